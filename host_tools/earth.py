"""WGS-84 earth model for the host's navigation: constants, radii, normal gravity, rates.

Frames as in ``rins-model.md`` section 2: the navigation frame is local level
east-north-up (ENU), the body frame right-forward-up. Angles in rad unless the name
says ``_deg``. References: Groves, "Principles of GNSS, Inertial, and Multisensor
Integrated Navigation Systems", 2nd ed. (2013), sections 2.4 and 2.4.7 (eqs. 2.105,
2.106, 2.134, 2.139); NIMA TR8350.2 (WGS-84). The firmware has its own earth model:
the two are written separately on purpose (the host relies only on the DBC).
"""

from __future__ import annotations

import numpy as np

#: WGS-84 semi-major axis, m.
A_M = 6378137.0
#: WGS-84 flattening.
FLATTENING = 1.0 / 298.257223563
#: WGS-84 first eccentricity squared.
E2 = FLATTENING * (2.0 - FLATTENING)
#: WGS-84 semi-minor axis, m.
B_M = A_M * (1.0 - FLATTENING)
#: Earth rotation rate (WGS-84), rad/s (``rins-model.md`` section 2).
OMEGA_IE_RAD_S = 7.292115e-5
#: WGS-84 geocentric gravitational constant, m^3/s^2.
MU_M3_S2 = 3.986004418e14
#: Normal gravity at the equator and at the poles (WGS-84), m/s^2.
G_EQUATOR_MPS2 = 9.7803253359
G_POLE_MPS2 = 9.8321849378
#: Standard gravity (for micro-g), m/s^2.
G0_MPS2 = 9.80665
#: Somigliana's constant k = (b g_p) / (a g_e) - 1 (Groves eq. 2.134).
_SOMIGLIANA_K = (B_M * G_POLE_MPS2) / (A_M * G_EQUATOR_MPS2) - 1.0
#: m = omega^2 a^2 b / mu (Groves eq. 2.139).
_M_RATIO = OMEGA_IE_RAD_S**2 * A_M**2 * B_M / MU_M3_S2
#: One nautical mile, m.
NMI_M = 1852.0


def radii_of_curvature(lat_rad, height_m=0.0):
    """Meridian and transverse radii of curvature plus height, (R_N + h, R_E + h) in m.

    Groves eqs. 2.105 (meridian, north-south) and 2.106 (transverse, east-west).
    """
    s2 = np.sin(lat_rad) ** 2
    w = 1.0 - E2 * s2
    r_meridian = A_M * (1.0 - E2) / w**1.5
    r_transverse = A_M / np.sqrt(w)
    return r_meridian + height_m, r_transverse + height_m


def normal_gravity(lat_rad, height_m=0.0):
    """Magnitude of WGS-84 normal gravity (gravitation plus centrifugal), m/s^2.

    Somigliana's formula on the ellipsoid (Groves eq. 2.134) with the second-order
    height correction (Groves eq. 2.139).
    """
    s2 = np.sin(lat_rad) ** 2
    g0 = G_EQUATOR_MPS2 * (1.0 + _SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2 * s2)
    h = height_m
    return g0 * (1.0 - 2.0 / A_M * (1.0 + FLATTENING + _M_RATIO - 2.0 * FLATTENING * s2) * h
                 + 3.0 * h * h / A_M**2)


def omega_ie_n(lat_rad) -> np.ndarray:
    """Earth rate in ENU, W_e (0, cos L, sin L), rad/s (``rins-model.md`` section 8)."""
    return OMEGA_IE_RAD_S * np.array([0.0, np.cos(lat_rad), np.sin(lat_rad)])


def schuler_period_s(lat_rad, height_m=0.0) -> float:
    """Schuler period 2 pi sqrt(R / g) with R the geometric mean radius, s (about 84.4 min)."""
    r_n, r_e = radii_of_curvature(lat_rad, height_m)
    return float(2.0 * np.pi * np.sqrt(np.sqrt(r_n * r_e) / normal_gravity(lat_rad, height_m)))


def _elementary_rotation(angle_rad, i: int, j: int) -> np.ndarray:
    """Right-handed rotation in the (i, j) plane: [[c, -s], [s, c]] there, 1 on the axis."""
    angle = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    axis = 3 - i - j
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    out[..., j, j] = c
    return out


def rotation_x(angle_rad) -> np.ndarray:
    """Right-handed elementary rotation about x (vectorised: angle (...) -> (..., 3, 3))."""
    return _elementary_rotation(angle_rad, 1, 2)


def rotation_y(angle_rad) -> np.ndarray:
    """Right-handed elementary rotation about y (vectorised)."""
    return _elementary_rotation(angle_rad, 2, 0)


def rotation_z(angle_rad) -> np.ndarray:
    """Right-handed elementary rotation about z (vectorised)."""
    return _elementary_rotation(angle_rad, 0, 1)


def dcm_body_to_nav_deg(heading_deg, pitch_deg, roll_deg) -> np.ndarray:
    """C_b^n for ENU navigation and right-forward-up body axes.

    Heading: the body's forward (y) axis from north, clockwise; pitch: nose up about
    the body's x (right) axis; roll: right wing down about the body's y axis.
    C_b^n = Rz(-heading) Rx(pitch) Ry(roll); identity for the level, north-pointing
    vehicle (``rins-model.md`` section 2). Vectorised: angles (...) give (..., 3, 3).
    """
    h, p, r = (np.radians(np.asarray(a, dtype=float)) for a in (heading_deg, pitch_deg, roll_deg))
    return rotation_z(-h) @ rotation_x(p) @ rotation_y(r)


def hpr_from_dcm_deg(C_b_n) -> np.ndarray:
    """(heading, pitch, roll) in deg of C_b^n = Rz(-heading) Rx(pitch) Ry(roll) (inverse of
    :func:`dcm_body_to_nav_deg`; heading in [-180, 180), pitch in [-90, 90]); vectorised (..., 3)."""
    from scipy.spatial.transform import Rotation
    C = np.asarray(C_b_n, dtype=float)
    zxy = Rotation.from_matrix(C.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True)
    return np.stack([-zxy[:, 0], zxy[:, 1], zxy[:, 2]], -1).reshape(C.shape[:-2] + (3,))


def dcm_platform_to_body(outer_rad, inner_rad) -> np.ndarray:
    """C_p^b = Rz(alpha) Rx(beta), the gimbal geometry (``rins-model.md`` section 3); vectorised."""
    return rotation_z(outer_rad) @ rotation_x(inner_rad)

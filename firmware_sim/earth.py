"""The emulator's earth: WGS-84 constants, normal gravity, earth rate, the vehicle's attitude.

Frames (rins-model.md section 2): navigation frame n = local level east-north-up (ENU),
body frame b = right-forward-up. Written independently of the host's earth model on
purpose (the two programs share only the DBC).

References: NIMA TR8350.2, "Department of Defense World Geodetic System 1984" (3rd ed.),
eqs. 4-1 (Somigliana) and 4-3 (height correction); Groves, "Principles of GNSS, Inertial,
and Multisensor Integrated Navigation Systems", 2nd ed., eqs. 2.134 and 2.139.
"""

from __future__ import annotations

import math

import numpy as np

#: WGS-84 semi-major axis a, m.
SEMI_MAJOR_AXIS_M = 6378137.0
#: WGS-84 flattening f.
FLATTENING = 1.0 / 298.257223563
#: Semi-minor axis b = a (1 - f), m.
SEMI_MINOR_AXIS_M = SEMI_MAJOR_AXIS_M * (1.0 - FLATTENING)
#: First eccentricity squared e^2 = f (2 - f).
ECCENTRICITY_SQ = FLATTENING * (2.0 - FLATTENING)
#: Earth rotation rate W_e, rad/s.
EARTH_RATE_RAD_S = 7.292115e-5
#: Geocentric gravitational constant GM (with the atmosphere), m^3/s^2.
GM_M3_S2 = 3.986004418e14
#: Normal gravity on the ellipsoid at the equator and at the poles, m/s^2 (TR8350.2 table 3.4).
GAMMA_EQUATOR_MPS2 = 9.7803253359
GAMMA_POLE_MPS2 = 9.8321849378
#: Standard gravity, m/s^2: the unit of micro-g (1 ug = 9.80665e-6 m/s^2, docs/config.md).
STANDARD_GRAVITY_MPS2 = 9.80665

_K_SOMIGLIANA = (SEMI_MINOR_AXIS_M * GAMMA_POLE_MPS2) / (SEMI_MAJOR_AXIS_M * GAMMA_EQUATOR_MPS2) - 1.0
_M_GEODETIC = EARTH_RATE_RAD_S**2 * SEMI_MAJOR_AXIS_M**2 * SEMI_MINOR_AXIS_M / GM_M3_S2


def normal_gravity_mps2(latitude_rad: float, height_m: float = 0.0) -> float:
    """Magnitude of WGS-84 normal gravity (gravitation plus centrifugal), m/s^2.

    Somigliana's closed formula on the ellipsoid,
    ``gamma_0 = gamma_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L)`` (TR8350.2 eq. 4-1,
    Groves eq. 2.134), times the second-order height correction
    ``1 - 2 h / a (1 + f + m - 2 f sin^2 L) + 3 h^2 / a^2`` (TR8350.2 eq. 4-3,
    Groves eq. 2.139). It points along the ellipsoid normal: (0, 0, -gamma) in ENU.
    """
    s2 = math.sin(latitude_rad) ** 2
    gamma0 = GAMMA_EQUATOR_MPS2 * (1.0 + _K_SOMIGLIANA * s2) / math.sqrt(1.0 - ECCENTRICITY_SQ * s2)
    a = SEMI_MAJOR_AXIS_M
    correction = (1.0 - 2.0 * height_m / a * (1.0 + FLATTENING + _M_GEODETIC - 2.0 * FLATTENING * s2)
                  + 3.0 * height_m**2 / a**2)
    return gamma0 * correction


def radii_of_curvature_m(latitude_rad: float, height_m: float = 0.0) -> tuple[float, float]:
    """Meridian and transverse radii plus the height, ``(R_N + h, R_E + h)``, m.

    ``R_N = a (1 - e^2) / (1 - e^2 sin^2 L)^1.5``, ``R_E = a / sqrt(1 - e^2 sin^2 L)``
    (Groves eqs. 2.105, 2.106).
    """
    w = 1.0 - ECCENTRICITY_SQ * math.sin(latitude_rad) ** 2
    return (SEMI_MAJOR_AXIS_M * (1.0 - ECCENTRICITY_SQ) / (w * math.sqrt(w)) + height_m,
            SEMI_MAJOR_AXIS_M / math.sqrt(w) + height_m)


def earth_rate_n(latitude_rad: float) -> np.ndarray:
    """Earth rate in the ENU navigation frame, ``omega_ie_n = W_e (0, cos L, sin L)``, rad/s.

    rins-model.md section 8.
    """
    return EARTH_RATE_RAD_S * np.array([0.0, math.cos(latitude_rad), math.sin(latitude_rad)])


def rot_x(angle_rad: float) -> np.ndarray:
    """Right-handed elementary rotation about x (maps rotated-frame vectors into the base)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Right-handed elementary rotation about y."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Right-handed elementary rotation about z."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def dcm_body_to_nav_rad(heading_rad: float, pitch_rad: float, roll_rad: float) -> np.ndarray:
    """``C_b_n`` for a right-forward-up body in the ENU frame, ``Rz(-heading) Rx(pitch) Ry(roll)``.

    Convention (docs/config.md ``[site]``): heading = angle of the forward axis y_b from
    north, clockwise seen from above (90 deg: forward points east); pitch = rotation about
    the right axis x_b, positive nose up; roll = rotation about the forward axis y_b,
    positive right side down. All zero: ``C_b_n = I`` (level, pointing north).
    """
    return rot_z(-heading_rad) @ rot_x(pitch_rad) @ rot_y(roll_rad)

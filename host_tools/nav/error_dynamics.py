"""The error dynamics of a static INS as matrices: x_dot = A x + u, no integration here.

State x = (phi_E, phi_N, phi_U, dv_E, dv_N, dv_U, dE, dN) (``N_STATES``), attitude error
by C_hat = (I - [phi x]) C, errors computed minus true, position errors in m, ENU.

- :func:`linear_system_matrix`: the full linearised local-level model (Titterton &
  Weston, 2nd ed., section 12.3.1, eqs. 12.6-12.10: earth rate, transport rate,
  Schuler coupling), the ``linear`` model's and ``sequences.conditions``' full model;
- :func:`simplified_system_matrix`: the paper's equations (rins-model.md section 5:
  f^n x phi and dp = dv only), the ``simplified`` model's.

Only numpy and ``host_tools.earth``: the sequence analysis uses these without the
navigation's numba kernels.
"""

from __future__ import annotations

import numpy as np

from host_tools.earth import OMEGA_IE_RAD_S, normal_gravity, omega_ie_n, radii_of_curvature

N_STATES = 8
PHI, DV, POS = slice(0, 3), slice(3, 6), slice(6, 8)


def skew(v: np.ndarray) -> np.ndarray:
    """[v x], the cross-product matrix."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def linear_system_matrix(lat_rad: float, height_m: float = 0.0) -> np.ndarray:
    """A of x_dot = A x + u for the full static-base model (8 x 8).

    Parameters
    ----------
    lat_rad : float
        Latitude, rad.
    height_m : float
        Height above the ellipsoid, m.

    Returns
    -------
    ndarray, shape (8, 8)
        phi_dot = -omega_ie^n x phi + d(omega_ie^n) + d(omega_en^n), dv_dot = f^n x phi
        - 2 omega_ie^n x dv, dp_dot = dv (Titterton & Weston eqs. 12.6-12.10, v = 0);
        the vertical channel held.
    """
    r_n, r_e = radii_of_curvature(lat_rad, height_m)
    g = float(normal_gravity(lat_rad, height_m))
    s, c = np.sin(lat_rad), np.cos(lat_rad)
    w_ie = omega_ie_n(lat_rad)
    A = np.zeros((N_STATES, N_STATES))
    A[PHI, PHI] = -skew(w_ie)
    A[PHI, 7] = OMEGA_IE_RAD_S * np.array([0.0, -s, c]) / r_n      # d(omega_ie) from dN
    A[0, 4] = -1.0 / r_n                                             # d(omega_en) from dv
    A[1, 3] = 1.0 / r_e
    A[2, 3] = np.tan(lat_rad) / r_e
    A[DV, PHI] = skew(np.array([0.0, 0.0, g]))                     # f^n x phi
    A[DV, DV] = -2.0 * skew(w_ie)                                  # Coriolis
    A[5, :] = 0.0                                                    # vertical channel held
    A[:, 5] = 0.0
    A[6, 3] = A[7, 4] = 1.0
    return A


def simplified_system_matrix(lat_rad: float, height_m: float = 0.0) -> np.ndarray:
    """A of the section-5 equations on the state (phi, dv, dE, dN): only f^n x phi and dp = dv."""
    A = np.zeros((N_STATES, N_STATES))
    A[3:6, 0:3] = skew(np.array([0.0, 0.0, float(normal_gravity(lat_rad, height_m))]))
    A[5, :] = 0.0
    A[6, 3] = A[7, 4] = 1.0
    return A

"""The accelerometer's 12 error terms per motion and per dwell: the velocity error they add.

Simplified model of rins-model.md section 5 (vehicle at rest and level, earth rate
neglected, IMU at the gimbal centre): the velocity error grows by ``dv_dot = C_p^n df`` with
``df = b_a + (S_a + M_a) f^p`` (section 4, ``f`` for ``w``). At rest the specific force is
``f^n = (0, 0, g)``, so ``f^p = C_p^n^T f^n = g C_p^b^T e_z = g (0, sin beta, cos beta)``:
gravity stays on the platform's z axis (``+g`` at A and D, ``-g`` at B and C) through an
outer motion and turns in the platform's y-z plane through an inner one. Per unit term the
body-frame acceleration error is::

    bias b_j:             C_p^b e_j
    matrix term E (S, M): g C_p^b E C_p^b^T e_z       (E = e_i e_j^T for m_ij and s_i)

The accelerometer errors do not move the attitude error in this model, so they enter the
velocity and position conditions (7.3, 7.4) directly: ``dv = integral C_p^n df dt`` and
``dp = integral (P - t) C_p^n df dt`` over the period.

Closed form per motion (rotation_moments): the bias row is the attitude moment of C_p^b
times ``e_j``, the matrix rows the gravity-product moments contracted with E. Over a whole
motion (u = pi) both are exact in units of 2 and pi/2::

    dv(motion) = (2 n2 + (pi/2) n_half) b / W      (bias, per m/s^2)
    dv(motion) = (2 n2 + (pi/2) n_half) g e / W    (scale factor or misalignment e)

(for instance ``Ax+`` gives ``+pi/2 g ma_yz/W`` north: the y accelerometer sees ``g cos beta``
on its z input while beta turns). A dwell of T_d at an attitude adds
``(C_p^b b + g C_p^b E C_p^b^T e_z) T_d`` with integer matrices (``+-ba_x``, ``+-g ma_xz``...),
which cancel over equal dwells at A, B, C and D.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.integrate import quad_vec

from host_tools.earth import dcm_platform_to_body
from host_tools.sequences.motion_errors import ERROR_TERMS, TERMS, C_p_b_attitude, ErrorTerm, attitude_angles_rad
from host_tools.sequences.motions import ATTITUDES, MOTIONS, Motion
from host_tools.sequences.rotation_moments import (
    attitude_moments_b,
    gravity_product_coefficients,
    gravity_product_moments_b,
    rotation_terms,
)

#: The 12 accelerometer terms, in the order of the gyro's TERMS: "ba_x" is the accelerometer's b_x.
ACCEL_TERMS = tuple(f"{name[0]}a{name[1:]}" for name in TERMS)
ACCEL_BIAS_TERMS = ACCEL_TERMS[:3]
#: The same unit forms as the gyro's: a bias vector or a matrix E (M[i][j] = m_ij).
ACCEL_ERROR_TERMS: tuple[ErrorTerm, ...] = tuple(ErrorTerm(a, t.bias, t.matrix) for a, t in zip(ACCEL_TERMS, ERROR_TERMS))
#: (symbol, per rate) in the formulas: dv = (2 n2 + (pi/2) n_half) b/W or ... g e/W.
ACCEL_SYMBOLS = tuple((name if name in ACCEL_BIAS_TERMS else f"g {name}", True) for name in ACCEL_TERMS)
_BIASES = np.array([t.bias for t in ACCEL_ERROR_TERMS])       # (12, 3)
_MATRICES = np.array([t.matrix for t in ACCEL_ERROR_TERMS])   # (12, 3, 3)
_IS_BIAS = np.array([t.is_bias for t in ACCEL_ERROR_TERMS])


def _per_term(attitude_moments: np.ndarray, product_moments: np.ndarray, g_mps2: float) -> np.ndarray:
    """(K, 12, 3) body frame: bias rows from C moments (K, 3, 3), matrix rows from product moments
    (K, 3, 3, 3) contracted with each term's E, times g."""
    bias = np.einsum("kij,tj->kti", attitude_moments, _BIASES)
    matrix = g_mps2 * np.einsum("kijm,tjm->kti", product_moments, _MATRICES)
    return np.where(_IS_BIAS[None, :, None], bias, matrix)


def motion_accel_moments_b(motion: Motion, rate_rad_s: float, g_mps2: float,
                           turned_rad: float = math.pi) -> np.ndarray:
    """(3, 12, 3): [k] = integral (T - t)^k / k! C_p^b df dt over the motion (up to ``turned_rad``),
    per unit term, body frame: k = 0 the velocity error it adds (m/s), k = 1 the position error."""
    to_time = np.array([rate_rad_s ** -(k + 1) for k in range(3)])[:, None, None]
    return _per_term(attitude_moments_b(motion, turned_rad), gravity_product_moments_b(motion, turned_rad),
                     g_mps2) * to_time


def dwell_accel_moments_b(attitude: str, dwell_s: float, g_mps2: float) -> np.ndarray:
    """(3, 12, 3): the same for a dwell of ``dwell_s`` at ``attitude`` (constant C_p^b)."""
    return exact_dwell_accel_errors(attitude)[None] * _g_scale(g_mps2)[None, :, None] * np.array(
        [dwell_s ** (k + 1) / math.factorial(k + 1) for k in range(3)])[:, None, None]


def _g_scale(g_mps2: float) -> np.ndarray:
    return np.where(_IS_BIAS, 1.0, g_mps2)


@lru_cache(maxsize=None)
def exact_motion_accel_errors(code: int) -> np.ndarray:
    """(12, 3, 2) int, body frame: the velocity error of motion ``code`` per unit term as
    (n2, n_half), meaning ``(2 n2 + (pi/2) n_half) / W``, times g for the matrix terms."""
    a0, _, b1 = rotation_terms(code)
    p0, _, p1s, _, _ = gravity_product_coefficients(code)
    # u = pi: integral C = pi A0 + 2 B1; integral C[ij] C[2m] = pi P0 + 2 P1s (rotation_moments)
    n2 = np.where(_IS_BIAS[:, None], _BIASES @ b1.T, np.einsum("ijm,tjm->ti", p1s, _MATRICES))
    n_half = np.where(_IS_BIAS[:, None], 2 * (_BIASES @ a0.T), 2 * np.einsum("ijm,tjm->ti", p0, _MATRICES))
    out = np.rint(np.stack([n2, n_half], axis=-1)).astype(np.int64)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=None)
def exact_dwell_accel_errors(attitude: str) -> np.ndarray:
    """(12, 3) int, body frame: velocity error per second of dwell at ``attitude`` per unit term,
    times g for the matrix terms: ``C b`` and ``C E C^T e_z``."""
    C = C_p_b_attitude(attitude)
    bias = _BIASES @ C.T
    matrix = np.einsum("ij,tjm,m->ti", C, _MATRICES, C[2])
    out = np.rint(np.where(_IS_BIAS[:, None], bias, matrix)).astype(np.int64)
    out.flags.writeable = False
    return out


def exact_accel_to_float(exact: np.ndarray, rate_rad_s: float, g_mps2: float) -> np.ndarray:
    """Evaluate (..., 12, 3, 2) exact motion errors: (..., 12, 3) m/s per unit term."""
    values = 2.0 * exact[..., 0] + 0.5 * math.pi * exact[..., 1]
    return values * (_g_scale(g_mps2) / rate_rad_s)[:, None]


def motion_accel_closed_form(motion: Motion, rate_rad_s: float, g_mps2: float,
                             C_b_n: np.ndarray | None = None) -> np.ndarray:
    """(12, 3) velocity error of a motion per unit accelerometer term, nav frame, m/s."""
    C_b_n = np.eye(3) if C_b_n is None else C_b_n
    return exact_accel_to_float(exact_motion_accel_errors(motion.code), rate_rad_s, g_mps2) @ C_b_n.T


def motion_accel_numerical(motion: Motion, rate_rad_s: float, g_mps2: float,
                           C_b_n: np.ndarray | None = None) -> np.ndarray:
    """(12, 3) the same by adaptive quadrature of ``C_p^n df``, an independent path: the gimbal
    angles advance at +-W, ``C_p^n = C_b^n Rz(alpha) Rx(beta)``, ``f^p = C_p^n^T (0, 0, g)``."""
    C_b_n = np.eye(3) if C_b_n is None else C_b_n
    alpha0, beta0 = attitude_angles_rad(motion.start)
    alpha_dot = motion.sign * rate_rad_s if motion.axis == "z" else 0.0
    beta_dot = motion.sign * rate_rad_s if motion.axis == "x" else 0.0
    f_n = np.array([0.0, 0.0, g_mps2])

    def accel_error_n(t: float) -> np.ndarray:
        C_p_n = C_b_n @ dcm_platform_to_body(alpha0 + alpha_dot * t, beta0 + beta_dot * t)
        df = _BIASES + _MATRICES @ (C_p_n.T @ f_n)          # (12, 3) platform frame
        return df @ C_p_n.T

    result, _ = quad_vec(accel_error_n, 0.0, math.pi / rate_rad_s, epsabs=1e-13, epsrel=1e-13)
    return result


def _horizontal_excitation(code_or_attitude) -> np.ndarray:
    """(12,) bool: the term's horizontal (body x, y = E, N at heading 0) acceleration error is not
    identically zero along the motion (int code) or dwell (attitude letter)."""
    if isinstance(code_or_attitude, str):
        return exact_dwell_accel_errors(code_or_attitude)[:, :2].any(axis=1)
    bias = np.einsum("cij,tj->cti", rotation_terms(code_or_attitude), _BIASES)
    matrix = np.einsum("cijm,tjm->cti", np.array(gravity_product_coefficients(code_or_attitude)), _MATRICES)
    return np.where(_IS_BIAS, np.abs(bias[:, :, :2]).max(axis=(0, 2)), np.abs(matrix[:, :, :2]).max(axis=(0, 2))) > 0


def accel_excited(motions) -> np.ndarray:
    """(12,) bool: terms a sequence's motions or dwells excite horizontally (simplified model)."""
    excited = np.zeros(len(ACCEL_TERMS), dtype=bool)
    for motion in motions:
        excited |= _horizontal_excitation(motion.code) | _horizontal_excitation(motion.end)
    return excited


def accel_never_excited_terms() -> tuple[str, ...]:
    """Accelerometer terms no motion and no dwell of this gimbal excites horizontally: those fed
    by the platform x input, which gravity never reaches (f^p = g (0, sin beta, cos beta))."""
    silent = ~accel_excited(MOTIONS)
    for attitude in ATTITUDES:
        silent &= ~_horizontal_excitation(attitude)
    return tuple(name for name, s in zip(ACCEL_TERMS, silent) if s)


def accel_motion_table(rate_rad_s: float, g_mps2: float) -> list[dict]:
    """One row per motion: ``exact`` (12, 3, 2) and ``closed``, ``numerical`` (12, 3) velocity
    errors per unit accelerometer term, nav frame (C_b^n = I), m/s (biases per m/s^2)."""
    return [{"motion": motion, "exact": exact_motion_accel_errors(motion.code),
             "closed": motion_accel_closed_form(motion, rate_rad_s, g_mps2),
             "numerical": motion_accel_numerical(motion, rate_rad_s, g_mps2)} for motion in MOTIONS]

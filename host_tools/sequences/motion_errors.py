"""The 16 gimbal motions: gyro rates (paper Table 1) and attitude errors (Table 2).

The simplified error model of rins-model.md sections 5 and 6, vehicle at rest and
the earth rate neglected: ``phi_dot = -C_p^n dw`` with ``dw = (S + M) w_bp^p + b``.
Every constant error term enters linearly, so one term at a time with unit size:

* bias ``b_j``:        ``dw = e_j``            (rad/s per rad/s of bias)
* scale factor ``s_j``: ``dw = e_j w_j``
* misalignment ``m_ij``: ``dw = e_i w_j``      (M[i][j] = m_ij: output axis i senses input axis j)

During a motion the platform rate ``w_bp^p = W u_p`` is constant in the platform frame
(``u_p``: outer motion ``sign * Rx(beta0)^T e_z``, inner ``sign * e_x``), so the
attitude error of a motion is ``-K c`` with ``K = integral C_p^b(u) du`` over the turned
angle u in [0, pi], and ``c = e_j / W`` for a bias, ``c = E u_p`` otherwise.
With the start angles at 0 or 180 degrees, ``K`` is exactly ``2 K2 + pi Kpi`` with
integer matrices (rins-model.md section 6): a perpendicular bias gives +-2 b/W, an axial
one +-pi b/W, a scale factor +-pi s, a misalignment +-2 m. Those integer pairs are the
exact keys the designer matches on.

Higher moments ``integral (pi - u)^k / k! C_p^b(u) du`` (k = 1, 2; rotation_moments)
give the integral and the double integral of phi over a motion (conditions.py, 7.3, 7.4).
Everything is first computed in the body frame (C_p^b); ``C_b^n`` is constant (the
vehicle at rest), applied last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.integrate import quad_vec

from host_tools.earth import dcm_platform_to_body, rotation_x
from host_tools.sequences.motions import ATTITUDE_ANGLES_DEG, MOTIONS, Motion
from host_tools.sequences.rotation_moments import rotation_terms

#: The 12 gyro error terms, in this order everywhere (arrays of shape (12, ...)).
TERMS = ("b_x", "b_y", "b_z", "s_x", "s_y", "s_z",
         "m_xy", "m_xz", "m_yx", "m_yz", "m_zx", "m_zy")
BIAS_TERMS = TERMS[:3]
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class ErrorTerm:
    """One error term as a rate error ``dw = bias + E w`` per unit of the term."""

    name: str
    bias: np.ndarray      # (3,) rate error independent of the rate, platform frame
    matrix: np.ndarray    # (3, 3) E: rate error per platform rate

    @property
    def is_bias(self) -> bool:
        return bool(self.bias.any())


def _error_term(name: str) -> ErrorTerm:
    kind, axes = name.split("_")
    bias, matrix = np.zeros(3), np.zeros((3, 3))
    if kind == "b":
        bias[_AXIS_INDEX[axes]] = 1.0
    elif kind == "s":
        matrix[_AXIS_INDEX[axes], _AXIS_INDEX[axes]] = 1.0
    else:
        matrix[_AXIS_INDEX[axes[0]], _AXIS_INDEX[axes[1]]] = 1.0
    return ErrorTerm(name, bias, matrix)


ERROR_TERMS: tuple[ErrorTerm, ...] = tuple(_error_term(name) for name in TERMS)


def attitude_angles_rad(attitude: str) -> tuple[float, float]:
    """(alpha, beta) of an attitude, rad."""
    alpha_deg, beta_deg = ATTITUDE_ANGLES_DEG[attitude]
    return math.radians(alpha_deg), math.radians(beta_deg)


@lru_cache(maxsize=None)
def C_p_b_attitude(attitude: str) -> np.ndarray:
    """C_p^b = Rz(alpha) Rx(beta) at a rest attitude, exactly (entries 0, +-1); read-only."""
    C = np.rint(dcm_platform_to_body(*attitude_angles_rad(attitude)))
    C.flags.writeable = False
    return C


def C_p_b_motion(motion: Motion, turned_rad) -> np.ndarray:
    """C_p^b after turning ``turned_rad`` (0..pi) into ``motion``; vectorised over the angle."""
    alpha0, beta0 = attitude_angles_rad(motion.start)
    turned = motion.sign * np.asarray(turned_rad, dtype=float)
    if motion.axis == "z":
        return dcm_platform_to_body(alpha0 + turned, beta0 + 0.0 * turned)
    return dcm_platform_to_body(alpha0 + 0.0 * turned, beta0 + turned)


def rate_direction_p(motion: Motion) -> np.ndarray:
    """u_p: the platform rate w_bp^p during ``motion`` per unit gimbal rate (Table 1).

    Outer: ``sign * Rx(beta)^T e_z`` (+-e_z from A and D, -+e_z from B and C);
    inner: ``sign * e_x``. Exact (entries 0, +-1).
    """
    _, beta0 = attitude_angles_rad(motion.start)
    if motion.axis == "z":
        return np.rint(motion.sign * rotation_x(beta0).T @ np.array([0.0, 0.0, 1.0]))
    return np.array([float(motion.sign), 0.0, 0.0])


@lru_cache(maxsize=None)
def exact_motion_integral(code: int) -> tuple[np.ndarray, np.ndarray]:
    """K = integral C_p^b du over the motion as integer matrices (K2, Kpi): K = 2 K2 + pi Kpi.

    With ``C_p^b(u) = A0 + A1 cos u + B1 sin u`` (rotation_moments): K2 = B1, Kpi = A0.
    """
    a0, _, b1 = rotation_terms(code)
    return b1, a0


def term_forcing_p(motion: Motion, term: ErrorTerm) -> np.ndarray:
    """c with dphi = -K c: e_j for a bias (in units of 1/W), E u_p otherwise (exact)."""
    return term.bias if term.is_bias else term.matrix @ rate_direction_p(motion)


@lru_cache(maxsize=None)
def exact_motion_errors(code: int) -> np.ndarray:
    """(12, 3, 2) int: the attitude error of a motion, body frame, per term.

    [t, axis] = (n2, npi) meaning (2 n2 + pi npi), in units of 1/W for the biases
    (rad per rad/s of bias) and of rad per unit error otherwise. Table 2 of the paper.
    """
    motion = MOTIONS[code]
    k2, kpi = exact_motion_integral(code)
    out = np.zeros((len(TERMS), 3, 2), dtype=np.int64)
    for t, term in enumerate(ERROR_TERMS):
        c = np.rint(term_forcing_p(motion, term)).astype(np.int64)
        out[t, :, 0] = -(k2 @ c)
        out[t, :, 1] = -(kpi @ c)
    out.flags.writeable = False
    return out


def exact_to_float(exact: np.ndarray, rate_rad_s: float) -> np.ndarray:
    """Evaluate (..., 12, 3, 2) exact errors at gimbal rate W: (..., 12, 3) rad per unit error."""
    values = 2.0 * exact[..., 0] + math.pi * exact[..., 1]
    scale = np.ones(len(TERMS))
    scale[: len(BIAS_TERMS)] = 1.0 / rate_rad_s
    return values * scale[:, None]


def motion_errors_closed_form(motion: Motion, rate_rad_s: float, C_b_n: np.ndarray | None = None) -> np.ndarray:
    """(12, 3) attitude error of a motion per unit error term, nav frame, rad (Table 2)."""
    C_b_n = np.eye(3) if C_b_n is None else C_b_n
    return exact_to_float(exact_motion_errors(motion.code), rate_rad_s) @ C_b_n.T


def motion_errors_numerical(motion: Motion, rate_rad_s: float, C_b_n: np.ndarray | None = None) -> np.ndarray:
    """(12, 3) the same as the closed form, by adaptive quadrature of phi_dot = -C_p^n dw.

    An independent path: the gimbal angles advance at +-W, ``C_p^n = C_b^n Rz(alpha)
    Rx(beta)`` and the platform rate ``w_bp^p = alpha_dot Rx(beta)^T e_z + beta_dot e_x``
    (the gimbal kinematics) are formed at each instant, then ``dw = b + (S + M) w``.
    """
    C_b_n = np.eye(3) if C_b_n is None else C_b_n
    alpha0, beta0 = attitude_angles_rad(motion.start)
    alpha_dot = motion.sign * rate_rad_s if motion.axis == "z" else 0.0
    beta_dot = motion.sign * rate_rad_s if motion.axis == "x" else 0.0
    biases = np.array([t.bias for t in ERROR_TERMS])        # (12, 3)
    matrices = np.array([t.matrix for t in ERROR_TERMS])    # (12, 3, 3)

    def phi_dot(t: float) -> np.ndarray:
        alpha, beta = alpha0 + alpha_dot * t, beta0 + beta_dot * t
        C_p_n = C_b_n @ dcm_platform_to_body(alpha, beta)
        omega_p = alpha_dot * rotation_x(beta).T @ np.array([0.0, 0.0, 1.0]) + beta_dot * np.array([1.0, 0.0, 0.0])
        dw = biases + matrices @ omega_p                     # (12, 3)
        return -(dw @ C_p_n.T)

    result, _ = quad_vec(phi_dot, 0.0, math.pi / rate_rad_s, epsabs=1e-13, epsrel=1e-13)
    return result


def _pi_text(count: int, half_pi: bool) -> str:
    """|count| pi (or |count| pi/2) as text: 'pi', '3 pi', 'pi/2', '3 pi/2'."""
    halves = abs(count) * (1 if half_pi else 2)
    if halves % 2:
        return "pi/2" if halves == 1 else f"{halves} pi/2"
    return "pi" if halves == 2 else f"{halves // 2} pi"


def format_exact(n2: int, npi: int, symbol: str, per_rate: bool, half_pi: bool = False) -> str:
    """Render (2 n2 + pi npi) * symbol [/W] as text, e.g. '+2 b_y/W', '-pi s_z', '0';
    with ``half_pi`` the second count is in units of pi/2 (the accelerometer's)."""
    parts = []
    for count, is_pi in ((n2, False), (npi, True)):
        if count:
            parts.append(("+" if count > 0 else "-") + (_pi_text(count, half_pi) if is_pi else str(2 * abs(count))))
    if not parts:
        return "0"
    coefficient = " ".join(parts)
    if len(parts) > 1:
        coefficient = f"({coefficient})"
    return f"{coefficient} {symbol}" + ("/W" if per_rate else "")


#: (symbol, per rate) of each gyro term in the formulas: the biases' errors scale with 1/W.
GYRO_SYMBOLS = tuple((name, name in BIAS_TERMS) for name in TERMS)


def format_axis_errors(exact_axis: np.ndarray, symbols=GYRO_SYMBOLS, half_pi: bool = False) -> str:
    """One nav axis of a motion's (or sequence's) exact error as a sum of terms, e.g. '+2 b_y/W +2 m_yz'."""
    pieces = [format_exact(int(exact_axis[t, 0]), int(exact_axis[t, 1]), symbol, per_rate, half_pi)
              for t, (symbol, per_rate) in enumerate(symbols)]
    pieces = [p for p in pieces if p != "0"]
    return " ".join(pieces) if pieces else "0"


def never_excited_terms() -> tuple[str, ...]:
    """Terms no motion and no dwell of this gimbal excites (simplified model), by structure.

    A term is never excited when its exact attitude error is zero in every one of the
    16 motions and it has no dwell effect (only biases act at rest). With rotations about
    the platform's x and z axes only, these are the terms fed by the y input axis.
    """
    exact = np.array([exact_motion_errors(code) for code in range(len(MOTIONS))])
    silent = ~exact.any(axis=(0, 2, 3))
    return tuple(name for t, name in enumerate(TERMS) if silent[t] and not ERROR_TERMS[t].is_bias)


def motion_table(rate_rad_s: float) -> list[dict]:
    """One row per motion: its geometry, gyro rate (Table 1), per-term attitude error (Table 2).

    Each row holds ``closed`` and ``numerical`` (12, 3) arrays in the nav frame (C_b^n = I),
    rad per unit term (biases per rad/s), and ``exact`` (12, 3, 2) integer keys.
    """
    rows = []
    for motion in MOTIONS:
        rows.append({
            "motion": motion,
            "omega_p": rate_rad_s * rate_direction_p(motion),
            "exact": exact_motion_errors(motion.code),
            "closed": motion_errors_closed_form(motion, rate_rad_s),
            "numerical": motion_errors_numerical(motion, rate_rad_s),
        })
    return rows


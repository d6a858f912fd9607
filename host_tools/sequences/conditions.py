"""The conditions on a rotation sequence (rins-model.md section 7), per error term.

One numbering, rins-model.md's: 1 attitude, 2 dwell (these two and feasibility make a
sequence optimal, sequences/verdict.py), 3 velocity, 4 position (graded).

The period and where it starts (the convention of conditions 3 and 4):
the device aligns at rest at the start attitude, then runs the sequence as
``motion 1, dwell 1, motion 2, dwell 2, ..., motion N, dwell N`` and repeats it.
``phi(0) = 0`` at the start of the first motion: that is the end of the alignment,
the only instant at which the attitude error is known to be zero, and the instant
from which the navigation error grows. So

* ``int_phi`` = integral of phi over one period ``[0, P]`` (P = N (pi/W + T_d));
  the velocity error it causes per period is ``dv_E = -g int_phi_N``,
  ``dv_N = +g int_phi_E`` (rins-model.md section 5, ``dv_dot = f^n x phi``);
* ``mean_tilt`` = ``int_phi / P``: the constant tilt that would cause the same
  velocity error over the period;
* ``double_int_phi`` = integral over [0, P] of integral over [0, t] of phi
  = integral (P - t) phi(t) dt; the position error it causes in one period from
  zero velocity error is ``dp_E = -g double_int_N``, ``dp_N = +g double_int_E``;
* the accelerometer terms (sequences/accel_errors.py) add ``dv = integral C_p^n df dt``
  and ``dp = integral (P - t) C_p^n df dt`` directly (they do not move phi).

phi(t) is piecewise: linear in the dwells (bias only, ``-C_p^n b``), and sums of
``sin``/``cos`` of the turned angle during motions; the accelerometer error is constant in
the dwells and a trigonometric polynomial of the turned angle (up to the second harmonic)
during motions. All are integrated in closed form segment by segment
(sequences/rotation_moments.py), so the integrals are exact up to rounding. Everything
is computed in the body frame per unit error term and rotated by the constant C_b^n at
the end (the vehicle is at rest).

Condition tests: 1 (attitude) is exact, on the integer keys (2 n2 + pi npi);
2 (dwell) is exact, on the dwell time per attitude (equal dwell after every
motion, so on the count of motions ending at each attitude); 3 and 4 are graded, and a
term's residual counts as cancelled when ``|residual| <= 1e-9 * P^k * V`` where ``V`` is
the total variation bound of phi (gyro, k = 1, 2) or of the velocity error (accelerometer,
k = 0, 1) over the period (the sum of the |change| over every segment).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from host_tools.earth import dcm_body_to_nav_deg, normal_gravity, omega_ie_n
from host_tools.exceptions import UsageError
from host_tools.nav.error_dynamics import linear_system_matrix
from host_tools.sequences.accel_errors import (
    ACCEL_ERROR_TERMS,
    ACCEL_TERMS,
    accel_excited,
    accel_never_excited_terms,
    dwell_accel_moments_b,
    motion_accel_moments_b,
)
from host_tools.sequences.motion_errors import (
    ERROR_TERMS,
    TERMS,
    C_p_b_attitude,
    C_p_b_motion,
    exact_motion_errors,
    never_excited_terms,
    rate_direction_p,
)
from host_tools.sequences.motions import ATTITUDES, Motion, check_chain, gimbal_travel_deg, parse_sequence
from host_tools.sequences.rotation_moments import attitude_moments_b

#: Every error term the velocity and position conditions grade: the gyro's 12, then the
#: accelerometer's 12 (arrays of shape (24, ...) follow this order).
ALL_TERMS = TERMS + ACCEL_TERMS
_N_GYRO = len(TERMS)

#: Relative tolerance of "cancelled" in conditions 3 and 4 (see the module docstring).
RELATIVE_TOLERANCE = 1e-9

#: Nominal 1-sigma sizes of the error terms, for the norms that rank sequences: a
#: navigation-grade IMU, the sizes of config/navgrade.toml. Gyro: 0.01 deg/h bias, 10 ppm
#: scale factor, 10 arcsec misalignment; accelerometer: 50 ug bias, 10 ppm, 10 arcsec.
NOMINAL_BIAS_DPH = 0.01
NOMINAL_SCALE_PPM = 10.0
NOMINAL_MISALIGNMENT_ARCSEC = 10.0
NOMINAL_ACCEL_BIAS_UG = 50.0
_MICRO_G_MPS2 = 1e-6 * 9.80665


def nominal_term_sizes() -> np.ndarray:
    """(24,) the nominal size of each term of ALL_TERMS in SI (rad/s or m/s^2 for biases)."""
    misalignment = math.radians(NOMINAL_MISALIGNMENT_ARCSEC / 3600.0)
    gyro = {"b": math.radians(NOMINAL_BIAS_DPH) / 3600.0, "s": NOMINAL_SCALE_PPM * 1e-6, "m": misalignment}
    accel = {"b": NOMINAL_ACCEL_BIAS_UG * _MICRO_G_MPS2, "s": NOMINAL_SCALE_PPM * 1e-6, "m": misalignment}
    return np.array([gyro[name[0]] for name in TERMS] + [accel[name[0]] for name in ACCEL_TERMS])


def term_values(errors) -> np.ndarray:
    """(24,) signed term values in SI from an ``error_config.ErrorConfig`` (gyro, then accel).

    Per instrument, in the order of TERMS: bias, diag(S), then M[i][j] = m_ij.
    """
    def values(terms, instrument):
        return [term.bias @ instrument.bias + np.sum(term.matrix * instrument.scale_misalignment)
                for term in terms]

    return np.array(values(ERROR_TERMS, errors.gyro) + values(ACCEL_ERROR_TERMS, errors.accel))


NORM_DEFINITION = (
    f"RSS over the 24 terms (12 gyro, 12 accelerometer) and both horizontal axes, each term at "
    f"its size (nominal: gyro bias {NOMINAL_BIAS_DPH:g} deg/h, accelerometer bias "
    f"{NOMINAL_ACCEL_BIAS_UG:g} ug, scale factors {NOMINAL_SCALE_PPM:g} ppm, misalignments "
    f"{NOMINAL_MISALIGNMENT_ARCSEC:g} arcsec; or the --errors file's values): the 1-sigma "
    f"change per period for independent errors"
)


def require_positive(value: float, what: str) -> float:
    """Return ``value`` if finite and > 0, else raise UsageError naming ``what``."""
    if not (math.isfinite(value) and value > 0.0):
        raise UsageError(f"{what} must be a positive number, got {value:g}")
    return value


@dataclass(frozen=True)
class Segment:
    """One segment of the period: a motion or the dwell after it.

    moments: (3, 3, 3) [k] = integral (T - t)^k / k! C_p^b(t) dt over the segment (s^(k+1));
    forcing: (12, 3) gyro rate error per unit term, platform frame, so phi_dot = -C_p^b forcing;
    accel_moments: (3, 12, 3) [k] = integral (T - t)^k / k! C_p^b df dt per unit accelerometer term.
    """

    duration_s: float
    moments: np.ndarray
    forcing: np.ndarray
    accel_moments: np.ndarray
    motion: Motion | None = None
    attitude: str | None = None


def _angle_to_time(rate_rad_s: float) -> np.ndarray:
    """(3, 1, 1) 1 / W^(k+1): turns the angle moments of rotation_moments into time moments."""
    return np.array([rate_rad_s ** -(k + 1) for k in range(3)])[:, None, None]


def motion_segment(motion: Motion, rate_rad_s: float, g_mps2: float) -> Segment:
    """The segment of a motion at gimbal rate W (rad/s), gravity g (m/s^2)."""
    omega_p = rate_rad_s * rate_direction_p(motion)
    forcing = np.array([t.bias + t.matrix @ omega_p for t in ERROR_TERMS])
    return Segment(math.pi / rate_rad_s, attitude_moments_b(motion) * _angle_to_time(rate_rad_s), forcing,
                   motion_accel_moments_b(motion, rate_rad_s, g_mps2), motion=motion)


def dwell_segment(attitude: str, dwell_s: float, g_mps2: float) -> Segment:
    """The segment of a dwell at an attitude: only the gyro bias acts (w = 0)."""
    C = C_p_b_attitude(attitude)
    moments = np.array([C * dwell_s ** (k + 1) / math.factorial(k + 1) for k in range(3)])
    forcing = np.array([t.bias for t in ERROR_TERMS])
    return Segment(dwell_s, moments, forcing, dwell_accel_moments_b(attitude, dwell_s, g_mps2), attitude=attitude)


def period_segments(motions, rate_rad_s: float, dwell_s: float, g_mps2: float) -> list[Segment]:
    """The period as the device runs it: motion 1, dwell 1, ..., motion N, dwell N."""
    segments = []
    for motion in motions:
        segments.append(motion_segment(motion, rate_rad_s, g_mps2))
        segments.append(dwell_segment(motion.end, dwell_s, g_mps2))
    return segments


def _zeros() -> np.ndarray:
    return np.zeros((_N_GYRO, 3))


@dataclass
class PeriodState:
    """Per unit term, body frame, (12, 3) each: phi, its integral and double integral (gyro
    terms), the velocity and position error (accelerometer terms)."""

    phi: np.ndarray = field(default_factory=_zeros)
    int_phi: np.ndarray = field(default_factory=_zeros)
    double_int_phi: np.ndarray = field(default_factory=_zeros)
    accel_dv: np.ndarray = field(default_factory=_zeros)
    accel_dp: np.ndarray = field(default_factory=_zeros)

    def advance(self, segment: Segment) -> tuple[np.ndarray, np.ndarray]:
        """Propagate over a segment in closed form; returns its dphi and its accelerometer dv (12, 3)."""
        T = segment.duration_s
        g0, g1, g2 = (-(segment.forcing @ segment.moments[k].T) for k in range(3))
        self.double_int_phi = self.double_int_phi + self.int_phi * T + self.phi * T * T / 2.0 + g2
        self.int_phi = self.int_phi + self.phi * T + g1
        self.phi = self.phi + g0
        a0, a1 = segment.accel_moments[0], segment.accel_moments[1]
        self.accel_dp = self.accel_dp + self.accel_dv * T + a1
        self.accel_dv = self.accel_dv + a0
        return g0, a0


def propagate_period(segments) -> tuple[PeriodState, np.ndarray, np.ndarray]:
    """Run the segments from rest; returns the end state and the total variation bounds (12, 3)
    of phi (gyro terms) and of the velocity error (accelerometer terms)."""
    state = PeriodState()
    variation, accel_variation = _zeros(), _zeros()
    for segment in segments:
        dphi, dv = state.advance(segment)
        variation += np.abs(dphi)
        accel_variation += np.abs(dv)
    return state, variation, accel_variation


def _horizontal_swap(int_phi: np.ndarray) -> np.ndarray:
    """(12, 2) (-x_N, x_E): what ``f^n x`` turns an integral of phi into, per unit g."""
    return np.stack([-int_phi[:, 1], int_phi[:, 0]], axis=1)


@dataclass
class Validation:
    """Everything the validator reports, per unit error term (arrays (12, 3) in ENU)."""

    motions: list[Motion]
    rate_rad_s: float
    dwell_s: float
    C_b_n: np.ndarray
    g_mps2: float
    period_s: float
    motion_residual_exact: np.ndarray      # (12, 3, 2) body frame, (2 n2 + pi npi) [/W]
    motion_residual: np.ndarray            # (12, 3)
    dwell_time_s: dict[str, float]
    dwell_residual: np.ndarray             # (12, 3)
    phi_end: np.ndarray                    # (12, 3)
    int_phi: np.ndarray                    # (12, 3) rad s per unit
    double_int_phi: np.ndarray             # (12, 3) rad s^2 per unit
    variation: np.ndarray                  # (12, 3)
    accel_dv: np.ndarray                   # (12, 3) m/s per unit accelerometer term (bias per m/s^2)
    accel_dp: np.ndarray                   # (12, 3) m per unit
    accel_variation: np.ndarray            # (12, 3)
    winding_deg: dict[str, dict[str, float]]
    never_excited: tuple[str, ...]         # of ALL_TERMS
    not_excited: tuple[str, ...]           # of ALL_TERMS

    @property
    def mean_tilt(self) -> np.ndarray:
        return self.int_phi / self.period_s

    @property
    def dv_mps(self) -> np.ndarray:
        """(24, 2) velocity error change per period (E, N) per unit term of ALL_TERMS, m/s."""
        return np.concatenate([self.g_mps2 * _horizontal_swap(self.int_phi), self.accel_dv[:, :2]])

    @property
    def dp_m(self) -> np.ndarray:
        """(24, 2) position error after one period from zero velocity error (E, N), m."""
        return np.concatenate([self.g_mps2 * _horizontal_swap(self.double_int_phi), self.accel_dp[:, :2]])

    def _cancelled(self, per_term: np.ndarray, gyro_power: int) -> np.ndarray:
        """(24,) |residual| within RELATIVE_TOLERANCE of its scale: P^k times the variation bound,
        in the units of dv_mps / dp_m (k = 1, 2 for the gyro's integrals of phi, 0, 1 for the accelerometer)."""
        P = self.period_s
        scale = np.concatenate([self.g_mps2 * P**gyro_power * self.variation.sum(axis=1),
                                P ** (gyro_power - 1) * self.accel_variation.sum(axis=1)])
        return np.all(np.abs(per_term) <= RELATIVE_TOLERANCE * scale[:, None], axis=1)

    @property
    def attitude_ok(self) -> np.ndarray:
        """(12,) condition 1 per gyro term, exact."""
        return ~self.motion_residual_exact.any(axis=(1, 2))

    @property
    def dwell_ok(self) -> bool:
        """Condition 2: equal total dwell at A, B, C and D (exact: equal counts)."""
        return len(set(self.dwell_time_s.values())) == 1

    @property
    def optimal(self) -> bool:
        """Optimal in the paper's sense: (feasible and closed, checked on entry) conditions 1 and 2."""
        return bool(self.attitude_ok.all() and self.dwell_ok)

    @property
    def velocity_ok(self) -> np.ndarray:
        """(24,) condition 3 per term: its velocity residual per period is cancelled."""
        return self._cancelled(self.dv_mps, 1)

    @property
    def position_ok(self) -> np.ndarray:
        """(24,) condition 4 per term: its position residual after one period is cancelled."""
        return self._cancelled(self.dp_m, 2)

    def norm(self, per_term: np.ndarray, sizes: np.ndarray | None = None) -> float:
        """The ranking norm (NORM_DEFINITION) of a (24, 2) per-unit quantity."""
        sizes = nominal_term_sizes() if sizes is None else sizes
        return float(np.sqrt(np.sum((per_term * sizes[:, None]) ** 2)))


def validate_sequence(motions, rate_rad_s: float, dwell_s: float, start: str | None = None,
                      heading_deg: float = 0.0, latitude_deg: float = 37.0) -> Validation:
    """Check a sequence against conditions 1-4 and report per term (see the module docstring).

    Raises UsageError for an infeasible or open chain, or a non-positive rate or dwell.
    """
    motions = list(motions)
    check_chain(motions, start=start, closed=True)
    require_positive(rate_rad_s, "the gimbal rate")
    require_positive(dwell_s, "the dwell time")
    C_b_n = dcm_body_to_nav_deg(heading_deg, 0.0, 0.0)
    g_mps2 = float(normal_gravity(math.radians(latitude_deg)))
    segments = period_segments(motions, rate_rad_s, dwell_s, g_mps2)
    state, variation, accel_variation = propagate_period(segments)
    per_motion = np.array([exact_motion_errors(m.code) for m in motions])
    exact = per_motion.sum(axis=0)
    motion_residual = _zeros()
    dwell_residual = _zeros()
    for segment in segments:
        dphi = -(segment.forcing @ segment.moments[0].T)
        if segment.motion is not None:
            motion_residual += dphi
        else:
            dwell_residual += dphi
    dwell_time = {a: dwell_s * sum(m.end == a for m in motions) for a in ATTITUDES}
    excited = per_motion.any(axis=(0, 2, 3))
    never = never_excited_terms() + accel_never_excited_terms()
    gyro_silent = [name for t, name in enumerate(TERMS) if not excited[t] and not ERROR_TERMS[t].is_bias]
    accel_silent = [name for name, on in zip(ACCEL_TERMS, accel_excited(motions)) if not on]
    not_excited = tuple(name for name in gyro_silent + accel_silent if name not in never)
    to_nav = C_b_n.T
    return Validation(
        motions=motions, rate_rad_s=rate_rad_s, dwell_s=dwell_s, C_b_n=C_b_n, g_mps2=g_mps2,
        period_s=sum(s.duration_s for s in segments),
        motion_residual_exact=exact, motion_residual=motion_residual @ to_nav,
        dwell_time_s=dwell_time, dwell_residual=dwell_residual @ to_nav,
        phi_end=state.phi @ to_nav, int_phi=state.int_phi @ to_nav,
        double_int_phi=state.double_int_phi @ to_nav, variation=variation @ np.abs(to_nav),
        accel_dv=state.accel_dv @ to_nav, accel_dp=state.accel_dp @ to_nav,
        accel_variation=accel_variation @ np.abs(to_nav),
        winding_deg=gimbal_travel_deg(motions), never_excited=never, not_excited=not_excited,
    )


def validate_text(text: str, rate_dps: float, dwell_s: float, start: str | None = None,
                  heading_deg: float = 0.0, latitude_deg: float = 37.0) -> Validation:
    """parse_sequence + validate_sequence, the rate in deg/s."""
    require_positive(rate_dps, "--rate")
    return validate_sequence(parse_sequence(text), math.radians(rate_dps), dwell_s, start=start,
                             heading_deg=heading_deg, latitude_deg=latitude_deg)


def phi_history(result: Validation, periods: int = 2,
                points_per_segment: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """phi(t), its integral and the accelerometer terms' velocity error sampled over ``periods``
    periods, body frame, exact per point.

    Returns (t (n,), phi (n, 12, 3), int_phi (n, 12, 3), accel_dv (n, 12, 3)). Within a motion
    the partial moments up to the turned angle give them in closed form; within a dwell phi is
    linear and the accelerometer error constant.
    """
    zero = _zeros()
    times, phis, ints, accels = [0.0], [zero], [zero], [zero]
    state, t0 = PeriodState(), 0.0
    rate, g = result.rate_rad_s, result.g_mps2
    segments = period_segments(result.motions, rate, result.dwell_s, g) * periods
    for segment in segments:
        for frac in np.linspace(0.0, 1.0, points_per_segment + 1)[1:]:
            t = frac * segment.duration_s
            if segment.motion is not None:
                moments = attitude_moments_b(segment.motion, frac * math.pi) * _angle_to_time(rate)
                accel = motion_accel_moments_b(segment.motion, rate, g, frac * math.pi)[0]
            else:
                moments = dwell_segment(segment.attitude, t, g).moments
                accel = segment.accel_moments[0] * frac
            g0, g1 = (-(segment.forcing @ moments[k].T) for k in range(2))
            times.append(t0 + t)
            phis.append(state.phi + g0)
            ints.append(state.int_phi + state.phi * t + g1)
            accels.append(state.accel_dv + accel)
        state.advance(segment)
        t0 += segment.duration_s
    return np.array(times), np.array(phis), np.array(ints), np.array(accels)


@dataclass(frozen=True)
class FullModelPeriod:
    """One period of the full linear error dynamics per unit term (ENU), and what the
    simplified model misses: full minus simplified, for phi and dv at the period's end."""

    latitude_rad: float
    phi_end: np.ndarray      # (24, 3) rad per unit term of ALL_TERMS
    dv_end: np.ndarray       # (24, 3) m/s per unit term (vertical held)
    missed_phi: np.ndarray   # (24, 3)
    missed_dv: np.ndarray    # (24, 3)


#: Gauss-Legendre nodes per segment for the full model's forcing convolution: the
#: integrand is a trigonometric polynomial of the turned angle times expm(A t) with
#: |A| T ~ 1e-2, so 48 nodes integrate it to rounding.
_FULL_MODEL_NODES = 48


def full_model_period(result: Validation, latitude_rad: float) -> FullModelPeriod:
    """Integrate the full linear error model (host_tools.nav.error_dynamics: earth rate at the
    latitude, Coriolis, Schuler coupling) over the validated period, from zero errors,
    for each of the 24 terms of ALL_TERMS.

    x = (phi, dv, dE, dN), x_dot = A x + u. Gyro terms: u_phi = -C_p^n dw with the gyros
    seeing the earth rate too, dw = b + (S + M)(w_bp^p + C_n^p w_ie^n) (rins-model.md
    section 8). Accelerometer terms: u_dv = C_p^n df, df = b + (S + M) C_n^p f^n, the
    horizontal part (the vertical channel is held, as in host_tools.nav).
    Per segment x(T) = expm(A T) x(0) + integral expm(A (T - t)) u(t) dt, the integral
    by Gauss-Legendre quadrature.
    """
    from scipy.linalg import expm  # here: only --model full needs scipy.linalg

    A = linear_system_matrix(latitude_rad)
    w_ie_n = omega_ie_n(latitude_rad)
    f_n = np.array([0.0, 0.0, result.g_mps2])
    nodes, weights = np.polynomial.legendre.leggauss(_FULL_MODEL_NODES)
    matrices = np.array([t.matrix for t in ERROR_TERMS])   # (12, 3, 3), the same unit forms for both
    biases = np.array([t.bias for t in ERROR_TERMS])
    x = np.zeros((len(ALL_TERMS), A.shape[0]))
    for segment in period_segments(result.motions, result.rate_rad_s, result.dwell_s, result.g_mps2):
        T = segment.duration_s
        t = 0.5 * T * (nodes + 1.0)
        if segment.motion is not None:
            C_p_n = result.C_b_n @ C_p_b_motion(segment.motion, result.rate_rad_s * t)
            omega_bp_p = result.rate_rad_s * rate_direction_p(segment.motion)
        else:
            C_p_n = np.broadcast_to(result.C_b_n @ C_p_b_attitude(segment.attitude), (len(t), 3, 3))
            omega_bp_p = np.zeros(3)
        omega_p = omega_bp_p + np.einsum("kji,j->ki", C_p_n, w_ie_n)          # (k, 3)
        f_p = np.einsum("kji,j->ki", C_p_n, f_n)
        dw = biases[None] + np.einsum("tij,kj->kti", matrices, omega_p)       # (k, 12, 3)
        df = biases[None] + np.einsum("tij,kj->kti", matrices, f_p)
        u = np.zeros((len(t), len(ALL_TERMS), A.shape[0]))
        u[:, :_N_GYRO, :3] = -np.einsum("kij,ktj->kti", C_p_n, dw)
        u[:, _N_GYRO:, 3:5] = np.einsum("kij,ktj->kti", C_p_n, df)[:, :, :2]
        transitions = np.array([expm(A * (T - tk)) for tk in t])              # (k, 8, 8)
        forced = np.einsum("k,kij,ktj->ti", 0.5 * T * weights, transitions, u)
        x = x @ expm(A * T).T + forced
    phi_end, dv_end = x[:, :3], x[:, 3:6]
    simplified_phi = np.concatenate([result.phi_end, _zeros()])
    simplified_dv = np.zeros_like(dv_end)
    simplified_dv[:, :2] = result.dv_mps
    return FullModelPeriod(latitude_rad, phi_end, dv_end, phi_end - simplified_phi, dv_end - simplified_dv)

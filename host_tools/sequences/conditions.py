"""The conditions on a rotation sequence (rins-model.md section 7), per error term.

The period and where it starts (the convention of conditions 7.3 and 7.4):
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
  zero velocity error is ``dp_E = -g double_int_N``, ``dp_N = +g double_int_E``.

phi(t) is piecewise: linear in the dwells (bias only, ``-C_p^n b``), and sums of
``sin``/``cos`` of the turned angle during motions. Both are integrated in closed
form segment by segment (host_tools.sequences.motion_errors: moments of C_p^b), so the integrals
are exact up to rounding. Everything is computed in the body frame per unit error
term and rotated by the constant C_b^n at the end (the vehicle is at rest).

Condition tests: 1 (attitude) is exact, on the integer keys (2 n2 + pi npi);
2 (dwell) is exact, on the dwell time per attitude (equal dwell after every
motion, so on the count of motions ending at each attitude); 3 and 4 are floating
point: a term meets them when ``|integral| <= 1e-9 * P^k * V`` (k = 1, 2) where ``V``
is the total variation bound of phi over the period (sum of |dphi| of every segment).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from host_tools.earth import dcm_body_to_nav_deg, normal_gravity, omega_ie_n
from host_tools.exceptions import UsageError
from host_tools.nav.error_dynamics import linear_system_matrix
from host_tools.sequences.motion_errors import (
    ERROR_TERMS,
    TERMS,
    C_p_b_attitude,
    C_p_b_motion,
    exact_motion_errors,
    motion_moments_b,
    never_excited_terms,
    rate_direction_p,
)
from host_tools.sequences.motions import ATTITUDES, Motion, check_chain, gimbal_travel_deg, parse_sequence

#: Relative tolerance of conditions 3 and 4 (see the module docstring).
RELATIVE_TOLERANCE = 1e-9

#: Nominal 1-sigma sizes of the error terms, for the norms that rank sequences:
#: navigation-grade gyro, 0.01 deg/h bias, 10 ppm scale factor, 10 arcsec misalignment.
NOMINAL_BIAS_DPH = 0.01
NOMINAL_SCALE_PPM = 10.0
NOMINAL_MISALIGNMENT_ARCSEC = 10.0


def nominal_term_sizes() -> np.ndarray:
    """(12,) the nominal size of each term in SI (rad/s for biases, dimensionless otherwise)."""
    sizes = np.empty(len(TERMS))
    for t, name in enumerate(TERMS):
        kind = name[0]
        sizes[t] = {"b": math.radians(NOMINAL_BIAS_DPH) / 3600.0, "s": NOMINAL_SCALE_PPM * 1e-6,
                    "m": math.radians(NOMINAL_MISALIGNMENT_ARCSEC / 3600.0)}[kind]
    return sizes


def term_values(gyro) -> np.ndarray:
    """(12,) signed term values in SI from an ``error_config.InstrumentErrors`` (the gyro's).

    Order of TERMS: bias (rad/s), diag(S), then M[i][j] = m_ij.
    """
    return np.array([term.bias @ gyro.bias + np.sum(term.matrix * gyro.scale_misalignment)
                     for term in ERROR_TERMS])


NORM_DEFINITION = (
    f"RSS over the 12 gyro terms and both horizontal axes, each term at its nominal size "
    f"(bias {NOMINAL_BIAS_DPH:g} deg/h, scale factor {NOMINAL_SCALE_PPM:g} ppm, "
    f"misalignment {NOMINAL_MISALIGNMENT_ARCSEC:g} arcsec): the 1-sigma change per period "
    f"for independent errors"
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
    forcing: (12, 3) rate error per unit term, platform frame, so phi_dot = -C_p^b forcing.
    """

    duration_s: float
    moments: np.ndarray
    forcing: np.ndarray
    motion: Motion | None = None
    attitude: str | None = None


def _angle_to_time(rate_rad_s: float) -> np.ndarray:
    """(3, 1, 1) 1 / W^(k+1): turns the angle moments of motions.motion_moments_b into time moments."""
    return np.array([rate_rad_s ** -(k + 1) for k in range(3)])[:, None, None]


def motion_segment(motion: Motion, rate_rad_s: float) -> Segment:
    """The segment of a motion at gimbal rate W (rad/s)."""
    omega_p = rate_rad_s * rate_direction_p(motion)
    forcing = np.array([t.bias + t.matrix @ omega_p for t in ERROR_TERMS])
    return Segment(math.pi / rate_rad_s, motion_moments_b(motion) * _angle_to_time(rate_rad_s), forcing,
                   motion=motion)


def dwell_segment(attitude: str, dwell_s: float) -> Segment:
    """The segment of a dwell at an attitude: only the bias acts (w = 0)."""
    C = C_p_b_attitude(attitude)
    moments = np.array([C * dwell_s ** (k + 1) / math.factorial(k + 1) for k in range(3)])
    forcing = np.array([t.bias for t in ERROR_TERMS])
    return Segment(dwell_s, moments, forcing, attitude=attitude)


def period_segments(motions, rate_rad_s: float, dwell_s: float) -> list[Segment]:
    """The period as the device runs it: motion 1, dwell 1, ..., motion N, dwell N."""
    segments = []
    for motion in motions:
        segments.append(motion_segment(motion, rate_rad_s))
        segments.append(dwell_segment(motion.end, dwell_s))
    return segments


@dataclass
class PeriodState:
    """phi, its integral and double integral, (12, 3) per unit term, body frame."""

    phi: np.ndarray = field(default_factory=lambda: np.zeros((len(TERMS), 3)))
    int_phi: np.ndarray = field(default_factory=lambda: np.zeros((len(TERMS), 3)))
    double_int_phi: np.ndarray = field(default_factory=lambda: np.zeros((len(TERMS), 3)))

    def advance(self, segment: Segment) -> np.ndarray:
        """Propagate over a segment in closed form; returns the segment's dphi (12, 3)."""
        T = segment.duration_s
        g0, g1, g2 = (-(segment.forcing @ segment.moments[k].T) for k in range(3))
        self.double_int_phi = self.double_int_phi + self.int_phi * T + self.phi * T * T / 2.0 + g2
        self.int_phi = self.int_phi + self.phi * T + g1
        self.phi = self.phi + g0
        return g0


def propagate_period(segments) -> tuple[PeriodState, np.ndarray]:
    """Run the segments from phi = 0; returns the end state and the total variation bound (12, 3)."""
    state = PeriodState()
    variation = np.zeros((len(TERMS), 3))
    for segment in segments:
        variation += np.abs(state.advance(segment))
    return state, variation


@dataclass
class Validation:
    """Everything the validator reports, per unit error term (arrays (12, 3) in ENU, rad)."""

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
    winding_deg: dict[str, dict[str, float]]
    never_excited: tuple[str, ...]
    not_excited: tuple[str, ...]

    @property
    def mean_tilt(self) -> np.ndarray:
        return self.int_phi / self.period_s

    @property
    def dv_mps(self) -> np.ndarray:
        """(12, 2) velocity error change per period (E, N) per unit term, m/s."""
        return self.g_mps2 * np.stack([-self.int_phi[:, 1], self.int_phi[:, 0]], axis=1)

    @property
    def dp_m(self) -> np.ndarray:
        """(12, 2) position error after one period from zero velocity error (E, N), m."""
        return self.g_mps2 * np.stack([-self.double_int_phi[:, 1], self.double_int_phi[:, 0]], axis=1)

    def _small(self, values: np.ndarray, power: int) -> np.ndarray:
        scale = RELATIVE_TOLERANCE * self.period_s**power * self.variation.sum(axis=1)
        return np.all(np.abs(values) <= scale[:, None], axis=1)

    @property
    def attitude_ok(self) -> np.ndarray:
        """(12,) condition 1 per term, exact."""
        return ~self.motion_residual_exact.any(axis=(1, 2))

    @property
    def dwell_ok(self) -> bool:
        """Condition 2: equal total dwell at A, B, C and D (exact: equal counts)."""
        return len(set(self.dwell_time_s.values())) == 1

    @property
    def velocity_ok(self) -> np.ndarray:
        """(12,) condition 3 per term (horizontal components of int phi)."""
        return self._small(self.int_phi[:, :2], 1)

    @property
    def position_ok(self) -> np.ndarray:
        """(12,) condition 4 per term (horizontal components of the double integral)."""
        return self._small(self.double_int_phi[:, :2], 2)

    @property
    def meets_conditions_1_to_3(self) -> bool:
        return bool(self.attitude_ok.all() and self.dwell_ok and self.velocity_ok.all())

    def norm(self, per_term: np.ndarray, sizes: np.ndarray | None = None) -> float:
        """The ranking norm (NORM_DEFINITION) of a (12, 2) per-unit quantity."""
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
    segments = period_segments(motions, rate_rad_s, dwell_s)
    state, variation = propagate_period(segments)
    per_motion = np.array([exact_motion_errors(m.code) for m in motions])
    exact = per_motion.sum(axis=0)
    motion_residual = np.zeros((len(TERMS), 3))
    dwell_residual = np.zeros((len(TERMS), 3))
    for segment in segments:
        dphi = -(segment.forcing @ segment.moments[0].T)
        if segment.motion is not None:
            motion_residual += dphi
        else:
            dwell_residual += dphi
    dwell_time = {a: dwell_s * sum(m.end == a for m in motions) for a in ATTITUDES}
    excited = per_motion.any(axis=(0, 2, 3))
    never = never_excited_terms()
    not_excited = tuple(name for t, name in enumerate(TERMS)
                        if not excited[t] and not ERROR_TERMS[t].is_bias and name not in never)
    to_nav = C_b_n.T
    return Validation(
        motions=motions, rate_rad_s=rate_rad_s, dwell_s=dwell_s, C_b_n=C_b_n,
        g_mps2=float(normal_gravity(math.radians(latitude_deg))),
        period_s=sum(s.duration_s for s in segments),
        motion_residual_exact=exact, motion_residual=motion_residual @ to_nav,
        dwell_time_s=dwell_time, dwell_residual=dwell_residual @ to_nav,
        phi_end=state.phi @ to_nav, int_phi=state.int_phi @ to_nav,
        double_int_phi=state.double_int_phi @ to_nav, variation=variation @ np.abs(to_nav),
        winding_deg=gimbal_travel_deg(motions), never_excited=never, not_excited=not_excited,
    )


def validate_text(text: str, rate_dps: float, dwell_s: float, start: str | None = None,
                  heading_deg: float = 0.0, latitude_deg: float = 37.0) -> Validation:
    """parse_sequence + validate_sequence, the rate in deg/s."""
    require_positive(rate_dps, "--rate")
    return validate_sequence(parse_sequence(text), math.radians(rate_dps), dwell_s, start=start,
                             heading_deg=heading_deg, latitude_deg=latitude_deg)


def phi_history(motions, rate_rad_s: float, dwell_s: float, periods: int = 2,
                points_per_segment: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi(t) and its integral sampled over ``periods`` periods, body frame, exact per point.

    Returns (t (n,), phi (n, 12, 3), int_phi (n, 12, 3)). Within a motion the partial
    moments of C_p^b up to the turned angle give phi and its integral in closed form;
    within a dwell phi is linear.
    """
    times, phis, ints = [0.0], [np.zeros((len(TERMS), 3))], [np.zeros((len(TERMS), 3))]
    state, t0 = PeriodState(), 0.0
    segments = period_segments(motions, rate_rad_s, dwell_s) * periods
    for segment in segments:
        for frac in np.linspace(0.0, 1.0, points_per_segment + 1)[1:]:
            t = frac * segment.duration_s
            if segment.motion is not None:
                moments = motion_moments_b(segment.motion, frac * math.pi) * _angle_to_time(rate_rad_s)
            else:
                moments = dwell_segment(segment.attitude, t).moments
            g0, g1 = (-(segment.forcing @ moments[k].T) for k in range(2))
            times.append(t0 + t)
            phis.append(state.phi + g0)
            ints.append(state.int_phi + state.phi * t + g1)
        state.advance(segment)
        t0 += segment.duration_s
    return np.array(times), np.array(phis), np.array(ints)


@dataclass(frozen=True)
class FullModelPeriod:
    """One period of the full linear error dynamics per unit term (ENU), and what the
    simplified model misses: full minus simplified, for phi and dv at the period's end."""

    latitude_rad: float
    phi_end: np.ndarray      # (12, 3) rad per unit term
    dv_end: np.ndarray       # (12, 3) m/s per unit term (vertical held)
    missed_phi: np.ndarray   # (12, 3)
    missed_dv: np.ndarray    # (12, 3)


#: Gauss-Legendre nodes per segment for the full model's forcing convolution: the
#: integrand is a trigonometric polynomial of the turned angle times expm(A t) with
#: |A| T ~ 1e-2, so 48 nodes integrate it to rounding.
_FULL_MODEL_NODES = 48


def full_model_period(result: Validation, latitude_rad: float) -> FullModelPeriod:
    """Integrate the full linear error model (host_tools.nav.error_dynamics: earth rate at the
    latitude, Coriolis, Schuler coupling) over the validated period, from zero errors.

    x = (phi, dv, dE, dN), x_dot = A x + u, u_phi = -C_p^n dw with the gyros seeing the
    earth rate too: dw = b + (S + M)(w_bp^p + C_n^p w_ie^n) (rins-model.md section 8).
    Per segment x(T) = expm(A T) x(0) + integral expm(A (T - t)) u(t) dt, the integral
    by Gauss-Legendre quadrature.
    """
    from scipy.linalg import expm  # here: only --model full needs scipy.linalg

    A = linear_system_matrix(latitude_rad)
    w_ie_n = omega_ie_n(latitude_rad)
    nodes, weights = np.polynomial.legendre.leggauss(_FULL_MODEL_NODES)
    matrices = np.array([t.matrix for t in ERROR_TERMS])   # (12, 3, 3)
    biases = np.array([t.bias for t in ERROR_TERMS])
    x = np.zeros((len(TERMS), A.shape[0]))
    for segment in period_segments(result.motions, result.rate_rad_s, result.dwell_s):
        T = segment.duration_s
        t = 0.5 * T * (nodes + 1.0)
        if segment.motion is not None:
            C_p_n = result.C_b_n @ C_p_b_motion(segment.motion, result.rate_rad_s * t)
            omega_bp_p = result.rate_rad_s * rate_direction_p(segment.motion)
        else:
            C_p_n = np.broadcast_to(result.C_b_n @ C_p_b_attitude(segment.attitude), (len(t), 3, 3))
            omega_bp_p = np.zeros(3)
        omega_p = omega_bp_p + np.einsum("kji,j->ki", C_p_n, w_ie_n)          # (k, 3)
        dw = biases[None] + np.einsum("tij,kj->kti", matrices, omega_p)       # (k, 12, 3)
        u = np.zeros((len(t), len(TERMS), A.shape[0]))
        u[:, :, :3] = -np.einsum("kij,ktj->kti", C_p_n, dw)
        transitions = np.array([expm(A * (T - tk)) for tk in t])              # (k, 8, 8)
        forced = np.einsum("k,kij,ktj->ti", 0.5 * T * weights, transitions, u)
        x = x @ expm(A * T).T + forced
    phi_end, dv_end = x[:, :3], x[:, 3:6]
    simplified_dv = np.zeros_like(dv_end)
    simplified_dv[:, :2] = result.dv_mps
    return FullModelPeriod(latitude_rad, phi_end, dv_end, phi_end - result.phi_end, dv_end - simplified_dv)

"""host_tools.sequences.conditions: conditions 1-4 per term against numerical integration."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from host_tools.earth import dcm_body_to_nav_deg, dcm_platform_to_body, omega_ie_n, rotation_x
from host_tools.error_config import error_config_from_dict
from host_tools.nav.error_dynamics import linear_system_matrix
from host_tools.sequences.conditions import (
    ALL_TERMS,
    full_model_period,
    nominal_term_sizes,
    term_values,
    validate_sequence,
    validate_text,
)
from host_tools.sequences.motion_errors import ERROR_TERMS, TERMS
from host_tools.sequences.motions import MOTIONS, motion_from, parse_sequence

OPT8 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"
FLIP_Z = "Az+ Dz-"
BIASES = np.array([t.bias for t in ERROR_TERMS])      # the accelerometer terms have the same unit forms
MATRICES = np.array([t.matrix for t in ERROR_TERMS])
N = len(TERMS)


def _gimbal_schedule(motions, rate, dwell):
    """[(t0, t1, alpha0, beta0, alpha_dot, beta_dot)] for motion then dwell, from the angles."""
    out, t, alpha, beta = [], 0.0, 0.0, 0.0
    for m in motions:
        T = math.pi / rate
        a_dot = m.sign * rate if m.axis == "z" else 0.0
        b_dot = m.sign * rate if m.axis == "x" else 0.0
        out.append((t, t + T, alpha, beta, a_dot, b_dot))
        alpha, beta, t = alpha + a_dot * T, beta + b_dot * T, t + T
        out.append((t, t + dwell, alpha, beta, 0.0, 0.0))
        t += dwell
    return out


def _integrate(motions, rate, dwell, g, C_b_n=np.eye(3), A=None, with_earth_rate=False, lat=0.0, rtol=1e-12):
    """Numerically, per unit term of ALL_TERMS (24 rows): without A the simplified states
    (phi, int phi, double int phi) of the gyro rows and (dv, dp) of the accelerometer rows; with
    A the full linear state, u_phi = -C_p^n dw (gyro), u_dv = horizontal C_p^n df (accelerometer)."""
    size = 9 if A is None else A.shape[0]
    y = np.zeros(2 * N * size)
    f_n = np.array([0.0, 0.0, g])
    for t0, t1, alpha0, beta0, a_dot, b_dot in _gimbal_schedule(motions, rate, dwell):
        def rhs(t, y):
            x = y.reshape(2 * N, size)
            alpha, beta = alpha0 + a_dot * (t - t0), beta0 + b_dot * (t - t0)
            C = C_b_n @ dcm_platform_to_body(alpha, beta)
            omega = a_dot * rotation_x(beta).T @ np.array([0, 0, 1.0]) + np.array([b_dot, 0, 0])
            if with_earth_rate:
                omega = omega + C.T @ omega_ie_n(lat)
            phi_dot = -(BIASES + MATRICES @ omega) @ C.T
            accel = (BIASES + MATRICES @ (C.T @ f_n)) @ C.T
            out = np.zeros_like(x)
            if A is None:
                out[:N, 0:3], out[:N, 3:6], out[:N, 6:9] = phi_dot, x[:N, 0:3], x[:N, 3:6]
                out[N:, 0:3], out[N:, 3:6] = accel, x[N:, 0:3]
            else:
                out = x @ A.T
                out[:N, 0:3] += phi_dot
                out[N:, 3:5] += accel[:, :2]
            return out.reshape(-1)
        y = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=rtol, atol=1e-14).y[:, -1]
    return y.reshape(2 * N, size)


def _close(a, b, rel=1e-8, scale=None):
    scale = np.abs(b).max() if scale is None else scale
    return np.abs(a - b).max() <= rel * scale


@pytest.mark.parametrize("text, rate_dps, dwell_s", [(OPT8, 10.0, 10.0), (FLIP_Z, 3.0, 25.0),
                                                      ("Ax+ Bz- Cx- Dz+", 40.0, 1.5)])
def test_closed_form_integrals_equal_numerical(text, rate_dps, dwell_s):
    v = validate_text(text, rate_dps, dwell_s)
    y = _integrate(v.motions, math.radians(rate_dps), dwell_s, v.g_mps2)
    for t in range(N):
        excursion = v.variation[t].sum() + 1e-6   # scale of phi (rounding floor for never-excited terms)
        assert _close(v.phi_end[t], y[t, 0:3], scale=excursion)
        assert _close(v.int_phi[t], y[t, 3:6], scale=excursion * v.period_s)
        assert _close(v.double_int_phi[t], y[t, 6:9], scale=excursion * v.period_s**2)
        excursion = v.accel_variation[t].sum() + 1e-6   # scale of the accelerometer's dv
        assert _close(v.accel_dv[t], y[N + t, 0:3], rel=1e-9, scale=excursion)
        assert _close(v.accel_dp[t], y[N + t, 3:6], rel=1e-9, scale=excursion * v.period_s)
    assert np.abs(v.int_phi).max() > 1.0 and np.abs(v.accel_dp).max() > 1.0   # the integrals are not zero


def test_heading_rotates_the_results():
    motions = parse_sequence(OPT8)
    v = validate_sequence(motions, 0.2, 5.0, heading_deg=40.0)
    y = _integrate(motions, 0.2, 5.0, v.g_mps2, C_b_n=dcm_body_to_nav_deg(40.0, 0, 0))
    assert _close(v.int_phi, y[:N, 3:6])
    assert _close(v.accel_dp, y[N:, 3:6])
    v0 = validate_sequence(motions, 0.2, 5.0)
    assert v.norm(v.dv_mps) == pytest.approx(v0.norm(v0.dv_mps), rel=1e-12)
    assert v.norm(v.dp_m) == pytest.approx(v0.norm(v0.dp_m), rel=1e-12)


def test_opt8_is_optimal_and_its_residuals_are_graded():
    v = validate_text(OPT8, 10.0, 10.0, start="A")
    assert v.attitude_ok.all() and v.dwell_ok and v.optimal
    assert not v.velocity_ok.all() and not v.position_ok.all()     # graded: residuals remain
    assert v.velocity_ok[N:].all()          # the accelerometer's velocity error cancels over the period
    assert np.abs(v.phi_end).max() < 1e-12   # closed and cancelled: phi returns to zero
    assert v.winding_deg["inner"]["net"] == 720.0
    assert v.never_excited == ("s_y", "m_xy", "m_zy", "sa_x", "ma_yx", "ma_zx") and v.not_excited == ()


def test_flip_z_residuals_and_unobservable_terms():
    v = validate_text(FLIP_Z, 10.0, 10.0)
    residual = {TERMS[t] for t in np.flatnonzero(~v.attitude_ok)}
    assert residual == {"b_x", "b_y", "b_z"}      # E +4 b_y/W, N -4 b_x/W, U -2 pi b_z/W
    # no inner motion: the x-input gyro terms are not excited; gravity never leaves platform z
    # (the turning axis), so the y-input accelerometer terms and ba_z, sa_z act only vertically
    assert set(v.not_excited) == {"s_x", "m_yx", "m_zx", "ba_z", "sa_y", "sa_z", "ma_xy", "ma_zy"}
    assert not set(v.not_excited) & set(v.never_excited)
    assert not v.optimal


def test_full_model_equals_numerical_and_differs_from_simplified():
    lat = math.radians(37.0)
    v = validate_text("Ax+ Bz- Cx- Dz+", 10.0, 10.0, latitude_deg=37.0)
    full = full_model_period(v, lat)
    y = _integrate(v.motions, v.rate_rad_s, v.dwell_s, v.g_mps2, A=linear_system_matrix(lat),
                   with_earth_rate=True, lat=lat, rtol=1e-10)
    assert _close(full.phi_end, y[:, 0:3], 1e-7)
    assert _close(full.dv_end, y[:, 3:6], 1e-7)
    assert _close(full.dv_end[N:], y[N:, 3:6], 1e-7)
    s_y = TERMS.index("s_y")
    assert np.abs(full.phi_end[s_y]).max() > 0   # earth rate couples the never-excited terms
    assert np.abs(full.missed_dv).max() > 0
    ba_x = ALL_TERMS.index("ba_x")   # accelerometer terms: only the Coriolis and Schuler couplings differ (~1 %)
    assert 0 < np.abs(full.missed_dv[ba_x, :2]).max() < 3e-2 * np.abs(full.dv_end[ba_x, :2]).max()


def test_term_values_from_the_errors_file():
    config = error_config_from_dict({"errors": {"gyro": {"bias_dph": [1.0, 0, 0]},
                                                "accel": {"bias_ug": [0, 100.0, 0],
                                                          "misalignment_arcsec": [0, 0, 0, 20.0, 0, 0]}}})
    values = term_values(config)
    assert len(values) == len(ALL_TERMS) == 24
    assert values[ALL_TERMS.index("b_x")] == pytest.approx(math.radians(1.0) / 3600)
    assert values[ALL_TERMS.index("ba_y")] == pytest.approx(100e-6 * 9.80665)
    assert values[ALL_TERMS.index("ma_yz")] == pytest.approx(math.radians(20 / 3600))
    assert np.count_nonzero(values) == 3
    assert np.all(nominal_term_sizes() > 0) and len(nominal_term_sizes()) == 24


@given(st.lists(st.integers(0, 3), min_size=2, max_size=12), st.sampled_from("ABCD"))
@settings(max_examples=60, deadline=None)
def test_exact_attitude_test_agrees_with_the_float_residual(choices, start):
    """Random feasible chains closed by construction: exact keys and float sums tell the same."""
    motions, attitude = [], start
    for choice in choices:
        motion = MOTIONS[4 * "ABCD".index(attitude) + choice]
        motions.append(motion)
        attitude = motion.end
    if attitude != start:                       # close it the shortest way (one or two steps)
        for axis in "zx":
            motion = motion_from(attitude, axis, +1)
            if motion.end == start or motion_from(motion.end, "zx"[axis == "z"], +1).end == start:
                motions.append(motion)
                if motion.end != start:
                    motions.append(motion_from(motion.end, "zx"[axis == "z"], +1))
                break
    v = validate_sequence(motions, 0.3, 2.0)
    small = np.abs(v.motion_residual).max(axis=1) < 1e-9
    assert np.array_equal(v.attitude_ok, small)

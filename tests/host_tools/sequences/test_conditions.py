"""host_tools.sequences.conditions and rins-host validate: conditions 1-4 against numerical integration."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from host_tools.cli import main
from host_tools.earth import dcm_body_to_nav_deg, dcm_platform_to_body, omega_ie_n, rotation_x
from host_tools.nav.error_dynamics import linear_system_matrix
from host_tools.sequences.conditions import full_model_period, validate_sequence, validate_text
from host_tools.sequences.motion_errors import ERROR_TERMS, TERMS
from host_tools.sequences.motions import MOTIONS, motion_from, parse_sequence

OPT8 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"
OPT16 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+ Az- Dz- Ax- Bz+ Cx- Dx- Cz+ Bx-"
FLIP_Z = "Az+ Dz-"
BIASES = np.array([t.bias for t in ERROR_TERMS])
MATRICES = np.array([t.matrix for t in ERROR_TERMS])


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


def _integrate(motions, rate, dwell, C_b_n=np.eye(3), A=None, with_earth_rate=False, lat=0.0, rtol=1e-12):
    """Numerical phi (and int phi, double int) or the full linear state, per unit term."""
    n_terms = len(TERMS)
    size = 9 if A is None else A.shape[0]
    y = np.zeros(n_terms * size)
    for t0, t1, alpha0, beta0, a_dot, b_dot in _gimbal_schedule(motions, rate, dwell):
        def rhs(t, y):
            x = y.reshape(n_terms, size)
            alpha, beta = alpha0 + a_dot * (t - t0), beta0 + b_dot * (t - t0)
            C = C_b_n @ dcm_platform_to_body(alpha, beta)
            omega = a_dot * rotation_x(beta).T @ np.array([0, 0, 1.0]) + np.array([b_dot, 0, 0])
            if with_earth_rate:
                omega = omega + C.T @ omega_ie_n(lat)
            phi_dot = -(BIASES + MATRICES @ omega) @ C.T
            out = np.zeros_like(x)
            if A is None:
                out[:, 0:3], out[:, 3:6], out[:, 6:9] = phi_dot, x[:, 0:3], x[:, 3:6]
            else:
                out = x @ A.T
                out[:, 0:3] += phi_dot
            return out.reshape(-1)
        y = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=rtol, atol=1e-14).y[:, -1]
    return y.reshape(n_terms, size)


def _close(a, b, rel=1e-8, scale=None):
    scale = np.abs(b).max() if scale is None else scale
    return np.abs(a - b).max() <= rel * scale


@pytest.mark.parametrize("text, rate_dps, dwell_s", [(OPT8, 10.0, 10.0), (FLIP_Z, 3.0, 25.0),
                                                      ("Ax+ Bz- Cx- Dz+", 40.0, 1.5)])
def test_closed_form_integrals_equal_numerical(text, rate_dps, dwell_s):
    v = validate_text(text, rate_dps, dwell_s)
    y = _integrate(v.motions, math.radians(rate_dps), dwell_s)
    for t in range(len(TERMS)):
        excursion = v.variation[t].sum() + 1e-6   # scale of phi (rounding floor for never-excited terms)
        assert _close(v.phi_end[t], y[t, 0:3], scale=excursion)
        assert _close(v.int_phi[t], y[t, 3:6], scale=excursion * v.period_s)
        assert _close(v.double_int_phi[t], y[t, 6:9], scale=excursion * v.period_s**2)
    assert np.abs(v.int_phi).max() > 1.0   # the integrals are not zero


def test_heading_rotates_the_results():
    motions = parse_sequence(OPT8)
    v = validate_sequence(motions, 0.2, 5.0, heading_deg=40.0)
    y = _integrate(motions, 0.2, 5.0, C_b_n=dcm_body_to_nav_deg(40.0, 0, 0))
    assert _close(v.int_phi, y[:, 3:6])
    v0 = validate_sequence(motions, 0.2, 5.0)
    assert v.norm(v.dv_mps) == pytest.approx(v0.norm(v0.dv_mps), rel=1e-12)


def test_opt8_meets_attitude_and_dwell_but_not_velocity():
    v = validate_text(OPT8, 10.0, 10.0, start="A")
    assert v.attitude_ok.all() and v.dwell_ok
    assert not v.velocity_ok.all()
    assert np.abs(v.phi_end).max() < 1e-12   # closed and cancelled: phi returns to zero
    assert v.winding_deg["inner"]["net"] == 720.0
    assert v.never_excited == ("s_y", "m_xy", "m_zy") and v.not_excited == ()


def test_flip_z_residuals_and_unobservable_terms():
    v = validate_text(FLIP_Z, 10.0, 10.0)
    residual = {TERMS[t] for t in np.flatnonzero(~v.attitude_ok)}
    assert residual == {"b_x", "b_y", "b_z"}      # E +4 b_y/W, N -4 b_x/W, U -2 pi b_z/W
    assert set(v.not_excited) == {"s_x", "m_yx", "m_zx"}   # no inner motion
    assert not set(v.not_excited) & set(v.never_excited)
    assert not v.meets_conditions_1_to_3


def test_full_model_equals_numerical_and_differs_from_simplified():
    lat = math.radians(37.0)
    v = validate_text("Ax+ Bz- Cx- Dz+", 10.0, 10.0, latitude_deg=37.0)
    full = full_model_period(v, lat)
    y = _integrate(v.motions, v.rate_rad_s, v.dwell_s, A=linear_system_matrix(lat), with_earth_rate=True, lat=lat,
                   rtol=1e-10)
    assert _close(full.phi_end, y[:, 0:3], 1e-7)
    assert _close(full.dv_end, y[:, 3:6], 1e-7)
    s_y = TERMS.index("s_y")
    assert np.abs(full.phi_end[s_y]).max() > 0   # earth rate couples the never-excited terms
    assert np.abs(full.missed_dv).max() > 0


def _run(capsys, *argv):
    status = main(["validate", *argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_exit_statuses(capsys, tmp_path):
    assert _run(capsys, OPT16)[0] == 1          # feasible, meets 1 and 2, not 3
    assert _run(capsys, FLIP_Z)[0] == 1
    status, out, _ = _run(capsys, OPT8, "--json")
    data = json.loads(out)
    assert status == 1 and data["dwell_ok"] and all(data["attitude_ok"].values())
    png = tmp_path / "p.png"
    assert _run(capsys, OPT8, "--plot", str(png))[0] == 1
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("argv, message", [
    (["Az+ Qz+"], "unknown motion 'Qz+' at position 2"),
    (["Az+ Dx+"], "not closed: ends at C, started at A"),
    (["Az+ Ax+"], "step 2 'Ax+' starts at A but step 1 'Az+' ends at D"),
    ([OPT8, "--start", "B"], "step 1 'Az+' starts at A, not at the start attitude B"),
    ([OPT8, "--start", "E"], "start attitude 'E'"),
    ([OPT8, "--rate", "0"], "argument --rate: must be a finite number >= 1 and <= 100, got '0'"),
    ([OPT8, "--dwell", "-1"], "argument --dwell: must be a finite number > 0 and <= 86400, got '-1'"),
    ([OPT8, "--latitude", "95"], "argument --latitude: must be a finite number > -90 and < 90, got '95'"),
    ([OPT8, "--errors", "/nonexistent.toml"], "cannot read"),
])
def test_cli_bad_input_one_line_exit_2(capsys, argv, message):
    status, out, err = _run(capsys, *argv)
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and message in err


def test_errors_file_scales_the_terms(capsys, tmp_path):
    cfg = tmp_path / "e.toml"
    cfg.write_text("[errors.gyro]\nmisalignment_arcsec = [0, 0, 0, 20, 0, 0]\n[gimbal]\nrate_dps = 5\n")
    status, out, _ = _run(capsys, OPT8, "--errors", str(cfg), "--json")
    data = json.loads(out)
    assert data["rate_dps"] == pytest.approx(5.0)
    assert data["term_values"]["m_yz"] == pytest.approx(math.radians(20 / 3600))
    assert data["term_values"]["b_x"] == 0.0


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

"""host_tools.sequences.motion_errors: Table 1 and Table 2, closed form against numerical integration."""

import math

import numpy as np
import pytest

from host_tools.earth import dcm_body_to_nav_deg
from host_tools.sequences.motion_errors import (
    ERROR_TERMS,
    TERMS,
    C_p_b_attitude,
    C_p_b_motion,
    exact_motion_errors,
    format_axis_errors,
    motion_errors_closed_form,
    motion_errors_numerical,
    never_excited_terms,
    rate_direction_p,
)
from host_tools.sequences.motions import MOTIONS, motion_from

RATES_DPS = (1.0, 10.0, 73.0)


@pytest.mark.parametrize("rate_dps", RATES_DPS)
@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.name)
def test_closed_form_equals_quadrature(motion, rate_dps):
    rate = math.radians(rate_dps)
    closed = motion_errors_closed_form(motion, rate)
    numerical = motion_errors_numerical(motion, rate)
    assert np.abs(closed - numerical).max() < 1e-9
    assert np.abs(closed).max() > 1.0   # not trivially zero: 2/W or pi at least


@pytest.mark.parametrize("heading_deg", (30.0, -117.0))
def test_closed_form_equals_quadrature_with_heading(heading_deg):
    C_b_n = dcm_body_to_nav_deg(heading_deg, 0.0, 0.0)
    for motion in MOTIONS:
        a = motion_errors_closed_form(motion, 0.2, C_b_n)
        b = motion_errors_numerical(motion, 0.2, C_b_n)
        assert np.abs(a - b).max() < 1e-9


def test_worked_row_az_plus():
    """rins-model.md section 6: Az+: E +2 b_y/W + 2 m_yz, N -2 b_x/W - 2 m_xz, U -pi b_z/W - pi s_z."""
    exact = exact_motion_errors(0)
    assert [format_axis_errors(exact[:, a, :]) for a in range(3)] == [
        "+2 b_y/W +2 m_yz", "-2 b_x/W -2 m_xz", "-pi b_z/W -pi s_z"]
    W = 0.3
    closed = motion_errors_closed_form(MOTIONS[0], W)
    assert closed[TERMS.index("b_y"), 0] == pytest.approx(2 / W)
    assert closed[TERMS.index("b_z"), 2] == pytest.approx(-math.pi / W)


def test_attitudes_match_the_model_table():
    assert np.array_equal(C_p_b_attitude("A"), np.eye(3))
    assert np.array_equal(C_p_b_attitude("B"), np.diag([1.0, -1.0, -1.0]))
    assert np.array_equal(C_p_b_attitude("C"), np.diag([-1.0, 1.0, -1.0]))
    assert np.array_equal(C_p_b_attitude("D"), np.diag([-1.0, -1.0, 1.0]))
    for motion in MOTIONS:   # a motion ends at its end attitude
        assert np.allclose(C_p_b_motion(motion, math.pi), C_p_b_attitude(motion.end), atol=1e-15)


def test_gyro_rates_table_1():
    """Outer: +-W e_z from A and D, -+W e_z from B and C; inner: +-W e_x everywhere."""
    for att, z_sign in (("A", 1), ("D", 1), ("B", -1), ("C", -1)):
        for sign in (1, -1):
            assert np.array_equal(rate_direction_p(motion_from(att, "z", sign)), [0, 0, sign * z_sign])
            assert np.array_equal(rate_direction_p(motion_from(att, "x", sign)), [sign, 0, 0])


def test_rate_direction_is_the_kinematic_rate():
    """u_p from C^T dC/du by finite differences of C_p^b along the motion."""
    for motion in MOTIONS:
        h, u = 1e-6, 0.7
        dC = (C_p_b_motion(motion, u + h) - C_p_b_motion(motion, u - h)) / (2 * h)
        skew = C_p_b_motion(motion, u).T @ dC
        assert np.allclose([skew[2, 1], skew[0, 2], skew[1, 0]], rate_direction_p(motion), atol=1e-8)


def test_structure_of_table_2():
    """Perpendicular bias +-2/W, axial +-pi/W; scale factor +-pi on the axis; misalignment +-2."""
    for motion in MOTIONS:
        exact = exact_motion_errors(motion.code)
        axis_p = np.flatnonzero(rate_direction_p(motion))[0]
        for t, term in enumerate(ERROR_TERMS):
            n2, npi = exact[t, :, 0], exact[t, :, 1]
            if term.is_bias:
                j = int(np.flatnonzero(term.bias)[0])
                if j == axis_p:
                    assert not n2.any() and sorted(np.abs(npi)) == [0, 0, 1]
                else:
                    assert not npi.any() and sorted(np.abs(n2)) == [0, 0, 1]
            elif term.name[0] == "s":
                on_axis = term.matrix[axis_p, axis_p] == 1
                assert not n2.any() and sorted(np.abs(npi)) == ([0, 0, 1] if on_axis else [0, 0, 0])
            else:
                j = int(np.flatnonzero(term.matrix.any(axis=0))[0])   # input axis
                assert not npi.any() and sorted(np.abs(n2)) == ([0, 0, 1] if j == axis_p else [0, 0, 0])


def test_misalignment_independent_of_direction():
    for motion in MOTIONS:
        opposite = motion_from(motion.start, motion.axis, -motion.sign)
        for t, name in enumerate(TERMS):
            if name.startswith("m_"):
                assert np.array_equal(exact_motion_errors(motion.code)[t], exact_motion_errors(opposite.code)[t])


def test_never_excited_terms_are_those_of_the_y_input():
    assert never_excited_terms() == ("s_y", "m_xy", "m_zy")


def test_all_sixteen_motions_cancel():
    """The sum over all 16 motions vanishes exactly for every term (so any order cancels)."""
    assert not np.sum([exact_motion_errors(c) for c in range(16)], axis=0).any()


def test_every_bias_is_modulated_by_the_attitudes():
    """No bias keeps one direction in the nav frame over A-D (else no sequence could cancel it)."""
    for term in ERROR_TERMS[:3]:
        directions = {tuple(C_p_b_attitude(a) @ term.bias) for a in "ABCD"}
        assert len(directions) > 1


def test_cli_table_and_json(capsys):
    import json

    from host_tools.cli import main

    assert main(["motions"]) == 0
    out = capsys.readouterr().out
    assert "   0 Az+    A->D   +W z_p     +2 b_y/W +2 m_yz         -2 b_x/W -2 m_xz         -pi b_z/W -pi s_z" in out
    assert "never excited by this gimbal (no motion turns about the platform y axis): s_y, m_xy, m_zy" in out
    assert main(["motions", "--rate", "20", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    row = data["motions"][0]["errors"]["b_y"]
    assert row["closed"][0] == pytest.approx(2 / math.radians(20.0)) == row["numerical"][0]
    assert data["max_closed_vs_numerical_rad"] < 1e-9


def test_cli_bad_rate(capsys):
    from host_tools.cli import main

    assert main(["motions", "--rate", "-5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "argument --rate: must be a finite number >= 1 and <= 100" in err

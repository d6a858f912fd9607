"""Attitudes, the 16 motions, feasibility, travel limits and homing (rins-model.md section 3)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_sim.gimbal import (
    MOTIONS,
    Attitude,
    TravelLimits,
    Winding,
    first_travel_violation,
    first_unchained_step,
    homing_motions,
    is_closed,
    motion_from,
    parse_motions,
)
from firmware_sim.protocol import load_database
from firmware_sim.trajectory import GimbalTrajectory

DB = load_database()
DIAG = {Attitude.A: (1, 1, 1), Attitude.B: (1, -1, -1), Attitude.C: (-1, 1, -1), Attitude.D: (-1, -1, 1)}


def C_p_b(alpha_rad, beta_rad):
    ca, sa, cb, sb = math.cos(alpha_rad), math.sin(alpha_rad), math.cos(beta_rad), math.sin(beta_rad)
    Rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, cb, -sb], [0, sb, cb]])
    return Rz @ Rx


def test_codes_and_names_match_the_dbc_value_table():
    table = DB.get_message_by_name("SeqUploadStep").get_signal_by_name("MotionCode").choices
    assert [m.name for m in MOTIONS] == [str(table[i]) for i in range(16)]
    assert all(m.code == 4 * m.start + 2 * ("outer", "inner").index(m.axis) + (m.sign < 0) for m in MOTIONS)


def test_attitudes_are_the_diagonal_dcms_of_the_model():
    for att, diag in DIAG.items():
        w = Winding.of(att)
        assert np.allclose(C_p_b(w.outer * math.pi, w.inner * math.pi), np.diag(diag), atol=1e-12)
        assert Winding.of(att).attitude == att


@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.name)
def test_each_motion_turns_its_axis_180_deg_and_lands_on_its_end_attitude(motion):
    links = {("outer", Attitude.A): Attitude.D, ("outer", Attitude.D): Attitude.A,
             ("outer", Attitude.B): Attitude.C, ("outer", Attitude.C): Attitude.B,
             ("inner", Attitude.A): Attitude.B, ("inner", Attitude.B): Attitude.A,
             ("inner", Attitude.D): Attitude.C, ("inner", Attitude.C): Attitude.D}
    assert motion.end == links[(motion.axis, motion.start)]
    w0 = Winding.of(motion.start)
    traj = GimbalTrajectory(w0.outer * math.pi, w0.inner * math.pi)
    t_end = traj.rotate(motion.axis, motion.delta_rad, math.radians(10.0))
    assert t_end == pytest.approx(18.0)                    # pi / W at 10 deg/s
    a, b, a_dot, b_dot, *_ = traj.kinematics(np.array([9.0, t_end]))
    assert np.allclose(C_p_b(a[1], b[1]), np.diag(DIAG[motion.end]), atol=1e-12)
    rate = a_dot[0] if motion.axis == "outer" else b_dot[0]
    assert math.copysign(1, rate) == motion.sign          # the sign is the sign of the angle change
    assert w0.after(motion).attitude == motion.end


def test_a_motion_from_the_wrong_attitude_is_refused():
    with pytest.raises(ValueError, match="cannot start"):
        Winding().after(motion_from(Attitude.B, "outer", +1))


def test_parse_and_format():
    motions = parse_motions("Az+, Dz+  Ax+\tBz-")
    assert [m.name for m in motions] == ["Az+", "Dz+", "Ax+", "Bz-"]
    with pytest.raises(ValueError, match="'Ay\\+'"):
        parse_motions("Az+ Ay+")


def test_chain_and_closure():
    assert first_unchained_step(parse_motions("Az+ Dx+ Cz- Bx+"), Attitude.A) is None
    assert is_closed(parse_motions("Az+ Dx+ Cz- Bx+"), Attitude.A)
    assert first_unchained_step(parse_motions("Az+ Ax+"), Attitude.A) == 1
    assert first_unchained_step(parse_motions("Az+"), Attitude.B) == 0
    assert not is_closed(parse_motions("Az+ Dx+"), Attitude.A)
    assert not is_closed([], Attitude.A)


def test_travel_limits_peak_and_net():
    limits = TravelLimits(outer_deg=360.0, inner_deg=math.inf)
    assert first_travel_violation(parse_motions("Az+ Dz+ Az- Dz-"), Winding(), limits) is None
    assert first_travel_violation(parse_motions("Az+ Dz+ Az+ Dz+"), Winding(), limits) == 2
    assert first_travel_violation(parse_motions("Az+ Dz+"), Winding(), limits) == 2          # net +360
    assert first_travel_violation(parse_motions("Ax+ Bx+"), Winding(), limits) is None       # slip ring
    assert first_travel_violation(parse_motions("Az+ Dz-"), Winding(2, 0), limits) == 0      # already wound


@given(st.integers(-8, 8), st.integers(-8, 8), st.booleans(), st.booleans())
def test_homing_reaches_a_and_never_winds_further(outer, inner, outer_limited, inner_limited):
    limits = TravelLimits(720.0 * 3 if outer_limited else math.inf, 720.0 * 3 if inner_limited else math.inf)
    w = Winding(outer, inner)
    for motion in homing_motions(w, limits):
        w = w.after(motion)
        assert abs(w.outer) <= abs(outer) and abs(w.inner) <= abs(inner)
    assert w.attitude == Attitude.A
    assert (w.outer == 0) or not outer_limited
    assert (w.inner == 0) or not inner_limited
    assert len(homing_motions(Winding(outer, inner), TravelLimits())) <= 2

"""Tests of firmware_sim.trajectory: exact landing, continuity, derivatives, profile areas."""

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.trajectory import GimbalTrajectory

DEG = math.pi / 180.0
OPT16 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+ Az- Dz- Ax- Bz+ Cx- Dx- Cz+ Bx-".split()


def run_sequence(traj, motions, rate, dwell, accel=0.0):
    for m in motions:
        axis = "outer" if m[1] == "z" else "inner"
        delta = math.pi if m[2] == "+" else -math.pi
        end = traj.rotate(axis, delta, rate, accel)
        traj.hold_until(end + dwell)


def test_initial_profile_is_a_point_then_holds():
    traj = GimbalTrajectory(0.5, -0.25, t0_s=3.0)
    assert traj.end_time_s == 3.0
    a, b, ad, bd, add, bdd = traj.kinematics(np.array([3.0]))
    assert (a[0], b[0], ad[0], bd[0], add[0], bdd[0]) == (0.5, -0.25, 0, 0, 0, 0)
    traj.hold_until(10.0)
    traj.hold_until(5.0)  # never shortens
    assert traj.end_time_s == 10.0
    assert traj.breakpoints(0.0, 20.0).size == 1  # only the end
    with pytest.raises(ValueError, match="outside the profile"):
        traj.kinematics(np.array([10.5]))
    with pytest.raises(ValueError, match="outside the profile"):
        traj.kinematics(np.array([2.9]))


def test_instant_rate_move_timing_and_values():
    traj = GimbalTrajectory()
    rate = 10 * DEG
    end = traj.rotate("outer", math.pi, rate)
    assert end == pytest.approx(18.0, abs=1e-12)
    a, b, ad, bd, add, bdd = traj.kinematics(np.array([0.0, 9.0, 18.0]))
    np.testing.assert_allclose(a, [0.0, math.pi / 2, math.pi], atol=1e-15)
    np.testing.assert_array_equal(ad, [rate] * 3)
    np.testing.assert_array_equal(b, 0.0)
    np.testing.assert_array_equal(bd, 0.0)
    assert a[-1] == math.pi  # lands exactly on the target
    end2 = traj.rotate("inner", -math.pi, rate)
    a, b, *_ = traj.kinematics(np.array([end2]))
    assert (a[0], b[0]) == (math.pi, -math.pi)


def test_exact_landing_after_thousands_of_moves():
    traj = GimbalTrajectory()
    rate = 10 * DEG
    for _ in range(200):  # 3200 moves, zero net winding per OPT16 period
        run_sequence(traj, OPT16, rate, 10.0)
        traj.discard_before(traj.end_time_s - 1.0)
        assert traj.end_angles_rad == (0.0, 0.0)
    a, b, *_ = traj.kinematics(np.array([traj.end_time_s]))
    assert (a[0], b[0]) == (0.0, 0.0)
    # 3200 moves in the same direction: exactly the rounded 3200 * pi
    traj = GimbalTrajectory()
    for _ in range(3200):
        traj.rotate("inner", math.pi, rate)
    assert traj.end_angles_rad[1] == float(3200 * Fraction(math.pi))
    assert traj.kinematics(np.array([traj.end_time_s]))[1][0] == traj.end_angles_rad[1]


def test_breakpoints_are_segment_boundaries():
    traj = GimbalTrajectory()
    rate = 10 * DEG
    end1 = traj.rotate("outer", math.pi, rate)        # [0, 18]
    traj.hold_until(end1 + 10.0)                      # [18, 28]
    end2 = traj.rotate("inner", math.pi, rate, 5 * DEG)  # trapezoid: 2 s ramps, 16 s cruise
    assert end2 == pytest.approx(28.0 + 20.0)
    np.testing.assert_allclose(traj.breakpoints(-1.0, 100.0), [18, 28, 30, 46, 48], atol=1e-12)
    np.testing.assert_allclose(traj.breakpoints(18.0, 30.0), [28.0])
    assert traj.breakpoints(18.5, 27.5).size == 0


@pytest.mark.parametrize("accel_dps2, peak_dps, duration_s", [
    (5.0, 10.0, 20.0),                    # trapezoid: ramps 2 s, cruise 16 s
    (0.5625, 10.0, 18.0 + 10.0 / 0.5625),  # trapezoid, 177.8 deg of ramps, short cruise
    (0.5, math.sqrt(90.0), 2 * math.sqrt(90.0) / 0.5),  # triangle: never reaches 10 deg/s
])
def test_finite_accel_profile_areas(accel_dps2, peak_dps, duration_s):
    traj = GimbalTrajectory(beta0_rad=1.0)
    end = traj.rotate("outer", -math.pi, 10 * DEG, accel_dps2 * DEG)
    assert end == pytest.approx(duration_s, rel=1e-12)
    t = np.linspace(0.0, end, 200001)
    a, b, ad, bd, add, bdd = traj.kinematics(t)
    assert ad.min() == pytest.approx(-peak_dps * DEG, rel=1e-9)
    assert ad.max() <= 0.0 and ad[0] == 0.0 and abs(ad[-1]) < 1e-15
    assert np.all(np.abs(add) <= accel_dps2 * DEG * (1 + 1e-15))
    # the area under the rate is the move (trapezoid rule on a fine grid)
    area = np.sum(0.5 * (ad[1:] + ad[:-1]) * np.diff(t))
    assert area == pytest.approx(-math.pi, abs=1e-8)
    assert a[-1] == -math.pi
    np.testing.assert_array_equal(b, 1.0)
    np.testing.assert_array_equal(bd, 0.0)


def test_kinematics_match_finite_differences_and_are_continuous():
    traj = GimbalTrajectory()
    rate = 20 * DEG
    run_sequence(traj, OPT16[:6], rate, 2.0, accel=30 * DEG)
    t0, t1 = 0.0, traj.end_time_s
    t = np.linspace(t0 + 1e-3, t1 - 1e-3, 40001)
    a, b, ad, bd, add, bdd = traj.kinematics(t)
    h = 1e-6
    ap, bp, adp, bdp, _, _ = traj.kinematics(t + h)
    am, bm, adm, bdm, _, _ = traj.kinematics(t - h)
    # away from breakpoints (the acceleration jumps there, which biases a difference across one)
    bps = traj.breakpoints(t0, t1)
    far = np.min(np.abs(t[:, None] - bps[None, :]), axis=1) > 2 * h
    assert far.sum() > 39000
    np.testing.assert_allclose(((ap - am) / (2 * h))[far], ad[far], atol=1e-8)
    np.testing.assert_allclose(((bp - bm) / (2 * h))[far], bd[far], atol=1e-8)
    np.testing.assert_allclose(((adp - adm) / (2 * h))[far], add[far], atol=1e-6)
    np.testing.assert_allclose(((bdp - bdm) / (2 * h))[far], bdd[far], atol=1e-6)
    # angle and rate continuous across every boundary
    eps = 1e-9
    left = traj.kinematics(bps - eps)
    right = traj.kinematics(bps + eps)
    for k in range(4):
        np.testing.assert_allclose(left[k], right[k], atol=1e-7)


def test_discard_keeps_the_answers():
    traj = GimbalTrajectory()
    run_sequence(traj, OPT16, 10 * DEG, 10.0)
    t = np.linspace(300.0, traj.end_time_s, 5001)
    before = traj.kinematics(t)
    bps_before = traj.breakpoints(300.0, traj.end_time_s)
    traj.discard_before(300.0)
    assert traj.start_time_s <= 300.0
    assert traj.start_time_s > 200.0
    after = traj.kinematics(t)
    for x, y in zip(before, after):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(bps_before, traj.breakpoints(300.0, traj.end_time_s))
    with pytest.raises(ValueError):
        traj.kinematics(np.array([10.0]))
    traj.discard_before(1e9)  # the last segment is always kept
    assert traj.kinematics(np.array([traj.end_time_s]))[0][0] == traj.end_angles_rad[0]


def test_bad_arguments():
    traj = GimbalTrajectory()
    with pytest.raises(ValueError, match="axis"):
        traj.rotate("z", 1.0, 1.0)
    with pytest.raises(ValueError, match="rate"):
        traj.rotate("outer", 1.0, 0.0)
    with pytest.raises(ValueError, match="accel"):
        traj.rotate("outer", 1.0, 1.0, -1.0)
    assert traj.rotate("outer", 0.0, 1.0) == 0.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["outer", "inner"]),
                          st.floats(-10.0, 10.0).filter(lambda x: abs(x) > 1e-6),
                          st.floats(0.01, 2.0), st.floats(0.0, 5.0),
                          st.floats(0.0, 3.0)), min_size=1, max_size=12))
def test_random_moves_land_on_targets(moves):
    traj = GimbalTrajectory()
    target = [0.0, 0.0]
    for axis, delta, rate, accel, dwell in moves:
        end = traj.rotate(axis, delta, rate, accel)
        target["outer inner".split().index(axis)] += delta
        a, b, ad, bd, _, _ = traj.kinematics(np.array([end]))
        assert a[0] == pytest.approx(target[0], abs=1e-12)
        assert b[0] == pytest.approx(target[1], abs=1e-12)
        assert abs(ad[0]) <= (rate if accel == 0 else 1e-12) + 1e-15
        traj.hold_until(end + dwell)


def test_left_and_right_limits_at_an_instant_rate_change():
    traj = GimbalTrajectory()
    traj.hold_until(1.0)
    end = traj.rotate("inner", math.pi, 10 * DEG)
    assert traj.kinematics(np.array([end]))[3][0] == 10 * DEG   # the end of the profile: its last segment
    traj.hold_until(end + 1.0)
    t = np.array([1.0, end])
    right = traj.kinematics(t)
    left = traj.kinematics(t, left_limit=True)
    np.testing.assert_array_equal(right[3], [10 * DEG, 0.0])   # beta_dot after the step
    np.testing.assert_array_equal(left[3], [0.0, 10 * DEG])    # and before it
    np.testing.assert_array_equal(left[1], right[1])           # the angle is continuous
    mixed = traj.kinematics(t, left_limit=np.array([True, False]))
    np.testing.assert_array_equal(mixed[3], [0.0, 0.0])
    assert traj.kinematics(np.array([0.0]), left_limit=True)[3][0] == 0.0   # profile start

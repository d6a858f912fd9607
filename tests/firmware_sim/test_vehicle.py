"""The moving vehicle: the [vehicle] table, and the IMU increments against an independent generation.

The reference is written here from the profile's definition (docs/firmware-physics.md,
"Vehicle motion") with full matrices: the body rate relative to the navigation frame
and the gimbal rate by central differences of C_b^n(t) and C_p^b(t), dv/dt by central
differences of the velocity, latitude by scipy's DOP853 at rtol 1e-13, and each sample's
integral by 16-point Gauss-Legendre between the breakpoints. It shares with the
emulator only the conventions (dcm_body_to_nav_rad, normal gravity, the radii).
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware_sim import earth
from firmware_sim.config import ConfigError, FirmwareConfig, ImuConfig, config_from_dict
from firmware_sim.imu import ImuSimulator
from firmware_sim.trajectory import GimbalTrajectory
from firmware_sim.vehicle import vehicle_config_from_dict

DEG = math.pi / 180.0
RATE_HZ = 100
SITE = {"latitude_deg": 37.0, "longitude_deg": 127.0, "heading_deg": 30.0, "pitch_deg": 1.0, "roll_deg": -0.5}
LEGS = [(3.0, 0.0, 0.0), (4.0, 2.0, 0.5), (4.0, -2.0, -0.5)]        # duration s, turn deg/s, accel m/s^2
SPEED = 8.0
SINES = {"roll": (5.0, 9.0, 20.0), "pitch": (2.0, 7.0, 0.0), "yaw": (1.0, 13.0, 45.0), "heave": (1.0, 8.0, 10.0)}


def profile_table():
    table = {"motion": "profile", "speed_mps": SPEED,
             "legs": [{"duration_s": d, "turn_rate_dps": r, "acceleration_mps2": a} for d, r, a in LEGS]}
    for name, (amp, period, phase) in SINES.items():
        table[name] = {("amplitude_m" if name == "heave" else "amplitude_deg"): amp, "period_s": period,
                       "phase_deg": phase}
    return table


def sine(name, t, derivative=0):
    amp, period, phase = SINES[name]
    w = 2 * math.pi / period
    scale = 1.0 if name == "heave" else DEG
    return scale * amp * w ** derivative * np.sin(w * t + phase * DEG + derivative * math.pi / 2)


def course_speed(t):
    """Course (rad) and speed (m/s) along the repeated legs, written out leg by leg."""
    t = np.asarray(t, dtype=float)
    course = np.full(t.shape, SITE["heading_deg"] * DEG)
    speed = np.full(t.shape, SPEED)
    cycle = sum(d for d, _, _ in LEGS)
    tau = t % cycle
    n_cycles = t // cycle
    net_turn = sum(d * r for d, r, _ in LEGS) * DEG
    course = course + n_cycles * net_turn
    start = 0.0
    for d, r, a in LEGS:
        dt = np.clip(tau - start, 0.0, d)
        course = course + r * DEG * dt
        speed = speed + a * dt
        start += d
    return course, speed


def velocity(t):
    course, speed = course_speed(t)
    return np.stack([speed * np.sin(course), speed * np.cos(course), sine("heave", t, 1)], -1)


def attitude(t):
    course, _ = course_speed(t)
    h = course + sine("yaw", t)
    p = SITE["pitch_deg"] * DEG + sine("pitch", t)
    r = SITE["roll_deg"] * DEG + sine("roll", t)
    return np.array([earth.dcm_body_to_nav_rad(*a) for a in zip(np.atleast_1d(h), np.atleast_1d(p), np.atleast_1d(r))])


def vee(S):
    return np.stack([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]], -1) / 2


def reference_increments(traj, t_end, breaks):
    """(dtheta, dv) per sample from the independent integrand (see the module docstring)."""
    height = lambda t: sine("heave", t)  # noqa: E731

    lat0, lon0 = SITE["latitude_deg"] * DEG, SITE["longitude_deg"] * DEG

    def rhs(t, y):          # y: latitude and longitude change since t = 0, rad
        r_n, r_e = earth.radii_of_curvature_m(lat0 + y[0], height(t))
        v = velocity(np.array([t]))[0]
        return [v[1] / r_n, v[0] / (r_e * math.cos(lat0 + y[0]))]

    change = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-18,
                       dense_output=True, max_step=0.5)
    sol = lambda t: np.array([lat0, lon0])[:, None] + change.sol(t)  # noqa: E731
    def integrand(t):
        # central differences that never straddle a breakpoint (a rate step)
        eps = np.minimum(1e-4, 0.5 * np.abs(t[:, None] - breaks[None, :]).min(axis=1))
        C = attitude(t)
        w_nb_b = vee(np.swapaxes(C, 1, 2) @ (attitude(t + eps) - attitude(t - eps)) / (2 * eps[:, None, None]))
        alpha, beta, *_ = traj.kinematics(t)
        C_pb = lambda a, b: np.array([earth.rot_z(x) @ earth.rot_x(y) for x, y in zip(a, b)])  # noqa: E731
        P = C_pb(alpha, beta)
        a_p, b_p, *_ = traj.kinematics(t + eps)
        a_m, b_m, *_ = traj.kinematics(t - eps)
        w_bp_p = vee(np.swapaxes(P, 1, 2) @ (C_pb(a_p, b_p) - C_pb(a_m, b_m)) / (2 * eps[:, None, None]))
        lat = sol(t)[0]
        h = height(t)
        v = velocity(t)
        dv_dt = (velocity(t + eps) - velocity(t - eps)) / (2 * eps[:, None])
        r = np.array([earth.radii_of_curvature_m(L, hh) for L, hh in zip(lat, h)])
        w_ie = np.stack([0 * lat, np.cos(lat), np.sin(lat)], -1) * earth.EARTH_RATE_RAD_S
        w_en = np.stack([-v[:, 1] / r[:, 0], v[:, 0] / r[:, 1], v[:, 0] * np.tan(lat) / r[:, 1]], -1)
        g_n = np.stack([0 * lat, 0 * lat, -np.array([earth.normal_gravity_mps2(L, hh) for L, hh in zip(lat, h)])], -1)
        f_n = dv_dt + np.cross(2 * w_ie + w_en, v) - g_n
        C_nb = np.swapaxes(C, 1, 2)
        w_ib_b = np.einsum("kij,kj->ki", C_nb, w_ie + w_en) + w_nb_b
        P_T = np.swapaxes(P, 1, 2)
        return (np.einsum("kij,kj->ki", P_T, w_ib_b) + w_bp_p,
                np.einsum("kij,kj->ki", P_T, np.einsum("kij,kj->ki", C_nb, f_n)))

    nodes, weights = np.polynomial.legendre.leggauss(16)
    n = int(round(t_end * RATE_HZ))
    dtheta, dvel = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n):
        lo_k, hi_k = k / RATE_HZ, (k + 1) / RATE_HZ
        cuts = np.concatenate([[lo_k], breaks[(breaks > lo_k) & (breaks < hi_k)], [hi_k]])
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            t = 0.5 * (lo + hi) + 0.5 * (hi - lo) * nodes
            w, f = integrand(t)
            dtheta[k] += 0.5 * (hi - lo) * weights @ w
            dvel[k] += 0.5 * (hi - lo) * weights @ f
    return dtheta, dvel, sol


def test_increments_match_an_independent_quadrature_of_the_profile():
    cfg = config_from_dict({"imu": {"rate_hz": RATE_HZ}, "site": SITE, "vehicle": profile_table()})
    traj = GimbalTrajectory(t0_s=-1.0)
    traj.hold_until(1.234)
    traj.rotate("outer", math.pi, 15 * DEG)             # a motion that starts inside a sample,
    traj.rotate("inner", -math.pi, 25 * DEG)      # then straight into another one
    traj.hold_until(20.0)
    t_end = 13.0                                        # legs repeat at 11 s: covers a whole cycle and more
    sim = ImuSimulator(cfg)
    ours = sim.generate(traj, 0, int(t_end * RATE_HZ))
    leg_starts = np.cumsum([0.0] + [d for d, _, _ in LEGS] * 2)
    breaks = np.union1d(traj.breakpoints(-1.0, t_end + 1.0), leg_starts)
    dtheta, dvel, sol = reference_increments(traj, t_end, breaks)
    err_theta = np.abs(ours.dtheta_rad - dtheta).max()
    err_vel = np.abs(ours.dvel_mps - dvel).max()
    print(f"\nmoving vehicle + gimbal, {len(dtheta)} samples: max |d dtheta| {err_theta:.2e} rad, "
          f"max |d dv| {err_vel:.2e} m/s (FD LSBs 1e-10 rad, 1e-9 m/s)")
    assert np.abs(dvel).max() > 0.05 and np.abs(dtheta).max() > 1e-3      # the profile is not trivial
    assert err_theta < 1e-11          # a tenth of the CAN FD LSB, 1/2000 of the classic one
    assert err_vel < 1e-10
    # the truth the emulator writes: position from its own integration against DOP853
    truth = sim.vehicle.truth(np.array([2.0, 7.5, 12.9]))
    lat_ref = np.degrees(sol(truth["time_s"])[0])
    np.testing.assert_allclose(truth["latitude_deg"], lat_ref, rtol=0, atol=1e-12)   # 0.1 mm
    np.testing.assert_allclose(truth["velocity_enu_mps"], velocity(truth["time_s"]), atol=1e-12)


def test_static_vehicle_is_the_default_and_unchanged():
    assert not FirmwareConfig().vehicle.moving
    cfg = config_from_dict({"vehicle": {"motion": "static"}})
    assert not cfg.vehicle.moving


@pytest.mark.parametrize("table, message", [
    ({"motion": "sail"}, 'motion = \'sail\': must be "static" or "profile"'),
    ({"speed_mps": 3.0}, 'speed_mps: given, but motion = "static"'),
    ({"motion": "profile", "roll": {"amplitude_deg": 3.0, "period_s": -8.0}}, "[vehicle.roll] period_s = -8.0: must be > 0"),
    ({"motion": "profile", "legs": [{"duration_s": 60.0, "turn_rate_dps": 150.0}]},
     "turn_rate_dps = 150.0: with the yaw oscillation, over the gimbal's limit of 100 deg/s"),
    ({"motion": "profile", "yaw": {"amplitude_deg": 90.0, "period_s": 2.0}}, "over the gimbal's limit"),
    ({"motion": "profile", "legs": [{"duration_s": 10.0, "acceleration_mps2": -1.0}]}, "the speed would become negative"),
    ({"motion": "profile", "legs": [{"duration_s": 10.0, "acceleration_mps2": 1.0}]}, "repeated legs must return"),
    ({"motion": "profile", "legs": [{"turn_rate_dps": 1.0}]}, "duration_s missing"),
    ({"motion": "profile", "legs": [{"duration_s": 1.0, "turn": 1.0}]}, "unknown key [vehicle.legs] turn"),
    ({"motion": "profile", "heave": {"amplitude_deg": 1.0}}, "unknown key [vehicle.heave] amplitude_deg"),
    ({"motion": "profile", "speed_mps": -1.0}, "speed_mps = -1.0: must be >= 0"),
    ({"motion": "profile", "speed_mps": "fast"}, "must be a finite number"),
    ({"motion": "profile", "pitch": {"amplitude_deg": 50.0, "period_s": 100.0}}, "must be < 45"),
    ({"motion": "profile", "repeat_legs": 1}, "must be true or false"),
    ({"colour": "red"}, "unknown key [vehicle] colour"),
])
def test_bad_vehicle_tables_are_one_line(table, message):
    with pytest.raises(ConfigError) as info:
        vehicle_config_from_dict(table)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_rins_fw_refuses_a_negative_period_with_one_line(tmp_path):
    import subprocess
    import sys
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\nmotion = "profile"\n[vehicle.roll]\namplitude_deg = 3.0\nperiod_s = -8.0\n')
    proc = subprocess.run([sys.executable, "-m", "firmware_sim.cli", "--config", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "[vehicle.roll] period_s = -8.0: must be > 0" in proc.stderr


def test_legs_without_repeat_continue_straight():
    cfg = dataclasses.replace(FirmwareConfig(), imu=ImuConfig(rate_hz=100),
                              vehicle=vehicle_config_from_dict({"motion": "profile", "speed_mps": 5.0,
                                                                "repeat_legs": False,
                                                                "legs": [{"duration_s": 10.0, "turn_rate_dps": 9.0}]}))
    truth = ImuSimulator(cfg).vehicle.truth(np.array([5.0, 10.0, 100.0, 1000.0]))
    np.testing.assert_allclose(truth["heading_deg"], [45.0, 90.0, 90.0, 90.0], atol=1e-9)
    np.testing.assert_allclose(truth["velocity_enu_mps"][-1], [5.0, 0.0, 0.0], atol=1e-9)

"""The IMU's true increments: earth model, closed forms, quadrature, and a strapdown check.

With every sensor error zero, the angle and velocity increments, integrated by an
independent test-only strapdown algorithm, must reproduce the true attitude C_p_n of
the trajectory and the true velocity (zero for the gimbal centre, C_p_n (omega_bp x r)
for an IMU on a lever arm) over a whole 16-motion sequence (fast test) and over hours
(slow test).
"""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from firmware_sim import earth
from firmware_sim.config import FirmwareConfig, ImuConfig
from firmware_sim.imu import ImuSimulator, dcm_platform_to_body
from firmware_sim.trajectory import GimbalTrajectory

DEG = math.pi / 180.0
OPT16 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+ Az- Dz- Ax- Bz+ Cx- Dx- Cz+ Bx-".split()


def sequence_trajectory(motions, rate_dps, dwell_s, periods=1, accel_dps2=0.0, t0_dwell_s=None):
    traj = GimbalTrajectory()
    traj.hold_until(dwell_s if t0_dwell_s is None else t0_dwell_s)
    for _ in range(periods):
        for m in motions:
            end = traj.rotate("outer" if m[1] == "z" else "inner",
                              math.pi if m[2] == "+" else -math.pi, rate_dps * DEG, accel_dps2 * DEG)
            traj.hold_until(end + dwell_s)
    return traj


def config(rate_hz=100, lever_arm_m=(0.0, 0.0, 0.0), **site):
    cfg = FirmwareConfig()
    return dataclasses.replace(cfg, imu=ImuConfig(rate_hz=rate_hz, lever_arm_m=lever_arm_m),
                               site=dataclasses.replace(cfg.site, **site))


# --- earth --------------------------------------------------------------------------

def test_normal_gravity_wgs84_values():
    assert earth.normal_gravity_mps2(0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert earth.normal_gravity_mps2(math.pi / 2) == pytest.approx(9.8321849378, abs=1e-10)
    # against the numerical form published with WGS 84 (TR8350.2 eq. 4-1 with its k and e^2)
    for lat_deg in (15.0, 37.0, 45.0, 70.0):
        s2 = math.sin(lat_deg * DEG) ** 2
        published = 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2)
        assert earth.normal_gravity_mps2(lat_deg * DEG) == pytest.approx(published, abs=1e-10)
    # free-air gradient about -3.086e-6 /s^2 per m near the surface
    dg = earth.normal_gravity_mps2(37 * DEG, 1000.0) - earth.normal_gravity_mps2(37 * DEG)
    assert dg == pytest.approx(-3.086e-3, rel=2e-3)


def test_earth_rate_and_body_attitude_convention():
    w = earth.earth_rate_n(37 * DEG)
    np.testing.assert_allclose(w, 7.292115e-5 * np.array([0, math.cos(37 * DEG), math.sin(37 * DEG)]))
    C = earth.dcm_body_to_nav_rad(90 * DEG, 0.0, 0.0)
    np.testing.assert_allclose(C @ [0, 1, 0], [1, 0, 0], atol=1e-15)   # heading 90: forward east
    C = earth.dcm_body_to_nav_rad(0.0, 10 * DEG, 0.0)
    assert (C @ [0, 1, 0])[2] > 0                                        # pitch up: nose up
    C = earth.dcm_body_to_nav_rad(0.0, 0.0, 10 * DEG)
    assert (C @ [1, 0, 0])[2] < 0                                        # roll +: right side down
    C = earth.dcm_body_to_nav_rad(0.3, -0.2, 0.7)
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(C) == pytest.approx(1.0)
    np.testing.assert_allclose(dcm_platform_to_body(math.pi, math.pi), np.diag([-1, 1, -1]), atol=1e-15)


# --- closed forms and independent quadrature -----------------------------------------

def test_static_attitude_a_increments_are_earth_rate_and_gravity():
    sim = ImuSimulator(config(rate_hz=200))
    traj = GimbalTrajectory()
    traj.hold_until(10.0)
    dtheta, dv = sim.true_increments(traj, 0, 2000)
    np.testing.assert_allclose(dtheta, np.tile(sim.omega_ie_n * 0.005, (2000, 1)), rtol=1e-12, atol=1e-22)
    np.testing.assert_allclose(dv, np.tile([0, 0, sim.gravity_mps2 * 0.005], (2000, 1)), rtol=1e-12, atol=1e-20)


def test_attitude_c_flips_x_and_z():
    sim = ImuSimulator(config(rate_hz=200))
    traj = GimbalTrajectory(math.pi, math.pi)
    traj.hold_until(1.0)
    dtheta, dv = sim.true_increments(traj, 0, 10)
    w = sim.omega_ie_n * 0.005
    np.testing.assert_allclose(dtheta[3], [-w[0], w[1], -w[2]], atol=1e-20)
    np.testing.assert_allclose(dv[3], [0, 0, -sim.gravity_mps2 * 0.005], atol=1e-17)


def integrand_by_matrices(sim, traj, t):
    """omega_ip_p and f_p at one time, written with full matrices (independent of imu.py)."""
    alpha, beta, alpha_dot, beta_dot, alpha_ddot, beta_ddot = (float(x) for x in traj.kinematics(np.asarray(t)))
    C_p_n = sim.C_b_n @ earth.rot_z(alpha) @ earth.rot_x(beta)
    omega_bp = earth.rot_x(beta).T @ np.array([0.0, 0.0, alpha_dot]) + np.array([beta_dot, 0.0, 0.0])
    omega = C_p_n.T @ sim.omega_ie_n + omega_bp
    r = sim.lever_arm_p_m
    return omega, C_p_n.T @ sim.f_n + np.cross(omega, np.cross(omega, r))


@pytest.mark.parametrize("accel_dps2", [0.0, 40.0])
def test_increments_match_adaptive_quadrature_across_breakpoints(accel_dps2):
    """Samples with a motion start, stop or ramp end inside them, against scipy.quad."""
    sim = ImuSimulator(config(rate_hz=100, heading_deg=30.0, pitch_deg=2.0, roll_deg=-1.0))
    traj = GimbalTrajectory()
    traj.hold_until(0.0123)
    end = traj.rotate("outer", math.pi, 30 * DEG, accel_dps2 * DEG)
    traj.hold_until(end + 0.0371)
    end = traj.rotate("inner", -math.pi, 60 * DEG, accel_dps2 * DEG)
    traj.hold_until(end + 1.0)
    n = int(traj.end_time_s * 100) - 1
    dtheta, dv = sim.true_increments(traj, 0, n)
    bps = traj.breakpoints(0.0, n / 100)
    samples = sorted({int(b * 100) for b in bps} | {0, 57, n - 1})
    for k in samples:
        t0, t1 = k / 100, (k + 1) / 100
        inner = [b for b in bps if t0 < b < t1]
        for axis in range(3):
            exp_w = quad(lambda t: integrand_by_matrices(sim, traj, t)[0][axis], t0, t1,
                         points=inner or None, epsabs=1e-18, epsrel=1e-13, limit=200)[0]
            exp_f = quad(lambda t: integrand_by_matrices(sim, traj, t)[1][axis], t0, t1,
                         points=inner or None, epsabs=1e-16, epsrel=1e-13, limit=200)[0]
            assert dtheta[k, axis] == pytest.approx(exp_w, abs=1e-16), (k, axis)
            assert dv[k, axis] == pytest.approx(exp_f, abs=1e-15), (k, axis)


def test_lever_arm_centripetal_and_tangential_terms():
    """r = 0.1 m along x, outer motion at W from A: dv_x = -|omega|^2-ish r dt, dv_y steps +-W r."""
    r = 0.1
    sim = ImuSimulator(config(rate_hz=200, lever_arm_m=(r, 0.0, 0.0)))
    plain = ImuSimulator(config(rate_hz=200))
    W = 20 * DEG
    traj = GimbalTrajectory()
    traj.hold_until(1.0025)   # the motion starts inside sample 200
    end = traj.rotate("outer", math.pi, W)
    traj.hold_until(end + 1.0)
    n = int(traj.end_time_s * 200) - 1
    dv = sim.generate(traj, 0, n).dvel_mps - plain.generate(traj, 0, n).dvel_mps
    k_mid = 200 + 900
    # mid-motion: centripetal (midpoint rule) plus the Euler term of the earth rate turning
    # in the platform axes, (omega(t1) - omega(t0)) x r
    omega = integrand_by_matrices(sim, traj, (k_mid + 0.5) / 200)[0]
    d_omega = (integrand_by_matrices(sim, traj, (k_mid + 1) / 200)[0]
               - integrand_by_matrices(sim, traj, k_mid / 200)[0])
    expected = (np.cross(omega, np.cross(omega, [r, 0, 0])) * 0.005 + np.cross(d_omega, [r, 0, 0]))
    np.testing.assert_allclose(dv[k_mid], expected, rtol=1e-6, atol=1e-20)
    assert dv[k_mid, 0] == pytest.approx(-W**2 * r * 0.005, rel=1e-3)   # centripetal, inward
    # tangential: the instant rate change gives a velocity step W x r in the sample with the start
    assert dv[200, 1] == pytest.approx(W * r, rel=1e-4)
    k_stop = int(end * 200)
    assert dv[k_stop, 1] == pytest.approx(-W * r, rel=1e-4)
    assert abs(dv[:, 1].sum()) < 1e-12   # at rest again: the steps cancel


# --- strapdown check ------------------------------------------------------------------

def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def quat_from_rotvec(x, y, z):
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-6:   # series, exact to double precision here
        s = 0.5 - angle * angle / 48.0
        return (1.0 - angle * angle / 8.0 + angle**4 / 384.0, s * x, s * y, s * z)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), s * x, s * y, s * z)


def quat_to_dcm(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def dcm_to_quat(C):
    w = math.sqrt(max(0.0, 1 + C[0, 0] + C[1, 1] + C[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + C[0, 0] - C[1, 1] - C[2, 2])) / 2, C[2, 1] - C[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - C[0, 0] + C[1, 1] - C[2, 2])) / 2, C[0, 2] - C[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - C[0, 0] - C[1, 1] + C[2, 2])) / 2, C[1, 0] - C[0, 1])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def strapdown(dtheta, dv, C_p_n0, omega_ie_n, g, dt, checkpoints, smooth_rate):
    """Test-only strapdown in a fixed ENU frame on the rotating earth (Savage, 1998).

    Attitude: q_k = q(-omega_ie dt) q_k-1 q(phi_k), phi_k = dtheta_k + dtheta_k-1 x dtheta_k / 12
    (two-sample coning). Velocity: dv_sf = (I + [dtheta x]/2 + [dtheta x]^2/12) dv, the
    inverse of integral_0^1 exp(-s [dtheta x]) ds to third order: exact for a uniform
    rotation within the sample under a specific force constant in n (the gimbal's case; a
    vibration sculling term would be wrong here); with ``smooth_rate``, minus
    (dtheta_k - dtheta_k-1) x dv_k / 12 for a rate that changes linearly within the sample
    (finite gimbal acceleration). Resolved with C_k-1 and the half nav-frame rotation,
    plus (g_n - 2 omega_ie x v) dt. The trajectories of these tests keep within those
    assumptions: instant rate changes fall on sample edges (and use smooth_rate=False).
    Returns {k: (C_p_n, v_n)} after sample k for k in checkpoints.
    """
    q = dcm_to_quat(C_p_n0)
    ex, ey, ez = (-c * dt for c in omega_ie_n)
    q_nav = quat_from_rotvec(ex, ey, ez)
    zx, zy, zz = (0.5 * c * dt for c in omega_ie_n)
    wx, wy, wz = omega_ie_n
    vx = vy = vz = 0.0
    ptx = pty = ptz = 0.0
    out = {}
    wanted = set(checkpoints)
    for k in range(len(dtheta)):
        tx, ty, tz = dtheta[k]
        ux, uy, uz = dv[k]
        # velocity (uses the attitude at the start of the interval)
        ax, ay, az = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux       # dtheta x dv
        dx, dy, dz = (tx - ptx, ty - pty, tz - ptz) if smooth_rate else (0.0, 0.0, 0.0)
        sx = ux + 0.5 * ax + (ty * az - tz * ay) / 12 - (dy * uz - dz * uy) / 12
        sy = uy + 0.5 * ay + (tz * ax - tx * az) / 12 - (dz * ux - dx * uz) / 12
        sz = uz + 0.5 * az + (tx * ay - ty * ax) / 12 - (dx * uy - dy * ux) / 12
        qw, qx, qy, qz = q
        # rotate s by q: s + 2 qv x (qv x s + qw s)
        cx = qy * sz - qz * sy + qw * sx
        cy = qz * sx - qx * sz + qw * sy
        cz = qx * sy - qy * sx + qw * sz
        nx = sx + 2 * (qy * cz - qz * cy)
        ny = sy + 2 * (qz * cx - qx * cz)
        nz = sz + 2 * (qx * cy - qy * cx)
        # half nav-frame rotation over the interval: (I - [zeta x]) n
        nx, ny, nz = nx - (zy * nz - zz * ny), ny - (zz * nx - zx * nz), nz - (zx * ny - zy * nx)
        vx += nx + (-2 * (wy * vz - wz * vy)) * dt
        vy += ny + (-2 * (wz * vx - wx * vz)) * dt
        vz += nz + (-g - 2 * (wx * vy - wy * vx)) * dt
        # attitude
        phx = tx + (pty * tz - ptz * ty) / 12
        phy = ty + (ptz * tx - ptx * tz) / 12
        phz = tz + (ptx * ty - pty * tx) / 12
        q = quat_mul(q_nav, quat_mul(q, quat_from_rotvec(phx, phy, phz)))
        if k % 1000 == 0:
            n = math.sqrt(sum(c * c for c in q))
            q = tuple(c / n for c in q)
        ptx, pty, ptz = tx, ty, tz
        if k in wanted:
            out[k] = (quat_to_dcm(q), np.array([vx, vy, vz]))
    return out


def attitude_error_rad(C_est, C_true):
    E = C_est @ C_true.T
    return 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])


def run_strapdown_check(sim, traj, checkpoint_times_s, smooth_rate=False):
    rate = sim.rate_hz
    n = int(round(traj.end_time_s * rate))
    dtheta, dv = [], []
    for first in range(0, n, 500):
        block = sim.generate(traj, first, min(500, n - first))
        dtheta.append(block.dtheta_rad)
        dv.append(block.dvel_mps)
    dtheta, dv = np.concatenate(dtheta), np.concatenate(dv)
    kin0 = traj.kinematics(np.array([0.0]))
    C0 = sim.dcm_platform_to_nav(kin0[0][0], kin0[1][0])
    checkpoints = [int(round(t * rate)) - 1 for t in checkpoint_times_s]
    result = strapdown(dtheta.tolist(), dv.tolist(), C0, sim.omega_ie_n.tolist(),
                       sim.gravity_mps2, sim.dt_s, checkpoints, smooth_rate)
    errors = []
    for t, k in zip(checkpoint_times_s, checkpoints):
        alpha, beta, alpha_dot, beta_dot, *_ = (float(x) for x in traj.kinematics(np.asarray(t)))
        C_true = sim.dcm_platform_to_nav(alpha, beta)
        omega_bp = np.array([beta_dot, alpha_dot * math.sin(beta), alpha_dot * math.cos(beta)])
        v_true = C_true @ np.cross(omega_bp, sim.lever_arm_p_m)
        C_est, v_est = result[k]
        errors.append((np.abs(attitude_error_rad(C_est, C_true)).max(),
                       np.abs(v_est - v_true).max(), np.abs(v_true).max()))
    return np.array(errors)


def test_strapdown_reproduces_one_opt16_period():
    """OPT16 at 10 deg/s, 10 s dwells, 100 Hz (448 s): attitude and velocity recovered."""
    sim = ImuSimulator(config(rate_hz=100))
    traj = sequence_trajectory(OPT16, 10.0, 10.0)
    motion_mid_s = [10.0 + 9.0 + 28.0 * i for i in range(16)]
    errors = run_strapdown_check(sim, traj, motion_mid_s + [traj.end_time_s])
    print("max attitude error %.3g rad, max velocity error %.3g m/s" % tuple(errors[:, :2].max(0)))
    assert errors[:, 0].max() < 5e-10     # the FD LSB is 1e-10 rad (per sample)
    assert errors[:, 1].max() < 1e-6      # the FD LSB is 1e-9 m/s (per sample)


def test_strapdown_with_lever_arm_and_finite_acceleration():
    """A 5 cm / 3 cm / 8 cm lever arm and 20 deg/s^2 ramps: the IMU point's velocity is recovered."""
    sim = ImuSimulator(config(rate_hz=200, lever_arm_m=(0.05, -0.03, 0.08), latitude_deg=-20.0,
                              heading_deg=30.0, pitch_deg=1.0, roll_deg=-2.0))
    traj = sequence_trajectory(OPT16[:8], 10.0, 5.0, accel_dps2=20.0)
    motion_mid_s = [5.0 + 9.25 + 23.5 * i for i in range(8)]
    errors = run_strapdown_check(sim, traj, motion_mid_s + [traj.end_time_s], smooth_rate=True)
    print("max attitude error %.3g rad, max velocity error %.3g m/s" % tuple(errors[:, :2].max(0)))
    assert errors[:-1, 2].min() > 1e-3     # mid-motion, the IMU point does move
    assert errors[:, 0].max() < 1e-11
    assert errors[:, 1].max() < 1e-7


@pytest.mark.slow
def test_strapdown_reproduces_hours_of_opt16():
    """OPT16 at 10 deg/s, 10 s dwells, 200 Hz, 25 periods (3.1 hours, 2.2 million samples)."""
    sim = ImuSimulator(config(rate_hz=200))
    traj = sequence_trajectory(OPT16, 10.0, 10.0, periods=25)
    period_ends = [10.0 + 448.0 * (i + 1) for i in range(25)]
    errors = run_strapdown_check(sim, traj, period_ends)
    print("max attitude error %.3g rad, max velocity error %.3g m/s" % tuple(errors[:, :2].max(0)))
    assert traj.end_time_s > 3 * 3600
    assert errors[:, 0].max() < 1e-10
    assert errors[:, 1].max() < 1e-6


def reference_increments(sim, traj, first, n, nodes=8):
    """Composite 8-point Gauss-Legendre on the sub-intervals, with full matrices and the
    numpy ``kinematics`` (a code path independent of the kernel), lever arm included."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    edges = np.arange(first, first + n + 1) / sim.rate_hz
    out_w, out_f = np.zeros((n, 3)), np.zeros((n, 3))
    r = sim.lever_arm_p_m
    for k in range(n):
        cuts = np.concatenate([[edges[k]], traj.breakpoints(edges[k], edges[k + 1]), [edges[k + 1]]])
        for a, b in zip(cuts[:-1], cuts[1:]):
            t = 0.5 * (a + b) + 0.5 * (b - a) * x
            alpha, beta, alpha_dot, beta_dot, _, _ = traj.kinematics(t)
            for ti, al, be, ad, bd, wi in zip(t, alpha, beta, alpha_dot, beta_dot, w):
                C_p_n = sim.C_b_n @ earth.rot_z(al) @ earth.rot_x(be)
                omega = C_p_n.T @ sim.omega_ie_n + earth.rot_x(be).T @ [0, 0, ad] + [bd, 0, 0]
                out_w[k] += 0.5 * (b - a) * wi * omega
                out_f[k] += 0.5 * (b - a) * wi * (C_p_n.T @ sim.f_n + np.cross(omega, np.cross(omega, r)))
    left = traj.kinematics(edges, left_limit=True)
    omega_edges = [sim.dcm_platform_to_nav(al, be).T @ sim.omega_ie_n + earth.rot_x(be).T @ [0, 0, ad] + [bd, 0, 0]
                   for al, be, ad, bd in zip(left[0], left[1], left[2], left[3])]
    out_f += np.cross(np.diff(np.array(omega_edges), axis=0), r)
    return out_w, out_f


@settings(max_examples=15, deadline=None)
@given(moves=st.lists(st.tuples(st.sampled_from(["outer", "inner"]), st.sampled_from([-1.0, 1.0]),
                                st.floats(5.0, 100.0), st.sampled_from([0.0, 20.0, 500.0]),
                                st.sampled_from([0.0, 0.003, 0.0137, 0.5])), min_size=1, max_size=5),
       lever=st.tuples(*[st.floats(-0.2, 0.2)] * 3), heading=st.floats(0.0, 360.0),
       start=st.floats(0.0, 0.02))
def test_kernel_matches_an_independent_quadrature_on_random_profiles(moves, lever, heading, start):
    """Random moves (instant, trapezoid, triangle; zero or odd dwells; starts inside samples)."""
    sim = ImuSimulator(config(rate_hz=200, lever_arm_m=lever, heading_deg=heading, pitch_deg=3.0))
    traj = GimbalTrajectory()
    traj.hold_until(start)
    for axis, sign, rate_dps, accel_dps2, dwell in moves:
        end = traj.rotate(axis, sign * math.pi / 4, rate_dps * DEG, accel_dps2 * DEG)
        traj.hold_until(end + dwell)
    n = int(traj.end_time_s * 200)
    bps = traj.breakpoints(0.0, n / 200)
    picks = sorted({0, n - 1} | {min(n - 1, int(b * 200)) for b in bps})[:8]
    dtheta, dv = sim.true_increments(traj, 0, n)
    for k in picks:
        ref_w, ref_f = reference_increments(sim, traj, k, 1)
        # the kernel's first edge of sample k is the previous sample's last: compare the
        # stateless single-sample truth of the kernel too
        one_w, one_f = sim.true_increments(traj, k, 1)
        np.testing.assert_allclose(dtheta[k], ref_w[0], rtol=1e-12, atol=1e-17)
        np.testing.assert_allclose(dv[k], ref_f[0], rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(one_w[0], dtheta[k])
        np.testing.assert_array_equal(one_f[0], dv[k])

"""Sensor errors of the IMU model: each term's effect, noise statistics, reproducibility."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.config import AccelErrors, FirmwareConfig, GyroErrors, ImuConfig, SensorErrors, load_config
from firmware_sim.imu import ImuSimulator
from firmware_sim.sensor_errors import misalignment_matrix
from firmware_sim.trajectory import GimbalTrajectory

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
MICRO_G = 9.80665e-6
NAVGRADE = load_config(Path(__file__).resolve().parents[2] / "config" / "navgrade.toml")


def with_errors(gyro=None, accel=None, rate_hz=200, lever_arm_m=(0.0, 0.0, 0.0)):
    return dataclasses.replace(FirmwareConfig(), imu=ImuConfig(rate_hz=rate_hz, lever_arm_m=lever_arm_m),
                               errors=SensorErrors(gyro or GyroErrors(), accel or AccelErrors()))


def moving_trajectory():
    """Rest, an outer motion (rate about z), rest, an inner motion with ramps (about x), rest."""
    traj = GimbalTrajectory()
    traj.hold_until(1.0)
    end = traj.rotate("outer", math.pi, 20 * DEG)
    traj.hold_until(end + 1.0)
    end = traj.rotate("inner", -math.pi, 30 * DEG, 60 * DEG)
    traj.hold_until(end + 2.0)
    return traj


def measured_minus_true(cfg, traj, n, seed=0):
    sim = ImuSimulator(cfg, seed)
    block = sim.generate(traj, 0, n)
    dtheta_true, dv_true = sim.true_increments(traj, 0, n)
    return block, dtheta_true, dv_true


def test_error_free_config_returns_the_truth_and_encoder_angles():
    traj = moving_trajectory()
    block, dtheta, dv = measured_minus_true(with_errors(), traj, 3900)
    np.testing.assert_array_equal(block.dtheta_rad, dtheta)
    np.testing.assert_array_equal(block.dvel_mps, dv)
    np.testing.assert_array_equal(block.sample_counter, np.arange(3900))
    np.testing.assert_allclose(block.time_s, (np.arange(3900) + 1) / 200, rtol=0, atol=1e-15)
    alpha, beta, *_ = traj.kinematics(block.time_s, left_limit=True)   # as latched at the edge
    np.testing.assert_array_equal(block.outer_deg, np.degrees(alpha))
    np.testing.assert_array_equal(block.inner_deg, np.degrees(beta))
    assert block.outer_deg[-1] == 180.0 and block.inner_deg[-1] == -180.0


def test_gyro_and_accel_bias_add_b_dt_to_every_increment():
    traj = moving_trajectory()
    cfg = with_errors(GyroErrors(bias_dph=(0.01, -0.02, 0.03)), AccelErrors(bias_ug=(50.0, -60.0, 70.0)))
    block, dtheta, dv = measured_minus_true(cfg, traj, 3900)
    dt = 1 / 200
    np.testing.assert_allclose(block.dtheta_rad - dtheta,
                               np.tile(np.array([0.01, -0.02, 0.03]) * DEG / 3600 * dt, (3900, 1)),
                               rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(block.dvel_mps - dv, np.tile(np.array([50.0, -60.0, 70.0]) * MICRO_G * dt, (3900, 1)),
                               rtol=1e-9, atol=1e-17)


def test_scale_factor_on_a_constant_rate():
    traj = moving_trajectory()
    cfg = with_errors(GyroErrors(scale_factor_ppm=(100.0, 200.0, 300.0)))
    block, dtheta, _ = measured_minus_true(cfg, traj, 3900)
    k = 200 + 900                      # mid outer motion: 20 deg/s about z
    assert dtheta[k, 2] == pytest.approx(20 * DEG / 200, rel=1e-3)
    np.testing.assert_allclose(block.dtheta_rad[k] - dtheta[k], np.array([100e-6, 200e-6, 300e-6]) * dtheta[k],
                               rtol=1e-9, atol=1e-24)
    # over the whole outer motion the z error is s_z * pi (plus the earth rate's share)
    motion = slice(200, 200 + 1800)
    assert (block.dtheta_rad[motion, 2] - dtheta[motion, 2]).sum() == pytest.approx(
        300e-6 * dtheta[motion, 2].sum(), rel=1e-9)
    earth_rate_z = 7.292115e-5 * math.sin(37 * DEG)   # about z_p = up during the whole motion
    assert dtheta[motion, 2].sum() == pytest.approx(math.pi + 9.0 * earth_rate_z, rel=1e-12)


@pytest.mark.parametrize("index, name", list(enumerate(["m_xy", "m_xz", "m_yx", "m_yz", "m_zx", "m_zy"])))
def test_misalignment_index_order(index, name):
    """m_ij: output axis i senses input axis j (rins-model.md section 4)."""
    m = [0.0] * 6
    m[index] = 100.0
    i, j = "xyz".index(name[2]), "xyz".index(name[3])
    expected_matrix = np.zeros((3, 3))
    expected_matrix[i, j] = 100.0 * ARCSEC
    np.testing.assert_array_equal(misalignment_matrix(tuple(x * ARCSEC for x in m)), expected_matrix)
    traj = moving_trajectory()
    block, dtheta, dv = measured_minus_true(with_errors(GyroErrors(misalignment_arcsec=tuple(m)),
                                                        AccelErrors(misalignment_arcsec=tuple(m))), traj, 3900)
    for measured, true in ((block.dtheta_rad, dtheta), (block.dvel_mps, dv)):
        diff = measured - true
        np.testing.assert_allclose(diff[:, i], 100.0 * ARCSEC * true[:, j], rtol=1e-9, atol=2e-17)  # ulp of true
        others = [a for a in range(3) if a != i]
        np.testing.assert_array_equal(diff[:, others], 0.0)
    # at rest in A, the accelerometer x/y outputs see m_xz g, m_yz g
    if j == 2:
        assert block.dvel_mps[100, i] == pytest.approx(100.0 * ARCSEC * 9.8 * 0.005, rel=2e-3)


def test_angle_and_velocity_random_walk_statistics():
    traj = GimbalTrajectory()
    traj.hold_until(600.0)
    n = 100_000
    cfg = with_errors(GyroErrors(arw_dpsh=(0.01, 0.02, 0.05)), AccelErrors(vrw_ug_rthz=(10.0, 20.0, 50.0)))
    block, dtheta, dv = measured_minus_true(cfg, traj, n, seed=7)
    dt = 1 / 200
    gyro_sigma = np.array([0.01, 0.02, 0.05]) * DEG / 60 * math.sqrt(dt)
    accel_sigma = np.array([10.0, 20.0, 50.0]) * MICRO_G * math.sqrt(dt)
    for noise, sigma in ((block.dtheta_rad - dtheta, gyro_sigma), (block.dvel_mps - dv, accel_sigma)):
        np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.015)   # 3 sigma of the estimate: 0.7 %
        assert np.all(np.abs(noise.mean(axis=0)) < 4 * sigma / math.sqrt(n))
        lag1 = [np.corrcoef(noise[1:, a], noise[:-1, a])[0, 1] for a in range(3)]
        assert np.all(np.abs(lag1) < 0.015)                                 # white
        # random walk: the summed angle's spread grows as sqrt(t)
        walks = noise[: (n // 1000) * 1000].reshape(-1, 1000, 3).sum(axis=1)
        np.testing.assert_allclose(walks.std(axis=0), sigma * math.sqrt(1000), rtol=0.2)


def test_bias_instability_is_a_first_order_gauss_markov_process():
    traj = GimbalTrajectory()
    traj.hold_until(1000.0)
    n = 200_000
    tau = 2.0        # short correlation time: 500 correlation times in the run
    cfg = with_errors(GyroErrors(bias_instability_dph=(0.05, 0.1, 0.2), bias_instability_tau_s=tau),
                      AccelErrors(bias_instability_ug=(30.0, 60.0, 90.0), bias_instability_tau_s=tau))
    block, dtheta, dv = measured_minus_true(cfg, traj, n, seed=3)
    dt = 1 / 200
    phi = math.exp(-dt / tau)
    for noise, sigma in (((block.dtheta_rad - dtheta) / dt, np.array([0.05, 0.1, 0.2]) * DEG / 3600),
                         ((block.dvel_mps - dv) / dt, np.array([30.0, 60.0, 90.0]) * MICRO_G)):
        np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.15)
        lag1 = np.array([np.corrcoef(noise[1:, a], noise[:-1, a])[0, 1] for a in range(3)])
        np.testing.assert_allclose(lag1, phi, atol=8e-4)   # 5 sigma of the estimate, sqrt((1 - phi^2) / n)
        lag_tau = np.array([np.corrcoef(noise[400:, a], noise[:-400, a])[0, 1] for a in range(3)])
        np.testing.assert_allclose(lag_tau, math.exp(-1), atol=0.08)         # e^-1 at one tau
        # the innovation b_k - phi b_k-1 is white with sigma sqrt(1 - phi^2)
        innovation = noise[1:] - phi * noise[:-1]
        np.testing.assert_allclose(innovation.std(axis=0), sigma * math.sqrt(1 - phi**2), rtol=0.02)


def full_error_config():
    cfg = dataclasses.replace(NAVGRADE, imu=ImuConfig(rate_hz=200, lever_arm_m=(0.02, 0.01, -0.03)))
    gyro = dataclasses.replace(cfg.errors.gyro, bias_instability_dph=(0.003, 0.003, 0.003))
    accel = dataclasses.replace(cfg.errors.accel, bias_instability_ug=(5.0, 5.0, 5.0))
    return dataclasses.replace(cfg, errors=SensorErrors(gyro, accel))


def run_in_blocks(cfg, traj, sizes, seed):
    sim = ImuSimulator(cfg, seed)
    blocks, first = [], 0
    for size in sizes:
        blocks.append(sim.generate(traj, first, size))
        first += size
    return {name: np.concatenate([getattr(b, name) for b in blocks])
            for name in ("sample_counter", "time_s", "dtheta_rad", "dvel_mps", "outer_deg", "inner_deg")}


def test_a_seed_reproduces_a_run_bit_for_bit_whatever_the_block_sizes():
    traj = moving_trajectory()
    cfg = full_error_config()
    n = 3900
    one = run_in_blocks(cfg, traj, [n], seed=42)
    again = run_in_blocks(cfg, traj, [n], seed=42)
    rng = np.random.default_rng(0)
    sizes = [int(s) for s in rng.integers(1, 100, size=60)]
    sizes = [1, 0, 7] + sizes + [n - 8 - sum(sizes)]
    assert sizes[-1] > 0
    chunked = run_in_blocks(cfg, traj, sizes, seed=42)
    other = run_in_blocks(cfg, traj, [n], seed=43)
    for name in one:
        np.testing.assert_array_equal(again[name], one[name])
        np.testing.assert_array_equal(chunked[name], one[name])
    assert not np.array_equal(other["dtheta_rad"], one["dtheta_rad"])
    assert not np.array_equal(other["dvel_mps"], one["dvel_mps"])


def test_blocks_must_be_consecutive():
    traj = moving_trajectory()
    sim = ImuSimulator(with_errors())
    sim.generate(traj, 10, 5)
    with pytest.raises(ValueError, match="expected sample 15"):
        sim.generate(traj, 16, 5)
    with pytest.raises(ValueError, match="outside the profile"):
        sim.generate(traj, 15, 10**6)


def test_trajectory_built_as_the_node_goes_gives_the_same_samples():
    """The node extends the profile just before each block and discards the past.

    Motions start exactly on block edges (the lever arm's velocity step must fall in the
    sample that starts there, not be lost between blocks); the result equals generating
    from the finished profile, bit for bit.
    """
    cfg = full_error_config()
    moves = [(1.0, "outer", math.pi, 0.0), (11.0, "inner", -math.pi, 0.0),
             (18.0025, "outer", -math.pi, 40 * DEG)]
    rate = 20 * DEG
    block = 50   # 0.25 s: the starts at 1.0 and 11.0 s are block edges, 18.0025 s is inside a sample

    def build(until_s, traj, pending):
        while pending and pending[0][0] <= until_s:
            t, axis, delta, accel = pending.pop(0)
            traj.hold_until(t)
            traj.rotate(axis, delta, rate, accel)
        traj.hold_until(until_s)

    incremental, pending = GimbalTrajectory(), list(moves)
    sim = ImuSimulator(cfg, seed=5)
    got = []
    for first in range(0, 5200, block):
        t_end = (first + block) / 200
        build(t_end, incremental, pending)
        got.append(sim.generate(incremental, first, block))
        incremental.discard_before(t_end)
    full = GimbalTrajectory()
    build(5200 / 200, full, list(moves))
    want = ImuSimulator(cfg, seed=5).generate(full, 0, 5200)
    for name in ("dtheta_rad", "dvel_mps", "outer_deg", "inner_deg"):
        np.testing.assert_array_equal(np.concatenate([getattr(b, name) for b in got]), getattr(want, name))
    # the step W x r of the start at 1.0 s is in sample 200, the one that starts there
    plain = ImuSimulator(dataclasses.replace(cfg, imu=ImuConfig(rate_hz=200)), seed=5).generate(full, 0, 5200)
    step = want.dvel_mps[200] - plain.dvel_mps[200]
    # (plus the centripetal term of one sample, omega^2 r dt ~ 1.2e-5 m/s)
    np.testing.assert_allclose(step, np.cross([0, 0, rate], cfg.imu.lever_arm_m), atol=2e-5)
    assert np.abs(want.dvel_mps[199] - plain.dvel_mps[199]).max() < 1e-9

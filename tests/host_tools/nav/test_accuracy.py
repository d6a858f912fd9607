"""Accuracy bounds of the issue: error-free data through strapdown, linear vs strapdown.

* Error-free increments (quantisation only) of a running OPT16 at 200 Hz: the horizontal
  position error stays under 10 m. CI runs 20 min (fast) and 6 h (slow); the 24-hour
  figure of docs/navigation.md comes from ``bench/nav_grade_table.py --config
  config/errorfree.toml --hours 24`` (same code path, run once).
* A fixed IMU with gyro biases only: the linear model's position error agrees with the
  strapdown model's within 5% over 24 h (100 Hz to keep the test short).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_sim.config import load_config
from host_tools.nav.navigate import run_linear, run_strapdown
from host_tools.nav.strapdown import Truth
from tests.helpers.imu_source import ENCODER_LSB_DEG, OPT16, host_errors, simulated_chunks


def _error_free(dbc_path):
    return load_config(dbc_path.parent.parent / "config" / "errorfree.toml")


@pytest.mark.parametrize("hours", [pytest.param(1 / 3, id="20min"),
                                   pytest.param(6.0, id="6h", marks=pytest.mark.slow)])
def test_error_free_opt16_stays_under_10_m(dbc_path, hours):
    cfg = _error_free(dbc_path)
    assert cfg.imu.rate_hz == 200
    result = run_strapdown(simulated_chunks(cfg, OPT16, hours * 3600.0), cfg.imu.rate_hz,
                           Truth.static(host_errors(cfg).site), output_interval_s=10.0)
    print(f"error-free OPT16, {hours:g} h: max horizontal error {result.horizontal_m.max():.3f} m")
    assert result.horizontal_m.max() < 10.0
    assert np.abs(result.phi_rad).max() < 1e-5


@pytest.mark.slow
def test_linear_matches_strapdown_fixed_imu_gyro_biases_24h(dbc_path):
    cfg = load_config(None)
    gyro = dataclasses.replace(cfg.errors.gyro, bias_dph=(0.01, -0.01, 0.01))
    cfg = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, rate_hz=100),
                              errors=dataclasses.replace(cfg.errors, gyro=gyro))
    errors = host_errors(cfg)
    duration = 24 * 3600.0
    strapdown = run_strapdown(simulated_chunks(cfg, None, duration, chunk_samples=1 << 19), cfg.imu.rate_hz,
                              Truth.static(errors.site), output_interval_s=60.0)
    linear = run_linear(simulated_chunks(cfg, None, duration, chunk_samples=1 << 19), cfg.imu.rate_hz, errors,
                        output_interval_s=60.0)
    difference = np.hypot(*(linear.dpos_m - strapdown.dpos_m).T)
    relative = difference.max() / strapdown.horizontal_m.max()
    print(f"fixed IMU, gyro biases, 24 h: strapdown max {strapdown.horizontal_m.max():.0f} m, "
          f"linear max {linear.horizontal_m.max():.0f} m, largest difference {difference.max():.1f} m "
          f"({100 * relative:.2f}%)")
    assert relative < 0.05


def test_error_free_with_heading_pitch_roll(dbc_path):
    """The site's heading, pitch and roll mean the same to the emulator and to nav."""
    cfg = _error_free(dbc_path)
    cfg = dataclasses.replace(cfg, site=dataclasses.replace(cfg.site, heading_deg=30.0, pitch_deg=2.0,
                                                            roll_deg=-3.0))
    result = run_strapdown(simulated_chunks(cfg, OPT16, 300.0), cfg.imu.rate_hz,
                           Truth.static(host_errors(cfg).site), output_interval_s=10.0)
    assert result.horizontal_m.max() < 0.05
    # mid-motion output samples see the encoder quantisation (half an LSB per angle)
    assert np.abs(result.phi_rad).max() < np.radians(ENCODER_LSB_DEG)

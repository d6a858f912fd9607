"""End to end: the validator's velocity prediction against the emulator's IMU and the host's navigation.

The emulator's physics (``firmware_sim.imu.ImuSimulator`` along a ``GimbalTrajectory``,
via the navigation tests' ``tests/helpers/imu_source.py``) produces the increments with the
gyro errors, or the accelerometer errors, of a TOML; the host's navigation (``host_tools.nav``: the simplified and the
linear error models on the encoder angles, and the strapdown mechanization of the
increments) turns them into a velocity error; the validator predicts the same velocity
error after one period in closed form (simplified) and by the full linear model.

The host's navigation starts at the first sample's time stamp (one sample interval after
the first motion starts), the validator at the start of the first motion: an offset of
first order in the sample interval (measured 1.6e-3 relative at 100 Hz, 4e-4 at 400 Hz),
hence the tolerance.
"""

import math

import numpy as np
import pytest

from firmware_sim.config import load_config
from firmware_sim.trajectory import GimbalTrajectory
from host_tools.error_config import load_error_config
from host_tools.nav.navigate import run_linear, run_simplified, run_strapdown
from host_tools.nav.strapdown import Truth
from host_tools.sequences.conditions import full_model_period, term_values, validate_text
from tests.helpers.imu_source import SequenceRunner, simulated_chunks

RATE_HZ = 100
TOLERANCE = 4e-3
_COMMON = f"""
[imu]
rate_hz = {RATE_HZ}
[gimbal]
rate_dps = 10.0
dwell_s = 10.0
[site]
latitude_deg = 37.0
"""
CONFIGS = {
    "gyro": _COMMON + """
[errors.gyro]
bias_dph = [0.05, -0.03, 0.04]
scale_factor_ppm = [50.0, 30.0, -40.0]
misalignment_arcsec = [10.0, -20.0, 15.0, 25.0, -12.0, 8.0]
""",
    # the accelerometer's 12 terms alone (issue 11): gravity turning in the platform frame
    "accel": _COMMON + """
[errors.accel]
bias_ug = [200.0, -150.0, 120.0]
scale_factor_ppm = [300.0, -200.0, 250.0]
misalignment_arcsec = [40.0, 30.0, 25.0, -35.0, -20.0, 30.0]
""",
}


class FromFirstMotion(SequenceRunner):
    """The device's order with phi(0) = 0 at the start of motion 1: motion, dwell, motion, ..."""

    def __init__(self, config, sequence):
        super().__init__(config, sequence)
        self.trajectory = GimbalTrajectory(0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def config_paths(tmp_path_factory):
    folder = tmp_path_factory.mktemp("e2e")
    for name, text in CONFIGS.items():
        (folder / f"{name}.toml").write_text(text)
    return {name: folder / f"{name}.toml" for name in CONFIGS}


def _velocity_after_one_period(config_path, sequence, model, period_s):
    firmware, host = load_config(config_path), load_error_config(config_path)
    chunks = simulated_chunks(firmware, sequence, period_s + 2.0, quantize=False,
                              runner=FromFirstMotion(firmware, sequence))
    if model == "simplified":
        nav = run_simplified(chunks, RATE_HZ, host)
    elif model == "linear":
        nav = run_linear(chunks, RATE_HZ, host)
    else:
        nav = run_strapdown(chunks, RATE_HZ, Truth.static(host.site))
    row = int(np.argmin(np.abs(nav.time_s - period_s)))
    assert nav.time_s[row] == pytest.approx(period_s)
    return nav.dvel_mps[row, :2]


@pytest.mark.slow
@pytest.mark.parametrize("errors, sequence", [("gyro", "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"), ("gyro", "Az+ Dz-"),
                                              ("gyro", "Ax+ Bz- Cx- Dz+"), ("accel", "Az+ Dz-"),
                                              ("accel", "Ax+ Bz- Cx- Dz+")])
@pytest.mark.parametrize("model", ["simplified", "linear", "strapdown"])
def test_predicted_velocity_error_matches_navigation(config_paths, errors, sequence, model):
    config_path = config_paths[errors]
    host = load_error_config(config_path)
    v = validate_text(sequence, 10.0, 10.0, latitude_deg=37.0)
    values = term_values(host)
    if model == "simplified":
        predicted = (v.dv_mps * values[:, None]).sum(axis=0)
    else:   # the linear model and the strapdown hold the earth rate and Schuler coupling
        predicted = (full_model_period(v, math.radians(37.0)).dv_end[:, :2] * values[:, None]).sum(axis=0)
    measured = _velocity_after_one_period(config_path, sequence, model, v.period_s)
    assert np.linalg.norm(predicted) > 0.05    # m/s: a real velocity error, not noise
    assert np.abs(measured - predicted).max() <= TOLERANCE * np.linalg.norm(predicted)

"""The three models against each other on the same stream (constant navigation-grade errors).

Over 5 minutes of OPT16 the earth-rate and Schuler couplings that only the linear and
strapdown models have are small ((omega_s t)^2 / 20 ~ 1%), so all three must agree
closely; over longer runs the simplified model departs (its position error has no
Schuler feedback), which the summary of ``rins-host nav`` reports as a result.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_sim.config import load_config
from host_tools.nav.navigate import run_linear, run_simplified, run_strapdown
from host_tools.nav.strapdown import Truth
from tests.helpers.imu_source import OPT16, host_errors, simulated_chunks


@pytest.fixture(scope="module")
def results(dbc_path):
    cfg = load_config(dbc_path.parent.parent / "config" / "navgrade.toml")
    quiet = dataclasses.replace(
        cfg.errors, gyro=dataclasses.replace(cfg.errors.gyro, arw_dpsh=(0.0, 0.0, 0.0)),
        accel=dataclasses.replace(cfg.errors.accel, vrw_ug_rthz=(0.0, 0.0, 0.0)))
    cfg = dataclasses.replace(cfg, errors=quiet)
    errors = host_errors(cfg)
    chunks = list(simulated_chunks(cfg, OPT16, 300.0))
    rate = cfg.imu.rate_hz
    return (run_strapdown(iter(chunks), rate, Truth.static(errors.site)),
            run_linear(iter(chunks), rate, errors), run_simplified(iter(chunks), rate, errors))


def _relative(a, b):
    return np.hypot(*(a.dpos_m - b.dpos_m).T).max() / b.horizontal_m.max()


def test_linear_matches_strapdown(results):
    strapdown, linear, _ = results
    assert np.array_equal(linear.time_s, strapdown.time_s)
    assert _relative(linear, strapdown) < 0.02
    assert np.abs(linear.phi_rad - strapdown.phi_rad).max() < 0.02 * np.abs(strapdown.phi_rad).max()


def test_simplified_matches_linear_over_minutes(results):
    _, linear, simplified = results
    assert _relative(simplified, linear) < 0.05
    # the paper's model neglects the earth rate: its attitude error departs a little
    assert np.abs(simplified.phi_rad - linear.phi_rad).max() < 0.05 * np.abs(linear.phi_rad).max()

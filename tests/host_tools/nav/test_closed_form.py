"""Closed-form cases: a single constant bias on a fixed IMU (attitude A, equator).

At latitude 0 the Foucault coupling vanishes and, for small errors, the horizontal
channels are the textbook Schuler loops (Titterton & Weston section 12.3.3; Groves
section 14.2.4), with omega_s^2 = g / R:

* gyro bias b along platform x (east at A): phi_E = -(b/omega_s) sin(omega_s t), so
  phi_E ~ -b t at first (linear growth), dv_N = -b R_N (1 - cos(omega_s t));
* accelerometer bias a along platform y (north), the same loop: dv_N gets
  (a/omega_s) sin(omega_s t) and phi_E gets -(a/g)(1 - cos(omega_s t)).

These neglect the earth-rate coupling (phi_U_dot = W_e phi_E and back, second order in
W_e t: about 3% of the amplitude after 95 min), hence the 5% bound on the curves; the
early slope and the period are checked within 1% and 0.5 min, and the linear model,
which has the coupling, must match the strapdown model within 1%.

The increments come from ImuSimulator (firmware_sim), quantised to the CAN LSBs; the
strapdown and the linear model must both follow these curves.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_sim.config import load_config
from host_tools.earth import normal_gravity, radii_of_curvature, schuler_period_s
from host_tools.nav.navigate import run_linear, run_strapdown
from host_tools.nav.strapdown import Truth
from tests.helpers.imu_source import host_errors, simulated_chunks

pytestmark = pytest.mark.slow  # about 20 s: 95 min of 100 Hz increments, two models

GYRO_BIAS_DPH = 0.05
ACCEL_BIAS_UG = 100.0
DURATION_S = 95 * 60.0


def test_schuler_period_is_84_4_minutes():
    assert schuler_period_s(math.radians(37.0)) / 60.0 == pytest.approx(84.4, abs=0.1)


@pytest.fixture(scope="module")
def runs():
    cfg = load_config(None)
    cfg = dataclasses.replace(
        cfg, imu=dataclasses.replace(cfg.imu, rate_hz=100),
        site=dataclasses.replace(cfg.site, latitude_deg=0.0),
        errors=dataclasses.replace(
            cfg.errors,
            gyro=dataclasses.replace(cfg.errors.gyro, bias_dph=(GYRO_BIAS_DPH, 0.0, 0.0)),
            accel=dataclasses.replace(cfg.errors.accel, bias_ug=(0.0, ACCEL_BIAS_UG, 0.0))))
    errors = host_errors(cfg)
    strapdown = run_strapdown(simulated_chunks(cfg, None, DURATION_S), cfg.imu.rate_hz,
                              Truth.static(errors.site), output_interval_s=10.0)
    linear = run_linear(simulated_chunks(cfg, None, DURATION_S), cfg.imu.rate_hz, errors,
                        output_interval_s=10.0)
    return errors, strapdown, linear


def _closed_form(t):
    r_n, _ = radii_of_curvature(0.0)
    g = float(normal_gravity(0.0))
    w_s = math.sqrt(g / r_n)
    b = math.radians(GYRO_BIAS_DPH) / 3600.0
    a = ACCEL_BIAS_UG * 1e-6 * 9.80665
    phi_e_gyro = -(b / w_s) * np.sin(w_s * t)
    phi_e_accel = -(a / g) * (1 - np.cos(w_s * t))
    dv_n = -b * r_n * (1 - np.cos(w_s * t)) + (a / w_s) * np.sin(w_s * t)
    return phi_e_gyro, phi_e_accel, dv_n, b, w_s


@pytest.mark.parametrize("model", ["strapdown", "linear"])
def test_attitude_grows_linearly_then_schuler(runs, model):
    _, strapdown, linear = runs
    r = strapdown if model == "strapdown" else linear
    phi_e_gyro, phi_e_accel, dv_n, b, _ = _closed_form(r.time_s)
    gyro_part = r.phi_rad[:, 0] - phi_e_accel
    early = r.time_s <= 120.0
    slope = np.polyfit(r.time_s[early], gyro_part[early], 1)[0]
    assert slope == pytest.approx(-b, rel=0.01)
    assert np.abs(gyro_part - phi_e_gyro).max() <= 0.05 * np.abs(phi_e_gyro).max()
    assert np.abs(r.dvel_mps[:, 1] - dv_n).max() <= 0.05 * np.abs(dv_n).max()


def test_linear_model_matches_strapdown(runs):
    _, strapdown, linear = runs
    assert np.abs(linear.phi_rad - strapdown.phi_rad).max() <= 0.01 * np.abs(strapdown.phi_rad).max()
    assert np.abs(linear.dvel_mps - strapdown.dvel_mps).max() <= 0.01 * np.abs(strapdown.dvel_mps).max()
    assert np.abs(linear.dpos_m - strapdown.dpos_m).max() <= 0.01 * np.abs(strapdown.dpos_m).max()


def test_velocity_oscillates_with_the_schuler_period(runs):
    _, strapdown, _ = runs
    *_, w_s = _closed_form(strapdown.time_s)
    # the gyro-driven part of dv_N returns to zero after one Schuler period: find its minimum
    b = math.radians(GYRO_BIAS_DPH) / 3600.0
    r_n, _ = radii_of_curvature(0.0)
    a = ACCEL_BIAS_UG * 1e-6 * 9.80665
    gyro_part = strapdown.dvel_mps[:, 1] - (a / w_s) * np.sin(w_s * strapdown.time_s)
    late = strapdown.time_s > 3600.0
    t_return = strapdown.time_s[late][np.argmax(gyro_part[late])]
    assert t_return / 60.0 == pytest.approx(2 * math.pi / w_s / 60.0, abs=0.5)
    assert gyro_part[late].max() == pytest.approx(0.0, abs=0.05 * 2 * b * r_n)

"""host_tools.earth against pyins' WGS-84 model (independent), and the --errors reader."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyins import earth as pyins_earth

from host_tools import earth
from host_tools.error_config import error_config_from_dict, load_error_config
from host_tools.exceptions import UsageError


@pytest.mark.parametrize("lat_deg", [0.0, 37.0, -60.0, 89.0])
def test_gravity_and_radii_match_pyins(lat_deg):
    lat = math.radians(lat_deg)
    assert earth.normal_gravity(lat) == pytest.approx(pyins_earth.gravity(lat_deg, 0.0), rel=1e-9)
    r_n, r_e = earth.radii_of_curvature(lat, 100.0)
    rn_ref, re_ref, _ = pyins_earth.principal_radii(lat_deg, 100.0)
    assert (r_n, r_e) == pytest.approx((rn_ref, re_ref), rel=1e-12)
    # height correction: Groves eq. 2.139 (ours) vs pyins' 1 - 2h/a; they differ by the
    # (f + m - 2 f sin^2 L) 2h/a term, about 2e-6 relative at 1 km
    assert earth.normal_gravity(lat, 1000.0) == pytest.approx(pyins_earth.gravity(lat_deg, 1000.0), rel=3e-6)


def test_earth_rate_and_frames():
    assert np.allclose(earth.omega_ie_n(math.radians(37.0)),
                       7.292115e-5 * np.array([0.0, math.cos(math.radians(37.0)), math.sin(math.radians(37.0))]))
    # heading 90 deg: forward (body y) points east
    assert np.allclose(earth.dcm_body_to_nav_deg(90.0, 0.0, 0.0) @ [0, 1, 0], [1, 0, 0])
    # attitude C of the model: C_p^b = diag(-1, 1, -1)
    assert np.allclose(earth.dcm_platform_to_body(math.pi, math.pi), np.diag([-1.0, 1.0, -1.0]))
    stacked = earth.dcm_body_to_nav_deg(np.array([0.0, 90.0]), np.zeros(2), np.zeros(2))
    assert stacked.shape == (2, 3, 3) and np.allclose(stacked[0], np.eye(3))


def test_navgrade_file_in_si(dbc_path):
    cfg = load_error_config(dbc_path.parent.parent / "config" / "navgrade.toml")
    dph = math.radians(1.0) / 3600.0
    arcsec = math.radians(1.0) / 3600.0
    assert np.allclose(cfg.gyro.bias, [0.01 * dph, -0.01 * dph, 0.01 * dph])
    assert cfg.gyro.scale_misalignment[0, 0] == pytest.approx(10e-6)
    assert cfg.gyro.scale_misalignment[0, 1] == pytest.approx(10 * arcsec)     # m_xy
    assert cfg.gyro.scale_misalignment[2, 1] == pytest.approx(-10 * arcsec)    # m_zy
    assert np.allclose(cfg.accel.bias, 50e-6 * 9.80665 * np.array([1, -1, 1]))
    assert cfg.site.latitude_rad == pytest.approx(math.radians(37.0))
    assert cfg.gimbal_rate_dps == 10.0 and cfg.dwell_s == 10.0


@pytest.mark.parametrize("data, message", [
    ({"errors": {"gyro": {"bias_dhp": [0, 0, 0]}}}, r"unknown key \[errors.gyro\] bias_dhp"),
    ({"errors": {"magnetometer": {}}}, r"unknown table \[errors.magnetometer\]"),
    ({"sight": {}}, r"unknown table \[sight\]"),
    ({"errors": {"gyro": {"bias_dph": [0, 0]}}}, "must be a list of 3 numbers"),
    ({"errors": {"accel": {"bias_ug": [0, "x", 0]}}}, "must be numbers"),
    ({"errors": {"accel": {"bias_ug": [0, float("nan"), 0]}}}, "must be finite"),
    ({"site": {"latitude_deg": 90.0}}, "must be > -90 and < 90"),
    ({"gimbal": {"rate_dps": 0.0}}, "must be >= 1 and <= 100"),
])
def test_bad_error_files(data, message):
    with pytest.raises(UsageError, match=message):
        error_config_from_dict(data, "x.toml")


def test_ignored_tables_and_infinite_travel():
    cfg = error_config_from_dict({"imu": {"rate_hz": 400}, "watchdog": {"heartbeat_timeout_s": 2.0},
                                  "gimbal": {"outer_travel_limit_deg": float("inf")}})
    assert cfg.gimbal_rate_dps == 10.0


def test_unreadable_file(tmp_path):
    with pytest.raises(UsageError, match="cannot read"):
        load_error_config(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[site\n")
    with pytest.raises(UsageError, match="invalid TOML"):
        load_error_config(bad)

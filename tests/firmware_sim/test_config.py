"""Tests of firmware_sim.config: defaults, the shipped files, and one-line errors naming the key."""

import dataclasses
import math
from pathlib import Path

import pytest

from firmware_sim.config import (
    ConfigError,
    FirmwareConfig,
    GimbalConfig,
    ImuConfig,
    load_config,
)

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_defaults_match_docs_config_md():
    cfg = load_config(None)
    assert cfg == FirmwareConfig()
    assert cfg.imu.rate_hz == 200 and cfg.imu.format == "classic"
    assert cfg.imu.lever_arm_m == (0.0, 0.0, 0.0)
    assert cfg.gimbal.rate_dps == 10.0 and cfg.gimbal.dwell_s == 10.0
    assert cfg.gimbal.accel_dps2 == 0.0
    assert math.isinf(cfg.gimbal.outer_travel_limit_deg)
    assert math.isinf(cfg.gimbal.inner_travel_limit_deg)
    assert (cfg.site.latitude_deg, cfg.site.longitude_deg, cfg.site.height_m) == (37.0, 127.0, 0.0)
    assert cfg.watchdog.heartbeat_timeout_s == 1.0
    assert cfg.errors.gyro.misalignment_arcsec == (0.0,) * 6
    assert cfg.errors.gyro.bias_instability_tau_s == 3600.0
    assert cfg.errors.accel.vrw_ug_rthz == (0.0,) * 3


def test_navgrade_loads():
    cfg = load_config(REPO_ROOT / "config" / "navgrade.toml")
    assert cfg.errors.gyro.bias_dph == (0.01, -0.01, 0.01)
    assert cfg.errors.gyro.misalignment_arcsec == (10.0, -10.0, 10.0, -10.0, 10.0, -10.0)
    assert cfg.errors.accel.bias_ug == (50.0, -50.0, 50.0)
    assert cfg.errors.accel.vrw_ug_rthz == (5.0, 5.0, 5.0)
    assert cfg.site.latitude_deg == 37.0


def test_errorfree_loads_with_zero_errors():
    cfg = load_config(REPO_ROOT / "config" / "errorfree.toml")
    assert cfg.errors == FirmwareConfig().errors


def test_full_schema_of_docs_loads(tmp_path):
    """The complete example of docs/config.md (every key) loads, inf included."""
    text = (REPO_ROOT / "docs" / "config.md").read_text()
    toml_block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "full.toml"
    path.write_text(toml_block)
    assert load_config(path) == FirmwareConfig()


def test_ints_are_accepted_for_floats_and_lists_become_tuples(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[gimbal]\nrate_dps = 20\n[imu]\nlever_arm_m = [0, 0.1, 0]\n")
    cfg = load_config(path)
    assert cfg.gimbal.rate_dps == 20.0 and isinstance(cfg.gimbal.rate_dps, float)
    assert cfg.imu.lever_arm_m == (0.0, 0.1, 0.0)


def test_replace_overrides_and_validates():
    cfg = FirmwareConfig()
    fd = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, format="fd", rate_hz=400))
    assert fd.imu.format == "fd" and fd.imu.rate_hz == 400
    with pytest.raises(ConfigError, match=r"\[imu\] rate_hz"):
        dataclasses.replace(cfg.imu, rate_hz=50)
    with pytest.raises(ConfigError, match=r"\[gimbal\] rate_dps"):
        GimbalConfig(rate_dps=-1.0)
    assert ImuConfig(lever_arm_m=[1, 2, 3]).lever_arm_m == (1.0, 2.0, 3.0)


BAD_CASES = [
    ("[gimbal]\nrat_dps = 10.0\n", "unknown key [gimbal] rat_dps"),
    ("[gimbl]\nrate_dps = 10.0\n", "unknown table [gimbl]"),
    ("[errors.gyr]\nbias_dph = [0, 0, 0]\n", "unknown table [errors.gyr]"),
    ("[errors.gyro]\nbias_dhp = [0, 0, 0]\n", "unknown key [errors.gyro] bias_dhp"),
    ("rate_hz = 200\n", "unknown key rate_hz"),
    ("[errors]\ngyro_bias = 1\n", "unknown key [errors] gyro_bias"),
    ("[errors]\ngyro = 1\n", "[errors.gyro] must be a table"),
    ("errors = 3\n", "[errors] must be a table"),
    ("imu = 3\n", "[imu] must be a table"),
    ("[imu]\nrate_hz = 50\n", "[imu] rate_hz = 50: must be >= 100 and <= 1000"),
    ("[imu]\nrate_hz = 2000\n", "[imu] rate_hz = 2000: must be >= 100"),
    ("[imu]\nrate_hz = 200.5\n", "[imu] rate_hz = 200.5: must be an integer"),
    ("[imu]\nrate_hz = true\n", "[imu] rate_hz = True: must be an integer"),
    ("[imu]\nrate_hz = \"200\"\n", "[imu] rate_hz = '200': must be an integer"),
    ("[imu]\nformat = \"can\"\n", "[imu] format = 'can': must be \"classic\" or \"fd\""),
    ("[imu]\nformat = 1\n", "[imu] format = 1: must be a string"),
    ("[imu]\nlever_arm_m = [0.0, 0.0]\n", "[imu] lever_arm_m = [0.0, 0.0]: must be a list of 3"),
    ("[imu]\nlever_arm_m = 0.1\n", "[imu] lever_arm_m = 0.1: must be a list of 3"),
    ("[imu]\nlever_arm_m = [0.0, \"a\", 0.0]\n", "[imu] lever_arm_m = [0.0, 'a', 0.0]: every element must be a number"),
    ("[imu]\nlever_arm_m = [0.0, nan, 0.0]\n", "[imu] lever_arm_m = [0.0, nan, 0.0]: every element must be finite"),
    ("[gimbal]\nrate_dps = 0.0\n", "[gimbal] rate_dps = 0.0: must be >= 1 and <= 100"),
    ("[gimbal]\nrate_dps = 100.5\n", "[gimbal] rate_dps = 100.5: must be >= 1 and <= 100"),
    ("[gimbal]\nrate_dps = inf\n", "[gimbal] rate_dps = inf: must be >= 1"),
    ("[gimbal]\ndwell_s = -1.0\n", "[gimbal] dwell_s = -1.0: must be >= 0"),
    ("[gimbal]\ndwell_s = inf\n", "[gimbal] dwell_s = inf: must be finite"),
    ("[gimbal]\naccel_dps2 = -5\n", "[gimbal] accel_dps2 = -5: must be >= 0"),
    ("[gimbal]\nouter_travel_limit_deg = 0\n", "[gimbal] outer_travel_limit_deg = 0: must be > 0 (or inf)"),
    ("[gimbal]\ninner_travel_limit_deg = nan\n", "[gimbal] inner_travel_limit_deg = nan: must be > 0"),
    ("[site]\nlatitude_deg = 91.0\n", "[site] latitude_deg = 91.0: must be >= -90 and <= 90"),
    ("[site]\nlatitude_deg = -inf\n", "[site] latitude_deg = -inf: must be >= -90"),
    ("[site]\nheading_deg = nan\n", "[site] heading_deg = nan: must be finite"),
    ("[watchdog]\nheartbeat_timeout_s = 0\n", "[watchdog] heartbeat_timeout_s = 0: must be > 0"),
    ("[errors.gyro]\narw_dpsh = [0.1, -0.1, 0.1]\n", "[errors.gyro] arw_dpsh = [0.1, -0.1, 0.1]: every element must be >= 0"),
    ("[errors.gyro]\nmisalignment_arcsec = [1, 2, 3]\n", "[errors.gyro] misalignment_arcsec = [1, 2, 3]: must be a list of 6"),
    ("[errors.gyro]\nbias_instability_tau_s = 0\n", "[errors.gyro] bias_instability_tau_s = 0: must be > 0"),
    ("[errors.accel]\nbias_ug = [1, inf, 0]\n", "[errors.accel] bias_ug = [1, inf, 0]: every element must be finite"),
    ("[errors.accel]\nvrw_ug_rthz = [1, 1, -1]\n", "[errors.accel] vrw_ug_rthz = [1, 1, -1]: every element must be >= 0"),
    ("[imu\nrate_hz = 200\n", "invalid TOML"),
]


@pytest.mark.parametrize("text, expected", BAD_CASES)
def test_bad_config_is_one_line_error_naming_the_key(tmp_path, text, expected):
    path = tmp_path / "config.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert expected in message


def test_missing_file_is_one_line_error(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(ConfigError, match=r"absent\.toml: cannot read: No such file"):
        load_config(path)

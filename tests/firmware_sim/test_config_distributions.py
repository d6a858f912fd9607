"""Statistical error files: NAME_sigma / NAME_uniform in [errors.*], one realisation per seed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.cli import main
from firmware_sim.config import ConfigError, load_statistical_config, statistical_config_from_dict

REPO = Path(__file__).resolve().parents[2]

STAT = {
    "errors": {
        "gyro": {"bias_dph": [0.1, 0.0, 0.0], "bias_dph_sigma": [0.01, 0.02, 0.0],
                 "misalignment_arcsec_uniform": [-10.0, 10.0], "arw_dpsh_uniform": [0.0, 0.002]},
        "accel": {"bias_ug_sigma": 50.0},
    },
}


def test_draw_is_a_pure_function_of_the_seed():
    stat = statistical_config_from_dict(STAT)
    assert stat.draw(7) == stat.draw(7)
    assert stat.draw(7).errors.gyro.bias_dph != stat.draw(8).errors.gyro.bias_dph
    assert stat.nominal.errors.gyro.bias_dph == (0.1, 0.0, 0.0)


def test_draws_follow_the_stated_distributions():
    stat = statistical_config_from_dict(STAT)
    draws = [stat.draw(seed).errors for seed in range(3000)]
    bias = np.array([d.gyro.bias_dph for d in draws])
    # normal added to NAME: mean NAME, per-axis sigma (a zero sigma leaves the axis alone)
    assert np.allclose(bias.mean(axis=0), [0.1, 0.0, 0.0], atol=4 * 0.02 / np.sqrt(3000))
    assert np.allclose(bias.std(axis=0), [0.01, 0.02, 0.0], rtol=0.05)
    mis = np.array([d.gyro.misalignment_arcsec for d in draws])
    assert mis.min() >= -10.0 and mis.max() <= 10.0
    assert np.allclose(mis.std(axis=0), 20.0 / np.sqrt(12.0), rtol=0.05)   # uniform on [-10, 10]
    arw = np.array([d.gyro.arw_dpsh for d in draws])
    assert arw.min() >= 0.0 and arw.max() <= 0.002
    accel = np.array([d.accel.bias_ug for d in draws])
    assert np.allclose(accel.std(axis=0), 50.0, rtol=0.05)       # a scalar sigma applies to every axis
    # every axis and key drawn independently
    assert abs(np.corrcoef(bias[:, 0], accel[:, 0])[0, 1]) < 0.1


def test_a_new_distribution_leaves_the_other_keys_draws_alone():
    base = statistical_config_from_dict({"errors": {"gyro": {"bias_dph_sigma": 0.01}}})
    more = statistical_config_from_dict({"errors": {"gyro": {"bias_dph_sigma": 0.01,
                                                             "scale_factor_ppm_sigma": 5.0}}})
    assert base.draw(3).errors.gyro.bias_dph == more.draw(3).errors.gyro.bias_dph


@pytest.mark.parametrize("table,message", [
    ({"bias_dph_lognormal": 0.01}, "unknown distribution 'lognormal' (use bias_dph_sigma or bias_dph_uniform)"),
    ({"bias_dph_sigma": -0.01}, "every element must be >= 0"),
    ({"bias_dph_sigma": [0.01, 0.01]}, "must be a number or a list of 3 numbers"),
    ({"bias_dph_sigma": float("nan")}, "must be finite"),
    ({"bias_dph_uniform": [1.0, -1.0]}, "low must be <= high"),
    ({"bias_dph_uniform": [1.0]}, "must be a list of 2 numbers"),
    ({"bias_dph_sigma": 0.1, "bias_dph_uniform": [0.0, 1.0]}, "more than one distribution"),
    ({"arw_dpsh_sigma": 0.001}, "a normal draw could be negative (use arw_dpsh_uniform)"),
    ({"arw_dpsh_uniform": [-0.001, 0.001]}, "low must be >= 0"),
    ({"bias_instability_tau_s_sigma": 10.0}, "bias_instability_tau_s takes no distribution"),
    ({"bias_dph_sigmaa": 0.1}, "unknown distribution 'sigmaa'"),
    ({"bogus_sigma": 0.1}, "unknown key [errors.gyro] bogus_sigma"),
])
def test_bad_distributions_are_one_line(table, message):
    with pytest.raises(ConfigError) as exc:
        statistical_config_from_dict({"errors": {"gyro": table}})
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_rins_fw_refuses_a_bad_distribution_with_one_line(tmp_path, capsys):
    path = tmp_path / "stat.toml"
    path.write_text("[errors.accel]\nbias_ug_sigma = -5.0\n")
    assert main(["--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bias_ug_sigma" in err and "must be >= 0" in err


def test_rins_fw_draws_one_realisation_from_its_seed(tmp_path):
    path = tmp_path / "stat.toml"
    path.write_text("[errors.gyro]\nbias_dph_sigma = 0.01\nscale_factor_ppm_sigma = 10.0\n")
    assert load_statistical_config(path).draw(5) != load_statistical_config(path).nominal
    proc = subprocess.Popen([sys.executable, "-m", "firmware_sim.cli", "--interface", "virtual", "--channel",
                             "stat-test", "--speed", "max", "--config", str(path), "--seed", "5"],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        banner = proc.stderr.readline()
        assert "seed 5" in banner and "2 error keys drawn from their distributions" in banner, banner
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
    assert proc.returncode == 0

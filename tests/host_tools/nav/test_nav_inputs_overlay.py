"""nav with several inputs: each navigated exactly as alone, one table, one plot; rins-host plot."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.config import load_config
from host_tools.cli import main
from tests.helpers.imu_source import decoded_arrays, simulated_chunks

REPO_CONFIG = "config/navgrade.toml"
FIELDS = ("time_s", "phi_rad", "dvel_mps", "dpos_m")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, dbc_path):
    """120 s of a fixed IMU and of 8 motions of OPT16, navigation-grade errors."""
    cfg = load_config(dbc_path.parent.parent / REPO_CONFIG)
    folder = tmp_path_factory.mktemp("overlay")
    paths = []
    for name, sequence in (("sins", None), ("rins", "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+")):
        path = folder / f"{name}.npz"
        np.savez(path, **decoded_arrays(simulated_chunks(cfg, sequence, 120.0, seed=2), cfg.imu.rate_hz))
        paths.append(path)
    return paths, dbc_path.parent.parent / REPO_CONFIG


def test_two_inputs_give_the_numbers_of_each_alone(tmp_path, capsys, runs):
    (sins, rins), errors = runs
    alone = []
    for path in (sins, rins):
        out = tmp_path / f"{path.stem}.alone.npz"
        assert main(["nav", str(path), "--errors", str(errors), "-o", str(out)]) == 0
        alone.append(dict(np.load(out)))
    out, png = tmp_path / "both.npz", tmp_path / "both.png"
    assert main(["nav", str(sins), str(rins), "--labels", "SINS,RINS", "--errors", str(errors),
                 "-o", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    both = dict(np.load(out))
    for label, single in zip(("SINS", "RINS"), alone):
        for f in FIELDS:
            np.testing.assert_array_equal(both[f"{label}.{f}"], single[f"strapdown.{f}"])
    assert list(both["models"]) == ["SINS", "RINS"]
    assert "| run | max | IMU gaps |" not in text and "| run |" in text
    assert "| SINS | " in text and "| RINS | " in text
    assert png.stat().st_size > 10_000


def test_plot_command_draws_the_raw_imu(tmp_path, capsys, runs):
    (_, rins), errors = runs
    png = tmp_path / "raw.png"
    assert main(["plot", str(rins), "-o", str(png), "--errors", str(errors)]) == 0
    text = capsys.readouterr().out
    assert png.stat().st_size > 10_000
    # what remains is navgrade.toml's errors: 0.01 deg/h bias, and during the motions 10 ppm and
    # 10 arcsec of the gimbal's 36000 deg/h (0.4 and 1.7 deg/h); the earth rate (15 deg/h) is gone
    gyro = [float(x) for x in text.split("gyro residual mean [")[1].split("]")[0].split(",")]
    assert max(abs(g) for g in gyro) < 2.0
    assert main(["plot", str(rins), "-o", str(tmp_path / "raw.jpg")]) == 2


def test_one_truth_per_input(tmp_path, capsys, runs):
    (sins, rins), errors = runs
    site = tmp_path / "site.npz"
    np.savez(site, time_s=[0.0], latitude_deg=[37.0], longitude_deg=[127.0], height_m=[0.0],
             velocity_enu_mps=[[0.0, 0.0, 0.0]], heading_deg=[0.0], pitch_deg=[0.0], roll_deg=[0.0])
    out, again = tmp_path / "per.npz", tmp_path / "one.npz"
    assert main(["nav", str(sins), str(rins), "--truth", f"{site},{site}", "--errors", str(errors), "-o", str(out)]) == 0
    assert main(["nav", str(sins), str(rins), "--truth", str(site), "--errors", str(errors), "-o", str(again)]) == 0
    per, one = np.load(out), np.load(again)
    np.testing.assert_array_equal(per["rins.dpos_m"], one["rins.dpos_m"])
    assert main(["nav", str(sins), str(rins), "--truth", f"{site},{site},{site}", "-o", str(out)]) == 2
    assert "give one file for all inputs or one per input (2)" in capsys.readouterr().err

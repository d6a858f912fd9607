"""rins-host nav end to end on a small decoded file: outputs, summary, one-line errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_sim.config import load_config
from host_tools.cli import main
from tests.helpers.imu_source import decoded_arrays, drop_samples, simulated_chunks

REPO_CONFIG = "config/navgrade.toml"


@pytest.fixture(scope="module")
def decoded(tmp_path_factory, dbc_path):
    """90 s of OPT16 with the navigation-grade errors, as `rins-host decode` would write it."""
    cfg = load_config(dbc_path.parent.parent / REPO_CONFIG)
    arrays = decoded_arrays(simulated_chunks(cfg, "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+", 90.0), cfg.imu.rate_hz)
    folder = tmp_path_factory.mktemp("nav")
    path = folder / "run.npz"
    np.savez(path, **arrays)
    gapped = folder / "gapped.npz"
    np.savez(gapped, **drop_samples(arrays, 4000, 30))
    return path, gapped, arrays


def _run(capsys, *argv):
    status = main(["nav", *map(str, argv)])
    out, err = capsys.readouterr()
    return status, out, err


def test_all_models_npz_plot_and_summary(tmp_path, capsys, decoded, dbc_path):
    path, _, _ = decoded
    errors = dbc_path.parent.parent / REPO_CONFIG
    out, png = tmp_path / "nav.npz", tmp_path / "nav.png"
    status, text, err = _run(capsys, path, "--model", "all", "--errors", errors, "-o", out, "--plot", png)
    assert status == 0, err
    assert "strapdown: 90 output samples" in text
    assert "model differences (against strapdown):" in text and "linear: position difference" in text
    assert "perfect alignment" in text and "vertical channel held" in text
    assert "gaps: none" in text
    with np.load(out) as npz:
        assert list(npz["models"]) == ["strapdown", "simplified", "linear"]
        assert npz["strapdown.dpos_m"].shape == (90, 2)
        assert np.allclose(npz["linear.time_s"], np.arange(1, 91))
        assert str(npz["summary"]).startswith("navigation of")
    assert png.stat().st_size > 10_000


def test_csv_per_model(tmp_path, capsys, decoded):
    path, _, _ = decoded
    status, _, err = _run(capsys, path, "--model", "strapdown,linear", "-o", tmp_path / "nav.csv",
                          "--interval", "10")
    assert status == 0, err
    lines = (tmp_path / "nav.strapdown.csv").read_text().splitlines()
    assert lines[0].startswith("time_s,phi_e_rad") and len(lines) == 1 + 9
    assert (tmp_path / "nav.linear.csv").exists()


def test_truth_file_static_equals_default(tmp_path, capsys, decoded):
    path, _, _ = decoded
    truth = tmp_path / "truth.npz"
    np.savez(truth, time_s=[0.0], latitude_deg=[37.0], longitude_deg=[127.0], height_m=[0.0],
             velocity_enu_mps=[[0.0, 0.0, 0.0]], heading_deg=[0.0], pitch_deg=[0.0], roll_deg=[0.0])
    assert _run(capsys, path, "-o", tmp_path / "a.npz")[0] == 0
    assert _run(capsys, path, "--truth", truth, "-o", tmp_path / "b.npz")[0] == 0
    with np.load(tmp_path / "a.npz") as a, np.load(tmp_path / "b.npz") as b:
        assert np.array_equal(a["strapdown.dpos_m"], b["strapdown.dpos_m"])


def test_lat_override_changes_the_truth(tmp_path, capsys, decoded):
    path, _, _ = decoded
    assert _run(capsys, path, "--lat", "10", "-o", tmp_path / "c.npz")[0] == 0
    assert _run(capsys, path, "--lat", "37", "-o", tmp_path / "d.npz")[0] == 0
    # the data were made at 37 deg: navigating them as if at 10 deg mis-compensates the earth rate
    with np.load(tmp_path / "c.npz") as c, np.load(tmp_path / "d.npz") as d:
        assert c["strapdown.horizontal_m"].max() > 5 * d["strapdown.horizontal_m"].max()


def test_gap_beyond_rule_refused_and_earlier_output_kept(tmp_path, capsys, decoded):
    _, gapped, _ = decoded
    out = tmp_path / "nav.npz"
    out.write_bytes(b"earlier result")
    status, text, err = _run(capsys, gapped, "-o", out)
    assert status == 1
    assert err.count("\n") == 1 and "gap of 30 samples" in err and "Traceback" not in err
    assert out.read_bytes() == b"earlier result"
    status, text, err = _run(capsys, gapped, "-o", out, "--max-gap", "30")
    assert status == 0 and "gaps: 1 bridged" in text and "sample 4000: 30 missing" in text


@pytest.mark.parametrize("argv, message", [
    (["--model", "kalman"], "--model 'kalman': choose from"),
    (["--lat", "95"], "argument --lat: must be a finite number > -90 and < 90"),
    (["--interval", "0"], "argument --interval: must be a finite number > 0"),
    (["--plot", "x.jpg"], "--plot x.jpg: must end in .png"),
])
def test_bad_arguments(tmp_path, capsys, decoded, argv, message):
    path, _, _ = decoded
    status, _, err = _run(capsys, path, "-o", tmp_path / "o.npz", *argv)
    assert status == 2 and message in err and err.count("\n") == 1


def test_bad_files(tmp_path, capsys, decoded):
    path, _, arrays = decoded
    status, _, err = _run(capsys, path, "-o", tmp_path / "o.txt")
    assert status == 2 and "must end in .npz or .csv" in err
    toml = tmp_path / "e.toml"
    toml.write_text("[errors.gyro]\nbias_dhp = [0.0, 0.0, 0.0]\n")
    status, _, err = _run(capsys, path, "--errors", toml, "-o", tmp_path / "o.npz")
    assert status == 2 and "unknown key [errors.gyro] bias_dhp" in err
    other = tmp_path / "other.npz"
    np.savez(other, **dict(arrays, dbc_version=np.array("0.9")))
    status, _, err = _run(capsys, other, "-o", tmp_path / "o.npz")
    assert status == 2 and "DBC version '0.9'" in err
    nan = tmp_path / "nan.npz"
    bad = dict(arrays, imu_dtheta_rad=arrays["imu_dtheta_rad"].copy())
    bad["imu_dtheta_rad"][500, 1] = math.inf
    np.savez(nan, **bad)
    status, _, err = _run(capsys, nan, "-o", tmp_path / "o.npz")
    assert status == 2 and "non-finite value in" in err and "imu_dtheta_rad at row 500, column 1" in err

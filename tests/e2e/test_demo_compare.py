"""The end-to-end demo and compare commands (issue 7, issue 5): the whole product path.

Emulator in-process on a virtual bus -> device client -> BLF log -> decode -> checks
of the executed sequence -> strapdown navigation, for a RINS and a fixed IMU on the
same errors. Short simulated durations keep them inside CI's budget; the README's
figures come from the default durations.
"""

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from host_tools.cli import main

pytestmark = pytest.mark.slow

NAVGRADE = str(Path(__file__).resolve().parents[2] / "config" / "navgrade.toml")


def test_demo_writes_everything_and_rins_beats_sins(tmp_path, capsys):
    out = tmp_path / "demo"
    status = main(["demo", "--duration", "1h", "--out", str(out)])
    printed = capsys.readouterr().out
    assert status == 0
    for name in ("rins.blf", "sins.blf", "rins.npz", "sins.npz", "gimbal_angles.png",
                 "attitude_error.png", "position_error.png", "summary.md", "summary.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    # the device executed OPT16 (from its DeviceStatus frames), which meets the attitude condition
    assert summary["sequence_executed"] == ("Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+ "
                                            "Az- Dz- Ax- Bz+ Cx- Dx- Cz+ Bx-")
    assert summary["conditions"]["attitude"] and summary["conditions"]["dwell"]
    # the summary's condition line is what rins-host validate says of the executed sequence
    check = summary["validate"]
    assert check["verdict"] == "optimal" and check["verdict_line"] in (out / "summary.md").read_text()
    validate_out = io.StringIO()
    with contextlib.redirect_stdout(validate_out):
        assert main(check["validate_argv"]) == 0
    assert validate_out.getvalue().splitlines()[-2:] == [check["graded_line"], check["verdict_line"]]
    assert abs(summary["measured_rate_dps"] - 10.0) < 0.2
    nav = summary["navigation"]
    assert nav["rins"]["imu_gaps"] == 0 and nav["sins"]["imu_gaps"] == 0
    # after one hour the fixed IMU has drifted far more than the rotating one (same errors, seed)
    assert nav["rins"]["horizontal_error_at_1h_m"] < 0.5 * nav["sins"]["horizontal_error_at_1h_m"]
    assert "RINS max horizontal error" in printed and "# RINS demo summary" in printed


def test_demo_refuses_a_bad_sequence_before_running(tmp_path):
    result = subprocess.run([sys.executable, "-m", "host_tools.cli", "demo", "--sequence", "Az+ Qx-",
                             "--out", str(tmp_path / "d")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "Qx-" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "d").exists()


def test_compare_table_sins_against_opt16_on_can_fd(tmp_path, capsys):
    status = main(["compare", "--errors", NAVGRADE, "--duration", "1h", "--fd", "--imu-rate", "100",
                   "--sequence", "OPT16", "--out", str(tmp_path), "--json"])
    assert status == 0
    table = json.loads(capsys.readouterr().out)
    runs = {r["run"]: r for r in table["runs"]}
    assert set(runs) == {"SINS (fixed at A)", "RINS OPT16"}
    sins = runs["SINS (fixed at A)"]["horizontal_error_m"]["1h"]
    assert runs["RINS OPT16"]["horizontal_error_m"]["1h"] < 0.5 * sins
    assert runs["RINS OPT16"]["executed"].startswith("Az+ Dz+ Ax+ Bz-")
    assert table["format"] == "fd"
    assert all(r["imu_gaps"] == 0 for r in runs.values())


def test_compare_bad_duration_is_one_line(capsys):
    assert main(["compare", "--errors", NAVGRADE, "--duration", "soon"]) == 2
    err = capsys.readouterr().err
    assert "soon" in err and len(err.strip().splitlines()) == 1

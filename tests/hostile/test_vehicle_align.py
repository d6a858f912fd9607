"""Issue 13's bad inputs, as a hostile user would try them: [vehicle], --truth-out, align, nav --align, --vehicle.

Each is one line on stderr and exit 2, and leaves an earlier output untouched.
"""

from __future__ import annotations

import pytest

from tests.hostile.harness import REPO, assert_promise, assert_unchanged, run_host, run_process, snapshot

NEGATIVE_PERIOD = '[vehicle]\nmotion = "profile"\n[vehicle.pitch]\namplitude_deg = 2.0\nperiod_s = -7.0\n'
FAST_TURN = '[vehicle]\nmotion = "profile"\n[[vehicle.legs]]\nduration_s = 10.0\nturn_rate_dps = 120.0\n'


def _one_line(result, needle: str) -> None:
    assert_promise(result, (2,))
    assert needle in result.err, result.describe()


@pytest.mark.parametrize("text, needle", [
    (NEGATIVE_PERIOD, "[vehicle.pitch] period_s = -7.0: must be > 0"),
    (FAST_TURN, "turn_rate_dps = 120.0: with the yaw oscillation, over the gimbal's limit of 100 deg/s"),
    ('[vehicle]\nmotion = "profile"\n[vehicle.roll]\namplitude_deg = "big"\n', "must be a finite number"),
    ('[vehicle]\nmotion = "profile"\nlegs = 3\n', "legs must be an array of tables"),
    ('[vehicle]\nmotion = "profile"\n[vehicle.heave]\namplitude_m = nan\n', "must be a finite number"),
])
def test_bad_vehicle_profiles_in_demo_and_compare(tmp_path, text, needle):
    vehicle = tmp_path / "vehicle.toml"
    vehicle.write_text(text)
    for argv in (["demo", "--vehicle", vehicle, "--out", tmp_path / "d"],
                 ["compare", "--errors", REPO / "config/errorfree.toml", "--duration", "60",
                  "--vehicle", vehicle, "--out", tmp_path / "c"]):
        _one_line(run_host(argv), needle)
        assert not (tmp_path / "d").exists() and not (tmp_path / "c").exists()


def test_rins_fw_bad_truth_out_and_vehicle(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(NEGATIVE_PERIOD)
    _one_line(run_process(["-m", "firmware_sim.cli", "--config", bad]), "[vehicle.pitch] period_s = -7.0")
    _one_line(run_process(["-m", "firmware_sim.cli", "--truth-out", tmp_path / "no" / "t.npz"]),
              "--truth-out")
    _one_line(run_process(["-m", "firmware_sim.cli", "--truth-out", tmp_path / "t.csv"]), "must end in .npz")
    _one_line(run_process(["-m", "firmware_sim.cli", "--truth-out", tmp_path / "t.npz", "--truth-interval",
                           "0.0001"]), "--truth-interval")


def test_alignment_refusals_keep_an_earlier_result(bases, tmp_path):
    decoded = tmp_path / "run.npz"
    assert run_host(["decode", bases["classic.blf"], "-o", decoded]).status == 0
    out = tmp_path / "nav.npz"
    out.write_bytes(b"earlier result")
    before = snapshot(out)
    for argv, needle in [
        (["nav", decoded, "--align", "3600", "-o", out], "is longer than the log"),
        (["nav", decoded, "--align", "-1", "-o", out], "--align '-1': must be a number of seconds > 0"),
        (["nav", decoded, "--align", "inf", "-o", out], "must be a number of seconds > 0"),
        (["nav", decoded, "--align", "2", "--align-method", "magic", "-o", out], "invalid choice"),
        (["align", decoded, "--static", "3600"], "is longer than the log"),
        (["align", decoded, "--static", "nan"], "--static nan: must be a number of seconds > 0"),
        (["align", decoded, "--static", "0.5"], "no static data at the start"),
        (["align", decoded, "--truth", tmp_path / "missing.npz"], "missing.npz"),
    ]:
        _one_line(run_host(argv), needle)
    assert_unchanged(before)

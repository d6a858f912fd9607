"""rins-host montecarlo attacked: hostile error files, outputs and stored studies.

In-process (no cluster starts: every case is refused before one would), except the
damaged-shard case, which resumes a tiny study on a LocalCluster (slow).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.hostile.harness import assert_promise, assert_unchanged, run_host, snapshot

STAT = "[errors.gyro]\nbias_dph_sigma = 0.01\n"
STUDY = ["--sequence", "OPT16", "--runs", "2", "--duration", "20s", "--imu-rate", "10", "--workers", "1"]


def _one_line(result) -> str:
    assert_promise(result, (2,))
    return result.err.strip()


@pytest.fixture
def stat(tmp_path):
    path = tmp_path / "stat.toml"
    path.write_text(STAT)
    return path


@pytest.mark.parametrize("content,fragment", [
    (b"\xff\xfe[errors.gyro]\n", "not a UTF-8 text file"),
    (b"[errors.gyro]\nbias_dph_sigma = [0.01, 0.01, 0.01, 0.01]\n", "must be a number or a list of 3 numbers"),
    (b"[errors.gyro]\nbias_dph_sigma = \"big\"\n", "must be a number"),
    (b"[errors.gyro]\nbias_dph_uniform = [0.0, inf]\n", "must be finite"),
    (b"[errors.gyro]\nbias_dph_sigma = true\n", "must be a number"),
    (b"[errors]\ngyro_sigma = 1\n", "unknown key [errors] gyro_sigma"),
    (b"[errors.gyro.bias_dph]\nsigma = 1\n", "bias_dph"),
])
def test_hostile_error_files(content, fragment, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    line = _one_line(run_host(["montecarlo", "--errors", str(path), *STUDY, "--out", str(tmp_path / "o")]))
    assert fragment in line
    assert not (tmp_path / "o").exists()


def test_out_is_a_file(stat, tmp_path):
    target = tmp_path / "file"
    target.write_text("keep me")
    assert "not a directory" in _one_line(run_host(["montecarlo", "--errors", str(stat), *STUDY, "--out", str(target)]))
    assert target.read_text() == "keep me"


def test_a_stored_study_is_kept(stat, tmp_path):
    out = tmp_path / "study"
    (out / "shards").mkdir(parents=True)
    (out / "study.json").write_text(json.dumps({"runs": 99}))
    (out / "shards" / "row00-run000000-n1.npz").write_bytes(b"someone's result")
    before = snapshot(out)
    assert "holds a study already" in _one_line(run_host(["montecarlo", "--errors", str(stat), *STUDY,
                                                          "--out", str(out)]))
    assert "holds a study with another" in _one_line(run_host(["montecarlo", "--errors", str(stat), *STUDY,
                                                               "--out", str(out), "--resume"]))
    (out / "study.json").write_text("{not json")
    before = snapshot(out)
    assert "unreadable" in _one_line(run_host(["montecarlo", "--errors", str(stat), *STUDY, "--out", str(out),
                                               "--resume"]))
    assert_unchanged(before)


@pytest.mark.slow
def test_a_damaged_shard_is_computed_again_on_resume(stat, tmp_path):
    out = tmp_path / "study"
    first = run_host(["montecarlo", "--errors", str(stat), *STUDY, "--out", str(out), "--json"])
    assert_promise(first, (0,))
    shards = sorted((out / "shards").glob("*.npz"))
    shards[0].write_bytes(shards[0].read_bytes()[:100])          # cut short (a full disk, a copy gone wrong)
    again = run_host(["montecarlo", "--errors", str(stat), *STUDY, "--out", str(out), "--json", "--resume"])
    assert_promise(again, (0,))
    assert f"{len(shards) - 1} stored already, 1 to compute" in again.err
    assert json.loads(again.out) == json.loads(first.out)
    with np.load(shards[0]) as shard:
        assert len(shard["run"]) == 1

"""A small Monte Carlo study on a LocalCluster (16 runs x 2 sequences x 2 h at 50 Hz), end to end.

Checks, as the commands run for a user (``rins-host montecarlo`` as a process):
the same master seed gives identical results with 1 and with 2 workers; a study
killed midway and resumed completes with identical results and computes no stored task
again; the linear model agrees with the strapdown one within LINEAR_TOLERANCE on the
percentiles; a run's stored result equals ``rins-host nav`` of the same realisation.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from host_tools.emulation import seam
from host_tools.emulation.montecarlo import run_seed
from tests.helpers.imu_source import decoded_arrays

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[3]
#: Constant errors only (the linear model sees no noise); the strapdown model also sees
#: the quantisation of the increments.
STAT = """\
[gimbal]
rate_dps = 10.0
dwell_s = 10.0
[errors.gyro]
bias_dph_sigma = 0.01
scale_factor_ppm_sigma = 10.0
misalignment_arcsec_uniform = [-10.0, 10.0]
[errors.accel]
bias_ug_sigma = 50.0
scale_factor_ppm_sigma = 10.0
misalignment_arcsec_sigma = 10.0
"""
STUDY = ["--sequence", "OPT8", "--sequence", "OPT16", "--runs", "16", "--duration", "2h", "--imu-rate", "50",
         "--seed", "11"]
TASKS = 3 * 16          # FIXED, OPT8, OPT16 x 16 runs, one strapdown run per task
LINEAR_TOLERANCE = 0.005
"""Linear vs strapdown: each percentile within 0.5 % (measured: see the test's output)."""


def _montecarlo(errors: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "host_tools.cli", "montecarlo", "--errors", str(errors),
                             *STUDY, "--out", str(out), "--json", *extra],
                            cwd=REPO, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    return result


def _shards(out: Path) -> dict[str, dict[str, np.ndarray]]:
    found = {}
    for path in sorted((out / "shards").glob("*.npz")):
        with np.load(path) as shard:
            found[path.name] = {k: shard[k] for k in shard.files}
    return found


@pytest.fixture(scope="module")
def errors_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("mc") / "stat.toml"
    path.write_text(STAT)
    return path


@pytest.fixture(scope="module")
def one_worker(errors_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "one"
    result = _montecarlo(errors_file, out, "--workers", "1")
    return out, json.loads(result.stdout)


@pytest.fixture(scope="module")
def killed_and_resumed(errors_file, tmp_path_factory):
    """Two workers, SIGKILL to the whole process group once a few shards are stored, then --resume."""
    out = tmp_path_factory.mktemp("mc") / "two"
    proc = subprocess.Popen([sys.executable, "-m", "host_tools.cli", "montecarlo", "--errors", str(errors_file),
                             *STUDY, "--out", str(out), "--workers", "2"],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 600
        while len(list((out / "shards").glob("*.npz"))) < 6 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)       # the study, its scheduler and its worker processes
        proc.wait(30)
    stored = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "shards").glob("*.npz")}
    assert 0 < len(stored) < TASKS, f"the kill did not land midway: {len(stored)} of {TASKS} stored"
    result = _montecarlo(errors_file, out, "--workers", "2", "--resume")
    return out, json.loads(result.stdout), stored, result.stderr


def test_one_and_two_workers_give_identical_results(one_worker, killed_and_resumed):
    (out1, doc1), (out2, doc2, _, _) = one_worker, killed_and_resumed
    assert doc1 == doc2
    assert doc1["runs"] == 16 and doc1["seed"] == 11 and doc1["marks_h"] == [1, 2]
    assert [s["sequence"] for s in doc1["sequences"]] == ["FIXED", "OPT8", "OPT16"]
    assert set(doc1["sequences"][0]) == {"sequence", "p50_m", "p95_m", "p99_m", "cep50_m"}
    a, b = _shards(out1), _shards(out2)
    assert a.keys() == b.keys() and len(a) == TASKS
    for name in a:
        for key in a[name]:
            assert np.array_equal(a[name][key], b[name][key]), (name, key)
    # the runs are different IMUs and a rotating IMU does better than the fixed one
    fixed, opt16 = doc1["sequences"][0], doc1["sequences"][2]
    assert opt16["p95_m"][1] < fixed["p95_m"][1]


def test_resume_completes_and_recomputes_no_stored_task(killed_and_resumed):
    out, _, stored, stderr = killed_and_resumed
    assert f"{len(stored)} stored already, {TASKS - len(stored)} to compute" in stderr
    for name, (inode, mtime) in stored.items():
        path = out / "shards" / name
        assert (path.stat().st_ino, path.stat().st_mtime_ns) == (inode, mtime), f"{name} was written again"
    assert len(list((out / "shards").glob("*.npz"))) == TASKS
    assert not list((out / "shards").glob("*.tmp"))


@pytest.fixture(scope="module")
def linear(errors_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "linear"
    return out, json.loads(_montecarlo(errors_file, out, "--model", "linear", "--workers", "2").stdout)


def test_linear_and_strapdown_percentiles_agree(one_worker, linear):
    (_, strapdown), (_, lin) = one_worker, linear
    worst = 0.0
    for s, q in zip(strapdown["sequences"], lin["sequences"]):
        assert s["sequence"] == q["sequence"]
        for key in ("p50_m", "p95_m", "p99_m", "cep50_m"):
            a, b = np.array(s[key]), np.array(q[key])
            worst = max(worst, float(np.max(np.abs(a - b) / a)))
    print(f"linear vs strapdown: largest relative difference of a percentile {worst:.2e}")
    assert worst < LINEAR_TOLERANCE


def _realised_toml(config) -> str:
    """A plain error file of one realisation (every key written out)."""
    def value(v):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]" if isinstance(v, tuple) else repr(v)
    lines = []
    for name, table in (("site", config.site), ("gimbal", config.gimbal), ("errors.gyro", config.errors.gyro),
                        ("errors.accel", config.errors.accel)):
        lines.append(f"[{name}]")
        lines += [f"{f.name} = {value(getattr(table, f.name))}" for f in dataclasses.fields(table)]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("row,label", [(0, None), (2, "OPT16")])
def test_a_run_equals_a_single_nav_of_its_realisation(row, label, one_worker, linear, errors_file, tmp_path):
    run = 5
    seed = run_seed(11, run)
    config, _ = seam.realise(seam.load_error_distributions(errors_file), seed)
    steps = seam.sequence_steps(label) if label else None
    stream = tmp_path / "run.npz"
    np.savez(stream, **decoded_arrays(seam.simulated_chunks(config, steps, 7200.0, seed=seed, rate_hz=50), 50))
    realised = tmp_path / "realised.toml"
    realised.write_text(_realised_toml(config))
    nav_out = tmp_path / "nav.npz"
    result = subprocess.run([sys.executable, "-m", "host_tools.cli", "nav", str(stream), "--model", "strapdown,linear",
                             "--errors", str(realised), "--interval", "10", "-o", str(nav_out)],
                            cwd=REPO, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    nav = np.load(nav_out)
    with np.load(one_worker[0] / "results.npz") as results:
        assert int(results["run_seed"][run]) == seed       # what rins-fw --seed takes to draw this IMU
    for (out, _), model in ((one_worker, "strapdown"), (linear, "linear")):
        shards = _shards(out)
        name = next(n for n in shards if n.startswith(f"row{row:02d}-"))
        shard = next(shards[n] for n in shards if n.startswith(f"row{row:02d}-")
                     and run in shards[n]["run"])
        i = int(np.flatnonzero(shard["run"] == run)[0])
        time_s, dpos = nav[f"{model}.time_s"], nav[f"{model}.dpos_m"]
        at = [int(np.searchsorted(time_s, h * 3600.0 - 1e-6)) for h in (1, 2)]
        tol = 1e-9 if model == "strapdown" else 1e-7        # linear: another summation order
        scale = float(np.abs(dpos).max())
        assert np.allclose(shard["marks_en_m"][i], dpos[at], rtol=0, atol=tol * scale), (name, model)
        assert abs(shard["max_m"][i] - np.hypot(dpos[:, 0], dpos[:, 1]).max()) <= tol * scale

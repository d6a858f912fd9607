"""Monte Carlo pieces without a cluster: seeds, marks, reduction, statistics, bad input."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from host_tools.cli import main
from host_tools.emulation.montecarlo import Reduction, ShardStore, make_spec, run_seed, study_marks_h
from host_tools.emulation.montecarlo_stats import mark_statistics, rank_rows
from host_tools.exceptions import UsageError

REPO = Path(__file__).resolve().parents[3]
STAT = "[errors.gyro]\nbias_dph_sigma = 0.01\n[errors.accel]\nbias_ug_sigma = 50.0\n"


@pytest.fixture
def stat_file(tmp_path) -> Path:
    path = tmp_path / "stat.toml"
    path.write_text(STAT)
    return path


def test_run_seeds_are_pure_and_distinct():
    seeds = [run_seed(1, i) for i in range(1000)]
    assert seeds == [run_seed(1, i) for i in range(1000)]
    assert len(set(seeds)) == 1000 and all(0 <= s < 2 ** 63 for s in seeds)
    assert run_seed(2, 0) != run_seed(1, 0)


@pytest.mark.parametrize("duration_h,marks", [(2, (1, 2)), (24, (1, 8, 24)), (72, (1, 8, 24, 72)),
                                              (0.5, (0.5,)), (100, (1, 8, 24, 72, 100))])
def test_marks(duration_h, marks):
    assert study_marks_h(duration_h * 3600.0) == marks


def test_reduction_takes_the_output_sample_at_each_mark_and_the_maximum():
    time_s = np.arange(10.0, 7201.0, 10.0)
    dpos = np.stack([np.stack([time_s, -time_s / 2], -1), np.stack([np.sin(time_s), np.cos(time_s)], -1)])
    whole = Reduction(2, [3600.0, 7200.0], [3600.0, 7200.0])
    whole.add(time_s, dpos)
    parts = Reduction(2, [3600.0, 7200.0], [3600.0, 7200.0])
    for chunk in np.array_split(np.arange(len(time_s)), 7):      # chunk boundaries change nothing
        parts.add(time_s[chunk], dpos[:, chunk])
    for r in (whole, parts):
        out = r.arrays()
        assert np.allclose(out["marks_en_m"][0], [[3600.0, -1800.0], [7200.0, -3600.0]])
        assert np.allclose(out["max_m"], [np.hypot(7200.0, 3600.0), 1.0])
        assert np.allclose(out["band_m"][0], out["marks_m"][0])


def test_statistics_and_ranking():
    rng = np.random.default_rng(0)
    en = rng.normal(0.0, 100.0, size=(400, 1, 2))
    stats = mark_statistics(en)
    radial = np.hypot(en[..., 0], en[..., 1])[:, 0]
    assert stats["p95_m"][0] == pytest.approx(np.percentile(radial, 95))
    assert stats["cep50_m"][0] == pytest.approx(stats["p50_m"][0])
    # Rayleigh: CEP = sigma sqrt(2 ln 2) = 1.1774 sigma
    assert stats["cep50_m"][0] == pytest.approx(117.74, rel=0.1)
    base = rng.lognormal(6.0, 0.5, 200)
    close = rank_rows(np.stack([base * 2.0, base, rng.permutation(base) * 1.01]), master_seed=1)
    assert close.order == [1, 2, 0]
    assert not close.significant              # 1 % apart, unpaired noise, 200 runs: not resolved
    paired = rank_rows(np.stack([base, base * 1.01]), master_seed=1)
    assert paired.significant                 # the same IMUs 1 % worse in every run: resolved by pairing
    apart = rank_rows(np.stack([base * 2.0, base]), master_seed=1)
    assert apart.order == [1, 0] and apart.significant
    low, high = apart.ci_m[1]
    assert low <= apart.p95_m[1] <= high
    assert rank_rows(np.stack([base, base * 2.0]), 1).difference_ci_m == apart.difference_ci_m


def _run(argv, capsys) -> tuple[int, str]:
    code = main(["montecarlo"] + argv)
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize("extra,fragment", [
    (["--runs", "0"], "--runs 0: must be 1 to 1,000,000"),
    (["--runs", "1000000000"], "--runs 1000000000: must be 1 to 1,000,000"),
    (["--runs", "2", "--top-from-design", "200"], "201 sequences: at most 100 in one study"),
    (["--runs", "2", "--imu-rate", "5"], "--imu-rate 5: must be 10 to 1000 Hz"),
    (["--runs", "2", "--duration", "15s"], "must be a multiple of 10 s and at least 20 s"),
    (["--runs", "2", "--sequence", "Az+ Qx-"], "Qx-"),
    (["--runs", "2", "--workers", "0"], "--workers 0: must be at least 1"),
    (["--runs", "2", "--seed", "-3"], "--seed -3: must be a non-negative integer"),
    (["--runs", "2", "--top-from-design", "0"], "--top-from-design 0: must be at least 1"),
])
def test_bad_arguments_are_one_line_exit_2(extra, fragment, stat_file, tmp_path, capsys):
    argv = ["--errors", str(stat_file), "--sequence", "OPT16", "--duration", "1h", "--out", str(tmp_path / "o")]
    code, err = _run(argv + extra, capsys)
    assert code == 2 and fragment in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text,fragment", [
    ("[errors.gyro]\nbias_dph_gauss = 0.01\n", "unknown distribution 'gauss'"),
    ("[errors.gyro]\nbias_dph_sigma = -0.01\n", "must be >= 0"),
    ("[errors.gyro]\nbias_dph_uniform = [0.01]\n", "must be a list of 2 numbers"),
])
def test_bad_error_files_are_one_line_exit_2(text, fragment, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, err = _run(["--errors", str(path), "--sequence", "OPT16", "--runs", "4", "--duration", "1h",
                      "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and fragment in err and err.count("\n") == 1, err


def test_nothing_to_run_and_a_missing_file(stat_file, tmp_path, capsys):
    code, err = _run(["--errors", str(stat_file), "--runs", "4", "--duration", "1h", "--out", str(tmp_path)], capsys)
    assert code == 2 and "give at least one --sequence or --top-from-design N" in err
    code, err = _run(["--errors", str(tmp_path / "none.toml"), "--sequence", "OPT8", "--runs", "4",
                      "--duration", "1h", "--out", str(tmp_path)], capsys)
    assert code == 2 and "no such file" in err


def test_an_existing_study_is_never_overwritten_and_resume_must_match(stat_file, tmp_path):
    spec = make_spec(str(stat_file), ["OPT16"], runs=4, seed=1, duration_s=3600.0, rate_hz=50, model="strapdown")
    ShardStore(tmp_path, spec, resume=False).prepare()
    with pytest.raises(UsageError, match="holds a study already"):
        ShardStore(tmp_path, spec, resume=False)
    other = make_spec(str(stat_file), ["OPT16"], runs=8, seed=1, duration_s=3600.0, rate_hz=50, model="strapdown")
    with pytest.raises(UsageError, match="another runs"):
        ShardStore(tmp_path, other, resume=True)
    ShardStore(tmp_path, spec, resume=True)          # the same study: fine


def test_an_unreachable_scheduler_is_one_line_exit_2_and_never_hangs(stat_file, tmp_path):
    start = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "host_tools.cli", "montecarlo", "--errors", str(stat_file),
                             "--sequence", "OPT16", "--runs", "2", "--duration", "1h", "--imu-rate", "10",
                             "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "o")],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    elapsed = time.monotonic() - start
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith("rins-host montecarlo: error: --scheduler tcp://127.0.0.1:1: no Dask scheduler "
                                "reachable within 5 s"), result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "o" / "study.json").exists()      # nothing written for a study that never started
    print(f"unreachable scheduler refused after {elapsed:.1f} s")

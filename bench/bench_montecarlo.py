"""Monte Carlo speed: runs per core-second of both models, and the speed-up from 1 to 2 workers.

Runs ``rins-host montecarlo`` as a process (start-up, cluster, storing and statistics
included) on the same study with ``--workers 1`` and ``--workers 2``, for the strapdown
and the linear model, in fresh output folders, after an untimed tiny study of each
model (so a stale numba cache is refilled before the timed runs). Prints per case: the wall time of the
whole command, the compute phase the command reports (first task submitted to last
result stored), runs per core-second (runs / (wall x workers), for the whole command and
for the compute phase), the CPU seconds all its processes used (``getrusage`` of the
reaped children: the command, its workers) and runs per CPU-second, and the 1 -> 2
worker speed-up of each (the issue's target: at least 1.7x). The machine is shared: when
other processes hold the cores, two workers get no more CPU than one and the speed-up
shows it, while runs per CPU-second stay; the ratios come from the same invocation.

    .venv/bin/python bench/bench_montecarlo.py                    # defaults below
    .venv/bin/python bench/bench_montecarlo.py --runs 8 --duration 1h
"""

from __future__ import annotations

import argparse
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
STAT = REPO / "config" / "navgrade_stat.toml"


def run_study(model: str, workers: int, args, out: Path) -> tuple[float, float, float]:
    """(wall s of the command, compute s it reports, CPU s of all its processes)."""
    argv = [sys.executable, "-m", "host_tools.cli", "montecarlo", "--errors", str(STAT), "--sequence", "OPT16",
            "--runs", str(args.runs if model == "strapdown" else args.linear_runs),
            "--duration", args.duration if model == "strapdown" else args.linear_duration,
            "--imu-rate", str(args.imu_rate), "--model", model, "--workers", str(workers), "--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = subprocess.run(argv, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if result.returncode != 0:
        sys.exit(f"montecarlo failed: {result.stderr.strip().splitlines()[-1]}")
    compute = float(re.search(r"computed \d+ tasks in ([0-9.]+) s", result.stderr).group(1))
    return wall, compute, cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12, help="strapdown runs per row (default 12; rows: FIXED, OPT16)")
    parser.add_argument("--duration", default="2h", help="strapdown duration (default 2h)")
    parser.add_argument("--linear-runs", type=int, default=400, help="linear runs per row (default 400: 4 tasks)")
    parser.add_argument("--linear-duration", default="24h", help="linear duration (default 24h)")
    parser.add_argument("--imu-rate", type=int, default=100, help="IMU rate, Hz (default 100)")
    args = parser.parse_args()
    print(f"Monte Carlo benchmark: {STAT.name}, rows FIXED and OPT16, {args.imu_rate} Hz; strapdown "
          f"{args.runs} runs x {args.duration}, linear {args.linear_runs} runs x {args.linear_duration}")
    with tempfile.TemporaryDirectory() as tmp:
        warm = argparse.Namespace(runs=1, duration="20s", linear_runs=1, linear_duration="20s", imu_rate=args.imu_rate)
        for model in ("strapdown", "linear"):      # untimed: numba's caches filled before any timed run
            run_study(model, 1, warm, Path(tmp) / f"warm-{model}")
        for model in ("strapdown", "linear"):
            total_runs = 2 * (args.runs if model == "strapdown" else args.linear_runs)
            figures = {}
            for workers in (1, 2):
                wall, compute, cpu = run_study(model, workers, args, Path(tmp) / f"{model}{workers}")
                figures[workers] = (wall, compute)
                print(f"  {model:9} {workers} worker(s): command {wall:6.1f} s, compute {compute:6.1f} s, "
                      f"CPU {cpu:6.1f} s; runs per core-second {total_runs / (wall * workers):8.2f} (command), "
                      f"{total_runs / (compute * workers):8.2f} (compute); runs per CPU-second "
                      f"{total_runs / cpu:8.2f}", flush=True)
            (w1, c1), (w2, c2) = figures[1], figures[2]
            print(f"  {model:9} speed-up 1 -> 2 workers: command {w1 / w2:.2f}x, compute {c1 / c2:.2f}x "
                  f"(target 1.7x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

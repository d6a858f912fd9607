"""rins-host montecarlo: which rotation sequence is best for an IMU known only statistically (Dask)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from host_tools.durations import format_duration, parse_duration_s
from host_tools.earth import NMI_M
from host_tools.emulation.montecarlo import MODELS, band_times_s, describe, make_spec, run_seed, run_study
from host_tools.emulation.montecarlo_stats import BOOTSTRAP_RESAMPLES, CONFIDENCE, band_percentiles, mark_statistics, rank_rows
from host_tools.exceptions import UsageError

NAME = "montecarlo"
HELP = "Monte Carlo on Dask: percentiles of the position error per sequence for an IMU known statistically"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--errors", required=True, metavar="FILE",
                        help="the emulator's TOML with errors as distributions: NAME_sigma (normal, "
                             "per-axis 1-sigma added to NAME), NAME_uniform = [low, high] (docs/config.md)")
    parser.add_argument("--sequence", action="append", default=[], metavar="NAME_OR_STEPS",
                        help="a built-in sequence (OPT8, OPT16, FLIP_Z) or steps 'Az+ Dz+ ...'; repeat for several")
    parser.add_argument("--top-from-design", type=int, metavar="N",
                        help="add the best N sequences of `rins-host design` (ranked by position, "
                             "at the file's gimbal rate and dwell)")
    parser.add_argument("--design-length", type=int, default=16, metavar="L",
                        help="motions per designed sequence for --top-from-design (default 16)")
    parser.add_argument("--runs", type=int, required=True, metavar="N", help="IMU realisations per sequence")
    parser.add_argument("--duration", required=True, metavar="D", help="mission duration of every run: 2h, 24h, 3d")
    parser.add_argument("--imu-rate", type=int, metavar="HZ",
                        help="IMU sample rate of the generated runs, 10 to 1000 Hz (default: the file's [imu] rate_hz)")
    parser.add_argument("--model", default="strapdown", choices=MODELS,
                        help="strapdown: the exact navigation of every run's generated increments (noise "
                             "included); linear: the linear error model vectorised over the runs, constant "
                             "errors only (quick)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDR", help="a running Dask scheduler, e.g. tcp://HOST:8786")
    where.add_argument("--workers", type=int, metavar="K",
                       help="worker processes of the embedded LocalCluster on 127.0.0.1 (default: one per core)")
    parser.add_argument("--seed", type=int, default=1, help="master seed (default 1); run i draws from (seed, i)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="results: study.json, shards/ (one npz per task, as it arrives), results.npz, "
                             "summary.md, bands.png")
    parser.add_argument("--resume", action="store_true",
                        help="continue the study in DIR: compute only the tasks not stored yet")
    parser.add_argument("--json", action="store_true", help="print the statistics as JSON")
    parser.epilog = """\
Rows: the fixed IMU (FIXED) first, then each sequence. Run i draws one IMU (its constant
errors and its noise) from a seed that is a pure function of (--seed, i), the same IMU
in every row, so the results do not depend on the workers or the order tasks finish in,
and `rins-fw --config FILE --seed SEED` reproduces run i's IMU (SEED: run_seed[i] in
DIR/results.npz). Each task generates increments with the emulator's physics (no
bus), navigates and returns only the horizontal error at the marks (1, 8, 24, 72 h as
far as the duration reaches, and the end), its maximum and a coarse series for the bands.
Ranking: by the 95th percentile of the maximum, with a paired bootstrap interval.

examples:
  rins-host montecarlo --errors config/navgrade_stat.toml --sequence OPT8 --sequence OPT16 \\
      --top-from-design 1 --runs 100 --duration 24h --imu-rate 50 --out mc-24h
  rins-host montecarlo --errors config/navgrade_stat.toml --sequence OPT16 --runs 1000 \\
      --duration 72h --model linear --out mc-linear --json
  rins-host montecarlo ... --scheduler tcp://HOST:8786 --out mc        # a real Dask cluster
  rins-host montecarlo ... --out mc --resume                           # after an interruption
"""


def _sequences(args, spec_rate_dwell_lat) -> list[str]:
    sequences = list(args.sequence)
    if args.top_from_design is not None:
        if args.top_from_design < 1:
            raise UsageError(f"--top-from-design {args.top_from_design}: must be at least 1")
        from host_tools.sequences.design import check_length, design, rank

        check_length(args.design_length)
        rate_dps, dwell_s, lat_deg = spec_rate_dwell_lat
        result = design(args.design_length, "A", math.radians(rate_dps), dwell_s, lat_deg)
        order = rank(result, "position")[: args.top_from_design] if result.count else []
        sequences += [result.sequence_text(int(row)) for row in order]
    if not sequences:
        raise UsageError("give at least one --sequence or --top-from-design N")
    return sequences


def run(args) -> int:
    duration_s = parse_duration_s(args.duration)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    if not Path(args.errors).is_file():
        raise UsageError(f"--errors {args.errors}: no such file")
    from host_tools.emulation.seam import load_error_distributions, nominal_gimbal_and_site

    sequences = _sequences(args, nominal_gimbal_and_site(load_error_distributions(args.errors)))
    spec = make_spec(args.errors, sequences, runs=args.runs, seed=args.seed, duration_s=duration_s,
                     rate_hz=args.imu_rate, model=args.model)
    results = run_study(spec, args.out, resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                        progress=sys.stderr.isatty())
    labels = [row.label for row in spec.rows]
    stats = [mark_statistics(results["marks_en_m"][r]) for r in range(len(labels))]
    ranking = rank_rows(results["max_m"], spec.master_seed)
    document = {"runs": spec.runs, "seed": spec.master_seed, "marks_h": list(spec.marks_h),
                "sequences": [{"sequence": label, **s} for label, s in zip(labels, stats)]}
    lines = summary_lines(spec, labels, stats, ranking, args.errors)
    _write_outputs(args.out, spec, labels, results, lines, args.errors)
    if args.json:
        print(json.dumps(document, indent=1))
    else:
        print("\n".join(lines))
        print(f"wrote {args.out}/results.npz, summary.md, bands.png")
    return 0


def summary_lines(spec, labels, stats, ranking, errors_path) -> list[str]:
    """The Markdown report: percentiles per mark and row, then the ranking."""
    def m(x: float) -> str:
        return f"{x:,.0f}" if 100 <= x < 1e7 else f"{x:.3g}"

    lines = [f"Monte Carlo: {describe(spec)}, errors {errors_path}",
             "horizontal position error over the runs, m (CEP about the truth; it equals p50, docs/montecarlo.md)",
             "", "| sequence | mark | p50 | p95 | p99 | CEP |", "|---|---|---|---|---|---|"]
    for label, s in zip(labels, stats):
        for j, h in enumerate(spec.marks_h):
            lines.append(f"| {label} | {format_duration(h * 3600.0)} | {m(s['p50_m'][j])} | {m(s['p95_m'][j])} | "
                         f"{m(s['p99_m'][j])} | {m(s['cep50_m'][j])} |")
    lines += ["", f"ranking by the 95th percentile of the maximum horizontal error over "
                  f"{format_duration(spec.duration_s)} ({CONFIDENCE:.0%} paired bootstrap interval, "
                  f"{BOOTSTRAP_RESAMPLES} resamples of the runs):"]
    for place, r in enumerate(ranking.order, 1):
        low, high = ranking.ci_m[r]
        lines.append(f"  {place}. {labels[r]}: {m(ranking.p95_m[r])} m ({m(ranking.p95_m[r] / NMI_M)} nmi) "
                     f"[{m(low)}, {m(high)}]")
    if len(labels) > 1:
        best, second = labels[ranking.order[0]], labels[ranking.order[1]]
        low, high = ranking.difference_ci_m
        verdict = "significant" if ranking.significant else "not significant"
        lines.append(f"best vs second: {best} is better than {second} by {m(ranking.difference_m)} m "
                     f"[{m(low)}, {m(high)}]: {verdict} at {CONFIDENCE:.0%}")
    return lines


def _write_outputs(out: Path, spec, labels, results, lines, errors_path) -> None:
    """results.npz, summary.md and bands.png, each replacing an earlier one only when written."""
    from host_tools.outputs import OutputSet
    from host_tools.plots import percentile_bands_figure, save_figure

    times_s = band_times_s(spec.duration_s)
    paths = {name: out / name for name in ("results.npz", "summary.md", "bands.png")}
    with OutputSet(inputs=[errors_path]) as outputs:
        for path in paths.values():
            outputs.add(path, "--out")
        seeds = np.array([run_seed(spec.master_seed, i) for i in range(spec.runs)], dtype=np.int64)
        np.savez(outputs.temporary(paths["results.npz"]), labels=np.array(labels), marks_h=np.array(spec.marks_h),
                 band_time_s=times_s, run_seed=seeds, **results)
        outputs.temporary(paths["summary.md"]).write_text("\n".join(lines) + "\n")
        bands = [band_percentiles(results["band_m"][r]) for r in range(len(labels))]
        save_figure(percentile_bands_figure(times_s / 3600.0, bands, labels,
                                            f"horizontal position error, {describe(spec)}"),
                    outputs.temporary(paths["bands.png"]))

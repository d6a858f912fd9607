"""SINS against RINS with a navigation-grade IMU: the table of docs/navigation.md.

Generates the increments directly with the emulator's physics (firmware_sim's
ImuSimulator, config/navgrade.toml, quantised to the CAN LSBs; no CAN), chunk by
chunk, once for a fixed IMU (SINS, attitude A) and once per rotation sequence, and
navigates each in one pass with the strapdown model and the linear model (driven by the
same constant errors; it does not see the noise).
Prints the horizontal position error at 1, 8, 24 and 72 h.

    .venv/bin/python bench/nav_grade_table.py                 # 72 h, OPT16 and OPT8 (long: about 15 min on a quiet machine)
    .venv/bin/python bench/nav_grade_table.py --hours 8 --sequence OPT16
    .venv/bin/python bench/nav_grade_table.py --no-noise      # constant errors only
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from firmware_sim.config import load_config  # noqa: E402
from host_tools.earth import NMI_M  # noqa: E402
from host_tools.nav.navigate import navigate  # noqa: E402
from host_tools.nav.strapdown import Truth  # noqa: E402
from tests.helpers.imu_source import OPT16, host_errors, simulated_chunks  # noqa: E402

SEQUENCES = {"OPT16": OPT16, "OPT8": "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+", "FLIP_Z": "Az+ Dz-"}
MARKS_H = (1, 8, 24, 72)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(REPO / "config" / "navgrade.toml"))
    parser.add_argument("--hours", type=float, default=72.0)
    parser.add_argument("--sequence", action="append", choices=sorted(SEQUENCES),
                        help="sequences to run (default OPT16 and OPT8)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-linear", action="store_true", help="strapdown only")
    parser.add_argument("--no-noise", action="store_true",
                        help="constant errors only: zero the random walks and bias instabilities")
    parser.add_argument("--plot", default=None, help="PNG of the strapdown errors")
    args = parser.parse_args()
    cfg = load_config(args.config)
    if args.no_noise:
        cfg = dataclasses.replace(cfg, errors=dataclasses.replace(
            cfg.errors,
            gyro=dataclasses.replace(cfg.errors.gyro, arw_dpsh=(0.0,) * 3, bias_instability_dph=(0.0,) * 3),
            accel=dataclasses.replace(cfg.errors.accel, vrw_ug_rthz=(0.0,) * 3, bias_instability_ug=(0.0,) * 3)))
    errors = host_errors(cfg)
    rate = cfg.imu.rate_hz
    runs = [("SINS (fixed)", None)] + [(f"RINS {n}", SEQUENCES[n]) for n in (args.sequence or ["OPT16", "OPT8"])]
    marks = [h for h in MARKS_H if h <= args.hours]
    rows, results = [], []
    models = ["strapdown"] if args.no_linear else ["strapdown", "linear"]
    for label, seq in runs:
        t0 = time.perf_counter()
        outcome = navigate(simulated_chunks(cfg, seq, args.hours * 3600.0, seed=args.seed), rate, models,
                           truth=Truth.static(errors.site), errors=errors, output_interval_s=10.0,
                           total_samples=int(args.hours * 3600 * rate))
        for result in outcome:
            rows.append((label, result.model, [result.horizontal_error_at_m(h) for h in marks], result.horizontal_m.max()))
        outcome[0].model = label
        results.append(outcome[0])
        print(f"# {label}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    print(f"horizontal position error, {Path(args.config).name}{' without noise' if args.no_noise else ''}, "
          f"{args.hours:g} h at {rate} Hz, dwell {cfg.gimbal.dwell_s:g} s, "
          f"rate {cfg.gimbal.rate_dps:g} deg/s, seed {args.seed} (nmi; m in parentheses)")
    header = "| run | model | " + " | ".join(f"{h} h" for h in marks) + " | max |"
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for label, model, values, peak in rows:
        cells = " | ".join(f"{v / NMI_M:.3f} ({v:.4g})" for v in values)
        print(f"| {label} | {model} | {cells} | {peak / NMI_M:.3f} ({peak:.4g}) |")
    if args.plot:
        from host_tools.plots import navigation_errors_figure, save_figure
        save_figure(navigation_errors_figure(results, "SINS vs RINS, navigation-grade IMU (strapdown)"), args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())

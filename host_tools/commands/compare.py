"""rins-host compare: SINS against RINS on the same errors, through the emulator and the whole host path."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host_tools.arguments import number
from host_tools.contract.dbc import load_database
from host_tools.durations import format_duration, parse_duration_s
from host_tools.emulation.cases import (
    Case,
    add_vehicle_and_align_arguments,
    alignment_summary,
    check_case_duration,
    run_cases,
)
from host_tools.emulation.seam import load_emulator_config, require_one_period, with_vehicle
from host_tools.error_config import load_error_config
from host_tools.exceptions import UsageError
from host_tools.nav.align import parse_window
from host_tools.nav.report import error_table_lines, table_marks_h
from host_tools.outputs import OutputSet
from host_tools.sequences.motions import resolve_sequence

NAME = "compare"
HELP = "run the emulator fixed and with each sequence on the same errors; table of position errors"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--errors", required=True, metavar="FILE",
                        help="the emulator's TOML (docs/config.md): sensor errors, site, gimbal rate and dwell")
    parser.add_argument("--duration", required=True, metavar="D",
                        help="simulated duration of every run: 5400, 90m, 24h, 3d")
    parser.add_argument("--sequence", action="append", metavar="NAME_OR_STEPS",
                        help="a built-in sequence (OPT8, OPT16, FLIP_Z) or steps 'Az+ Dz+ ...'; "
                             "repeat for several (default OPT16)")
    parser.add_argument("--fd", action="store_true", help="IMU as CAN FD frames (default classic CAN)")
    parser.add_argument("--imu-rate", type=number(int, 100, 1000), metavar="HZ",
                        help="IMU output rate, 100 to 1000 Hz (default: the --errors file's, else 200)")
    parser.add_argument("--seed", type=number(int, 0, 2**32 - 1), default=1, help="noise seed, the same for every run (default 1)")
    parser.add_argument("--out", type=Path, default=Path("compare-out"), metavar="DIR",
                        help="logs, decoded data and the table go here (default %(default)s)")
    parser.add_argument("--plot", metavar="PNG", help="plot the errors of every run")
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    add_vehicle_and_align_arguments(parser)
    parser.epilog = """\
Every run goes the product's whole way: the emulator in-process on a virtual bus,
faster than real time, driven by the host's device client (identity, upload, START,
heartbeat), recorded to a BLF log, decoded, and navigated by the strapdown model
against the truth the emulator recorded (DIR/SLUG.truth.npz, the `nav --truth` format;
perfect initial alignment unless --align S; vertical channel held). Runs use the same
seed and errors; at most two run at a time (one per core).
Horizontal position error at 1 h, 8 h, 24 h and 72 h, as far as the duration reaches.

examples:
  rins-host compare --errors config/navgrade.toml --duration 8h --plot compare.png
  rins-host compare --errors config/navgrade.toml --duration 24h --sequence OPT16 --sequence OPT8 --fd
  rins-host compare --errors config/navgrade.toml --duration 8h --vehicle config/ship.toml --align 600
"""


def _slug(index: int, text: str) -> str:
    keep = "".join(c if c.isalnum() else "_" for c in text.strip())[:24].strip("_")
    return f"rins{index}_{keep}"


def run(args) -> int:
    duration_s = check_case_duration(parse_duration_s(args.duration))
    if not Path(args.errors).is_file():
        raise UsageError(f"--errors {args.errors}: no such file")
    load_error_config(args.errors)                  # a bad file: one line, before anything runs
    db = load_database()
    sequences = args.sequence or ["OPT16"]
    config = load_emulator_config(args.errors, **({} if args.imu_rate is None else {"rate_hz": args.imu_rate}))
    config = with_vehicle(config, args.vehicle)     # a bad rate or vehicle: one line, before anything runs
    align_s = parse_window(args.align)
    for text in sequences:                  # malformed, infeasible or too short: refused before anything runs
        require_one_period(config, text.strip(), *resolve_sequence(text, db), duration_s)
    cases = [Case("SINS (fixed at A)", None, "sins")] + [
        Case(f"RINS {text.strip()}", text, _slug(i, text)) for i, text in enumerate(sequences, 1)]
    with OutputSet(inputs=[args.errors, args.vehicle]) as outputs:   # earlier files kept unless all of it succeeds
        plot_in_out = args.plot is not None and Path(args.plot).parent.resolve() == args.out.resolve()
        if args.plot is not None and not plot_in_out:
            outputs.add(args.plot, "--plot", suffixes=(".png",))
        staging = outputs.staging_dir(args.out)
        if plot_in_out:
            outputs.add(args.plot, "--plot", suffixes=(".png",))
        results = run_cases(cases, staging, args.errors, duration_s, fd=args.fd, seed=args.seed,
                            imu_rate_hz=args.imu_rate, vehicle_path=args.vehicle, align_s=align_s,
                            align_method=args.align_method)
        _report(args, results, duration_s, config, outputs)
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def _report(args, results, duration_s: float, config, outputs: OutputSet) -> None:
    marks = table_marks_h(duration_s)
    rows = [{
        "run": r.case.label,
        "executed": r.executed_period() or "-",
        "horizontal_error_m": {f"{h:g}h": r.nav.horizontal_error_at_m(h) for h in marks},
        "max_horizontal_error_m": float(r.nav.horizontal_m.max()),
        "alignment": alignment_summary(r),
        "imu_gaps": r.imu_gaps,
        "frames": r.frames,
        "wall_s": r.wall_s,
    } for r in results]
    if args.json:
        print(json.dumps({"duration_s": duration_s, "errors": args.errors, "seed": args.seed,
                          "format": "fd" if args.fd else "classic", "runs": rows}, indent=2))
    else:
        print("\n".join(table_lines(results, rows, marks, duration_s, args, config.vehicle.moving)))
    if args.plot:
        from host_tools.plots import navigation_errors_figure, save_figure
        save_figure(navigation_errors_figure([r.nav for r in results],
                                             f"SINS vs RINS, {args.errors}, {format_duration(duration_s)}"),
                    outputs.temporary(args.plot))


def table_lines(results, rows: list[dict], marks: list[float], duration_s: float, args, moving: bool) -> list[str]:
    """The Markdown table (``nav.report.error_table_lines``) and a line per run."""
    align = "perfect alignment" if args.align == "none" else f"{args.align_method} alignment over {args.align} s"
    title = (f"horizontal position error, strapdown, {args.errors}, {format_duration(duration_s)}, "
             f"{'CAN FD' if args.fd else 'classic CAN'}, seed {args.seed}, "
             f"{'moving vehicle' if moving else 'static vehicle'}, {align}")
    lines = error_table_lines([(r.case.label, r.nav, r.imu_gaps) for r in results], marks, title)
    lines.append("")
    for row in rows:
        lines.append(f"{row['run']}: executed {row['executed']}; {row['frames']} frames; "
                     f"{row['wall_s']:.0f} s of wall time"
                     + (f"; alignment error roll {row['alignment']['error_arcsec']['roll']:.1f}, "
                        f"pitch {row['alignment']['error_arcsec']['pitch']:.1f}, heading "
                        f"{row['alignment']['error_arcsec']['heading']:.1f} arcsec" if row["alignment"] else ""))
    return lines

"""rins-host demo: the whole product on one machine, in one command.

The emulator runs in-process on a python-can ``virtual`` bus, faster than real time,
with a navigation-grade error set; the host drives it through a 16-motion optimal
sequence (by default), records the log, decodes it, checks the sequence the device
actually executed (its DeviceStatus frames) against the optimal conditions, navigates,
and compares with a fixed IMU (SINS) on the same errors and seed.
"""

from __future__ import annotations

import argparse
import json
import shlex
import time
from pathlib import Path

import numpy as np

from host_tools.arguments import number
from host_tools.commands.validate import executed_verdict
from host_tools.contract.dbc import load_database
from host_tools.durations import format_duration, parse_duration_s
from host_tools.emulation.cases import Case, add_vehicle_and_align_arguments, alignment_summary, run_cases
from host_tools.emulation.seam import load_emulator_config, require_one_period, with_vehicle
from host_tools.error_config import load_error_config
from host_tools.exceptions import UsageError
from host_tools.nav.align import parse_window
from host_tools.nav.report import metres_and_nmi as _m
from host_tools.outputs import OutputSet
from host_tools.sequences.motions import resolve_sequence

NAME = "demo"
HELP = "end-to-end demo: emulator, record, decode, check the executed sequence, navigate, SINS vs RINS"

DEFAULT_ERRORS = Path(__file__).resolve().parents[2] / "config" / "navgrade.toml"
DEFAULT_DURATION = "1.5h"      # more than one Schuler period (84.4 min)
GIMBAL_PLOT_PERIODS = 2        # the gimbal-angle plot shows this many sequence periods
DEMO_IMU_RATE_HZ = 100         # half the emulator's default: the demo fits in three minutes on 2 cores


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sequence", default="OPT16", metavar="NAME_OR_STEPS",
                        help="a built-in sequence (OPT8, OPT16, FLIP_Z) or steps 'Az+ Dz+ ...' "
                             "(default OPT16, each motion once)")
    parser.add_argument("--duration", default=DEFAULT_DURATION, metavar="D",
                        help=f"simulated duration: 5400, 90m, 1.5h (default {DEFAULT_DURATION}: "
                             "more than one Schuler period)")
    parser.add_argument("--fd", action="store_true", help="IMU as CAN FD frames (default classic CAN)")
    parser.add_argument("--errors", default=str(DEFAULT_ERRORS), metavar="FILE",
                        help="the emulator's TOML (default: config/navgrade.toml, a navigation-grade IMU)")
    parser.add_argument("--imu-rate", type=number(int, 100, 1000), default=DEMO_IMU_RATE_HZ, metavar="HZ",
                        help=f"IMU output rate, 100 to 1000 Hz (default {DEMO_IMU_RATE_HZ}, so that the "
                             "1.5 h demo runs in about three minutes on two cores; 200 is the emulator's default)")
    parser.add_argument("--seed", type=number(int, 0, 2**32 - 1), default=1, help="noise seed (default 1)")
    parser.add_argument("--out", type=Path, default=Path("demo-out"), metavar="DIR",
                        help="everything is written here (default %(default)s)")
    add_vehicle_and_align_arguments(parser)
    parser.epilog = """\
writes to DIR: rins.blf and sins.blf (every CAN frame), rins.npz and sins.npz (decoded),
rins.truth.npz and sins.truth.npz (the emulator's true trajectory, the `nav --truth` format),
gimbal_angles.png, attitude_error.png, position_error.png, summary.md, summary.json.

examples:
  rins-host demo
  rins-host demo --sequence OPT8 --duration 3h --fd --out /tmp/demo
  rins-host demo --sequence 'Az+ Dz-' --duration 2h      (a single-axis flip, for contrast)
  rins-host demo --vehicle config/ship.toml --align 600  (a ship, aligning while moored)
"""


def run(args) -> int:
    duration_s = parse_duration_s(args.duration)
    if not Path(args.errors).is_file():
        raise UsageError(f"--errors {args.errors}: no such file")
    config = with_vehicle(load_emulator_config(args.errors, rate_hz=args.imu_rate), args.vehicle)
    load_error_config(args.errors)
    align_s = parse_window(args.align)
    sequence_id, motions = resolve_sequence(args.sequence, load_database())   # refused before anything runs
    require_one_period(config, args.sequence, sequence_id, motions, duration_s)
    with OutputSet(inputs=[args.errors, args.vehicle]) as outputs:   # DIR's earlier files stay unless all succeeds
        staging = outputs.staging_dir(args.out)
        started = time.monotonic()
        print(f"demo: {args.sequence} against a fixed IMU, {format_duration(duration_s)} simulated, "
              f"{'CAN FD' if args.fd else 'classic CAN'} at {config.imu.rate_hz} Hz, errors {args.errors}",
              flush=True)
        rins, sins = run_cases([Case(f"RINS {args.sequence}", args.sequence, "rins"),
                                Case("SINS (fixed at A)", None, "sins")],
                               staging, args.errors, duration_s, fd=args.fd, seed=args.seed,
                               imu_rate_hz=args.imu_rate, vehicle_path=args.vehicle, align_s=align_s,
                               align_method=args.align_method)
        summary = _summary(args, duration_s, config, rins, sins, time.monotonic() - started)
        figures = _figures(staging, rins, sins)
        summary["files"] = sorted(p.name for p in staging.iterdir() if p.is_file()
                                  and p.suffix in (".blf", ".npz", ".png")) + ["summary.md", "summary.json"]
        text = _markdown(summary)
        (staging / "summary.md").write_text(text)
        (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(text)
    print(f"wrote {args.out}/: " + ", ".join(summary["files"]) + f" ({len(figures)} plots)")
    return 0


def _summary(args, duration_s: float, config, rins, sins, wall_s: float) -> dict:
    executed = rins.executed_period()
    rate_dps = rins.measured_rate_dps() or config.gimbal.rate_dps
    dwell_s = rins.measured_dwell_s() or config.gimbal.dwell_s
    check = executed_verdict(executed, rate_dps, dwell_s, args.errors)   # what rins-host validate says
    failed = {f["condition"] for f in check["failed"]}
    conditions = {"attitude": "attitude" not in failed, "dwell": "dwell" not in failed}
    nav = {}
    for key, r in (("sins", sins), ("rins", rins)):
        nav[key] = {
            "label": r.case.label,
            "max_horizontal_error_m": float(r.nav.horizontal_m.max()),
            "final_horizontal_error_m": float(r.nav.horizontal_m[-1]),
            "horizontal_error_at_1h_m": r.nav.horizontal_error_at_m(1.0),
            "max_tilt_error_arcsec": r.nav.max_tilt_error_arcsec(),
            "max_heading_error_arcsec": r.nav.max_heading_error_arcsec(),
            "imu_gaps": r.imu_gaps, "frames": r.frames, "wall_s": r.wall_s,
            "notes": r.nav.notes,
            "alignment": alignment_summary(r),
        }
    ratio = nav["rins"]["max_horizontal_error_m"] / nav["sins"]["max_horizontal_error_m"]
    return {
        "sequence_requested": args.sequence,
        "sequence_executed": executed,
        "motions_reported": len(rins.executed_motions),
        "measured_rate_dps": rate_dps,
        "measured_dwell_s": dwell_s,
        "conditions": conditions,
        "validate": check,
        "duration_s": duration_s,
        "imu": {"format": "fd" if args.fd else "classic", "rate_hz": config.imu.rate_hz},
        "errors_file": str(args.errors),
        "vehicle": "moving ([vehicle] profile)" if config.vehicle.moving else "static",
        "alignment_used": ("perfect (the true attitude, --align none)" if rins.alignment is None else
                           rins.alignment.describe()),
        "seed": args.seed,
        "navigation": nav,
        "rins_to_sins_max_error_ratio": ratio,
        "wall_s": wall_s,
    }


def _figures(out: Path, rins, sins) -> list[Path]:
    from host_tools.plots import attitude_errors_figure, gimbal_angles_figure, horizontal_error_figure, save_figure
    with np.load(rins.decoded_path) as data:
        t_s, outer, inner = data["imu_time_s"], data["gimbal_outer_deg"], data["gimbal_inner_deg"]
    motions = rins.executed_motions
    period_end_s = (motions[min(len(motions), GIMBAL_PLOT_PERIODS * rins.sequence_length) - 1][2]
                    if motions else t_s[-1])
    keep = t_s <= period_end_s + (rins.measured_dwell_s() or 0.0)
    step = max(1, int(keep.sum() // 5000))
    paths = [out / "gimbal_angles.png", out / "attitude_error.png", out / "position_error.png"]
    save_figure(gimbal_angles_figure(t_s[keep][::step], outer[keep][::step], inner[keep][::step],
                                     f"Gimbal angles reported by the device, first {GIMBAL_PLOT_PERIODS} "
                                     f"periods of {rins.case.sequence}"), paths[0])
    save_figure(attitude_errors_figure([sins.nav, rins.nav], "Attitude error (strapdown), SINS vs RINS"),
                paths[1])
    save_figure(horizontal_error_figure([sins.nav, rins.nav],
                                        "Horizontal position error (strapdown), SINS vs RINS"), paths[2])
    return paths


def _arcsec3(report: dict) -> str:
    e = report["error_arcsec"]
    return f"{e['roll']:.1f}, {e['pitch']:.1f}, {e['heading']:.1f} arcsec"


def _markdown(s: dict) -> str:
    sins, rins = s["navigation"]["sins"], s["navigation"]["rins"]
    lines = [
        "# RINS demo summary", "",
        f"- emulated: {format_duration(s['duration_s'])} of device time, {s['imu']['format']} CAN, "
        f"IMU at {s['imu']['rate_hz']} Hz, errors `{s['errors_file']}`, seed {s['seed']}; "
        f"whole demo {s['wall_s']:.0f} s of wall time",
        f"- vehicle: {s['vehicle']}; alignment: {s['alignment_used']}",
        f"- sequence requested: `{s['sequence_requested']}`",
        f"- sequence executed (first period, from DeviceStatus): `{s['sequence_executed']}` "
        f"({s['motions_reported']} motions reported in all; measured rate {s['measured_rate_dps']:.2f} deg/s, "
        f"dwell {s['measured_dwell_s']:.2f} s)",
        f"- the executed sequence, as `{shlex.join(['rins-host', *s['validate']['validate_argv']])}` judges it: "
        f"{s['validate']['verdict_line']}; {s['validate']['graded_line']}",
        "",
        "| strapdown navigation | SINS (fixed at A) | RINS |",
        "|---|---|---|",
        f"| horizontal error at 1 h | {_m(sins['horizontal_error_at_1h_m'])} | {_m(rins['horizontal_error_at_1h_m'])} |",
        f"| max horizontal error | {_m(sins['max_horizontal_error_m'])} | {_m(rins['max_horizontal_error_m'])} |",
        f"| final horizontal error | {_m(sins['final_horizontal_error_m'])} | {_m(rins['final_horizontal_error_m'])} |",
        f"| max tilt error | {sins['max_tilt_error_arcsec']:.2f} arcsec | {rins['max_tilt_error_arcsec']:.2f} arcsec |",
        f"| max heading error | {sins['max_heading_error_arcsec']:.2f} arcsec | {rins['max_heading_error_arcsec']:.2f} arcsec |",
        f"| IMU gaps in the log | {sins['imu_gaps']} | {rins['imu_gaps']} |",
        *([f"| alignment error roll, pitch, heading | {_arcsec3(sins['alignment'])} | {_arcsec3(rins['alignment'])} |"]
          if rins["alignment"] else []),
        "",
        f"RINS max horizontal error = {s['rins_to_sins_max_error_ratio']:.3f} x SINS's, on the same errors and seed.",
        "",
        "Navigation: " + "; ".join(rins["notes"]) + ".",
    ]
    return "\n".join(lines) + "\n"

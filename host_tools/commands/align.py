"""rins-host align: self-alignment from the first seconds of a log (analytic or Kalman), against the truth and the floor."""

from __future__ import annotations

import json
import math

from host_tools.commands.nav import read_input
from host_tools.error_config import load_error_config
from host_tools.exceptions import UsageError
from host_tools.nav.align import METHODS, align, alignment_report, report_lines
from host_tools.nav.strapdown import Truth, load_truth

NAME = "align"
HELP = "self-align from the first seconds of a log: attitude, its error against the truth and the floor"


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="LOG_OR_NPZ", help="output of `rins-host decode` (.npz) or a CAN log")
    parser.add_argument("--static", type=float, default=300.0, metavar="S",
                        help="the window: the first S seconds, on a static or moored base (default 300)")
    parser.add_argument("--method", default="kalman", choices=METHODS,
                        help="analytic (coarse: gravity and earth rate, least squares over the gimbal "
                             "attitudes) or kalman (then zero-velocity fine alignment; default)")
    parser.add_argument("--errors", metavar="FILE",
                        help="the emulator's TOML: the site, and the biases whose floor is reported")
    parser.add_argument("--truth", metavar="FILE",
                        help="truth npz (the `nav --truth` format, e.g. rins-fw --truth-out); default: the site")
    parser.add_argument("--json", action="store_true",
                        help="print roll_deg, pitch_deg, heading_deg, error_arcsec and floor_arcsec as JSON")
    parser.epilog = """\
Errors are estimate minus truth (arcsec; keys roll, pitch, heading). The floor is what
no static alignment of a fixed IMU beats for constant biases: tilt = accelerometer
bias / g, heading = east gyro bias / (earth rate cos latitude) (+ the tilt's share,
tan latitude); a gimbal that turns during the window separates the biases and beats it.

examples:
  rins-host align run.npz --static 600 --errors config/navgrade.toml
  rins-host align run.blf --static 300 --method analytic --truth truth.npz --json
"""


def run(args) -> int:
    if not (math.isfinite(args.static) and args.static > 0):
        raise UsageError(f"--static {args.static}: must be a number of seconds > 0")
    errors = load_error_config(args.errors)
    truth = load_truth(args.truth) if args.truth else Truth.static(errors.site)
    stream = read_input(args.input)
    lat0 = float(truth.at([0.0])[0][0])
    alignment = align(stream, args.static, args.method, lat0, errors.site.height_m, errors)
    report = alignment_report(alignment, truth, errors if args.errors else None,
                              float(stream.outer_deg[0]), float(stream.inner_deg[0]))
    if args.json:
        print(json.dumps({"input": args.input, **report}, indent=2))
    else:
        print("\n".join([f"alignment of {args.input}"] + report_lines(report)
                        + [f"  note: {n}" for n in alignment.notes]))
    return 0

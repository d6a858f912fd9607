"""rins-host nav: navigation errors from a decoded IMU stream (simplified, linear, strapdown)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from host_tools.contract.dbc import dbc_version_text, load_database
from host_tools.error_config import load_error_config
from host_tools.exceptions import UsageError
from host_tools.nav import MODELS
from host_tools.nav.inputs import DEFAULT_MAX_GAP_SAMPLES, ImuStream, load_stream, stream_from_arrays
from host_tools.nav.navigate import navigate
from host_tools.nav.report import check_output_path, summary_text, write_results
from host_tools.nav.strapdown import Truth, load_truth

NAME = "nav"
HELP = "navigate the decoded IMU stream: attitude, velocity and position errors (3 models)"


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="INPUT", help="output of `rins-host decode` (.npz) or a CAN log")
    parser.add_argument("--model", default="strapdown", metavar="MODEL[,MODEL...]",
                        help=f"one or more of {', '.join(MODELS)}, comma-separated, or 'all' "
                             "(default strapdown); with several, the summary states their differences")
    parser.add_argument("--lat", type=float, default=None, metavar="DEG",
                        help="site latitude, deg (default: the --errors file's, else 37)")
    parser.add_argument("--truth", default=None, metavar="FILE",
                        help="truth npz (time_s, latitude_deg, longitude_deg, height_m, velocity_enu_mps, "
                             "heading_deg, pitch_deg, roll_deg; one row = static); default: the site")
    parser.add_argument("--errors", default=None, metavar="FILE",
                        help="the emulator's TOML (docs/config.md): site, and the sensor errors that "
                             "drive the simplified and linear models")
    parser.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="OUT.npz, or OUT.csv (writes OUT.<model>.csv per model)")
    parser.add_argument("--plot", default=None, metavar="PNG", help="plot the errors to a PNG file")
    parser.add_argument("--interval", type=float, default=1.0, metavar="S",
                        help="output interval, s (default 1)")
    parser.add_argument("--max-gap", type=int, default=DEFAULT_MAX_GAP_SAMPLES, metavar="N",
                        help=f"longest gap bridged by holding the last rate, samples (default "
                             f"{DEFAULT_MAX_GAP_SAMPLES}); a longer gap is refused")
    parser.epilog = """\
conventions: ENU navigation frame, body right-forward-up, C_p^b = Rz(alpha) Rx(beta) from
the encoder angles; errors = computed minus true; attitude error phi by C_hat = (I - [phi x]) C.
strapdown: initialised at the true attitude (perfect alignment), true position, zero
velocity; vertical channel held (static base). simplified/linear: constant errors of
--errors only. Gaps: held rate up to --max-gap samples, each reported with its effect.

examples:
  rins-host decode run.blf -o run.npz
  rins-host nav run.npz -o nav.npz --plot nav.png
  rins-host nav run.npz --model all --errors config/navgrade.toml -o nav.csv
"""


def read_input(path: str) -> ImuStream:
    """The decoded IMU stream of INPUT: a ``rins-host decode`` npz is read; any other file is
    a CAN log, decoded first (in memory). The one place that decides."""
    db = load_database()
    host_dbc_version = dbc_version_text(db)
    if path.endswith(".npz") or not Path(path).is_file():
        return load_stream(path, host_dbc_version=host_dbc_version)
    from host_tools.traffic.decode.decoder import decode_to_arrays
    return stream_from_arrays(decode_to_arrays(path, db), path, host_dbc_version=host_dbc_version)


def _models(text: str) -> list[str]:
    names = list(MODELS) if text.strip() == "all" else [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in names if m not in MODELS]
    if bad or not names:
        raise UsageError(f"--model {text!r}: choose from {', '.join(MODELS)} or 'all'")
    # strapdown first: the others are compared with it
    return sorted(dict.fromkeys(names), key=lambda m: (m != "strapdown", MODELS.index(m)))


def run(args) -> int:
    models = _models(args.model)
    check_output_path(args.output)
    if args.plot is not None and not args.plot.endswith(".png"):
        raise UsageError(f"--plot {args.plot}: must be a .png file")
    if not (args.interval > 0 and math.isfinite(args.interval)):
        raise UsageError(f"--interval {args.interval}: must be > 0")
    if args.max_gap < 0:
        raise UsageError(f"--max-gap {args.max_gap}: must be >= 0")
    errors = load_error_config(args.errors)
    if args.lat is not None:
        if not -90.0 < args.lat < 90.0:
            raise UsageError(f"--lat {args.lat}: must be > -90 and < 90")
        errors = dataclasses.replace(errors, site=dataclasses.replace(errors.site, latitude_rad=math.radians(args.lat)))
    truth = load_truth(args.truth) if args.truth else Truth.static(errors.site)
    stream = read_input(args.input)
    results = navigate(stream.slices(), stream.rate_hz, models, truth=truth, errors=errors,
                       output_interval_s=args.interval, max_gap_samples=args.max_gap,
                       gap_reasons=stream.gap_reasons, total_samples=len(stream))
    summary = summary_text(results, args.input)
    written = write_results(args.output, results, summary)
    if args.plot:
        from host_tools.plots import navigation_errors_figure, save_figure
        save_figure(navigation_errors_figure(results, f"rins-host nav {args.input}"), args.plot)
        written.append(args.plot)
    print(summary)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0

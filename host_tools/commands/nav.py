"""rins-host nav: navigation errors from a decoded IMU stream (simplified, linear, strapdown)."""

from __future__ import annotations

import dataclasses
import math

from host_tools.arguments import number
from host_tools.error_config import load_error_config
from host_tools.exceptions import UsageError
from host_tools.nav import MODELS
from host_tools.nav.inputs import DEFAULT_MAX_GAP_SAMPLES, load_stream
from host_tools.nav.navigate import navigate
from host_tools.nav.report import output_paths, summary_text, write_results
from host_tools.nav.strapdown import Truth, load_truth
from host_tools.outputs import OutputSet

NAME = "nav"
HELP = "navigate the decoded IMU stream: attitude, velocity and position errors (3 models)"

MAX_GAP_LIMIT_SAMPLES = 1_000_000   # --max-gap: beyond this a "gap" is a missing recording, not a gap


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="INPUT", help="output of `rins-host decode` (.npz) or a CAN log")
    parser.add_argument("--model", default="strapdown", metavar="MODEL[,MODEL...]",
                        help=f"one or more of {', '.join(MODELS)}, comma-separated, or 'all' "
                             "(default strapdown); with several, the summary states their differences")
    parser.add_argument("--lat", type=number(float, -90, 90, low_open=True, high_open=True), default=None, metavar="DEG",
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
    parser.add_argument("--interval", type=number(float, 0, 86_400, low_open=True), default=1.0, metavar="S",
                        help="output interval, s (default 1)")
    parser.add_argument("--max-gap", type=number(int, 0, MAX_GAP_LIMIT_SAMPLES), default=DEFAULT_MAX_GAP_SAMPLES, metavar="N",
                        help=f"longest gap bridged by holding the last rate, samples (default "
                             f"{DEFAULT_MAX_GAP_SAMPLES}); a longer gap is refused")
    parser.add_argument("--run", type=number(int, 1), default=1, metavar="K",
                        help="when the device rebooted during the recording (the decode splits the stream "
                             "there): navigate its K-th run (default 1)")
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


def _models(text: str) -> list[str]:
    names = list(MODELS) if text.strip() == "all" else [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in names if m not in MODELS]
    if bad or not names:
        raise UsageError(f"--model {text!r}: choose from {', '.join(MODELS)} or 'all'")
    # strapdown first: the others are compared with it
    return sorted(dict.fromkeys(names), key=lambda m: (m != "strapdown", MODELS.index(m)))


def run(args) -> int:
    models = _models(args.model)
    with OutputSet(inputs=[args.input, args.errors, args.truth]) as outputs:
        for path in output_paths(args.output, models):
            outputs.add(path, "-o")
        if args.plot is not None:
            outputs.add(args.plot, "--plot", suffixes=(".png",))
        written = _navigate(args, models, outputs)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _navigate(args, models: list[str], outputs: OutputSet) -> list:
    errors = load_error_config(args.errors)
    if args.lat is not None:
        errors = dataclasses.replace(errors, site=dataclasses.replace(errors.site, latitude_rad=math.radians(args.lat)))
    truth = load_truth(args.truth) if args.truth else Truth.static(errors.site)
    stream = load_stream(args.input, run=args.run)
    results = navigate(stream.slices(), stream.rate_hz, models, truth=truth, errors=errors,
                       output_interval_s=args.interval, max_gap_samples=args.max_gap,
                       gap_reasons=stream.gap_reasons, total_samples=len(stream))
    summary = summary_text(results, args.input)
    if stream.runs > 1:
        summary += (f"\n  the device rebooted during the recording: {stream.runs} runs; navigated run {stream.run} "
                    "(--run K picks another)")
    if stream.decode_stopped_at:
        summary += (f"\n  {args.input} is a partial decode (the decode stopped early: {stream.decode_stopped_at}); "
                    "navigated what was decoded")
    written = write_results(args.output, results, summary, outputs)
    if args.plot:
        from host_tools.plots import navigation_errors_figure, save_figure
        save_figure(navigation_errors_figure(results, f"rins-host nav {args.input}"), outputs.temporary(args.plot))
        written.append(args.plot)
    print(summary)
    return written

"""rins-host nav: navigation errors from a decoded IMU stream (simplified, linear, strapdown)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from host_tools.arguments import number
from host_tools.contract.dbc import dbc_version_text, load_database
from host_tools.error_config import load_error_config
from host_tools.exceptions import UsageError
from host_tools.nav import MODELS
from host_tools.nav.align import METHODS, align, alignment_report, parse_window, report_lines
from host_tools.nav.inputs import DEFAULT_MAX_GAP_SAMPLES, ImuStream, load_decoded, load_stream, stream_from_arrays
from host_tools.nav.navigate import navigate
from host_tools.nav.report import error_table_lines, output_paths, summary_text, table_marks_h, write_results
from host_tools.nav.strapdown import Truth, load_truth
from host_tools.outputs import OutputSet

NAME = "nav"
HELP = "navigate the decoded IMU stream: attitude, velocity and position errors (3 models)"

MAX_GAP_LIMIT_SAMPLES = 1_000_000   # --max-gap: beyond this a "gap" is a missing recording, not a gap


def add_arguments(parser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="output of `rins-host decode` (.npz) or a CAN log; several are navigated "
                             "alike and overlaid in one plot and one table")
    parser.add_argument("--labels", default=None, metavar="A,B,...",
                        help="comma-separated names of the inputs, one each (default: the file names)")
    parser.add_argument("--align", default="none", metavar="S|none",
                        help="self-align over the first S seconds (a static or moored start) and navigate "
                             "from the estimated attitude; 'none' (default): perfect alignment, the true attitude")
    parser.add_argument("--align-method", default="kalman", choices=METHODS,
                        help="analytic (coarse) or kalman (coarse, then zero-velocity fine alignment; default)")
    parser.add_argument("--model", default="strapdown", metavar="MODEL[,MODEL...]",
                        help=f"one or more of {', '.join(MODELS)}, comma-separated, or 'all' "
                             "(default strapdown); with several, the summary states their differences")
    parser.add_argument("--lat", type=number(float, -90, 90, low_open=True, high_open=True), default=None, metavar="DEG",
                        help="site latitude, deg (default: the --errors file's, else 37)")
    parser.add_argument("--truth", default=None, metavar="FILE[,FILE...]",
                        help="truth npz (time_s, latitude_deg, longitude_deg, height_m, velocity_enu_mps, "
                             "heading_deg, pitch_deg, roll_deg; one row = static), one for every input or "
                             "one per input, comma-separated; default: the site")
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
strapdown: initialised at the true attitude (perfect alignment, --align none), or at
the attitude of a self-alignment over the first S s (--align S; the navigation then
starts at S), true position, zero velocity; vertical channel held. simplified/linear: constant errors of
--errors only. Gaps: held rate up to --max-gap samples, each reported with its effect.

examples:
  rins-host decode run.blf -o run.npz
  rins-host nav run.npz -o nav.npz --plot nav.png
  rins-host nav run.npz --model all --errors config/navgrade.toml -o nav.csv
  rins-host nav sins.npz rins.npz --labels SINS,RINS --truth truth.npz --align 600 -o nav.npz --plot nav.png
"""


def read_decoded(path: str, db) -> dict:
    """The decoded arrays of INPUT (``docs/decoded-format.md``): a ``rins-host decode`` npz is
    read; any other file is a CAN log, decoded first, in memory, without the per-message arrays
    of the IMU messages (``decode --no-raw-imu``: neither command reads them, and they are two
    thirds of a long log's arrays). The one place that decides (``nav`` and ``plot``)."""
    if path.endswith(".npz") or not Path(path).is_file():
        return load_decoded(path)
    from host_tools.traffic.decode.decoder import decode_to_arrays
    return decode_to_arrays(path, db, keep_imu_messages=False)


def read_input(path: str, run: int = 1) -> ImuStream:
    """The checked IMU stream of INPUT (:func:`read_decoded`); ``run``: the device's run."""
    db = load_database()
    if path.endswith(".npz"):
        return load_stream(path, host_dbc_version=dbc_version_text(db), run=run)
    return stream_from_arrays(read_decoded(path, db), path, host_dbc_version=dbc_version_text(db), run=run)


def _models(text: str) -> list[str]:
    names = list(MODELS) if text.strip() == "all" else [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in names if m not in MODELS]
    if bad or not names:
        raise UsageError(f"--model {text!r}: choose from {', '.join(MODELS)} or 'all'")
    # strapdown first: the others are compared with it
    return sorted(dict.fromkeys(names), key=lambda m: (m != "strapdown", MODELS.index(m)))


def _labels(args) -> list[str]:
    if args.labels is None:
        names = [Path(p).stem for p in args.inputs]
        return names if len(set(names)) == len(names) else list(args.inputs)
    labels = [x.strip() for x in args.labels.split(",")]
    if len(labels) != len(args.inputs) or not all(labels) or len(set(labels)) != len(labels):
        raise UsageError(f"--labels {args.labels!r}: give {len(args.inputs)} distinct non-empty names, "
                         "one per input, comma-separated")
    return labels


def _result_names(labels: list[str], models: list[str]) -> list[str]:
    """The name of every result, in order: the model, or with several inputs their label (and model)."""
    if len(labels) == 1:
        return list(models)
    return [label if len(models) == 1 else f"{label} {model}" for label in labels for model in models]


def _truths(args, errors) -> list[Truth]:
    """One truth per input: ``--truth`` for all, one per input (comma-separated), or the site."""
    if not args.truth:
        return [Truth.static(errors.site)] * len(args.inputs)
    files = [f.strip() for f in args.truth.split(",")]
    if len(files) == 1:
        return [load_truth(files[0])] * len(args.inputs)
    if len(files) != len(args.inputs) or not all(files):
        raise UsageError(f"--truth {args.truth!r}: give one file for all inputs or one per input "
                         f"({len(args.inputs)}), comma-separated")
    return [load_truth(f) for f in files]


def run(args) -> int:
    models = _models(args.model)
    labels = _labels(args)
    window_s = parse_window(args.align)
    truth_files = [f.strip() for f in args.truth.split(",")] if args.truth else []
    with OutputSet(inputs=[*args.inputs, args.errors, *truth_files]) as outputs:   # every output checked first
        for path in output_paths(args.output, _result_names(labels, models)):
            outputs.add(path, "-o")
        if args.plot is not None:
            outputs.add(args.plot, "--plot", suffixes=(".png",))
        written = _navigate(args, models, labels, window_s, outputs)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _navigate(args, models: list[str], labels: list[str], window_s, outputs: OutputSet) -> list:
    errors = load_error_config(args.errors)
    if args.lat is not None:
        errors = dataclasses.replace(errors, site=dataclasses.replace(errors.site, latitude_rad=math.radians(args.lat)))
    truths = _truths(args, errors)
    results, texts, rows = [], [], []
    for path, label, truth in zip(args.inputs, labels, truths):
        stream = read_input(path, run=args.run)
        alignment, first_row, extra = None, 0, []
        if window_s is not None:
            lat0 = float(truth.at(np.zeros(1))[0][0])
            alignment = align(stream, window_s, args.align_method, lat0, errors.site.height_m, errors)
            first_row = alignment.last_counter - int(stream.sample_counter[0])
            extra = report_lines(alignment_report(alignment, truth, errors if args.errors else None,
                                                  float(stream.outer_deg[0]), float(stream.inner_deg[0])))
        found = navigate(stream.slices(first=first_row), stream.rate_hz, models, truth=truth, errors=errors,
                         output_interval_s=args.interval, max_gap_samples=args.max_gap,
                         gap_reasons=stream.gap_reasons, total_samples=len(stream) - first_row,
                         alignment=alignment)
        if stream.runs > 1:
            extra.append(f"  the device rebooted during the recording: {stream.runs} runs; navigated run "
                         f"{stream.run} (--run K picks another)")
        if stream.decode_stopped_at:
            extra.append(f"  {path} is a partial decode (the decode stopped early: {stream.decode_stopped_at}); "
                         "navigated what was decoded")
        texts.append("\n".join([summary_text(found, path)] + extra))
        if len(args.inputs) > 1:
            for r in found:
                r.model = label if len(models) == 1 else f"{label} {r.model}"
        results.extend(found)
        rows.extend((r.model, r, len(r.gaps)) for r in found)
    summary = "\n\n".join(texts)
    if len(args.inputs) > 1:
        duration_s = max(float(r.elapsed_s[-1]) for r in results if len(r.time_s)) if any(
            len(r.time_s) for r in results) else 0.0
        summary += "\n\n" + "\n".join(error_table_lines(
            rows, table_marks_h(duration_s), f"horizontal position error, {', '.join(models)}, "
            f"{'alignment ' + args.align_method + ' ' + args.align + ' s' if window_s else 'perfect alignment'}, "
            f"{len(args.inputs)} inputs"))
    written = write_results(args.output, results, summary, outputs)
    if args.plot:
        from host_tools.plots import navigation_errors_figure, save_figure
        save_figure(navigation_errors_figure(results, f"rins-host nav {' '.join(args.inputs)}"),
                    outputs.temporary(args.plot))
        written.append(args.plot)
    print(summary)
    return written

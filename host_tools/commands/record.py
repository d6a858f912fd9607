"""rins-host record: record every frame of a bus to a log, until Ctrl-C, SIGTERM or --duration."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

import can

from host_tools.canbus.buses import BUS_EXAMPLES, add_bus_arguments, close_bus, open_bus
from host_tools.canbus.logs import LogRecorder, log_suffix, parse_rotation
from host_tools.canbus.rotated import earlier_parts, log_set
from host_tools.durations import duration_arg
from host_tools.exceptions import CommandError, UsageError
from host_tools.outputs import OutputSet
from host_tools.stop_signals import stop_on_signals

NAME = "record"
HELP = "record every frame of a bus to a log (.asc .blf .log .csv, .mf4 with the extra)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="LOG",
                        help="the log to write; its suffix picks the format")
    parser.add_argument("--duration", type=duration_arg("--duration"), metavar="D",
                        help="stop after D of WALL time (90s, 10m, 1.5h, 3d; a bare number is seconds; "
                             "default: until Ctrl-C or SIGTERM)")
    parser.add_argument("--rotate", type=_rotation, metavar="SIZE|TIME",
                        help="start a new file after SIZE (10MB, 500kB, 2MiB) or TIME of the frames' "
                             "timestamps (30s, 10m, 1h): python-can's rotating loggers; the file written so "
                             "far becomes LOG-STEM_<date>T<time>_#NNN.SUFFIX (.asc .blf .csv .log)")
    parser.epilog = (
        "The log is written as frames arrive and flushed at least every second, so a\n"
        "killed recorder leaves a readable log up to the last flush (.mf4 excepted).\n"
        "A rotated set is read as one stream by decode, inspect, nav and monitor --replay\n"
        "when they are given the base name LOG.\n\n"
        "examples:\n"
        "  rins-host record --interface socketcan --channel vcan0 -o bench.blf\n"
        "  rins-host record --interface remote --channel ws://127.0.0.1:54701/ -o bench.log --duration 30\n"
        "  rins-host record -i socketcan -c can0 -o day.blf --rotate 100MB    (then: rins-host decode day.blf)\n\n"
        "buses:\n" + BUS_EXAMPLES
    )


def _rotation(text: str):
    try:
        return parse_rotation(text)
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def record(bus: can.BusABC, recorder: LogRecorder, duration_s: float | None) -> str:
    """Feed every frame of ``bus`` to ``recorder`` for ``duration_s`` (None: until Ctrl-C).

    Returns how it ended: "done", "interrupted" (Ctrl-C or SIGTERM), "bus failed" (the bus
    raised while receiving; ``recorder.errors`` holds why) or "write failed" (the log could not
    be written: ``recorder.write_error``).
    """
    notifier = can.Notifier(bus, [recorder], timeout=0.05)
    tick = threading.Event()
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        with stop_on_signals():
            until = "Ctrl-C or SIGTERM" if duration_s is None else f"{duration_s:g} s, Ctrl-C or SIGTERM"
            print(f"recording to {recorder.name} until {until}", flush=True)
            while end is None or time.monotonic() < end:
                if recorder.write_error is not None:
                    return "write failed"
                if recorder.errors:
                    return "bus failed"
                tick.wait(0.5 if end is None else max(0.0, min(0.5, end - time.monotonic())))
        return "done"
    except KeyboardInterrupt:
        return "interrupted"
    finally:
        notifier.stop(timeout=2.0)   # also stops the recorder (its stop() writes and closes the log)


def run(args) -> int:
    log_suffix(args.output)
    with OutputSet() as outputs:
        # the log (and, rotated, the set) replaces an earlier log of that name, and the earlier
        # set's rotated parts, from its first frame on; until then they are untouched
        outputs.add(args.output, "-o", replaces=earlier_parts(args.output))
        bus = open_bus(args)
        try:
            recorder = LogRecorder(outputs.temporary(args.output), name=args.output, rotate=args.rotate,
                                   on_first_frame=lambda: outputs.commit_now(args.output))
            started = time.monotonic()
            ended = record(bus, recorder, args.duration)
        finally:
            close_bus(bus)
        if not recorder.frames_written:
            outputs.mark_empty(args.output)
    print(f"recorded {recorder.frames_written} frames in {time.monotonic() - started:.1f} s to {args.output}"
          + ("" if ended == "done" else f" ({ended})"))
    if recorder.rotations:
        print(f"rotated {recorder.rotations} times: {len(log_set(args.output))} files, read as one stream "
              f"when given {args.output}")
    if ended == "write failed":
        error = recorder.write_error
        raise CommandError(f"cannot write {args.output}: {error.strerror or error}; recording stopped, "
                           f"the frames written up to then are kept")
    if ended == "bus failed":
        first = recorder.errors[0]
        raise CommandError(f"the bus failed while recording ({type(first).__name__}: {first}); "
                           f"the log up to then is kept in {args.output}")
    return 130 if ended == "interrupted" else 0

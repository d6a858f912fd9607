"""rins-host record: record every frame of a bus to a log, until Ctrl-C, SIGTERM or --duration."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

import can

from host_tools.arguments import number
from host_tools.canbus.buses import BUS_EXAMPLES, add_bus_arguments, close_bus, open_bus, stop_on_signals
from host_tools.canbus.logs import LogRecorder, log_suffix
from host_tools.exceptions import CommandError
from host_tools.outputs import OutputSet

NAME = "record"
HELP = "record every frame of a bus to a log (.asc .blf .log .csv, .mf4 with the extra)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="LOG",
                        help="the log to write; its suffix picks the format")
    parser.add_argument("--duration", type=number(float, 0, low_open=True), metavar="S",
                        help="stop after S s of wall time (default: until Ctrl-C or SIGTERM)")
    parser.epilog = (
        "The log is written as frames arrive and flushed at least every second, so a\n"
        "killed recorder leaves a readable log up to the last flush (.mf4 excepted).\n\n"
        "examples:\n"
        "  rins-host record --interface socketcan --channel vcan0 -o bench.blf\n"
        "  rins-host record --interface remote --channel ws://127.0.0.1:54701/ -o bench.log --duration 30\n\n"
        "buses:\n" + BUS_EXAMPLES
    )


def record(bus: can.BusABC, recorder: LogRecorder, duration_s: float | None) -> str:
    """Feed every frame of ``bus`` to ``recorder`` for ``duration_s`` (None: until Ctrl-C).

    Returns how it ended: "done", "interrupted" (Ctrl-C or SIGTERM) or "bus failed"
    (the bus raised while receiving; ``recorder.errors`` holds why).
    """
    notifier = can.Notifier(bus, [recorder], timeout=0.05)
    tick = threading.Event()
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        with stop_on_signals():
            until = "Ctrl-C or SIGTERM" if duration_s is None else f"{duration_s:g} s, Ctrl-C or SIGTERM"
            print(f"recording to {recorder.name} until {until}", flush=True)
            while end is None or time.monotonic() < end:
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
        outputs.add(args.output, "-o")
        bus = open_bus(args)
        try:
            # the log replaces an earlier one from its first frame on (crash-safe under its own name)
            recorder = LogRecorder(outputs.temporary(args.output), name=args.output,
                                   on_first_frame=lambda: outputs.commit_now(args.output))
            started = time.monotonic()
            ended = record(bus, recorder, args.duration)
        finally:
            close_bus(bus)
        if not recorder.frames_written:
            outputs.mark_empty(args.output)
    print(f"recorded {recorder.frames_written} frames in {time.monotonic() - started:.1f} s to {args.output}"
          + ("" if ended == "done" else f" ({ended})"))
    if ended == "bus failed":
        first = recorder.errors[0]
        raise CommandError(f"the bus failed while recording ({type(first).__name__}: {first}); "
                           f"the log up to then is kept in {args.output}")
    return 130 if ended == "interrupted" else 0

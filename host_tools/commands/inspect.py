"""rins-host inspect: what a device sent, from a log or live from a bus."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

import can

from host_tools.canbus.blocks import open_log
from host_tools.canbus.buses import (
    BUS_EXAMPLES,
    add_bus_arguments,
    bus_bitrates,
    bus_name,
    close_bus,
    live_bus_wanted,
    open_bus,
)
from host_tools.canbus.frames import LogReadError
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_user_database
from host_tools.durations import duration_arg
from host_tools.exceptions import CommandError
from host_tools.stop_signals import stop_on_signals
from host_tools.traffic.busload import DEFAULT_BITRATE, DEFAULT_DATA_BITRATE
from host_tools.traffic.inspect import TrafficStats, format_report

NAME = "inspect"
HELP = "per-message rates, jitter, counter and CRC errors, gaps, unknown IDs, bus load, state timeline"

LIVE_DURATION_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", nargs="?", type=Path, metavar="LOG",
                        help="a log file (.asc .blf .log .csv .mf4); omit it and give --interface to inspect live")
    add_bus_arguments(parser)
    parser.add_argument("--duration", type=duration_arg("--duration"), metavar="D",
                        help=f"live: listen for D of WALL time (90s, 10m, 1.5h; a bare number is seconds; "
                             f"default {LIVE_DURATION_S:g} s; Ctrl-C ends it early, with the report)")
    parser.add_argument("--dbc", type=Path, default=DEFAULT_DBC_PATH, help="the DBC (default: %(default)s)")
    parser.epilog = (
        "Log timestamps are the recorder's wall clock: rates and periods are wall-clock\n"
        "figures; the report says so when the device's sample counter ran at another pace\n"
        "(an emulator faster than real time). Jitter is the standard deviation and the\n"
        "99th percentile of |period - mean period|. The bus load counts worst-case bit\n"
        f"stuffing at --bitrate (default {DEFAULT_BITRATE:,}) and --data-bitrate (FD, default\n"
        f"{DEFAULT_DATA_BITRATE:,}) bit/s, against the DBC's budget for the same rates.\n\n"
        "examples:\n"
        "  rins-host inspect run.blf\n"
        "  rins-host inspect --interface socketcan --channel vcan0 --duration 30\n"
        "  rins-host inspect --interface remote --channel ws://127.0.0.1:54701/\n\n"
        "buses:\n" + BUS_EXAMPLES
    )


def _inspect_log(path: Path, stats: TrafficStats) -> str | None:
    """Feed the log to ``stats`` (read by ``canbus.blocks.open_log``, the readers decode uses);
    return what went wrong (where reading stopped, damaged stretches skipped), None if nothing."""
    reader = open_log(path)
    stopped = None
    try:
        for block in reader:
            stats.add_block(block)
    except LogReadError as exc:
        stopped = str(exc)
    return reading_problem(reader, stopped)


def reading_problem(reader, stopped: str | None) -> str | None:
    """What went wrong reading a log with ``reader`` (``open_log``'s): the damaged stretches it
    skipped, then ``stopped`` (where it stopped early); None if nothing."""
    if reader.damaged:
        first = reader.damaged[0]
        skipped = f"skipped {len(reader.damaged)} damaged stretch(es), first at frame {first.frame_index}: " \
                  f"{first.reason}"
        stopped = skipped if stopped is None else f"{skipped}; {stopped}"
    return stopped


def _inspect_live(args, stats: TrafficStats) -> bool:
    """Listen for --duration; True when Ctrl-C or SIGTERM ended it (at any moment, opening the bus too)."""
    bus = notifier = None
    stop = threading.Event()
    try:
        with stop_on_signals():
            try:
                bus = open_bus(args)
                notifier = can.Notifier(bus, [stats], timeout=0.05)
                end = time.monotonic() + (args.duration or LIVE_DURATION_S)
                while (left := end - time.monotonic()) > 0:
                    stop.wait(min(left, 0.5))
            except KeyboardInterrupt:
                return True
    finally:
        if notifier is not None:
            notifier.stop(timeout=2.0)
        if bus is not None:
            close_bus(bus)
    return False


def run(args) -> int:
    live = live_bus_wanted(args, args.log, "a LOG file")
    db = load_user_database(args.dbc)
    bitrate, data_bitrate = bus_bitrates(args)
    stats = TrafficStats(db, bitrate=bitrate or DEFAULT_BITRATE, data_bitrate=data_bitrate or DEFAULT_DATA_BITRATE)
    if live:
        interrupted = _inspect_live(args, stats)
        _print(format_report(stats.report(), f"live on {bus_name(args)}"))
        return 130 if interrupted else 0
    stopped = _inspect_log(args.log, stats)
    _print(format_report(stats.report(), str(args.log)))
    if stopped:
        raise CommandError(f"{args.log}: the log is damaged, figures above cover the frames read: {stopped}")
    return 0


def _print(lines: list[str]) -> None:
    print("\n".join(lines))

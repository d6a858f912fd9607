"""rins-host inspect: what a device sent, from a log or live from a bus."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

import can

from host_tools.arguments import number
from host_tools.canbus.blocks import open_log
from host_tools.canbus.buses import BUS_EXAMPLES, add_bus_arguments, bus_requested, close_bus, open_bus, stop_on_signals
from host_tools.canbus.frames import LogReadError
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_user_database
from host_tools.exceptions import CommandError, UsageError
from host_tools.traffic.inspect import DEFAULT_BITRATE, DEFAULT_DATA_BITRATE, InspectReport, TrafficStats

NAME = "inspect"
HELP = "per-message rates, jitter, counter and CRC errors, gaps, unknown IDs, bus load, state timeline"

LIVE_DURATION_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", nargs="?", type=Path, metavar="LOG",
                        help="a log file (.asc .blf .log .csv .mf4); omit it and give --interface to inspect live")
    add_bus_arguments(parser)
    parser.add_argument("--duration", type=number(float, 0, low_open=True), metavar="S",
                        help=f"live: listen for S s of wall time (default {LIVE_DURATION_S:g}; Ctrl-C ends it early)")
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


def print_report(report: InspectReport, source: str) -> None:
    """The report as text, on stdout."""
    print(f"{source}: {report.frames} frames over {report.span_s:.3f} s")
    for line in report.notes():
        print(line)
    note = report.speed_note()
    if note:
        print(note)
    for line in report.format_table():
        print(line)
    print(report.format_unknown())
    for line in report.format_load():
        print(line)
    if report.error_frames or report.remote_frames:
        print(f"error frames: {report.error_frames}, remote frames: {report.remote_frames}")
    print("state timeline:")
    for line in report.observer.timeline.format_lines():
        print(f"  {line}")
    faults = report.observer.timeline.faults_seen()
    print(f"faults seen: {', '.join(faults) or 'none'}")


def _inspect_log(path: Path, stats: TrafficStats) -> str | None:
    """Feed the log to ``stats`` (read by ``canbus.blocks.open_log``, the readers decode uses);
    return what went wrong (where reading stopped, damaged stretches skipped), None if nothing."""
    reader = open_log(path)
    stopped = None
    try:
        for block in reader:
            for msg in block.messages():
                stats(msg)
    except LogReadError as exc:
        stopped = str(exc)
    if reader.damaged:
        first = reader.damaged[0]
        skipped = f"skipped {len(reader.damaged)} damaged stretch(es), first at frame {first.frame_index}: " \
                  f"{first.reason}"
        stopped = skipped if stopped is None else f"{skipped}; {stopped}"
    return stopped


def _inspect_live(args, stats: TrafficStats) -> None:
    bus = open_bus(args)
    stop = threading.Event()
    notifier = can.Notifier(bus, [stats], timeout=0.05)
    try:
        with stop_on_signals():
            end = time.monotonic() + (args.duration or LIVE_DURATION_S)
            while (left := end - time.monotonic()) > 0:
                stop.wait(min(left, 0.5))
    except KeyboardInterrupt:
        pass
    finally:
        notifier.stop(timeout=2.0)
        close_bus(bus)


def run(args) -> int:
    live = bus_requested(args)
    if live == (args.log is not None):
        raise UsageError("give either a LOG file or a bus (--interface IFACE --channel CH), not both"
                         if live else "give a LOG file, or a bus to inspect live (--interface IFACE --channel CH)")
    db = load_user_database(args.dbc)
    stats = TrafficStats(db, bitrate=args.bitrate or DEFAULT_BITRATE,
                         data_bitrate=args.data_bitrate or DEFAULT_DATA_BITRATE)
    if live:
        _inspect_live(args, stats)
        print_report(stats.report(), f"live on {args.interface or args.bus_config} {args.channel or ''}".strip())
        return 0
    stopped = _inspect_log(args.log, stats)
    print_report(stats.report(), str(args.log))
    if stopped:
        raise CommandError(f"{args.log}: the log is damaged, figures above cover the frames read: {stopped}")
    return 0

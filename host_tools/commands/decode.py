"""rins-host decode: a CAN log to unit-scaled arrays, the IMU stream reassembled, gaps marked."""

from __future__ import annotations

import sys

from host_tools.arguments import number
from host_tools.canbus.follow import DEFAULT_IDLE_S
from host_tools.canbus.formats import READ_SUFFIXES
from host_tools.contract.dbc import DEFAULT_DBC_PATH
from host_tools.stop_signals import on_stop_signals, stop_on_signals

NAME = "decode"
HELP = "decode a log (asc, blf, log, csv, mf4) to .npz or .csv: per-message arrays, the IMU table, the gap table"


def add_arguments(parser) -> None:
    parser.add_argument("log", metavar="LOG",
                        help=f"the log (python-can reads {', '.join(READ_SUFFIXES)}); a set rotated by "
                             "record --rotate is read as one stream when given its base name")
    parser.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="OUT.npz (one file), or OUT.csv (OUT.imu.csv, OUT.gaps.csv, OUT.<Message>.csv, "
                             "OUT.summary.csv)")
    parser.add_argument("--dbc", default=str(DEFAULT_DBC_PATH), metavar="PATH",
                        help="the DBC (default: the project's dbc/rins_gimbal.dbc)")
    parser.add_argument("--no-raw-imu", action="store_true",
                        help="leave the per-message arrays of the IMU messages out (the IMU table has them); "
                             "cuts the .npz of a long log to about a third (FD: two fifths)")
    parser.add_argument("--follow", action="store_true",
                        help="the log is still being written (.blf, .log): decode it block by block as it grows, "
                             "and a recording made with record --rotate into each next file as it rotates (a log "
                             "not there yet is waited for up to --idle seconds), "
                             "until it stops growing for --idle seconds or Ctrl-C / SIGTERM, then write OUT")
    parser.add_argument("--idle", type=number(float, 0, 86_400, low_open=True), default=DEFAULT_IDLE_S, metavar="S",
                        help=f"with --follow: the recording has ended after S s without growth (default "
                             f"{DEFAULT_IDLE_S:g})")
    parser.epilog = """\
The format of the output is docs/decoded-format.md; how it is made, docs/decoding.md.
Frames with a wrong length, a failed CRC or a repeated counter are counted per message and
left out; a missing IMU sample is a row of the gap table (reason lost, crc or counter),
never filled. A log that stops early (cut or corrupt) is decoded up to there: the output is
written, where it stopped is said on stderr, and the exit status is 1. A damaged BLF
container or candump line is skipped and counted, the rest decoded (exit status 1 too).

examples:
  rins-host decode run.log -o run.npz
  rins-host decode run.blf -o run.csv
  rins-host decode bench.asc -o bench.npz --dbc dbc/rins_gimbal.dbc --no-raw-imu
  rins-host decode recording.blf -o live.npz --follow --idle 10
"""


def _on_stop(follow):
    """What SIGINT and SIGTERM do within the block: following, end the following (``follow.stop``;
    the output is then written as usual); else interrupt the decode (``stop_on_signals``: nothing
    is written, an earlier output is kept, the temporaries are removed, exit 130)."""
    if follow is None:
        return stop_on_signals()
    return on_stop_signals(lambda *_: follow.stop.set())


def run(args) -> int:
    from pathlib import Path

    from host_tools.canbus.blocks import VECTORISED
    from host_tools.canbus.follow import Follow
    from host_tools.canbus.imports import import_can_without_mf4
    from host_tools.contract.compiled import compiled_dbc
    from host_tools.contract.dbc import load_user_database
    from host_tools.outputs import OutputSet
    from host_tools.traffic.decode.decoder import decode_log, output_paths

    suffix = Path(args.log).suffix.lower()

    def load(path):
        """cantools (and python-can under it) only for a DBC not compiled yet; no mf4 support unless needed."""
        if suffix != ".mf4":
            import_can_without_mf4()
        return load_user_database(path)

    if suffix != ".mf4" and suffix not in VECTORISED:
        import_can_without_mf4()   # python-can's reader reads this log: without asammdf and pandas
    with OutputSet(inputs=[args.log, args.dbc]) as outputs:     # every output checked before the work
        for path in output_paths(args.output):
            outputs.add(path, "-o")
        db = compiled_dbc(args.dbc, load)
        follow = Follow(idle_s=args.idle) if args.follow else None
        with _on_stop(follow):
            summary = decode_log(args.log, args.output, db, keep_imu_messages=not args.no_raw_imu, follow=follow,
                                 outputs=outputs)
    for line in summary.lines():
        print(line)
    if not summary.imu_format:
        print(f"rins-host decode: warning: {args.log} holds no IMU frames; the IMU table is empty",
              file=sys.stderr)
    status = 0
    if summary.damaged:
        print(f"rins-host decode: {args.log}: {summary.damage_text()}; the output holds every intact frame",
              file=sys.stderr)
        status = 1
    if summary.stopped_at:
        print(f"rins-host decode: {args.log}: {summary.stopped_at}; the output holds what was read",
              file=sys.stderr)
        status = 1
    return status

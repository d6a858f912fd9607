"""rins-host decode: a CAN log to unit-scaled arrays, the IMU stream reassembled, gaps marked."""

from __future__ import annotations

import sys

from host_tools.canbus.logs import SUPPORTED_SUFFIXES
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_user_database
from host_tools.outputs import OutputSet
from host_tools.traffic.decode.decoder import decode_log, output_paths

NAME = "decode"
HELP = "decode a log (asc, blf, log, csv, mf4) to .npz or .csv: per-message arrays, the IMU table, the gap table"


def add_arguments(parser) -> None:
    parser.add_argument("log", metavar="LOG", help=f"the log ({', '.join(SUPPORTED_SUFFIXES)})")
    parser.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="OUT.npz (one file), or OUT.csv (OUT.imu.csv, OUT.gaps.csv, OUT.<Message>.csv, "
                             "OUT.summary.csv)")
    parser.add_argument("--dbc", default=str(DEFAULT_DBC_PATH), metavar="PATH",
                        help="the DBC (default: the project's dbc/rins_gimbal.dbc)")
    parser.add_argument("--no-raw-imu", action="store_true",
                        help="leave the per-message arrays of the IMU messages out (the IMU table has them); "
                             "cuts the .npz of a long log to about a third (FD: two fifths)")
    parser.epilog = """\
The format of the output is docs/decoded-format.md; how it is made, docs/decoding.md.
Frames with a wrong length, a failed CRC or a repeated counter are counted per message and
left out; a missing IMU sample is a row of the gap table (reason lost, crc or counter),
never filled. A log that stops early (cut or corrupt) is decoded up to there: the output is
written, where it stopped is said on stderr, and the exit status is 1.

examples:
  rins-host decode run.log -o run.npz
  rins-host decode run.blf -o run.csv
  rins-host decode bench.asc -o bench.npz --dbc dbc/rins_gimbal.dbc --no-raw-imu
"""


def run(args) -> int:
    with OutputSet(inputs=[args.log, args.dbc]) as outputs:
        for path in output_paths(args.output):
            outputs.add(path, "-o")
        db = load_user_database(args.dbc)
        summary = decode_log(args.log, args.output, db, keep_imu_messages=not args.no_raw_imu, outputs=outputs)
    for line in summary.lines():
        print(line)
    if not summary.imu_format:
        print(f"rins-host decode: warning: {args.log} holds no IMU frames; the IMU table is empty",
              file=sys.stderr)
    if summary.stopped_at:
        print(f"rins-host decode: {args.log}: {summary.stopped_at}; the output holds what was read",
              file=sys.stderr)
        return 1
    return 0

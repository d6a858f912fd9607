"""rins-host busload: the bus-load budget from the DBC's cycle times, worst-case stuffing counted."""

from __future__ import annotations

from pathlib import Path

from host_tools.arguments import number
from host_tools.canbus.buses import BITRATE_RANGE_BPS, DATA_BITRATE_RANGE_BPS
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_user_database
from host_tools.exceptions import UsageError
from host_tools.traffic.busload import BUDGET_FRACTION, DEFAULT_BITRATE, DEFAULT_DATA_BITRATE, bus_budget, total_load

NAME = "busload"
HELP = "bus-load budget of the DBC's cyclic messages at a bit rate (worst-case bit stuffing); exit 1 over half the bus"

IMU_RATE_RANGE_HZ = (100, 1000)  # the ImuSync.ImuRate signal's range


def add_arguments(parser) -> None:
    parser.add_argument("dbc", nargs="?", default=str(DEFAULT_DBC_PATH), metavar="DBC",
                        help="the DBC (default: the project's dbc/rins_gimbal.dbc)")
    parser.add_argument("--bitrate", type=number(float, *BITRATE_RANGE_BPS), default=DEFAULT_BITRATE, metavar="B",
                        help=f"nominal bit rate, bit/s (default {DEFAULT_BITRATE}, as inspect and monitor)")
    parser.add_argument("--data-bitrate", type=number(float, *DATA_BITRATE_RANGE_BPS), default=DEFAULT_DATA_BITRATE,
                        metavar="B", help=f"CAN FD data-phase bit rate, bit/s (default {DEFAULT_DATA_BITRATE}; used with --fd)")
    parser.add_argument("--imu-rate", type=number(float, *IMU_RATE_RANGE_HZ), default=None, metavar="HZ",
                        help="IMU output rate, 100 to 1000 Hz (default: the IMU messages' cycle time, 200 Hz)")
    parser.add_argument("--fd", action="store_true",
                        help="the IMU sends ImuFd (CAN FD, bit-rate switch) instead of the four ImuClassic frames")
    parser.epilog = """\
Worst-case frame lengths: classic CAN by Davis et al. 2007 (8-byte standard frame: 135 bits),
CAN FD with the ISO 11898-1:2015 stuffing rules (dynamic stuff bits to the end of the data,
stuff count and fixed stuff bits in the CRC field); see host_tools/traffic/busload.py. Messages
without a cycle time (commands, acknowledgements) are not counted. Exit status 0 when the
total is within 50% of the bus, 1 over it.

examples:
  rins-host busload
  rins-host busload --imu-rate 1000
  rins-host busload --fd --data-bitrate 2000000
  rins-host busload dbc/rins_gimbal.dbc --bitrate 500000
"""


def run(args) -> int:
    dbc = Path(args.dbc)
    db = load_user_database(dbc)
    fmt = "fd" if args.fd else "classic"
    rows = bus_budget(db, args.bitrate, args.data_bitrate, args.imu_rate, fmt)
    if not rows:
        raise UsageError(f"{dbc}: no message with a cycle time (GenMsgCycleTime)")
    rates = f"{args.bitrate / 1e6:g} Mbit/s" + (f", data phase {args.data_bitrate / 1e6:g} Mbit/s" if args.fd else "")
    print(f"bus load budget: {dbc.name}, IMU {fmt}, {rates}, worst-case bit stuffing")
    print(f"{'message':<18}{'ID':>7}{'bytes':>6}{'cycle ms':>10}{'frames/s':>10}{'bits':>10}{'us/frame':>10}"
          f"{'load %':>9}")
    for r in rows:
        bits = f"{r.nominal_bits}+{r.data_bits}" if r.is_fd else f"{r.nominal_bits}"
        print(f"{r.name:<18}{f'0x{r.frame_id:X}':>7}{r.length:>6}{r.cycle_s * 1e3:>10.4g}{r.frames_per_s:>10.1f}"
              f"{bits:>10}{r.frame_time_s * 1e6:>10.1f}{100 * r.load:>9.2f}")
    total = total_load(rows)
    frames = sum(r.frames_per_s for r in rows)
    verdict = "within" if total <= BUDGET_FRACTION else "OVER"
    print(f"{'total':<18}{'':>7}{'':>6}{'':>10}{frames:>10.1f}{'':>10}{'':>10}{100 * total:>9.2f}")
    print(f"{verdict} the {100 * BUDGET_FRACTION:g}% budget")
    return 0 if total <= BUDGET_FRACTION else 1

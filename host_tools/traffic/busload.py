"""Bus-load budget from the DBC's cycle times, worst-case bit stuffing counted.

Classic CAN (Davis, Burns, Bril, Lukkien 2007, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", Real-Time Systems 35(3),
eq. 15): a data frame of ``s`` bytes takes at most

    C = g + 8 s + 13 + floor((g + 8 s - 1) / 4)   bits,

``g = 34`` for 11-bit identifiers, 54 for 29-bit; the 13 are CRC delimiter, ACK slot
and delimiter, 7 EOF bits and the 3-bit interframe space, which are not stuffed.

CAN FD (ISO 11898-1:2015 frame format; stuffing rules as in Vector's CAN FD
e-learning, "Bit stuffing for CAN FD", and Hartwich, "CAN with Flexible Data-Rate",
iCC 2012): dynamic stuff bits (one after five equal bits, worst case one per four
bits after the first, ``floor((n - 1) / 4)`` over ``n`` bits) from SOF to the end of
the data field; then a 4-bit stuff count and the CRC (17 bits up to 16 data bytes, 21
above) with fixed stuff bits: one before the stuff count and one after every 4 bits,
``ceil((4 + crc) / 4)`` in all. The arbitration phase (SOF to BRS: 17 bits with an
11-bit ID, 36 with a 29-bit one) and the end of frame (ACK slot, ACK delimiter, 7 EOF,
3 IFS = 12 bits) run at the nominal bit rate; ESI, DLC, data, stuff count, CRC and CRC
delimiter at the data bit rate when the frame switches bit rate (BRS), else at the
nominal rate too. A frame's dynamic stuff bits are split between the phases as they
fall: ``floor((arbitration bits - 1) / 4)`` in the arbitration phase, the rest in the
data phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from host_tools.traffic.decode.imu import IMU_FORMATS

BUDGET_FRACTION = 0.5
DEFAULT_BITRATE = 1_000_000        # bit/s, nominal (arbitration) rate assumed when none is given
DEFAULT_DATA_BITRATE = 2_000_000   # bit/s, CAN FD data phase
FD_DLC_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _dynamic_stuff_bits(stuffed_bits: int) -> int:
    return (stuffed_bits - 1) // 4


def classic_frame_bits(data_bytes: int, extended_id: bool = False) -> int:
    """Worst-case length of a classic CAN data frame in bits (Davis et al. 2007, eq. 15)."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0 to 8 bytes, not {data_bytes}")
    g = 54 if extended_id else 34
    return g + 8 * data_bytes + 13 + _dynamic_stuff_bits(g + 8 * data_bytes)


@dataclass(frozen=True)
class FdFrameBits:
    """Worst-case bits of a CAN FD frame in its two phases."""

    nominal: int  # arbitration phase and end of frame, at the nominal bit rate
    data: int     # ESI .. CRC delimiter, at the data bit rate (when BRS)


def fd_frame_bits(data_bytes: int, extended_id: bool = False) -> FdFrameBits:
    """Worst-case length of a CAN FD data frame (see the module docstring)."""
    length = next((n for n in FD_DLC_LENGTHS if n >= data_bytes), None)
    if length is None:
        raise ValueError(f"a CAN FD frame carries at most 64 bytes, not {data_bytes}")
    arbitration = 36 if extended_id else 17          # SOF, ID (SRR, IDE, ID ext), RRS, IDE/FDF, res, BRS
    control_and_data = 1 + 4 + 8 * length            # ESI, DLC, data
    dynamic = _dynamic_stuff_bits(arbitration + control_and_data)
    dynamic_in_arbitration = _dynamic_stuff_bits(arbitration)
    crc = 17 if length <= 16 else 21
    fixed = math.ceil((4 + crc) / 4)
    data = control_and_data + (dynamic - dynamic_in_arbitration) + 4 + crc + fixed + 1  # + CRC delimiter
    return FdFrameBits(nominal=arbitration + dynamic_in_arbitration + 12, data=data)


def frame_time_s(data_bytes: int, is_fd: bool, bitrate: float, data_bitrate: float | None = None,
                 extended_id: bool = False, bitrate_switch: bool = True) -> float:
    """Worst-case time one frame occupies the bus, s."""
    if not is_fd:
        return classic_frame_bits(data_bytes, extended_id) / bitrate
    bits = fd_frame_bits(data_bytes, extended_id)
    fast = data_bitrate if (bitrate_switch and data_bitrate) else bitrate
    return bits.nominal / bitrate + bits.data / fast


@dataclass(frozen=True)
class MessageLoad:
    """One cyclic message's share of the bus."""

    name: str
    frame_id: int
    length: int
    is_fd: bool
    cycle_s: float
    nominal_bits: int
    data_bits: int
    frame_time_s: float

    @property
    def frames_per_s(self) -> float:
        return 1.0 / self.cycle_s

    @property
    def load(self) -> float:
        """Fraction of the bus time this message takes."""
        return self.frame_time_s / self.cycle_s


def bus_budget(db, bitrate: float, data_bitrate: float, imu_rate_hz: float | None = None,
               imu_format: str = "classic") -> list[MessageLoad]:
    """Every cyclic message of the DBC sent in the given IMU format, with its worst-case load.

    The IMU messages' cycle is ``1 / imu_rate_hz`` (default: their GenMsgCycleTime);
    the other format's IMU messages are left out; event messages have no cycle time.
    """
    left_out = IMU_FORMATS["fd" if imu_format == "classic" else "classic"]
    rows = []
    for message in sorted(db.messages, key=lambda m: m.frame_id):
        if not message.cycle_time or message.name in left_out:
            continue
        cycle_s = message.cycle_time / 1000.0
        if imu_rate_hz and message.name in IMU_FORMATS[imu_format]:
            cycle_s = 1.0 / imu_rate_hz
        if message.is_fd:
            bits = fd_frame_bits(message.length, message.is_extended_frame)
            nominal, data = bits.nominal, bits.data
        else:
            nominal, data = classic_frame_bits(message.length, message.is_extended_frame), 0
        rows.append(MessageLoad(message.name, message.frame_id, message.length, message.is_fd, cycle_s,
                                nominal, data, frame_time_s(message.length, message.is_fd, bitrate, data_bitrate,
                                                            message.is_extended_frame)))
    return rows


def total_load(rows: list[MessageLoad]) -> float:
    return sum(r.load for r in rows)

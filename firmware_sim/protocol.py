"""The device's side of the CAN contract ``dbc/rins_gimbal.dbc``.

Everything the firmware needs from the DBC: loading it, the value tables as enums,
the end-to-end protection (E2E: rolling counter and CRC, rules in the DBC's top
comment), encoding of the device's frames and validation and decoding of the host's.

CRCs come from ``crccheck`` (CRC-8/AUTOSAR for 8-byte frames, CRC-16/CCITT-FALSE for
ImuFd and for the upload checksum). The IMU stream is encoded a block of samples at a
time with numpy: the bit layout is read from the DBC signals, and the block's CRCs are
computed by a small numba loop over a 256-entry step table that is itself *computed by
crccheck* (``_crc_step_table``), so they equal crccheck's byte for byte
(``tests/firmware_sim/test_protocol.py`` proves it on random frames).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import can
import cantools
import numba
import numpy as np
from crccheck.crc import Crc8Autosar, Crc16CcittFalse

DEFAULT_DBC_PATH = Path(__file__).resolve().parent.parent / "dbc" / "rins_gimbal.dbc"

HOST_COUNTER_MODULUS = 16
"""Host frames carry a 4-bit rolling counter."""

NO_STEP = 255
"""CommandAck.RejectStep when the rejection refers to no step."""


@lru_cache(maxsize=8)
def load_database(path: str | Path = DEFAULT_DBC_PATH) -> cantools.database.can.Database:
    """Load the DBC strictly (overlapping signals or bad lengths are errors)."""
    return cantools.database.load_file(str(path), strict=True)


def dbc_version(db: cantools.database.can.Database) -> tuple[int, int]:
    """(major, minor) from the DBC's ``VERSION "major.minor"`` line."""
    major, minor = (int(x) for x in db.version.split(".")[:2])
    return major, minor


# --- value tables (numbers fixed by the DBC; tests check them against it) --------------

class State(enum.IntEnum):
    """DeviceStatus.State."""
    BOOT = 0
    IDLE = 1
    RUNNING = 2
    STOPPING = 3
    HOMING = 4
    FAULT = 5


class Phase(enum.IntEnum):
    """DeviceStatus.Phase."""
    HOLD = 0
    DWELL = 1
    ROTATING = 2


class Command(enum.IntEnum):
    """HostCommand.CommandCode."""
    START_SEQUENCE = 1
    STOP = 2
    HOME = 3
    CLEAR_FAULT = 4
    SET_RATE = 5
    SET_DWELL = 6
    REQUEST_IDENTITY = 7
    RESET = 8


class RejectReason(enum.IntEnum):
    """CommandAck.RejectReason."""
    NONE = 0
    WRONG_STATE = 1
    UNKNOWN_COMMAND = 2
    BAD_ARGUMENT = 3
    NOT_CHAINED = 4
    NOT_CLOSED = 5
    UNKNOWN_MOTION = 6
    CHECKSUM_MISMATCH = 7
    TRAVEL_LIMIT = 8
    NO_SEQUENCE = 9
    UPLOAD_NOT_OPEN = 10
    STEP_OUT_OF_ORDER = 11
    LENGTH_MISMATCH = 12
    BAD_LENGTH = 13
    FAULT_ACTIVE = 14
    WRONG_START_ATTITUDE = 15
    UNKNOWN_SEQUENCE = 16


MOTION_NONE = 31
"""DeviceStatus.Motion when no motion is in progress."""

HOST_MESSAGES = ("HostCommand", "SeqUploadBegin", "SeqUploadStep", "SeqUploadCommit", "HostHeartbeat")


# --- CRCs -----------------------------------------------------------------------------

def _id_bytes(frame_id: int) -> bytes:
    return frame_id.to_bytes(2, "little")


def crc8_frame(frame_id: int, data: bytes | bytearray) -> int:
    """E2E CRC of an 8-byte frame: CRC-8/AUTOSAR over the ID (2 bytes LE) and bytes 1..7."""
    return Crc8Autosar.calc(_id_bytes(frame_id) + bytes(data[1:8]))


def crc16_fd_frame(frame_id: int, data: bytes | bytearray) -> int:
    """E2E CRC of ImuFd: CRC-16/CCITT-FALSE over the ID (2 bytes LE) and bytes 2..47."""
    return Crc16CcittFalse.calc(_id_bytes(frame_id) + bytes(data[2:]))


def upload_checksum(motion_codes) -> int:
    """SeqUploadCommit.Checksum: CRC-16/CCITT-FALSE over the motion codes, one byte each."""
    return Crc16CcittFalse.calc(bytes(int(c) for c in motion_codes))


@lru_cache(maxsize=None)
def _crc_step_table(crc_class: type) -> np.ndarray:
    """T[x] = crc_class's register after one byte x from register 0, computed by crccheck.

    For a non-reflected CRC of width w the register update for one byte b is
    ``crc' = ((crc << 8) mod 2^w) ^ T[(crc >> (w - 8)) ^ b]``; T[x] is the CRC of the single
    byte x with initial value 0 and the output XOR undone.
    """
    xor_out = crc_class._xor_output
    return np.array([crc_class.calc(bytes([x]), initvalue=0) ^ xor_out for x in range(256)], dtype=np.int64)


def _crc_register_after(crc_class: type, prefix: bytes) -> int:
    """crc_class's register after ``prefix`` (initial value applied, output XOR not)."""
    return crc_class.calc(prefix) ^ crc_class._xor_output


@numba.njit(cache=True)
def _crc_rows_kernel(table: np.ndarray, registers: np.ndarray, rows: np.ndarray, first_col: int,
                     width: int) -> np.ndarray:
    """Table-driven non-reflected CRC of ``rows[i, first_col:]`` for every row, from
    ``registers[i]`` (the register after that frame's ID prefix); output XOR not applied."""
    n, m = rows.shape
    out = np.empty(n, dtype=np.int64)
    shift = width - 8
    mask = (1 << width) - 1
    for i in range(n):
        crc = registers[i]
        for j in range(first_col, m):
            crc = ((crc << 8) & mask) ^ table[((crc >> shift) ^ rows[i, j]) & 0xFF]
        out[i] = crc
    return out


def _id_registers(crc_class: type, frame_ids) -> np.ndarray:
    """crc_class's register after each frame ID's two bytes."""
    return np.array([_crc_register_after(crc_class, _id_bytes(int(f))) for f in frame_ids], dtype=np.int64)


def _crc_rows(crc_class: type, registers: np.ndarray, rows: np.ndarray, first_col: int) -> np.ndarray:
    crc = _crc_rows_kernel(_crc_step_table(crc_class), registers, np.ascontiguousarray(rows), first_col,
                           crc_class._width)
    return crc ^ crc_class._xor_output


def crc8_rows(frame_id: int, rows: np.ndarray) -> np.ndarray:
    """Vectorised :func:`crc8_frame` for an (n, 8) uint8 array of frames (column 0 ignored)."""
    registers = np.repeat(_id_registers(Crc8Autosar, [frame_id]), rows.shape[0])
    return _crc_rows(Crc8Autosar, registers, rows, 1).astype(np.uint8)


def crc16_rows(frame_id: int, rows: np.ndarray) -> np.ndarray:
    """Vectorised :func:`crc16_fd_frame` for an (n, 48) uint8 array of ImuFd frames (columns 0-1 ignored)."""
    registers = np.repeat(_id_registers(Crc16CcittFalse, [frame_id]), rows.shape[0])
    return _crc_rows(Crc16CcittFalse, registers, rows, 2).astype(np.uint16)


# --- host frames: validation and decoding ------------------------------------------------

class RxVerdict(enum.Enum):
    """What the receiver made of one frame."""
    OK = "ok"
    INVALID = "invalid"          # unknown ID, wrong length or frame type (DeviceDiag.RxInvalidFrames)
    CRC_ERROR = "crc"            # DeviceDiag.RxCrcErrors
    COUNTER_ERROR = "counter"    # DeviceDiag.RxCounterErrors


@dataclass
class HostFrame:
    """A validated host frame: message name, its counter, the decoded raw signals."""
    name: str
    frame_id: int
    counter: int
    signals: dict[str, int]


@dataclass
class HostFrameReceiver:
    """Checks and decodes frames from the host (E2E receive side).

    Rules, in order:
    1. ID must be one of the host's messages, standard 11-bit, a data frame (not remote,
       not error), classic (not FD), with exactly the DBC length (8): else INVALID;
    2. Crc must match (CRC-8/AUTOSAR, DBC comment): else CRC_ERROR;
    3. Counter, per message ID: the first valid frame is accepted whatever its counter;
       after that the counter must be the previous one + 1 mod 16, else COUNTER_ERROR
       and the frame is ignored. The ignored frame's counter becomes the reference, so
       a host that restarts its counters loses exactly one frame per message and is then
       back in step; a repeated (duplicated) frame is always rejected.
    Only frames that pass all three are decoded (raw integers, no scaling).
    """

    db: cantools.database.can.Database
    _messages: dict[int, Any] = field(init=False)
    _last_counter: dict[int, int] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self._messages = {m.frame_id: m for m in (self.db.get_message_by_name(n) for n in HOST_MESSAGES)}

    def reset(self) -> None:
        """Forget the counter references (device reset)."""
        self._last_counter.clear()

    def check(self, msg: can.Message) -> tuple[RxVerdict, HostFrame | None]:
        message = self._messages.get(msg.arbitration_id)
        if (message is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame
                or msg.is_fd or len(msg.data) != message.length or msg.dlc != message.length):
            return RxVerdict.INVALID, None
        data = bytes(msg.data)
        if data[0] != crc8_frame(message.frame_id, data):
            return RxVerdict.CRC_ERROR, None
        counter = (data[1] & 0x0F)
        last = self._last_counter.get(message.frame_id)
        self._last_counter[message.frame_id] = counter
        if last is not None and counter != (last + 1) % HOST_COUNTER_MODULUS:
            return RxVerdict.COUNTER_ERROR, None
        try:
            signals = message.decode(data, decode_choices=False, scaling=False)
        except (cantools.database.errors.DecodeError, ValueError):
            return RxVerdict.INVALID, None
        return RxVerdict.OK, HostFrame(message.name, message.frame_id, counter, signals)


# --- device frames: the low-rate ones (status, ack, identity, diag, sync) -----------------

class DeviceFrameEncoder:
    """Encodes the device's 8-byte frames with their rolling counter and CRC-8.

    One counter per message, incremented per frame and wrapped at the width of the
    message's Counter signal. Values are checked against the DBC (``strict=True``) unless
    the caller bounds them by construction and asks for speed (``strict=False`` is 2-3x
    faster in cantools; the node uses it for its 50 Hz and 10 Hz status frames).
    """

    def __init__(self, db: cantools.database.can.Database) -> None:
        self.db = db
        self._counters: dict[str, int] = {}

    def next_counter(self, name: str) -> int:
        message = self.db.get_message_by_name(name)
        counter = self._counters.get(name, 0)
        self._counters[name] = (counter + 1) % (1 << message.get_signal_by_name("Counter").length)
        return counter

    def encode(self, name: str, signals: dict[str, int | float], strict: bool = True) -> can.Message:
        """The frame ``name`` with ``signals`` (all but Crc and Counter, physical values)."""
        message = self.db.get_message_by_name(name)
        payload = dict(signals, Crc=0, Counter=self.next_counter(name))
        data = bytearray(message.encode(payload, scaling=True, strict=strict))
        data[0] = crc8_frame(message.frame_id, data)
        return can.Message(arbitration_id=message.frame_id, data=data, is_extended_id=False)


def encode_host_frame(db: cantools.database.can.Database, name: str, counter: int,
                      signals: dict[str, int]) -> bytes:
    """Bytes of a host frame with a valid CRC (for tests, benches and the fuzz generator);
    signals not given are 0."""
    message = db.get_message_by_name(name)
    values = {s.name: 0 for s in message.signals}
    values.update(signals, Crc=0, Counter=counter)
    data = bytearray(message.encode(values, strict=True))
    data[0] = crc8_frame(message.frame_id, data)
    return bytes(data)


# --- the IMU stream: a block of samples at a time -------------------------------------------

@dataclass(frozen=True)
class _Field:
    """Bit position, width and LSB of one DBC signal."""
    start: int
    length: int
    scale: float

    @classmethod
    def of(cls, message, name: str) -> "_Field":
        s = message.get_signal_by_name(name)
        if s.byte_order != "little_endian":
            raise ValueError(f"{message.name}.{name}: the block encoder needs little-endian signals")
        return cls(s.start, s.length, float(s.scale))

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


def wrap_angle_raw(angle_deg: np.ndarray, scale_deg: float, bits: int) -> np.ndarray:
    """Encoder angle (unwrapped, deg) as the raw unsigned count of an angle wrapped to [0, 360)."""
    counts = np.rint(np.asarray(angle_deg, dtype=np.float64) / scale_deg).astype(np.int64)
    return np.mod(counts, 1 << bits)


@dataclass
class ImuRaw:
    """One block of quantised IMU samples, raw DBC integers.

    sample_counter (n,) int64; dtheta, dvel (n, 3) int64 raw increments (platform x, y, z);
    gyro_sat, accel_sat (n, 3) bool; outer_deg, inner_deg (n,) unwrapped encoder angles, deg.
    """
    sample_counter: np.ndarray
    dtheta: np.ndarray
    dvel: np.ndarray
    gyro_sat: np.ndarray
    accel_sat: np.ndarray
    outer_deg: np.ndarray
    inner_deg: np.ndarray


class ClassicImuEncoder:
    """ImuClassicX/Y/Z + ImuClassicGimbal for each sample (Counter = sample counter & 0xFFF).

    The four 64-bit words of a sample are built in one numpy expression: a (n, 4, 5)
    array of raw field values (two's complement for signed ones), masked to the field
    widths and shifted to their DBC start bits, then summed (the fields do not overlap).
    """

    AXES = ("ImuClassicX", "ImuClassicY", "ImuClassicZ")

    def __init__(self, db: cantools.database.can.Database) -> None:
        axis = db.get_message_by_name("ImuClassicX")
        gimbal = db.get_message_by_name("ImuClassicGimbal")
        self.frame_ids = [db.get_message_by_name(n).frame_id for n in self.AXES] + [gimbal.frame_id]
        counter = _Field.of(axis, "Counter")
        self.dtheta, self.dvel = _Field.of(axis, "dTheta"), _Field.of(axis, "dVel")
        axis_fields = [counter, _Field.of(axis, "GyroSat"), _Field.of(axis, "AccelSat"), self.dtheta, self.dvel]
        self.angle = _Field.of(gimbal, "OuterAngle")
        gimbal_fields = [_Field.of(gimbal, "Counter"), self.angle, _Field.of(gimbal, "InnerAngle")]
        layout = [axis_fields] * 3 + [gimbal_fields + [_Field(0, 0, 1.0)] * 2]
        self._masks = np.array([[f.mask for f in frame] for frame in layout], dtype=np.uint64)
        self._shifts = np.array([[f.start for f in frame] for frame in layout], dtype=np.uint64)
        self._registers = _id_registers(Crc8Autosar, self.frame_ids)
        self._tiled: dict[int, np.ndarray] = {}        # the registers repeated for n samples
        self.dtheta_lsb_rad, self.dvel_lsb_mps = self.dtheta.scale, self.dvel.scale
        crc8_rows(self.frame_ids[0], np.zeros((1, 8), dtype=np.uint8))   # compile (or load) the kernel now

    def encode(self, block: ImuRaw) -> list[list[bytes]]:
        """Frame payloads: ``result[i]`` = the 4 payloads (X, Y, Z, gimbal) of sample i."""
        n = block.sample_counter.shape[0]
        values = np.zeros((n, 4, 5), dtype=np.int64)
        values[:, :, 0] = block.sample_counter[:, None]
        values[:, :3, 1] = block.gyro_sat
        values[:, :3, 2] = block.accel_sat
        values[:, :3, 3] = block.dtheta
        values[:, :3, 4] = block.dvel
        values[:, 3, 1] = wrap_angle_raw(block.outer_deg, self.angle.scale, self.angle.length)
        values[:, 3, 2] = wrap_angle_raw(block.inner_deg, self.angle.scale, self.angle.length)
        words = ((values.view(np.uint64) & self._masks) << self._shifts).sum(axis=2, dtype=np.uint64)
        rows = words.astype("<u8").view(np.uint8).reshape(4 * n, 8)
        registers = self._tiled.get(n)
        if registers is None:
            registers = self._tiled[n] = np.tile(self._registers, n)
        rows[:, 0] = _crc_rows(Crc8Autosar, registers, rows, 1)
        raw = rows.tobytes()
        return [[raw[32 * i + 8 * j:32 * i + 8 * j + 8] for j in range(4)] for i in range(n)]


_FD_LAYOUT = np.dtype([
    ("crc", "<u2"), ("counter", "<u4"), ("sat", "u1"), ("pad", "u1"),
    ("dtheta", "<i4", (3,)), ("dvel", "<i4", (3,)), ("angles", "<u4", (2,)), ("tail", "u1", (8,)),
])


class FdImuEncoder:
    """One ImuFd frame per sample (Counter = full 32-bit sample counter).

    The byte layout ``_FD_LAYOUT`` is checked against the DBC signals at construction.
    """

    def __init__(self, db: cantools.database.can.Database) -> None:
        message = db.get_message_by_name("ImuFd")
        self.frame_id = message.frame_id
        self.length = message.length
        expected = {"Crc": (0, 16), "Counter": (16, 32), "GyroSatX": (48, 1), "AccelSatX": (51, 1),
                    "dThetaX": (64, 32), "dVelX": (160, 32), "OuterAngle": (256, 32), "InnerAngle": (288, 32)}
        for name, (start, length) in expected.items():
            s = message.get_signal_by_name(name)
            if (s.start, s.length, s.byte_order) != (start, length, "little_endian"):
                raise ValueError(f"ImuFd.{name} moved in the DBC: the FD block layout needs updating")
        if _FD_LAYOUT.itemsize != self.length:
            raise ValueError("ImuFd length changed in the DBC")
        self.dtheta_lsb_rad = float(message.get_signal_by_name("dThetaX").scale)
        self.dvel_lsb_mps = float(message.get_signal_by_name("dVelX").scale)
        self.angle = _Field.of(message, "OuterAngle")
        self._register = _id_registers(Crc16CcittFalse, [self.frame_id])
        crc16_rows(self.frame_id, np.zeros((1, self.length), dtype=np.uint8))   # compile (or load) the kernel now

    def encode(self, block: ImuRaw) -> list[bytes]:
        n = block.sample_counter.shape[0]
        rec = np.zeros(n, dtype=_FD_LAYOUT)
        rec["counter"] = (block.sample_counter & 0xFFFFFFFF).astype(np.uint32)
        sat = np.zeros(n, dtype=np.uint8)
        for axis in range(3):
            sat |= block.gyro_sat[:, axis].astype(np.uint8) << axis
            sat |= block.accel_sat[:, axis].astype(np.uint8) << (3 + axis)
        rec["sat"] = sat
        rec["dtheta"] = block.dtheta
        rec["dvel"] = block.dvel
        rec["angles"][:, 0] = wrap_angle_raw(block.outer_deg, self.angle.scale, self.angle.length)
        rec["angles"][:, 1] = wrap_angle_raw(block.inner_deg, self.angle.scale, self.angle.length)
        rows = rec.view(np.uint8).reshape(n, self.length)
        rec["crc"] = _crc_rows(Crc16CcittFalse, np.repeat(self._register, n), rows, 2)
        raw = rows.tobytes()
        return [raw[self.length * i:self.length * (i + 1)] for i in range(n)]

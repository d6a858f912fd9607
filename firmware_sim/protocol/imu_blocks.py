"""The IMU stream, a block of samples at a time: the bit layout is read from the DBC
signals and the frames are built with numpy, their CRCs by :mod:`.e2e`'s block CRCs."""

from __future__ import annotations

from dataclasses import dataclass

import cantools
import numpy as np
from crccheck.crc import Crc8Autosar, Crc16CcittFalse

from .e2e import crc8_rows, crc16_rows, crc_rows, id_registers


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
        self._registers = id_registers(Crc8Autosar, self.frame_ids)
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
        rows[:, 0] = crc_rows(Crc8Autosar, registers, rows, 1)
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
        self._register = id_registers(Crc16CcittFalse, [self.frame_id])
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
        rec["crc"] = crc_rows(Crc16CcittFalse, np.repeat(self._register, n), rows, 2)
        raw = rows.tobytes()
        return [raw[self.length * i:self.length * (i + 1)] for i in range(n)]

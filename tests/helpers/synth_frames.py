"""Test and benchmark helper: real, sealed frames of the DBC's messages.

``encoded_frames`` encodes with cantools itself (the reference); ``imu_payloads``
builds large IMU streams with numpy for long logs, bit for bit what cantools would
encode (checked in tests/host_tools/traffic/test_decode.py), sealed by the DBC's CRC rule.
"""

from __future__ import annotations

import can
import numpy as np

from host_tools.contract.dbc import load_database
from host_tools.contract.e2e import batch_frame_crc, seal

IMU_CLASSIC = ("ImuClassicX", "ImuClassicY", "ImuClassicZ", "ImuClassicGimbal")


def encoded_frame(name: str, signals: dict, counter: int, timestamp: float = 0.0) -> can.Message:
    """One frame of message ``name``, encoded by cantools, Counter set, Crc sealed."""
    msg = load_database().get_message_by_name(name)
    values = {s.name: 0 for s in msg.signals} | dict(signals) | {"Counter": counter, "Crc": 0}
    data = seal(msg.frame_id, bytearray(msg.encode(values, strict=False)))
    return can.Message(
        timestamp=timestamp, arbitration_id=msg.frame_id, data=data, is_extended_id=False,
        is_fd=msg.is_fd, bitrate_switch=msg.is_fd,
    )


def _pack_le(length: int, fields: list[tuple[int, int, np.ndarray]]) -> np.ndarray:
    """Pack raw integer fields (start bit, bit length, values) little-endian into (n, length) bytes."""
    n = len(fields[0][2])
    words = np.zeros((n, length // 8), dtype=np.uint64)
    for start, bits, values in fields:
        raw = np.asarray(values).astype(np.int64).astype(np.uint64) & np.uint64((1 << bits) - 1)
        word, offset = divmod(start, 64)
        words[:, word] |= raw << np.uint64(offset)
        spill = offset + bits - 64
        if spill > 0:
            words[:, word + 1] |= raw >> np.uint64(bits - spill)
    return words.view(np.uint8).reshape(n, length).copy()


def imu_payloads(sample_counters: np.ndarray, fmt: str = "classic", seed: int = 0) -> dict[str, np.ndarray]:
    """Sealed payloads of the IMU messages for the given sample counters, {name: (n, L) uint8}.

    Increments are random within range; gimbal angles ramp. Raw (unscaled) integers.
    """
    db = load_database()
    rng = np.random.default_rng(seed)
    k = np.asarray(sample_counters, dtype=np.int64)
    n = len(k)
    out = {}

    def layout(name):
        msg = db.get_message_by_name(name)
        return msg, {s.name: (s.start, s.length) for s in msg.signals}

    if fmt == "classic":
        for name in IMU_CLASSIC:
            msg, sig = layout(name)
            fields = [(*sig["Counter"], k & 0xFFF)]
            if name == "ImuClassicGimbal":
                fields += [(*sig["OuterAngle"], (k * 7) % (1 << 22)), (*sig["InnerAngle"], (k * 3) % (1 << 22))]
            else:
                fields += [
                    (*sig["dTheta"], rng.integers(-(1 << 20), 1 << 20, n)),
                    (*sig["dVel"], rng.integers(-(1 << 20), 1 << 20, n)),
                ]
            payload = _pack_le(msg.length, fields)
            payload[:, 0] = batch_frame_crc(msg.frame_id, payload)
            out[name] = payload
    else:
        msg, sig = layout("ImuFd")
        fields = [(*sig["Counter"], k & 0xFFFFFFFF)]
        for axis in "XYZ":
            fields += [(*sig[f"dTheta{axis}"], rng.integers(-(1 << 31), 1 << 31, n)),
                       (*sig[f"dVel{axis}"], rng.integers(-(1 << 31), 1 << 31, n))]
        fields += [(*sig["OuterAngle"], (k * 7) % (1 << 32)), (*sig["InnerAngle"], (k * 3) % (1 << 32))]
        payload = _pack_le(msg.length, fields)
        crc = batch_frame_crc(msg.frame_id, payload)
        payload[:, 0], payload[:, 1] = crc & 0xFF, crc >> 8
        out["ImuFd"] = payload
    return out


def imu_stream(n_samples: int, fmt: str = "classic", rate_hz: int = 200, first: int = 0,
               sync_every: int = 20, t0: float = 0.0, seed: int = 0):
    """Yield can.Message of an IMU stream in send order: per sample its IMU frames, and
    ImuSync (full SampleCounter) after every ``sync_every``-th sample, as the device sends."""
    db = load_database()
    sync = db.get_message_by_name("ImuSync")
    counters = np.arange(first, first + n_samples, dtype=np.int64)
    payloads = imu_payloads(counters, fmt, seed)
    ids = {name: db.get_message_by_name(name).frame_id for name in payloads}
    is_fd = fmt != "classic"
    sync_counter = 0
    for i, k in enumerate(counters):
        t = float(t0 + (k + 1) / rate_hz)
        for name, rows in payloads.items():
            yield can.Message(timestamp=t, arbitration_id=ids[name], data=rows[i].tobytes(),
                              is_extended_id=False, is_fd=is_fd, bitrate_switch=is_fd)
        if (i + 1) % sync_every == 0:
            yield encoded_frame(
                "ImuSync", {"SampleCounter": int(k), "ImuRate": rate_hz, "ImuFormat": int(is_fd)},
                sync_counter, timestamp=t,
            )
            sync_counter = (sync_counter + 1) % (1 << sync.get_signal_by_name("Counter").length)


def recorded(path, frames):
    """``frames`` (can.Message) written to the log ``path`` by the host's LogRecorder
    (python-can's writer for the suffix); returns ``path``."""
    from host_tools.canbus.logs import LogRecorder

    with LogRecorder(path) as rec:
        for msg in frames:
            rec.on_message_received(msg)
    return path

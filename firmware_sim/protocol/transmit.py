"""The transmit side: the device's low-rate frames (status, ack, identity, diag, sync)
with their rolling counter and CRC-8, and host frames for tests and benches."""

from __future__ import annotations

import can
import cantools

from .e2e import crc8_frame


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

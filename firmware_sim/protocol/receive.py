"""The receive side: validation (E2E) and decoding of the host's frames."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import can
import cantools

from .e2e import crc8_frame
from .enums import HOST_COUNTER_MODULUS, HOST_MESSAGES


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

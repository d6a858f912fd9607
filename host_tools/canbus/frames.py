"""Blocks of CAN frames as numpy arrays: what the log readers yield and the decoder eats.

A :class:`FrameBlock` holds, for ``n`` frames in log order, the fields of python-can's
``can.Message`` that decoding and inspection use: timestamp, arbitration ID, the flag
bits (extended ID, remote, error frame, CAN FD, bit-rate switch, error-state
indicator, received), ``dlc`` and the data bytes (``length`` of them, zero-padded to the
block's widest frame). ``FrameBlock.from_messages`` builds one from python-can messages
(the python-can reader path) and :meth:`FrameBlock.messages` turns one back, so the
vectorised readers are checked against python-can field by field. The channel is not
kept (nothing downstream reads it).

This module imports numpy only: ``import can`` pulls asammdf and pandas in when the
``mf4`` extra is installed, and reading a .blf or .log never needs them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

EXTENDED = np.uint8(0x01)   # 29-bit identifier (Message.is_extended_id)
REMOTE = np.uint8(0x02)     # remote frame (Message.is_remote_frame)
ERROR = np.uint8(0x04)      # error frame (Message.is_error_frame)
FD = np.uint8(0x08)         # CAN FD frame (Message.is_fd)
BRS = np.uint8(0x10)        # CAN FD bit-rate switch (Message.bitrate_switch)
ESI = np.uint8(0x20)        # CAN FD error-state indicator (Message.error_state_indicator)
RX = np.uint8(0x40)         # received, not sent (Message.is_rx)
MAX_DATA_BYTES = 255        # data bytes kept per frame (a CAN_FD_MESSAGE_64 record's most); a longer
                            # frame (a candump line can say anything) keeps its length, not its bytes

_FLAG_ATTRIBUTES = ((EXTENDED, "is_extended_id"), (REMOTE, "is_remote_frame"), (ERROR, "is_error_frame"),
                    (FD, "is_fd"), (BRS, "bitrate_switch"), (ESI, "error_state_indicator"), (RX, "is_rx"))


class LogReadError(Exception):
    """A log could not be read to its end.

    ``frame_index``: index of the first frame that could not be read (= the number of
    frames read before it); ``time_s``: timestamp of the last frame read, None when
    none was; ``reason``: what was wrong, one line.
    """

    def __init__(self, frame_index: int, time_s: float | None, reason: str):
        self.frame_index = frame_index
        self.time_s = time_s
        self.reason = reason
        at = "" if time_s is None else f" (t={time_s:.6f} s)"
        super().__init__(f"stopped at frame {frame_index}{at}: {reason}")

    def __reduce__(self):
        return type(self), (self.frame_index, self.time_s, self.reason)


@dataclass(frozen=True)
class Damage:
    """A damaged stretch of a log that a reader skipped (and went on after).

    ``byte_offset``: where it starts in the file; ``frame_index``: frames read before it;
    ``what``: "line" or "container" (or "bytes" for a stretch between BLF containers);
    ``reason``: one line.
    """

    byte_offset: int
    frame_index: int
    what: str
    reason: str


@dataclass(frozen=True)
class FrameBlock:
    """``n`` CAN frames in log order, one array per field (see the module docstring)."""

    timestamp_s: np.ndarray     # (n,) float64, as python-can gives it
    arbitration_id: np.ndarray  # (n,) uint32
    flags: np.ndarray           # (n,) uint8, the bits EXTENDED .. RX
    dlc: np.ndarray             # (n,) int64, Message.dlc
    length: np.ndarray          # (n,) int64, len(Message.data)
    payload: np.ndarray         # (n, W) uint8, data zero-padded to W = max(length) (at most MAX_DATA_BYTES)

    def __len__(self) -> int:
        return len(self.timestamp_s)

    @classmethod
    def empty(cls) -> FrameBlock:
        return cls(np.empty(0, np.float64), np.empty(0, np.uint32), np.empty(0, np.uint8),
                   np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 0), np.uint8))

    @classmethod
    def from_messages(cls, messages: Iterable) -> FrameBlock:
        """A block of python-can ``Message`` objects (any object with their attributes)."""
        messages = list(messages)
        n = len(messages)
        lengths = np.fromiter((len(m.data) for m in messages), np.int64, n)
        kept = np.minimum(lengths, MAX_DATA_BYTES)
        width = int(kept.max()) if n else 0
        payload = np.zeros((n, width), np.uint8)
        if n and width:
            flat = np.frombuffer(b"".join(bytes(m.data[:MAX_DATA_BYTES]) for m in messages), np.uint8)
            rows = np.repeat(np.arange(n), kept)
            cols = np.arange(flat.size) - np.repeat(np.cumsum(kept) - kept, kept)
            payload[rows, cols] = flat
        flags = np.zeros(n, np.uint8)
        for bit, attribute in _FLAG_ATTRIBUTES:
            flags |= np.fromiter((bool(getattr(m, attribute)) for m in messages), bool, n).astype(np.uint8) * bit
        return cls(np.fromiter((m.timestamp for m in messages), np.float64, n),
                   np.fromiter((m.arbitration_id for m in messages), np.uint32, n), flags,
                   np.fromiter((m.dlc for m in messages), np.int64, n), lengths, payload)

    def has(self, bit: np.uint8) -> np.ndarray:
        """Bool mask of the frames with flag ``bit`` set."""
        return (self.flags & bit) != 0

    def data(self, i: int) -> bytes:
        """The data bytes of frame ``i`` (the first MAX_DATA_BYTES of a longer one)."""
        return self.payload[i, : self.length[i]].tobytes()

    def messages(self) -> list:
        """The frames as ``can.Message`` (imports python-can; for the few frames that need one)."""
        import can

        return [can.Message(timestamp=float(t), arbitration_id=int(i), dlc=int(d), data=self.data(k),
                            **{a: bool(f & bit) for bit, a in _FLAG_ATTRIBUTES})
                for k, (t, i, f, d) in enumerate(zip(self.timestamp_s.tolist(), self.arbitration_id.tolist(),
                                                     self.flags.tolist(), self.dlc.tolist()))]

    def payload_rows(self, rows: np.ndarray, width: int) -> np.ndarray:
        """``payload[rows, :width]`` (``rows``: indices), C-contiguous: by ``np.take`` along the
        rows, several times faster than 2-D fancy indexing (8 to 17x for 8-byte rows)."""
        rows_payload = np.take(self.payload, rows, axis=0)
        if width < rows_payload.shape[1]:
            rows_payload = np.ascontiguousarray(rows_payload[:, :width])
        return rows_payload

    def take(self, index: np.ndarray | slice) -> FrameBlock:
        """The frames at ``index`` (a bool mask, indices or a slice), payload narrowed to their widest."""
        if not isinstance(index, slice):
            index = np.flatnonzero(index) if np.asarray(index).dtype == bool else np.asarray(index)
        length = self.length[index]
        width = min(int(length.max()), MAX_DATA_BYTES) if length.size else 0
        payload = self.payload[index, :width] if isinstance(index, slice) else self.payload_rows(index, width)
        return FrameBlock(self.timestamp_s[index], self.arbitration_id[index], self.flags[index],
                          self.dlc[index], length, payload)


def concatenate(blocks: list[FrameBlock]) -> FrameBlock:
    """One block of several, in order (payloads padded to the widest)."""
    blocks = [b for b in blocks if len(b)]
    if not blocks:
        return FrameBlock.empty()
    if len(blocks) == 1:
        return blocks[0]
    width = max(b.payload.shape[1] for b in blocks)
    payload = np.zeros((sum(len(b) for b in blocks), width), np.uint8)
    row = 0
    for b in blocks:
        payload[row: row + len(b), : b.payload.shape[1]] = b.payload
        row += len(b)
    return FrameBlock(*(np.concatenate([getattr(b, f) for b in blocks])
                        for f in ("timestamp_s", "arbitration_id", "flags", "dlc", "length")), payload)

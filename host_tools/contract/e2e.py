"""The DBC's end-to-end (E2E) integrity rule, host side.

From the comment of ``dbc/rins_gimbal.dbc`` (the firmware has its own copy of the
rule; the DBC is the only thing the two share):

- 8-byte (classic) frames: ``Crc`` (byte 0) = CRC-8/AUTOSAR over the two bytes of
  the frame ID, little-endian, then payload bytes 1..7;
- ImuFd (48 bytes, and any CAN FD frame longer than 8 bytes): ``Crc`` (bytes 0-1,
  little-endian) = CRC-16/CCITT-FALSE over the two ID bytes, then payload bytes
  2..L-1;
- ``Counter`` increments by one per frame of the same message and wraps at its
  bit width (how a receiver judges it: :class:`CounterCheck`, the AUTOSAR E2E evaluation);
- the sequence-upload checksum is CRC-16/CCITT-FALSE over the motion codes, one
  byte each, in step order.

Every CRC is computed by ``crccheck``; the vectorised :func:`batch_frame_crc` uses
tables derived from the 256-entry tables that crccheck itself computes (no CRC table is
typed in here).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from crccheck.crc import Crc8Autosar, Crc16CcittFalse, CrcBase

CLASSIC_MAX_LEN = 8
CRC_BLOCK_BYTES = 1 << 20     # payload bytes whose CRCs batch_frame_crc computes together (about a core's L2)


def _crc_class(length: int) -> type[CrcBase]:
    """The CRC of a frame of ``length`` payload bytes: CRC-8 up to 8 bytes, else CRC-16."""
    if length < 2:
        raise ValueError(f"a frame of {length} bytes has no room for Crc and Counter")
    return Crc8Autosar if length <= CLASSIC_MAX_LEN else Crc16CcittFalse


def _id_bytes(frame_id: int) -> bytes:
    if not 0 <= frame_id <= 0xFFFF:
        raise ValueError(f"frame ID 0x{frame_id:X} does not fit the two ID bytes of the E2E rule")
    return frame_id.to_bytes(2, "little")


def frame_crc(frame_id: int, data: bytes) -> int:
    """The CRC the DBC's rule gives for a frame (its stored Crc bytes are not covered).

    Parameters
    ----------
    frame_id : int
        The 11-bit frame ID (its two bytes, little-endian, start the covered data).
    data : bytes
        The whole payload: 8 bytes (CRC-8/AUTOSAR over bytes 1..7) or more (CRC-16/CCITT-FALSE
        over bytes 2..L-1).

    Returns
    -------
    int
        The CRC value.
    """
    crc = _crc_class(len(data))
    covered = _id_bytes(frame_id) + bytes(data[crc.bytewidth():])
    return crc.calc(covered)


def stored_crc(data: bytes) -> int:
    """The Crc value a frame carries.

    Parameters
    ----------
    data : bytes
        The payload.

    Returns
    -------
    int
        Byte 0, or bytes 0-1 little-endian for a frame longer than 8 bytes.
    """
    width = _crc_class(len(data)).bytewidth()
    return int.from_bytes(bytes(data[:width]), "little")


def crc_ok(frame_id: int, data: bytes) -> bool:
    """Whether a frame's stored Crc matches the rule (:func:`frame_crc`).

    Parameters
    ----------
    frame_id : int
        The frame ID.
    data : bytes
        The payload.

    Returns
    -------
    bool
        False also for a frame too short to carry a Crc and a Counter.
    """
    try:
        return stored_crc(data) == frame_crc(frame_id, data)
    except ValueError:
        return False


def seal(frame_id: int, data: bytearray) -> bytes:
    """Write the rule's CRC into a payload, in place.

    Parameters
    ----------
    frame_id : int
        The frame ID.
    data : bytearray
        The payload, Counter set; its Crc bytes (byte 0, or bytes 0-1 little-endian) are written.

    Returns
    -------
    bytes
        The sealed payload.
    """
    crc = _crc_class(len(data))
    data[: crc.bytewidth()] = frame_crc(frame_id, data).to_bytes(crc.bytewidth(), "little")
    return bytes(data)


@lru_cache(maxsize=None)
def _register_table(crc: type[CrcBase]) -> np.ndarray:
    """T[b] = the CRC register after feeding byte b into a zero register, computed by crccheck.

    For a non-reflected CRC of width w the byte-wise update is then
    ``reg = ((reg << 8) & mask) ^ T[((reg >> (w - 8)) ^ byte) & 0xFF]`` (Williams,
    "A painless guide to CRC error detection algorithms", section 10).
    """
    if crc.reflect_input() or crc.reflect_output():
        raise ValueError(f"{crc.__name__}: only non-reflected CRCs are tabled here")
    dtype = np.uint8 if crc.width() == 8 else np.uint16
    return np.array([crc.calc(bytes([b]), initvalue=0) ^ crc.xor_output() for b in range(256)], dtype=dtype)


@lru_cache(maxsize=None)
def _pair_tables(crc: type[CrcBase], length: int) -> np.ndarray:
    """P[j, v]: what the two payload bytes ``2j, 2j + 1`` (``v``, little-endian) of an
    ``length``-byte frame add (XOR) to its CRC register, shape (length // 2, 65536).

    The register update ``reg' = advance(reg) ^ T[b]`` (``advance``: one zero byte in) is
    linear, so the register after all the covered bytes is ``advance^m(start) ^ XOR_k
    G_k[b_k]``, with ``G_k[b] = advance^(length - 1 - k)(T[b])`` the part of byte ``b`` at
    position ``k`` (zero for the stored Crc bytes); ``P`` pairs the ``G_k``. ``T`` is
    ``_register_table``'s, computed by crccheck.
    """
    table = _register_table(crc)
    shift, mask = crc.width() - 8, (1 << crc.width()) - 1
    part = np.zeros((length + length % 2, 256), table.dtype)
    reg = table.astype(np.uint32)
    for k in range(length - 1, crc.bytewidth() - 1, -1):
        part[k] = reg
        reg = ((reg << 8) & mask) ^ table[(reg >> shift) & 0xFF]
    low, high = part[0::2], part[1::2]   # P[j, high << 8 | low] = G_2j[low] ^ G_2j+1[high]
    return (high[:, :, None] ^ low[:, None, :]).reshape(len(low), 1 << 16)


def batch_frame_crc(frame_id: int, payloads: np.ndarray) -> np.ndarray:
    """:func:`frame_crc` of every row of an array of payloads, vectorised over rows.

    The CRC is affine in the payload bytes (``_pair_tables``): the CRC of the frame with
    zero bytes, XOR one table look-up per two bytes.

    Parameters
    ----------
    frame_id : int
        The frame ID of every row.
    payloads : ndarray of uint8, shape (n, L)
        One payload per row.

    Returns
    -------
    ndarray, shape (n,)
        uint8 for classic frames (L <= 8), uint16 for FD frames.
    """
    payloads = np.asarray(payloads, dtype=np.uint8)
    if payloads.ndim != 2:
        raise ValueError("payloads must be an (n, L) array")
    n, length = payloads.shape
    crc = _crc_class(length)
    tables = _pair_tables(crc, length)
    out = np.full(n, _zero_frame_crc(frame_id, length), tables.dtype)
    if n == 0:
        return out
    if length % 2:   # an odd length: a zero byte after the last one adds nothing (its table is zero)
        payloads = np.concatenate([payloads, np.zeros((n, 1), np.uint8)], axis=1)
    pairs = np.ascontiguousarray(payloads).view("<u2")   # (n, pairs): bytes 2j | 2j + 1 << 8
    rows = max(1, CRC_BLOCK_BYTES // length)
    index, looked = np.empty(min(n, rows), np.intp), np.empty(min(n, rows), tables.dtype)
    for start in range(0, n, rows):   # a block of rows at a time, its bytes in cache across the look-ups
        block, crcs = pairs[start: start + rows], out[start: start + rows]
        block_index, block_looked = index[: len(block)], looked[: len(block)]
        for j in range(crc.bytewidth() // 2, tables.shape[0]):   # (CRC-16: pair 0 is the stored Crc)
            np.copyto(block_index, block[:, j])
            crcs ^= np.take(tables[j], block_index, out=block_looked, mode="clip")   # (in range: no copy of out)
    return out


@lru_cache(maxsize=None)
def _zero_frame_crc(frame_id: int, length: int) -> int:
    """:func:`frame_crc` of a ``length``-byte frame of zero bytes (``batch_frame_crc``'s start)."""
    return frame_crc(frame_id, bytes(length))


def batch_stored_crc(payloads: np.ndarray) -> np.ndarray:
    """:func:`stored_crc` of every row of an ``(n, L)`` uint8 array (uint8 or uint16, shape (n,))."""
    payloads = np.asarray(payloads, dtype=np.uint8)
    if _crc_class(payloads.shape[1]).bytewidth() == 1:
        return payloads[:, 0].copy()
    return payloads[:, 0].astype(np.uint16) | (payloads[:, 1].astype(np.uint16) << 8)


def batch_crc_ok(frame_id: int, payloads: np.ndarray) -> np.ndarray:
    """:func:`crc_ok` of every row of an ``(n, L)`` uint8 array of payloads (bool, shape (n,))."""
    return batch_stored_crc(payloads) == batch_frame_crc(frame_id, payloads)


@dataclass(frozen=True)
class CounterCheck:
    """The counter-continuity verdict of one message's intact frames, in order (AUTOSAR E2E).

    The one rule of the host (``decode`` and ``inspect`` both use it; docs/decoding.md):
    only frames of the right length whose Crc passes take part, each compared with the
    last *intact* frame before it (a corrupt frame has no trustworthy Counter, so it keeps
    no slot: the AUTOSAR E2E receiver's "WRONGCRC" leaves its reference counter alone).
    With ``delta`` = (Counter - previous Counter) mod 2^bits:

    - 1: in sequence ("OK");
    - 0: the same frame again ("REPEATED", a stale repetition);
    - 2 .. 2^bits / 2: ``delta - 1`` frames missing before it, corrupt ones among them
      ("OKSOMELOST");
    - any other: out of sequence ("WRONGSEQUENCE"), no count of missing frames.

    Every delta but 1 is a counter error. The first frame of a stream (no ``previous``)
    is taken as in sequence.

    Attributes
    ----------
    delta : ndarray of int64
        (Counter - previous Counter) mod ``modulus`` per frame.
    modulus : int
        2^bits of the Counter signal.
    """

    delta: np.ndarray
    modulus: int

    @property
    def errors(self) -> np.ndarray:
        """Bool mask: a Counter that is not the previous one + 1."""
        return self.delta != 1

    @property
    def repeated(self) -> np.ndarray:
        """Bool mask: the previous Counter again."""
        return self.delta == 0

    @property
    def missing(self) -> np.ndarray:
        """Frames missing just before each frame (0 unless 2 <= delta <= modulus / 2)."""
        jump = (self.delta >= 2) & (self.delta <= self.modulus // 2)
        return np.where(jump, self.delta - 1, 0)


def out_of_order(names_frames_errors) -> list[str]:
    """The messages whose Counter breaks its sequence in more than half of at least 10 frames:
    the frames are out of order (a reversed, shuffled or merged log; python-can's candump
    writer even flattens the timestamps of a reversed one), or not this device's."""
    return [name for name, frames, errors in names_frames_errors if frames >= 10 and errors > frames / 2]


def check_counters(counters: np.ndarray, modulus: int, previous: int | None = None) -> CounterCheck:
    """Apply the counter rule (:class:`CounterCheck`) to the Counters of consecutive intact frames.

    Parameters
    ----------
    counters : array_like of int
        The Counter of each intact frame of one message, in arrival order.
    modulus : int
        2^bits of the Counter signal.
    previous : int, optional
        Counter of the last intact frame before ``counters[0]`` (the previous chunk's);
        without it the first frame is in sequence.
    """
    counters = np.asarray(counters, dtype=np.int64)
    delta = np.empty_like(counters)
    if counters.size:
        np.subtract(counters[1:], counters[:-1], out=delta[1:])
        delta[0] = 1 if previous is None else counters[0] - previous
    return CounterCheck(counter_mod(delta, modulus, in_place=True), modulus)


def counter_mod(values: np.ndarray, modulus: int, in_place: bool = False) -> np.ndarray:
    """``np.mod(values, modulus)`` of integers (in ``values`` itself with ``in_place``); a bit mask
    when ``modulus`` is a power of two (every Counter's), the same values ten times faster."""
    target = values if in_place else None
    if modulus & (modulus - 1) == 0:
        return np.bitwise_and(values, modulus - 1, out=target)
    return np.mod(values, modulus, out=target)


def upload_checksum(motion_codes: Sequence[int]) -> int:
    """SeqUploadCommit.Checksum of a sequence.

    Parameters
    ----------
    motion_codes : sequence of int
        The motion codes (0..15), in step order.

    Returns
    -------
    int
        CRC-16/CCITT-FALSE over the codes, one byte each.
    """
    return Crc16CcittFalse.calc(bytes(motion_codes))

"""candump -L logs (``.log``) read into :class:`~host_tools.canbus.frames.FrameBlock` arrays, fast.

A line, as python-can's ``CanutilsLogWriter`` writes it and ``CanutilsLogReader``
(python-can 4.6, ``can/io/canutils.py``) reads it::

    (1797268352.368925) vcan0 010#8D00100100820100 R
    (TIMESTAMP) CHANNEL ID#DATA [R|T]           ID: 3 hex digits, or 8 for a 29-bit ID
                        ID##F DATA              CAN FD; F one digit: 1 BRS, 2 ESI
                        ID#R[DLC]               remote frame (no data)
                        20000080#               error frame (CAN_ERR_FLAG | CAN_ERR_BUSERROR)

The file is read in blocks of ``BLOCK_BYTES``, cut after the last newline, and every
line of the usual shape above (printable ASCII, single spaces, a timestamp of plain
digits with at most 15 significant digits, 3- or 8-digit hex ID, an even number of hex
data digits) is parsed by numpy for the whole block at once. The timestamp is the
integer of its digits divided by a power of ten: both are exact in binary64, so the
quotient is correctly rounded, as ``float()`` is. Every other line (any other shape,
CR line ends, non-ASCII bytes, odd values) is handed to python-can's own
``CanutilsLogReader``, so such lines read exactly as python-can reads them; a line it
rejects is skipped and recorded in ``damaged`` (issue 16: one bad line no longer ends
the log). Blank lines are skipped, as python-can skips them.

A last line without its newline (a recorder killed, a file truncated) is never
yielded: after every frame before it, :class:`~host_tools.canbus.frames.LogReadError`
says so.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from host_tools.canbus.follow import Follow
from host_tools.canbus.frames import BRS, ERROR, ESI, EXTENDED, FD, REMOTE, RX, Damage, FrameBlock, LogReadError, concatenate

BLOCK_BYTES = 8 << 20
MAX_DIGITS = 15             # significant digits: their integer is exact in binary64 (< 2**53)
MAX_DATA_CHARS = 128        # 64 data bytes
PAD = 256                   # zero bytes after a block, so that a line's row never runs past the end
MAX_GROUPS = 64             # line layouts parsed per block (python-can reads the lines of any others)
CAN_ERR_FLAG, CAN_ERR_BUSERROR = 0x20000000, 0x00000080

_HEX = np.full(256, 255, np.uint8)
_HEX[np.frombuffer(b"0123456789", np.uint8)] = np.arange(10)
_HEX[np.frombuffer(b"ABCDEF", np.uint8)] = np.arange(10, 16)
_HEX[np.frombuffer(b"abcdef", np.uint8)] = np.arange(10, 16)
_POW10 = 10.0 ** np.arange(23)       # exact powers of ten (up to 1e22)
# two ASCII characters read as one little-endian uint16 -> their value (hex: 0..255, decimal:
# 0..99), or _BAD when either is not a digit
_BAD = 0xFFFF
_first, _second = np.arange(65536) & 0xFF, np.arange(65536) >> 8
_HEX2 = np.where((_HEX[_first] < 16) & (_HEX[_second] < 16),
                 _HEX[_first].astype(np.uint16) * 16 + _HEX[_second], _BAD).astype(np.uint16)
_DEC = (np.arange(256) - ord("0")).astype(np.int64)
_DEC2 = np.where((_DEC[_first] >= 0) & (_DEC[_first] <= 9) & (_DEC[_second] >= 0) & (_DEC[_second] <= 9),
                 _DEC[_first] * 10 + _DEC[_second], _BAD).astype(np.uint16)
del _first, _second
_SPACE, _HASH, _OPEN, _CLOSE, _DOT, _NL = (ord(c) for c in " #().\n")


class CandumpBlocks:
    """Iterate a candump .log file as FrameBlocks (see the module docstring).

    ``follow``: wait for a file still being written; ``damaged``: the lines skipped,
    filled while iterating; ``frames``: frames yielded so far.
    """

    def __init__(self, path: str | Path, follow: Follow | None = None, block_bytes: int = BLOCK_BYTES):
        self.path = Path(path)
        self.follow = follow
        self.block_bytes = block_bytes
        self.damaged: list[Damage] = []
        self.frames = 0
        self.last_time_s: float | None = None

    def __iter__(self) -> Iterator[FrameBlock]:
        # one buffer for the whole file, reused (a fresh 8 MiB array per block costs more than
        # parsing it): the carried part of a line, the block read after it, PAD zero bytes
        buf = bytearray(self.block_bytes + PAD)
        have = 0            # bytes carried at the start of buf
        offset = 0          # file offset of buf[0]
        with self.path.open("rb") as f:
            while True:
                if have + self.block_bytes + PAD > len(buf):   # a line longer than a block
                    buf.extend(bytes(len(buf)))
                n = f.readinto(memoryview(buf)[have: have + self.block_bytes])
                if not n:
                    if self.follow and self.follow.wait():
                        continue
                    break
                if self.follow:
                    self.follow.grew()
                total = have + n
                buf[total: total + PAD] = bytes(PAD)
                cut = buf.rfind(b"\n", 0, total) + 1
                if cut:
                    block = self._lines(buf, cut, offset)
                    if len(block):
                        self.frames += len(block)
                        self.last_time_s = float(block.timestamp_s[-1])
                        yield block
                buf[: total - cut] = buf[cut: total]
                have, offset = total - cut, offset + cut
        if have:
            raise LogReadError(self.frames, self.last_time_s,
                               "last line cut short (recorder killed or file truncated)")

    def _lines(self, buf: bytearray, size: int, offset: int) -> FrameBlock:
        """The frames of ``buf[:size]`` (whole lines, each ending in a newline; PAD zero bytes
        follow), in order."""
        padded = np.frombuffer(buf, np.uint8, count=size + PAD)
        arr = padded[:size]
        odd = np.flatnonzero(np.subtract(arr, 0x20, dtype=np.uint8) > 0x5E)   # outside ' '..'~', newlines too
        newline = arr[odd] == _NL
        ends = odd[newline]
        starts = np.concatenate([[0], ends[:-1] + 1])
        clean = np.ones(ends.size, bool)
        if not newline.all():   # the line of each other odd byte: the newlines before it
            clean[np.cumsum(newline)[~newline]] = False
        parsed, ok = _parse(arr, padded, starts, ends, clean)
        odd = np.flatnonzero(~ok & (ends > starts))
        if odd.size == 0:
            return parsed
        pieces, order = [parsed], [np.flatnonzero(ok)]
        for i in odd.tolist():
            messages = self._python_can(bytes(buf[starts[i]: ends[i] + 1]), offset + int(starts[i]))
            if messages:
                pieces.append(FrameBlock.from_messages(messages))
                order.append(np.full(len(messages), i))
        block = concatenate(pieces)
        return block.take(np.argsort(np.concatenate(order), kind="stable"))

    def _python_can(self, line: bytes, offset: int) -> list:
        """The frames python-can's CanutilsLogReader reads from one line (recorded as damage if none)."""
        from can.io.canutils import CanutilsLogReader

        try:
            text = line.decode("utf-8")
            return list(CanutilsLogReader(io.StringIO(text, newline=None)))
        except Exception as exc:  # noqa: BLE001 - whatever python-can's parser raises marks a damaged line
            reason = f"{type(exc).__name__}: {str(exc).splitlines()[0]}" if str(exc) else type(exc).__name__
            self.damaged.append(Damage(offset, self.frames, "line", f"line at byte {offset}: {reason}"))
            return []


def _parse(arr: np.ndarray, padded: np.ndarray, starts: np.ndarray, ends: np.ndarray,
           ok: np.ndarray) -> tuple[FrameBlock, np.ndarray]:
    """The lines of the usual shape among those marked ``ok`` (printable ASCII), parsed:
    (their frames, bool mask of the lines parsed); ``padded``: ``arr`` and PAD bytes after it.

    Lines are grouped by their layout (length, where the spaces and the '#' are, FD,
    remote): within a group every field is at one column, so each is read for the whole
    group with fixed slices of an (n, line length) array.
    """
    n_lines = starts.size
    spaces = np.flatnonzero(arr == _SPACE)
    if spaces.size == 0:
        return FrameBlock.empty(), np.zeros(n_lines, bool)
    spaces_before_end = np.searchsorted(spaces, ends)
    first_space = np.concatenate([[0], spaces_before_end[:-1]])   # no space sits on a newline
    count = spaces_before_end - first_space
    first_space = np.minimum(first_space, spaces.size - 3 if spaces.size >= 3 else 0)
    p1, p2 = spaces[first_space], spaces[np.minimum(first_space + 1, spaces.size - 1)]
    p3 = np.where(count == 3, spaces[np.minimum(first_space + 2, spaces.size - 1)], ends)
    # the first '#' ends the ID: 3 or 8 characters (checked to be hex digits by _parse_group)
    h = np.where(padded[p2 + 4] == _HASH, p2 + 4, np.where(padded[p2 + 9] == _HASH, p2 + 9, p3))
    id_len = h - p2 - 1
    ok &= (((count == 2) | (count == 3)) & (p1 > starts) & (p2 > p1 + 1) & (p3 > p2 + 1) & (h < p3)
           & ((id_len == 3) | (id_len == 8)) & (ends - starts < 256) & ((count == 2) | (ends == p3 + 2)))
    is_fd = padded[h + 1] == _HASH
    data_start = np.where(is_fd, h + 3, h + 1)
    ok &= ~is_fd | (data_start <= p3)
    first_data = padded[data_start]
    remote = (data_start < p3) & ((first_data == ord("R")) | (first_data == ord("r")))
    key = (((ends - starts) << 34) | ((p1 - starts) << 26) | ((p2 - starts) << 18) | ((h - starts) << 10)
           | ((p3 - starts) << 2) | (is_fd << 1) | remote)
    fields = [np.zeros(n_lines, np.float64), np.zeros(n_lines, np.uint32), np.zeros(n_lines, np.uint8),
              np.zeros(n_lines, np.int64), np.zeros(n_lines, np.int64)]
    n_bytes = np.where(ok & ~remote, (p3 - data_start) // 2, 0)
    payload = np.zeros((n_lines, int(n_bytes.max()) if n_lines else 0), np.uint8)
    todo = np.flatnonzero(ok)
    groups = 0
    while todo.size and groups < MAX_GROUPS:
        k = key[todo[0]]
        same = key[todo] == k
        rows, todo = todo[same], todo[~same]
        s = int(starts[rows[0]])
        good, values, data = _parse_group(padded, starts[rows], int(ends[rows[0]]) - s, int(p1[rows[0]]) - s,
                                          int(p2[rows[0]]) - s, int(h[rows[0]]) - s, int(p3[rows[0]]) - s,
                                          bool(is_fd[rows[0]]), bool(remote[rows[0]]))
        ok[rows] = good
        for column, value in zip(fields, values):
            column[rows] = value
        payload[rows, : data.shape[1]] = data
        groups += 1
    ok[todo] = False   # a file of too many layouts: python-can reads the rest of this block
    keep = np.flatnonzero(ok)
    length = fields[4][keep]
    return FrameBlock(fields[0][keep], fields[1][keep], fields[2][keep], fields[3][keep], length,
                      payload[keep, : int(length.max()) if keep.size else 0]), ok


def _pairs(chars: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Rows of an even number of ASCII characters, two at a time through ``table``: (n, k/2) uint16."""
    if chars.shape[1] == 0:
        return np.zeros((len(chars), 0), np.uint16)
    if chars.strides[1] != 1:
        chars = np.ascontiguousarray(chars)
    return table[chars.view("<u2")]


def _decimal(digits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the integers written by rows of ASCII digits, bool mask of the rows that are all digits)."""
    value = np.zeros(len(digits), np.int64)
    valid = np.ones(len(digits), bool)
    if digits.shape[1] % 2:
        value = _DEC[digits[:, 0]]
        valid = (value >= 0) & (value <= 9)
        digits = digits[:, 1:]
    pairs = _pairs(digits, _DEC2)
    valid &= (pairs != _BAD).all(axis=1)
    for column in pairs.T:
        value = value * 100 + column
    return value, valid


def _parse_group(padded, starts, length, a1, a2, ah, a3, is_fd, remote):
    """Lines of one layout (columns of the spaces a1..a3 and the '#' ah, line length):
    (bool mask of those parsed, (timestamp, ID, flags, dlc, data length), data bytes)."""
    if starts.size > 1 and (np.diff(starts) == length + 1).all():   # consecutive lines: a view, no copy
        rows = np.lib.stride_tricks.as_strided(padded[int(starts[0]):], (starts.size, length), (length + 1, 1))
    else:
        rows = np.lib.stride_tricks.sliding_window_view(padded, length)[starts]
    good = (rows[:, 0] == _OPEN) & (rows[:, a1 - 1] == _CLOSE)
    # timestamp: digits, at most one dot (at the first line's column)
    stamp = rows[:, 1: a1 - 1]
    dots = np.flatnonzero(stamp[0] == _DOT)
    dot = int(dots[0]) if dots.size else None
    whole, fraction = (stamp, stamp[:, :0]) if dot is None else (stamp[:, :dot], stamp[:, dot + 1:])
    if dot is not None:
        good &= stamp[:, dot] == _DOT
    if not 1 <= whole.shape[1] + fraction.shape[1] <= MAX_DIGITS:
        good[:] = False
        whole, fraction = whole[:, :1], fraction[:, :0]
    (whole_value, whole_ok), (fraction_value, fraction_ok) = _decimal(whole), _decimal(fraction)
    good &= whole_ok & fraction_ok
    timestamp = (whole_value * 10 ** fraction.shape[1] + fraction_value).astype(np.float64) / _POW10[fraction.shape[1]]
    # ID: 3 or 8 hex digits
    if ah - a2 - 1 == 3:
        high = _HEX[rows[:, a2 + 1]].astype(np.int64)
        low = _pairs(rows[:, a2 + 2: ah], _HEX2)[:, 0].astype(np.int64)
        good &= (high < 16) & (low != _BAD)
        can_id = high << 8 | low
    else:
        pairs = _pairs(rows[:, a2 + 1: ah], _HEX2).astype(np.int64)
        good &= (pairs != _BAD).all(axis=1)
        can_id = pairs[:, 0] << 24 | pairs[:, 1] << 16 | pairs[:, 2] << 8 | pairs[:, 3]
    extended = ah - a2 - 1 == 8
    error = extended & ((can_id & CAN_ERR_FLAG) != 0) & ((can_id & CAN_ERR_BUSERROR) != 0)
    flags = np.full(len(rows), (EXTENDED if extended else 0), np.uint8)
    if is_fd:
        fd_flags = rows[:, ah + 2].astype(np.int64) - ord("0")
        good &= (fd_flags >= 0) & (fd_flags <= 9)
        flags |= FD | np.where(fd_flags & 1, BRS, 0).astype(np.uint8) | np.where(fd_flags & 2, ESI, 0).astype(np.uint8)
    first = ah + (3 if is_fd else 1)
    if remote:   # "R" then at most 3 decimal digits: the DLC
        dlc_chars = rows[:, first + 1: a3].astype(np.int64) - ord("0")
        good &= ((dlc_chars >= 0) & (dlc_chars <= 9)).all(axis=1) & (a3 - first - 1 <= 3)
        dlc = dlc_chars @ (10 ** np.arange(dlc_chars.shape[1] - 1, -1, -1, dtype=np.int64))
        flags |= REMOTE
        data = np.zeros((len(rows), 0), np.uint8)
    else:
        if (a3 - first) % 2 or a3 - first > MAX_DATA_CHARS:
            good[:] = False
            data = np.zeros((len(rows), 0), np.uint8)
        else:
            pairs = _pairs(rows[:, first: a3], _HEX2)
            good &= (pairs != _BAD).all(axis=1)
            data = pairs.astype(np.uint8)
        dlc = np.full(len(rows), data.shape[1], np.int64)
    if a3 < length:   # the direction letter
        letter = rows[:, a3 + 1]
        good &= np.isin(letter, np.frombuffer(b"RrTt", np.uint8))
        flags |= np.where((letter == ord("R")) | (letter == ord("r")), RX, 0).astype(np.uint8)
    else:
        flags |= RX
    n_data = np.full(len(rows), data.shape[1], np.int64)
    # an error frame is python-can's Message(timestamp, is_error_frame=True): every other field a default
    if error.any():
        flags = np.where(error, ERROR | EXTENDED | RX, flags).astype(np.uint8)
        can_id, dlc, n_data = np.where(error, 0, can_id), np.where(error, 0, dlc), np.where(error, 0, n_data)
        data = np.where(error[:, None], 0, data).astype(np.uint8)
    return good, (timestamp, (can_id & 0x1FFFFFFF).astype(np.uint32), flags, dlc, n_data), data

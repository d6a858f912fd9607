"""candump -L logs (``.log``) read into :class:`~host_tools.canbus.frames.FrameBlock` arrays, fast.

A line, as python-can's ``CanutilsLogWriter`` writes it and ``CanutilsLogReader``
(python-can 4.6, ``can/io/canutils.py``) reads it::

    (1797268352.368925) vcan0 010#8D00100100820100 R
    (TIMESTAMP) CHANNEL ID#DATA [R|T]           ID: 3 hex digits, or 8 for a 29-bit ID
                        ID##F DATA              CAN FD; F one digit: 1 BRS, 2 ESI
                        ID#R[DLC]               remote frame (no data)
                        20000080#               error frame (CAN_ERR_FLAG | CAN_ERR_BUSERROR)

The file is read in blocks of ``BLOCK_BYTES``, cut after the last newline. The lines of
a block are grouped by length; in a group, the first line gives a layout (where the
spaces, the '#', the timestamp's dot are), and every line that has the same constant
columns ('(', ')', spaces, channel, '#', '##', direction, the leading digits of the
whole seconds: all but the last two) and valid digits in the others is parsed at once,
with fixed columns of an (n, length) byte array: hex and decimal digits two at a time
through 65536-entry tables, the timestamp as the integer of its digits divided by a
power of ten (both exact in binary64 when the integer is below 2**53, so the quotient is
correctly rounded, as ``float()`` is). Then the next layout of the group. A recording's
lines have a handful of lengths, and one layout each, so a block is a few groups of
whole array operations and no Python work per line. CR LF ends a line as LF does
(python-can reads text with universal newlines).

Every other line (any other shape, a stray CR, non-ASCII bytes, timestamps of more than
18 digits or beyond 2**53 as an integer, lines longer than ``MAX_LINE``) is handed to
python-can's own ``CanutilsLogReader``, so such lines read exactly as python-can reads
them; a line it rejects is skipped and recorded in ``damaged`` (issue 16: one bad line
no longer ends the log). Blank lines are skipped, as python-can skips them.

A last line without its newline (a recorder killed, a file truncated) is never
yielded: after every frame before it, :class:`~host_tools.canbus.frames.LogReadError`
says so.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from host_tools.canbus.follow import Follow, shrunk
from host_tools.canbus.frames import BRS, ERROR, ESI, EXTENDED, FD, REMOTE, RX, Damage, FrameBlock, LogReadError, concatenate
from host_tools.canbus.prefetch import prefetch
from host_tools.canbus.raw_bytes import byte_rows

BLOCK_BYTES = 1 << 20       # (1 MiB: its arrays stay in the caches; 8 MiB took 1.4x as long)
JOINED_FRAMES = 200_000     # blocks joined into one, up to this many frames (the decoder's chunk: it takes one
                            # as it comes, where it would join smaller ones on its own thread, the decoder's)
JOINED_QUEUE = 2            # joined blocks parsed ahead of the caller
MIN_LINE, MAX_LINE = 10, 255    # line lengths parsed here ("(0) c 123#" is the shortest); others: python-can's
MAX_DIGITS = 18             # timestamp digits: their integer fits int64 (and is exact in binary64 below 2**53)
EXACT = 2**53
MAX_DATA_CHARS = 128        # 64 data bytes
PAD = 256                   # zero bytes after a block, so that a line's row never runs past the end
MAX_LAYOUTS = 256           # line layouts tried per block (python-can reads the lines of any others)
CAN_ERR_FLAG, CAN_ERR_BUSERROR = 0x20000000, 0x00000080

# ASCII characters -> their value, or a value with a high byte (0xFF00) when not a digit: one
# character (_HEX1, _DEC1), or two read as one little-endian uint16 (_HEX2: 0..255, _DEC2: 0..99)
_BAD = 0xFF00
_HIGH_BYTES = {2: 0xFF00, 4: 0xFF00FF00, 8: 0xFF00FF00FF00FF00}   # the high bytes of 1, 2, 4 uint16 in a word
_HEX1 = np.full(256, _BAD, np.uint16)
_HEX1[np.frombuffer(b"0123456789ABCDEFabcdef", np.uint8)] = [*range(16), *range(10, 16)]
_DEC1 = np.full(256, _BAD, np.uint16)
_DEC1[np.frombuffer(b"0123456789", np.uint8)] = range(10)
_first, _second = np.arange(65536) & 0xFF, np.arange(65536) >> 8
_HEX2 = np.where((_HEX1[_first] < 16) & (_HEX1[_second] < 16), _HEX1[_first] * 16 + _HEX1[_second], _BAD
                 ).astype(np.uint16)
_DEC2 = np.where((_DEC1[_first] < 10) & (_DEC1[_second] < 10), _DEC1[_first] * 10 + _DEC1[_second], _BAD
                 ).astype(np.uint16)
del _first, _second
_POW10 = 10.0 ** np.arange(MAX_DIGITS + 1)       # exact powers of ten
_HASH, _OPEN, _CLOSE, _NL, _CR = (ord(c) for c in "#()\n\r")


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
        # parsed and joined on a thread of its own, ahead of the caller (the decoder): numpy
        # releases the GIL, so on two cores the two overlap
        return prefetch(self._joined(self._blocks()), JOINED_QUEUE)

    @staticmethod
    def _joined(blocks: Iterator[FrameBlock | None]) -> Iterator[FrameBlock]:
        """The blocks of ``blocks`` joined: the first alone, each next join up to twice the
        frames of the one before and never past ``JOINED_FRAMES`` (unless one block is larger);
        a None (no more data for now, a followed log) hands over what is joined so far, and so
        does an exception, raised after it (a cut last line: every frame before it is yielded).
        (Measured on a 10-minute .log, 1 MiB blocks of about 25,000 frames, 8 rounds in turns:
        the decode's warm median 0.180 s, against 0.203 s with the decoder joining them and its
        memory not kept; a prototype of the join alone, 0.179 against 0.201 s.)"""
        pending: list[FrameBlock] = []
        frames, target = 0, 0
        try:
            for block in blocks:
                if block is not None:
                    pending.append(block)
                    frames += len(block)
                    if frames < target and frames + len(block) <= JOINED_FRAMES:   # (the next, if as large, fits)
                        continue
                if pending:
                    yield concatenate(pending)
                    target = min(2 * frames, JOINED_FRAMES)
                    pending, frames = [], 0
        except Exception:
            if pending:
                yield concatenate(pending)
            raise
        if pending:
            yield concatenate(pending)

    def _blocks(self) -> Iterator[FrameBlock | None]:
        """The frames of the file, block by block; a None where a followed log has no more
        data for now (before waiting for it)."""
        # one buffer for the whole file, reused (a fresh array per block costs more than
        # parsing it): the carried part of a line, the block read after it, PAD zero bytes
        buf = bytearray(self.block_bytes + PAD)
        have = 0            # bytes carried at the start of buf
        offset = 0          # file offset of buf[0]
        with self.path.open("rb") as f:
            while True:
                if have > len(buf) // 2 - PAD:    # a line longer than half the buffer
                    buf.extend(bytes(len(buf)))
                n = f.readinto(memoryview(buf)[have: len(buf) - PAD])
                if not n:
                    if self.follow:
                        problem = shrunk(f)
                        if problem:
                            raise LogReadError(self.frames, self.last_time_s, problem)
                        yield None
                        if self.follow.wait():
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
        newlines = np.flatnonzero(padded[:size] == _NL)
        starts = np.empty_like(newlines)
        starts[:1] = 0
        starts[1:] = newlines[:-1] + 1
        # "\r\n" is one line end in python-can's text mode (universal newlines)
        ends = newlines - ((padded[newlines - 1] == _CR) & (newlines > starts))
        parsed, ok = _parse(padded, starts, ends - starts)
        odd = np.flatnonzero(~ok & (ends > starts))
        if odd.size == 0:
            return parsed
        pieces, order = [parsed], [np.flatnonzero(ok)]
        for i in odd.tolist():
            messages = self._python_can(bytes(buf[starts[i]: newlines[i] + 1]), offset + int(starts[i]))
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


class _Layout(NamedTuple):
    """Where the fields of one line shape are: columns of the first, second and third
    space (``a3`` = the line length when there is no direction letter), of the '#' after
    the ID and of the timestamp's '.' (-1: none); CAN FD ('##F'); remote ('R' data)."""

    length: int
    a1: int
    a2: int
    ah: int
    a3: int
    dot: int
    fd: bool
    remote: bool

    @property
    def data(self) -> int:
        """Column of the first data character (after '#', or '##F')."""
        return self.ah + (3 if self.fd else 1)


def _layout(line: bytes) -> _Layout | None:
    """The layout of one line (no newline), or None when it is not of the usual shape
    (python-can's parser reads such a line)."""
    n = len(line)
    a1 = line.find(b" ")
    a2 = line.find(b" ", a1 + 1)
    if a1 < 3 or a2 < a1 + 2 or line[0] != _OPEN or line[a1 - 1] != _CLOSE:
        return None
    if not all(0x21 <= c <= 0x7E for c in line[a1 + 1: a2]):   # the channel: printable, no blank
        return None
    a3 = line.find(b" ", a2 + 1)
    if a3 < 0:
        a3 = n
    elif a3 != n - 2 or line[-1] not in b"RrTt":   # " R" / " T" ends the line; anything else: python-can's
        return None
    ah = line.find(b"#", a2 + 1, a3)
    if ah - a2 - 1 not in (3, 8):
        return None
    fd = ah + 1 < a3 and line[ah + 1] == _HASH
    first = ah + (3 if fd else 1)
    if first > a3:
        return None
    remote = first < a3 and line[first] in b"Rr"
    if (a3 - first - 1 > 3) if remote else ((a3 - first) % 2 or a3 - first > MAX_DATA_CHARS):
        return None
    dot = line.find(b".", 1, a1 - 1)
    whole, fraction = (a1 - 2, 0) if dot < 0 else (dot - 1, a1 - 2 - dot)
    if not 1 <= whole + fraction <= MAX_DIGITS:
        return None
    return _Layout(n, a1, a2, ah, a3, dot, fd, remote)


def _parse(padded: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> tuple[FrameBlock, np.ndarray]:
    """The lines of the usual shape (``lengths`` without the line end), parsed: (their
    frames in line order, bool mask of the lines parsed); ``padded``: the block and PAD
    bytes after it.

    Lines are grouped by length; within a group, the first line not yet parsed gives a
    layout, and every line of the group that has it (the same constant columns, valid
    digits in the others) is parsed at once with fixed slices of an (n, length) array;
    then the next layout, until the group is done or ``MAX_LAYOUTS`` were tried.
    """
    n = starts.size
    ok = np.zeros(n, bool)
    key = np.where((lengths >= MIN_LINE) & (lengths <= MAX_LINE), lengths, 0).astype(np.uint16)
    if n and (key == key[0]).all():       # one length (the usual block): no sort
        groups = [np.arange(n)] if key[0] else []
    else:
        order = np.argsort(key, kind="stable")
        groups = [g for g in np.split(order, np.flatnonzero(np.diff(key[order])) + 1) if g.size and key[g[0]]]
    pieces: list[tuple[np.ndarray, tuple]] = []
    tried = 0
    for lines in groups:
        length = int(lengths[lines[0]])
        rows = _rows(padded, starts, lines, length + 8)   # 8 more: whole 8-byte words for _same_columns
        todo = np.arange(lines.size)
        while todo.size and tried < MAX_LAYOUTS:
            tried += 1
            sub = rows if todo.size == lines.size else np.take(rows, todo, axis=0)
            layout = _layout(sub[0, :length].tobytes())
            mask, fields = _parse_group(sub, layout) if layout else (None, None)
            if mask is not None and mask.any():
                where = lines[todo] if mask.all() else lines[todo[mask]]
                pieces.append((where, fields if mask.all() else tuple(np.compress(mask, f, axis=0) for f in fields)))
                ok[where] = True
                rest = ~mask
            else:
                rest = np.ones(todo.size, bool)
            rest[0] = False        # the line that gave the layout: parsed, or python-can's
            todo = todo[rest]
    return _assemble(pieces, ok), ok


def _rows(padded: np.ndarray, starts: np.ndarray, lines: np.ndarray, width: int) -> np.ndarray:
    """(len(lines), width) bytes from each line's start: a view when the lines follow each
    other evenly (the usual block), else a copy."""
    first, count = int(starts[lines[0]]), lines.size
    step = int(starts[lines[1]]) - first if count > 1 else width
    if count == 1 or (lines[-1] - lines[0] == count - 1 and int(starts[lines[-1]]) - first == (count - 1) * step):
        return np.lib.stride_tricks.as_strided(padded[first:], (count, width), (step, 1), writeable=False)
    return byte_rows(padded, starts[lines], width)


def _assemble(pieces: list[tuple[np.ndarray, tuple]], ok: np.ndarray) -> FrameBlock:
    """One FrameBlock, in line order, of the pieces (line indices, fields) _parse_group gave."""
    if not pieces:
        return FrameBlock.empty()
    if len(pieces) == 1 and pieces[0][0].size == ok.size:   # every line, in order
        timestamp, can_id, flags, dlc, length, data = pieces[0][1]
        return FrameBlock(timestamp, can_id, flags, dlc, length, data[:, : int(length.max())])
    # the pieces one after the other, then every row moved to its line's place by one gather
    # (numpy gathers rows of a 2-D array with take far faster than it scatters them by index)
    at = np.cumsum(ok) - 1
    total = int(at[-1]) + 1
    width = max(int(fields[4].max()) for _, fields in pieces)
    source = np.empty(total, np.int64)
    data = np.zeros((total, width), np.uint8)
    offset = 0
    for lines, fields in pieces:
        source[at[lines]] = np.arange(offset, offset + lines.size)
        data[offset: offset + lines.size, : min(width, fields[5].shape[1])] = fields[5][:, :width]
        offset += lines.size
    columns = [np.concatenate([fields[k] for _, fields in pieces]) for k in range(5)]
    if (np.diff(source) == 1).all():     # the pieces were stretches of lines, in order
        return FrameBlock(*columns, data)
    return FrameBlock(*(np.take(c, source) for c in columns), np.take(data, source, axis=0))


def _same_columns(rows: np.ndarray, template: bytes, columns: list[int]) -> np.ndarray:
    """Bool mask of the rows whose bytes at ``columns`` are those of ``template``, compared
    8 bytes at a time (``rows``: at least 8 columns past the last one)."""
    words = rows[:, : (rows.shape[1] // 8) * 8].view("<u8")
    mask = np.zeros(words.shape[1] * 8, np.uint8)
    mask[columns] = 0xFF
    mask = mask.view("<u8")
    expect = np.frombuffer(template.ljust(mask.size * 8, b"\0"), "<u8") & mask
    good = np.ones(len(rows), bool)
    for k in np.flatnonzero(mask).tolist():
        good &= (words[:, k] & mask[k]) == expect[k]
    return good


def _word_or(values: np.ndarray) -> np.ndarray:
    """Bitwise OR along each row of a C-contiguous (n, k) unsigned array, as few words as
    possible at a time (numpy reduces short rows slowly)."""
    row_bytes = values.shape[1] * values.itemsize
    word = next(size for size in (8, 4, 2, 1) if row_bytes % size == 0 and size >= values.itemsize)
    values = values.view(f"<u{word}")
    acc = values[:, 0].copy()
    for k in range(1, values.shape[1]):
        acc |= values[:, k]
    return acc


def _pairs(chars: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of an even number (> 0) of ASCII characters, two at a time through ``table``:
    ((n, k/2) uint16 values, bool mask of the rows where every pair is valid)."""
    values = np.take(table, chars.view("<u2"))
    bad = _word_or(values)
    return values, (bad & bad.dtype.type(_HIGH_BYTES[bad.itemsize])) == 0


def _decimal(digits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the integers written by rows of ASCII digits, bool mask of the rows that are all digits)."""
    value = np.zeros(len(digits), np.int64)
    valid = np.ones(len(digits), bool)
    if digits.shape[1] % 2:
        value = np.take(_DEC1, digits[:, 0]).astype(np.int64)
        valid = value < 10
        digits = digits[:, 1:]
    if digits.shape[1]:
        pairs, pairs_ok = _pairs(digits, _DEC2)
        valid &= pairs_ok
        for column in pairs.T:
            value = value * 100 + column
    return value, valid


def _parse_group(rows: np.ndarray, layout: _Layout) -> tuple[np.ndarray, tuple]:
    """Lines of one length and, where parsed, one layout (``rows``: their bytes, 8 more
    columns after each): (bool mask of the lines parsed, (timestamp, ID, flags, dlc, data
    length, data bytes)); the template is the first line."""
    a1, a2, ah, a3, dot, first = layout.a1, layout.a2, layout.ah, layout.a3, layout.dot, layout.data
    length = layout.length
    constant = [0, a1 - 1, *range(a1, a2 + 1), ah] + ([dot] if dot >= 0 else []) + ([ah + 1] if layout.fd else [])
    constant += [a3, length - 1] if a3 < length else []    # " R" / " T": the direction
    # timestamp: whole and fraction digits, their integer exact in binary64. The leading whole
    # digits (all but the last two, which change every 100 s) are the template's in the lines
    # parsed here (constant columns); a line where they differ is parsed with its own layout
    template = rows[0, :length].tobytes()
    end = a1 - 1 if dot < 0 else dot                        # one past the whole digits
    lead = max(0, end - 3) if template[1: end - 2].isdigit() else 0
    constant += range(1, 1 + lead)
    good = _same_columns(rows, template, constant)
    whole, fraction = rows[:, 1 + lead: end], rows[:, end + 1: a1 - 1] if dot >= 0 else rows[:, :0]
    (whole_value, whole_ok), (fraction_value, fraction_ok) = _decimal(whole), _decimal(fraction)
    if lead:
        whole_value += int(template[1: 1 + lead]) * 10 ** whole.shape[1]
    scaled = whole_value * 10 ** fraction.shape[1] + fraction_value
    good &= whole_ok & fraction_ok & (scaled < EXACT)
    timestamp = scaled.astype(np.float64) / _POW10[fraction.shape[1]]
    # ID: 3 or 8 hex digits
    if ah - a2 - 1 == 3:
        high = np.take(_HEX1, rows[:, a2 + 1])
        low, low_ok = _pairs(rows[:, a2 + 2: ah], _HEX2)
        good &= (high < 16) & low_ok
        can_id = (high.astype(np.uint32) << 8) | low[:, 0]
    else:
        pairs, pairs_ok = _pairs(rows[:, a2 + 1: ah], _HEX2)
        good &= pairs_ok
        pairs = pairs.astype(np.uint32)
        can_id = pairs[:, 0] << 24 | pairs[:, 1] << 16 | pairs[:, 2] << 8 | pairs[:, 3]
    extended = ah - a2 - 1 == 8
    flags = np.full(len(rows), EXTENDED if extended else 0, np.uint8)
    if layout.fd:            # one decimal digit: bit 0 BRS, bit 1 ESI
        fd_flags = np.subtract(rows[:, ah + 2], ord("0"), dtype=np.uint8)
        good &= fd_flags <= 9
        flags |= FD | (fd_flags & 1) * BRS | (fd_flags >> 1 & 1) * ESI
    if layout.remote:        # "R" then at most 3 decimal digits: the DLC
        dlc = np.zeros(len(rows), np.int64)
        good &= (rows[:, first] | 0x20) == ord("r")
        for k in range(first + 1, a3):
            digit = np.subtract(rows[:, k], ord("0"), dtype=np.uint8)
            good &= digit <= 9
            dlc = dlc * 10 + digit
        flags |= REMOTE
        data = np.zeros((len(rows), 0), np.uint8)
    else:
        if a3 > first:
            pairs, pairs_ok = _pairs(rows[:, first: a3], _HEX2)
            good &= pairs_ok
            data = pairs.astype(np.uint8)
        else:
            data = np.zeros((len(rows), 0), np.uint8)
        dlc = np.full(len(rows), data.shape[1], np.int64)
    if a3 == length or (rows[0, length - 1] | 0x20) == ord("r"):
        flags |= RX
    n_data = np.full(len(rows), data.shape[1], np.int64)
    # an error frame is python-can's Message(timestamp, is_error_frame=True): every other field a default
    error = ((can_id & CAN_ERR_FLAG) != 0) & ((can_id & CAN_ERR_BUSERROR) != 0) if extended else None
    if error is not None and error.any():
        flags = np.where(error, ERROR | EXTENDED | RX, flags).astype(np.uint8)
        can_id, dlc, n_data = np.where(error, 0, can_id), np.where(error, 0, dlc), np.where(error, 0, n_data)
        data = np.where(error[:, None], 0, data).astype(np.uint8)
    return good, (timestamp, (can_id & 0x1FFFFFFF).astype(np.uint32), flags, dlc, n_data, data)

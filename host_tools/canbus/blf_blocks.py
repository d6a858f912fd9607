"""Vector BLF logs read into :class:`~host_tools.canbus.frames.FrameBlock` arrays, fast.

The file is python-can's ``can.io.blf`` layout (python-can 4.6, after Toby Lorenz's
vector_blf): a ``LOGG`` file header (its ``header size`` field says where objects
start), then top-level ``LOBJ`` objects, each padded by ``object size % 4`` bytes;
the log containers among them (object type 10) hold zlib-compressed (method 2) or
stored (method 0) data. Concatenated, the containers' data is a stream of objects
that may cross container boundaries (python-can's writer cuts it every 128 KiB).
Each object: a 16-byte base header (``LOBJ``, header size, header version, object
size, object type), a version-1 (16 bytes) or version-2 (24 bytes) header with the
timestamp flags and the 64-bit timestamp, then the record.

Records read, as python-can's ``BLFReader`` reads them (field for field; the
equality is tested on random frames written by python-can's own writers):

- CAN_MESSAGE (1) and CAN_MESSAGE2 (86): channel, flags (0x80 remote, 0x01 sent),
  DLC, ID (bit 31 extended), 8 data bytes of which the first DLC are the data;
- CAN_ERROR_EXT (73): an error frame with its DLC, ID and data;
- CAN_FD_MESSAGE (100): channel, flags, DLC code (data length by ``dlc2len``), ID,
  FD flags (EDL 0x1, BRS 0x2, ESI 0x4), valid data bytes, 64 data bytes;
- CAN_FD_MESSAGE_64 (101): DLC code, valid bytes, ID, flags (remote 0x10, EDL
  0x1000, BRS 0x2000, ESI 0x4000), direction, extended-data offset; the data follow
  the 40-byte record, zero-padded to the valid bytes as python-can does (its issue 1905).

Any other object type is skipped, as python-can skips it. Timestamps: the object's
integer timestamp times 1e-5 s (flags == 1) or 1e-9 s, plus the file header's start
time; the integer is below 2**53, so ``ts / 1e9`` in binary64 is the correctly rounded
quotient, which is what python-can's ``float(Decimal(ts) * Decimal("1e-9"))`` gives
(larger ones are computed with ``Decimal`` row by row).

How it is fast: the containers of a group (``GROUP_BYTES`` of data) are decompressed
and joined; a run of CAN records of one kind and size back to back (python-can's writer
with frames of one kind) is checked and parsed as a strided view of the data, in slices
that stay in the core's cache for all their fields, with no search; otherwise every
``LOBJ`` in the joined data is found with numpy, and when each one starts where the one
before it ends (up to python-can's 4 padding bytes) that is the object chain, checked for
all objects at once, the fields then gathered with array indexing. Where the check fails
(a payload that happens to hold ``LOBJ``, an odd object), the chain is walked object by
object with python-can's rules. The file, zlib and the joining of each group run on a
thread of their own (``canbus.prefetch``), a group or two ahead; the object stream is
parsed in the caller's thread (the decoder's). zlib releases the GIL, so on two cores it
runs beside the parse and the decoder. (The parse on a third thread was slower: it and
the decoder contend for the GIL and two cores, 0.142 against 0.124 s median for a
10-minute log; handing over joined groups instead of each 128 KiB container cut the
caller's CPU from 0.134 to 0.119 s median; session 5, ``/tmp/s5/ab.sh``, ``ab_main.sh``.)

Damage (issue 16): a container zlib rejects, or whose object chain breaks, is skipped
and recorded in ``damaged`` (the reader finds the first whole object of the next
container and goes on); bytes that are not a BLF object between containers are
skipped to the next container header. A last container cut short (a recorder killed,
a file truncated) is read as far as zlib can (as python-can does), then reported by
raising :class:`~host_tools.canbus.frames.LogReadError` after every frame is yielded.
"""

from __future__ import annotations

import datetime
import os
import struct
from collections.abc import Iterator
from contextlib import closing, suppress
from decimal import Decimal
from pathlib import Path

import numpy as np
from zlib_ng import zlib_ng

from host_tools.canbus.follow import Follow, shrunk
from host_tools.canbus.frames import BRS, ERROR, ESI, EXTENDED, FD, REMOTE, RX, Damage, FrameBlock, LogReadError, concatenate
from host_tools.canbus.prefetch import prefetch
from host_tools.canbus.raw_bytes import byte_rows

FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")   # python-can's FILE_HEADER_STRUCT
OBJ_HEADER_BASE = struct.Struct("<4sHHLL")             # signature, header size, version, size, type
LOG_CONTAINER = struct.Struct("<H6xL4x")               # python-can's: compression method, uncompressed size
LOG_CONTAINER_TYPE = 10
CAN_MESSAGE, CAN_ERROR_EXT, CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64 = 1, 73, 86, 100, 101
NO_COMPRESSION, ZLIB_DEFLATE = 0, 2
CAN_MSG_EXT = 0x80000000
CAN_FD_DLC = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], np.int64)  # python-can util
# record size after the object headers, per type (python-can's CAN_MSG_STRUCT and friends)
RECORD_BYTES = {CAN_MESSAGE: 16, CAN_MESSAGE2: 16, CAN_ERROR_EXT: 32, CAN_FD_MESSAGE: 84, CAN_FD_MESSAGE_64: 40}
CLASSIC_RECORDS = (CAN_MESSAGE, CAN_MESSAGE2, CAN_ERROR_EXT)   # at most 8 data bytes
GROUP_BYTES = 8 << 20       # decompressed bytes parsed together (the first groups smaller: see _blocks)
FIRST_GROUP_BYTES = 1 << 20
GROUP_QUEUE = 2             # groups joined ahead of the parse (up to 16 MiB)
HEADROOM = 4096             # bytes left in front of a group's data for the object carried from the group before
_DATA, _FLUSH, _CUT = "data", "flush", "cut"   # kinds of what _containers and _groups yield, beside the damage kinds
EXACT_FLOAT_LIMIT = 1 << 53
SLICE_ROWS = 8192           # records parsed together (see _records): 384 KiB of CAN_MESSAGE objects (paired:
                            # 0.96x the parse CPU of 16384, 4096 1.08x of 8192, 32768 1.17x of 16384)
MAX_SIZE_HINT = 16 << 20    # a larger stated container size (a damaged field) is not allocated up front
_LOBJ_U32 = np.frombuffer(b"LOBJ", "<u4")[0]


def systemtime_to_timestamp(systemtime: tuple[int, ...]) -> float:
    """The file header's SYSTEMTIME as a Unix time, 0 when it is not a date (python-can's rule)."""
    try:
        return datetime.datetime(systemtime[0], systemtime[1], systemtime[3], systemtime[4], systemtime[5],
                                 systemtime[6], systemtime[7] * 1000, tzinfo=datetime.timezone.utc).timestamp()
    except ValueError:
        return 0


def inflate(data, size: int = 0) -> bytes:
    """A container's zlib data as python-can reads it, ``zlib.decompressobj().decompress(data)``
    (as far as the data goes when it is cut short), by zlib-ng: the same output and errors
    (zlib_ng.error, with zlib's text), about 1.5x faster.

    ``size``: the container's stated uncompressed size. A whole stream is inflated by one
    ``decompress`` into a buffer of that size (the same bytes: both stop at the stream's end;
    10 % faster than letting the output buffer grow, measured on python-can's 128 KiB
    containers); a stream ``decompress`` refuses (cut short, damaged) is inflated again as
    python-can does, so its partial output and its errors stay python-can's."""
    if 0 < size <= MAX_SIZE_HINT:
        try:
            return zlib_ng.decompress(data, 15, size)
        except zlib_ng.error:
            pass
    return zlib_ng.decompressobj().decompress(data)


def _rows(arr: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """The ``width`` bytes at each offset, as an (m, width) array (zeros past the end of ``arr``)."""
    if arr.size < width or (offsets.size and int(offsets.max()) + width > arr.size):
        arr = np.concatenate([arr, np.zeros(width, np.uint8)])
    return byte_rows(arr, offsets, width)


def _field(rows: np.ndarray, at: int, dtype: str) -> np.ndarray:
    """Field ``dtype`` at byte ``at`` of every row (rows: any (m, w) uint8 array, w >= at + size)."""
    size = np.dtype(dtype).itemsize
    return rows[:, at: at + size].view(dtype)[:, 0]


class _Shrunk(Exception):
    """The followed file became shorter than what was read of it: ``_containers`` ends."""


class BlfBlocks:
    """Iterate a .blf file as FrameBlocks (see the module docstring).

    ``follow``: wait for a file still being written (``Follow``); ``damaged``: the
    skipped stretches, filled while iterating; ``frames``: frames yielded so far.
    """

    def __init__(self, path: str | Path, follow: Follow | None = None, group_bytes: int = GROUP_BYTES):
        self.path = Path(path)
        self.follow = follow
        self.group_bytes = group_bytes
        self.damaged: list[Damage] = []
        self.frames = 0
        self.last_time_s: float | None = None
        self._start_s = 0.0
        self._tail = b""            # object bytes carried to the next group
        self._resync = False        # the next data starts after a damaged container

    def __iter__(self) -> Iterator[FrameBlock]:
        # the file and zlib on a thread of their own; the object stream in the caller's thread
        return self._blocks()

    # -- the object stream: groups of containers' data to FrameBlocks ------------------
    def _blocks(self) -> Iterator[FrameBlock]:
        """The frames of the groups ``_groups`` joins on the file-and-zlib thread, group by group."""
        problem = None
        with closing(prefetch(self._groups(), GROUP_QUEUE)) as groups:
            for kind, pos, payload in groups:
                if kind == _DATA:
                    yield from self._parse(*payload)
                elif kind == _CUT:
                    problem = payload
                else:                       # damage (what was read before it is parsed): start afresh
                    self._damage(pos, kind, payload)
                    if kind == "container":
                        self._tail, self._resync = b"", True
        if problem:
            raise LogReadError(self.frames, self.last_time_s, problem)

    def _groups(self) -> Iterator[tuple[str, int, object]]:
        """On the file-and-zlib thread: the containers' data (``_containers``) joined in groups,
        (``_DATA``, 0, (data behind ``HEADROOM`` bytes, file offsets, sizes)); the first group is
        ``FIRST_GROUP_BYTES`` and each next one twice the one before up to ``group_bytes``, so
        that the caller (the decoder) starts on the first frames early, while the reader reads
        on. A group ends early where a followed file has no more data yet and before a damaged
        stretch or a cut, which follow it as ``_containers`` yields them."""
        group_bytes = min(FIRST_GROUP_BYTES, self.group_bytes)
        parts: list = []
        at: list[int] = []
        size = 0
        for kind, pos, payload in self._containers():
            if kind == _DATA:
                parts.append(payload)
                at.append(pos)
                size += len(payload)
                if size < group_bytes:
                    continue
                group_bytes = min(2 * group_bytes, self.group_bytes)
            if parts:
                yield _DATA, 0, (bytearray().join([bytes(HEADROOM), *parts]), at, [len(p) for p in parts])
                parts, at, size = [], [], 0
            if kind not in (_DATA, _FLUSH):
                yield kind, pos, payload
        if parts:
            yield _DATA, 0, (bytearray().join([bytes(HEADROOM), *parts]), at, [len(p) for p in parts])

    # -- the file: top-level objects ---------------------------------------------
    def _containers(self) -> Iterator[tuple[str, int, bytes | str | None]]:
        """The file's log containers, decompressed, as (``_DATA``, file offset, data), with
        (``_FLUSH``, ...) where a followed file has no more data yet, ("container" or
        "bytes", offset, reason) for a damaged stretch, (``_CUT``, offset, reason) last for a
        file cut short."""
        with self.path.open("rb") as f, suppress(_Shrunk):   # (reported as a _CUT first)
            pos = self._read_header(f)
            while True:
                f.seek(pos)
                base = f.read(OBJ_HEADER_BASE.size)
                if len(base) < OBJ_HEADER_BASE.size:
                    if (yield from self._wait(f)):
                        continue
                    if base:
                        yield _CUT, pos, f"BLF object header at byte {pos} cut short (recorder killed or file " \
                                         "truncated)"
                    return
                signature, _, _, obj_size, obj_type = OBJ_HEADER_BASE.unpack(base)
                if signature != b"LOBJ" or obj_size < OBJ_HEADER_BASE.size:
                    found = self._next_container(f, pos + 1)
                    if found is None and (yield from self._wait(f)):
                        continue
                    yield "bytes", pos, (f"no BLF object at byte {pos}; skipped "
                                         + ("to the end of the file" if found is None else f"{found - pos} bytes"))
                    if found is None:
                        return
                    pos = found
                    continue
                # never more than the file holds (a damaged size field may say 4 GiB)
                available = os.fstat(f.fileno()).st_size - pos - OBJ_HEADER_BASE.size
                body = f.read(max(0, min(obj_size - OBJ_HEADER_BASE.size, available)))
                cut = len(body) < obj_size - OBJ_HEADER_BASE.size or len(f.read(obj_size % 4)) < obj_size % 4
                if cut and (yield from self._wait(f)):
                    continue
                if obj_type == LOG_CONTAINER_TYPE:
                    yield from self._container(pos, body, cut)
                if cut:
                    yield _CUT, pos, f"BLF container at byte {pos} cut short (recorder killed or file truncated)"
                    return
                if self.follow:
                    self.follow.grew()
                pos += obj_size + obj_size % 4

    def _wait(self, f) -> Iterator[tuple[str, int, str | None]]:
        """At the end of the data so far in ``f``: following, have what is pending parsed and
        wait for more (True: look again); else False. A file now shorter than what was read of
        it (``shrunk``) ends the stream: ``_CUT`` with the reason, then ``_Shrunk``."""
        if self.follow is None:
            return False
        yield _FLUSH, 0, None
        problem = shrunk(f)
        if problem:
            yield _CUT, f.tell(), problem
            raise _Shrunk
        return self.follow.wait()

    def _read_header(self, f) -> int:
        """Check the file header; the offset of the first object."""
        data = f.read(FILE_HEADER.size)
        while len(data) < FILE_HEADER.size and self.follow and self.follow.wait():
            f.seek(0)
            data = f.read(FILE_HEADER.size)
        if len(data) < FILE_HEADER.size:
            raise LogReadError(0, None, f"not a BLF file: {len(data)}-byte file header")
        header = FILE_HEADER.unpack(data)
        if header[0] != b"LOGG":
            raise LogReadError(0, None, "not a BLF file (no LOGG signature)")
        self._start_s = systemtime_to_timestamp(header[14:22])
        # python-can reads ``header size - 72`` more bytes; a smaller header size reads to the end
        return header[1] if header[1] >= FILE_HEADER.size else f.seek(0, 2)

    def _next_container(self, f, start: int) -> int | None:
        """File offset of the next LOBJ that heads a log container, None when there is none."""
        f.seek(start)
        carry = b""
        offset = start
        while chunk := f.read(1 << 20):
            data = carry + chunk
            at = data.find(b"LOBJ")
            while at >= 0:
                if at + OBJ_HEADER_BASE.size > len(data):
                    break
                _, header_size, version, obj_size, obj_type = OBJ_HEADER_BASE.unpack_from(data, at)
                if obj_type == LOG_CONTAINER_TYPE and header_size == OBJ_HEADER_BASE.size and obj_size >= 32:
                    return offset + at
                at = data.find(b"LOBJ", at + 1)
            keep = min(len(data), OBJ_HEADER_BASE.size + 3)
            carry = data[-keep:]
            offset += len(data) - keep
        return None

    def _damage(self, offset: int, what: str, reason: str) -> None:
        self.damaged.append(Damage(offset, self.frames, what, reason))

    @staticmethod
    def _container(pos: int, body: bytes, cut: bool) -> Iterator[tuple[str, int, bytes | str]]:
        """One log container's data (zlib releases the GIL: this runs beside the parse)."""
        if len(body) < 16:  # no room for the container header (python-can fails to unpack it)
            if not cut:
                yield "container", pos, f"BLF container at byte {pos}: {len(body)}-byte container header"
            return
        method, size = LOG_CONTAINER.unpack_from(body)
        data = memoryview(body)[LOG_CONTAINER.size:]
        if method == NO_COMPRESSION:
            yield _DATA, pos, data
        elif method == ZLIB_DEFLATE:
            try:
                yield _DATA, pos, inflate(data, size)
            except zlib_ng.error as exc:
                yield "container", pos, f"BLF container at byte {pos}: zlib: {exc}"
        # else python-can warns "Unknown compression method" and skips it

    def _parse(self, data: bytearray, at: list[int], sizes: list[int], first: int = HEADROOM) -> Iterator[FrameBlock]:
        """Parse a group's data (``data`` from ``first``; the containers at file offsets ``at``,
        of ``sizes`` bytes) behind the carried tail, written into the room in front of it, and
        yield its frames."""
        tail = self._tail
        if len(tail) > first:       # (a carried object longer than the room: the data joined behind it)
            data, first = bytearray().join([tail, memoryview(data)[first:]]), len(tail)
        base = first - len(tail)
        data[base:first] = tail
        arr = np.frombuffer(data, np.uint8, offset=base)
        ends = len(tail) + np.cumsum(sizes)
        start = 0
        if self._resync:
            start = _first_object(arr)
            self._resync = start is None
            if start is None:
                self._tail = b""
                return
        block, stop, problem = _chain_records(arr, start, ends, self._start_s)
        if problem is not None:
            # the chain breaks inside the container holding byte ``stop``: skip the rest of it
            k = min(int(np.searchsorted(ends, stop, side="right")), len(sizes) - 1)
            yield from self._emit(block)
            self._damage(at[k], "container", f"BLF container at byte {at[k]}: {problem}")
            self._tail, self._resync = b"", True
            if k + 1 < len(sizes):
                yield from self._parse(data, at[k + 1:], sizes[k + 1:], base + int(ends[k]))
            return
        self._tail = arr[stop:].tobytes()
        yield from self._emit(block)

    def _emit(self, block: FrameBlock) -> Iterator[FrameBlock]:
        if len(block):
            self.frames += len(block)
            self.last_time_s = float(block.timestamp_s[-1])
            yield block


def _candidates(arr: np.ndarray, start: int) -> np.ndarray:
    """Offsets (>= start) of every b"LOBJ" in ``arr``, sorted."""
    tail = arr[start:]
    n = tail.size
    found = [np.flatnonzero(np.frombuffer(tail, "<u4", count=(n - k) // 4, offset=k) == _LOBJ_U32) * 4 + k
             for k in range(4) if n - k >= 4]
    return (np.sort(np.concatenate(found)) if found else np.empty(0, np.int64)).astype(np.int64) + start


def _base_headers(arr: np.ndarray, c: np.ndarray):
    """(header size, version, object size, object type, bytes python-can unpacks) of the objects at ``c``."""
    return _headers(_rows(arr, c, OBJ_HEADER_BASE.size))


def _headers(rows: np.ndarray):
    """``_base_headers`` of objects whose first 16 bytes start each row."""
    header_size, version = _field(rows, 4, "<u2"), _field(rows, 6, "<u2")
    size, obj_type = _field(rows, 8, "<u4").astype(np.int64), _field(rows, 12, "<u4")
    record = np.zeros(len(rows), np.int64)
    for t, nbytes in RECORD_BYTES.items():
        record[obj_type == t] = nbytes
    known = (version == 1) | (version == 2)
    needed = np.where(version == 1, 32, np.where(version == 2, 40, 16)) + np.where(known, record, 0)
    return header_size, version, size, obj_type, needed


def _first_object(arr: np.ndarray) -> int | None:
    """After a damaged container: the first LOBJ that heads a plausible object followed by another."""
    c = _candidates(arr, 0)
    c = c[c + 16 <= arr.size]
    if c.size == 0:
        return None
    _, version, size, _, _ = _base_headers(arr, c)
    plausible = (size >= 32) & ((version == 1) | (version == 2))
    follows = np.isin(c + size, c) | (c + size >= arr.size)
    good = np.flatnonzero(plausible & follows)
    return int(c[good[0]]) if good.size else None


def _chain_records(arr: np.ndarray, start: int, ends: np.ndarray, start_s: float) -> tuple[FrameBlock, int, str | None]:
    """The frames of the object stream from ``start`` (``_object_chain``'s objects, parsed by
    ``_stream_records``), where the unparsed rest starts, and a problem or None.

    CAN records of one kind and size back to back from ``start`` (python-can's writer with
    frames of one kind) are checked and parsed in one pass, slice by slice (``_records`` with
    ``like``: each slice's headers compared with the first while its bytes are in the cache),
    without searching the objects or listing their offsets; when a header differs, the
    stream is chained as any other."""
    claim = _uniform_claim(arr, start)
    if claim is not None:
        size, count = claim
        block = _uniform_records(np.lib.stride_tricks.as_strided(arr[start:], (count, size), (size, 1)), None,
                                 ends, start_s)
        if block is not None:
            stop = start + count * size
            if stop + 8 > arr.size:
                return block, stop, None
            rest, stop, problem = _chain_records(arr, stop, ends, start_s)
            return concatenate([block, rest]), stop, problem
    offsets, stop, problem, headers = _object_chain(arr, start)
    return _stream_records(arr, offsets, ends, start_s, headers), stop, problem


def _uniform_records(rows: np.ndarray, offsets: np.ndarray | None, ends: np.ndarray,
                     start_s: float) -> FrameBlock | None:
    """The FrameBlock of objects of one size back to back (``rows``: a strided view, an object
    a row; ``offsets``: theirs, or None) when they are CAN records of one kind (every header the
    first's, compared as they are parsed: ``_records`` with ``like``), else None."""
    header_size, version, obj_size, obj_type, needed = (int(a[0]) for a in _headers(rows[:1]))
    if obj_type in RECORD_BYTES and obj_type != CAN_FD_MESSAGE_64 and version in (1, 2) and needed <= rows.shape[1]:
        return _records(rows, offsets, obj_type, version, obj_size, header_size, ends, start_s, like=rows[0])
    return None


def _object_chain(arr: np.ndarray, start: int) -> tuple[np.ndarray, int, str | None, tuple | None]:
    """The objects of the stream from ``start``: (their offsets, where the unparsed rest
    starts, a problem or None, their ``_base_headers`` when found on the way or None). The
    rest is an object continued by the next container, as python-can carries it; a problem
    is where python-can raises BLFParseError."""
    n = arr.size
    uniform = _uniform_chain(arr, start)
    if uniform is not None:
        return (*uniform, None)
    c = _candidates(arr, start)
    if c.size and c[0] - start <= 4:
        whole = c + 16 <= n
        size = np.zeros(c.size, np.int64)
        needed = np.zeros(c.size, np.int64)
        headers = _base_headers(arr, c[whole])     # (whole: the candidates but the last few)
        size[whole], needed[whole] = headers[2], headers[4]
        nxt = c + size
        linked = (c[1:] >= nxt[:-1]) & (c[1:] <= nxt[:-1] + 4)
        if linked.all() and not (whole & (size < 16)).any():
            done = whole & (nxt <= n) & (c + needed <= n)
            count = int(np.argmin(done)) if not done.all() else c.size
            offsets, headers = c[:count], tuple(field[:count] for field in headers)
            stop = int(nxt[count - 1]) if count else start
            if count == c.size and stop + 8 <= n:
                return offsets, stop, "could not find the next object", headers
            return offsets, stop, None, headers
    return (*_walk(arr, start), None)


def _uniform_chain(arr: np.ndarray, start: int) -> tuple[np.ndarray, int, str | None] | None:
    """``_object_chain`` when the objects from ``start`` lie back to back at one size and
    kind (python-can's writer with frames of one kind): checked on a strided view, no
    search; None when they do not."""
    n = arr.size
    claim = _uniform_claim(arr, start)
    if claim is None:
        return None
    size, count = claim
    rows = np.lib.stride_tricks.as_strided(arr[start:], (count, size), (size, 1))
    if not _same_headers(rows, rows[0]):
        return None
    if int(_headers(rows[:1])[4][0]) > size:
        return None
    stop = start + count * size
    offsets = np.arange(start, stop, size, dtype=np.int64)
    if stop + 8 > n:
        return offsets, stop, None
    rest, stop, problem, _ = _object_chain(arr, stop)
    return np.concatenate([offsets, rest]), stop, problem


def _uniform_claim(arr: np.ndarray, start: int) -> tuple[int, int] | None:
    """(size, count) of the objects from ``start`` if they lie back to back at the first one's
    size (at least two whole ones; not checked beyond the first's signature), else None."""
    n = arr.size
    if start + 16 > n or arr[start: start + 4].tobytes() != b"LOBJ":
        return None
    size = int(arr[start + 8: start + 12].view("<u4")[0])
    count = (n - start) // size if size >= 32 else 0
    return (size, count) if count >= 2 else None


def _same_headers(rows: np.ndarray, like: np.ndarray) -> bool:
    """Whether every row starts with the 16 header bytes of ``like`` (a row), compared as two
    8-byte words one column at a time (five times faster than the (m, 2) comparison)."""
    words, first = rows[:, :16].view("<u8"), like[:16].view("<u8")
    return bool((words[:, 0] == first[0]).all() and (words[:, 1] == first[1]).all())


def _walk(arr: np.ndarray, start: int) -> tuple[np.ndarray, int, str | None]:
    """``_object_chain`` object by object, python-can's ``_parse_data`` loop."""
    buf = arr.tobytes()
    n = len(buf)
    offsets = []
    pos = start
    while True:
        at = buf.find(b"LOBJ", pos, pos + 8)
        if at < 0:
            return np.array(offsets, np.int64), pos, (None if pos + 8 > n else "could not find the next object")
        if at + 16 > n:
            return np.array(offsets, np.int64), pos, None
        _, _, version, obj_size, obj_type = OBJ_HEADER_BASE.unpack_from(buf, at)
        if obj_size < 16:
            return np.array(offsets, np.int64), pos, "object smaller than its header"
        if at + obj_size > n:
            return np.array(offsets, np.int64), pos, None
        if version in (1, 2):
            if at + int(_base_headers(arr, np.array([at]))[4][0]) > n:
                return np.array(offsets, np.int64), pos, None
            offsets.append(at)
        pos = at + obj_size


def _stream_records(arr: np.ndarray, offsets: np.ndarray, ends: np.ndarray, start_s: float,
                    headers: tuple | None = None) -> FrameBlock:
    """The CAN records among the objects at ``offsets`` as a FrameBlock (python-can's fields);
    ``headers``: their ``_base_headers``, when the chain had them (else read here)."""
    if offsets.size == 0:
        return FrameBlock.empty()
    stride = int(offsets[1] - offsets[0]) if offsets.size > 1 else 0
    if stride >= 32 and int(offsets[-1]) + stride <= arr.size and (np.diff(offsets) == stride).all():
        # objects back to back at one size: a strided view of the buffer, no copy
        block = _uniform_records(np.lib.stride_tricks.as_strided(arr[int(offsets[0]):], (offsets.size, stride),
                                                                 (stride, 1)), offsets, ends, start_s)
        if block is not None:
            return block
    header_size, version, obj_size, obj_type, needed = _base_headers(arr, offsets) if headers is None else headers
    keep = np.isin(obj_type, list(RECORD_BYTES)) & ((version == 1) | (version == 2))
    if not keep.any():
        return FrameBlock.empty()
    o, obj_type, version, obj_size, header_size = (a[keep] for a in (offsets, obj_type, version, obj_size,
                                                                     header_size))
    kind = obj_type.astype(np.int64) * 4 + version
    kinds = np.unique(kind).tolist()
    parts = []
    for key in kinds:       # each kind of record gathered at its own width
        index = np.flatnonzero(kind == key) if len(kinds) > 1 else slice(None)
        t, v = divmod(key, 4)
        at, d = o[index], 32 if v == 1 else 40
        width = d + RECORD_BYTES[t]
        if t == CAN_FD_MESSAGE_64:   # and the valid data bytes, which python-can may read past the object
            width += int(arr[at + d + 2].max())
        parts.append((index, _records(_rows(arr, at, width), at, t, v, obj_size[index], header_size[index], ends,
                                      start_s)))
    return parts[0][1] if len(parts) == 1 else _merged(parts, o.size)


def _merged(parts: list[tuple[np.ndarray, FrameBlock]], m: int) -> FrameBlock:
    """One block of ``m`` frames from blocks of the frames at each ``index``."""
    width = max(block.payload.shape[1] for _, block in parts)
    fields = {name: np.empty(m, dtype) for name, dtype in (("timestamp_s", np.float64), ("arbitration_id", np.uint32),
                                                            ("flags", np.uint8), ("dlc", np.int64),
                                                            ("length", np.int64))}
    payload = np.zeros((m, width), np.uint8)
    for index, block in parts:
        for name, values in fields.items():
            values[index] = getattr(block, name)
        payload[index, : block.payload.shape[1]] = block.payload
    return FrameBlock(payload=payload, **fields)


def _records(rows: np.ndarray, o: np.ndarray | None, obj_type: int, version: int, obj_size, header_size,
             ends: np.ndarray, start_s: float, like: np.ndarray | None = None) -> FrameBlock | None:
    """The FrameBlock of CAN objects of one type and header version whose bytes start each row
    of ``rows``; ``o``: their offsets in the stream (needed for CAN_FD_MESSAGE_64 only),
    ``obj_size`` and ``header_size``: their header fields (arrays or one value for all);
    ``like``: a row whose 16 header bytes every row must start with (``_same_headers``),
    None (and nothing parsed) when one does not.

    ``SLICE_ROWS`` records at a time, each slice's fields written into the block's arrays:
    every field is a pass over the records' bytes, and a slice's bytes stay in the core's
    cache for all of them."""
    m, d = len(rows), (32 if version == 1 else 40)
    timestamp_s, can_id, flags = np.empty(m, np.float64), np.empty(m, np.uint32), np.empty(m, np.uint8)
    dlc, length = np.empty(m, np.int64), np.empty(m, np.int64)
    # classic data (at most 8 bytes, nearly always some frame's 8) filled in the same pass, FD's after it
    payload = np.empty((m, 8), np.uint8) if obj_type in CLASSIC_RECORDS else None
    data_of_slices = []
    for i in range(0, m, SLICE_ROWS):
        part = slice(i, i + SLICE_ROWS)
        if like is not None and not _same_headers(rows[part], like):
            return None
        _timestamps(rows[part], start_s, timestamp_s[part])
        f_id, data, avail = _record_fields(obj_type, rows[part, d:], _part(o, part), d, _part(obj_size, part),
                                           _part(header_size, part), ends, flags[part], dlc[part], length[part])
        np.bitwise_and(f_id, np.uint32(0x1FFFFFFF), out=can_id[part])
        flags[part] |= (f_id >> 31).astype(np.uint8) * EXTENDED     # bit 31: an extended ID (CAN_MSG_EXT)
        if payload is not None:
            _fill_payload(payload[part], data, length[part], avail)
        else:
            data_of_slices.append((part, data, avail))
    width = int(length.max()) if m else 0    # the payload is as wide as the longest data
    if payload is None:
        payload = np.empty((m, width), np.uint8)
        for part, data, avail in data_of_slices:
            _fill_payload(payload[part], data, length[part], avail)
    elif width < 8:
        payload = np.ascontiguousarray(payload[:, :width])
    return FrameBlock(timestamp_s, can_id, flags, dlc, length, payload)


def _part(values, part: slice):
    """``values[part]``, or ``values`` when it is one value for all rows."""
    return values if np.ndim(values) == 0 else values[part]


def _timestamps(rows: np.ndarray, start_s: float, out: np.ndarray) -> None:
    """``out``: the objects' times, python-can's: the integer timestamp times 1e-5 s (flags == 1)
    or 1e-9 s (exact below 2**53, by ``Decimal`` above), plus the file's start time."""
    ts = _field(rows, 24, "<u8")
    ten_us = _field(rows, 16, "<u4") == 1
    np.divide(ts, np.where(ten_us, 1e5, 1e9) if ten_us.any() else 1e9, out=out)
    if len(ts) and int(ts.max()) >= EXACT_FLOAT_LIMIT:
        for i in np.flatnonzero(ts >= EXACT_FLOAT_LIMIT).tolist():
            out[i] = float(Decimal(int(ts[i])) * (Decimal("1e-5") if ten_us[i] else Decimal("1e-9")))
    out += start_s


def _fill_payload(out: np.ndarray, data: np.ndarray, length: np.ndarray, avail: np.ndarray) -> None:
    """``out`` (m, w): row i's first min(avail, length) bytes of ``data`` (at least w wide), zeros after."""
    width = out.shape[1]
    if avail is not length:
        avail = np.minimum(avail, length)
    if avail.size == 0 or avail.min() >= width:
        if width == 8:    # copied as one 8-byte word a row: twice as fast as byte by byte
            out.view("<u8")[:, 0] = data[:, :8].view("<u8")[:, 0]
        else:
            out[:] = data[:, :width]
    else:
        out[:] = np.where(np.arange(width) < avail[:, None], data[:, :width], 0)


def _fd_dlc(code: np.ndarray) -> np.ndarray:
    """python-can's ``dlc2len``."""
    code = code.astype(np.int64)
    return np.where(code <= 15, CAN_FD_DLC[np.minimum(code, 15)], 64)


def _record_fields(obj_type: int, rec: np.ndarray, obj_at: np.ndarray, headers: int, obj_size, header_size,
                   ends: np.ndarray, flags: np.ndarray, dlc: np.ndarray, length: np.ndarray):
    """(ID, data bytes, bytes of them from the file) of records of one type; their flags, dlc and
    data length written into ``flags``, ``dlc`` and ``length``.

    ``rec``: rows starting at the record (``headers`` bytes into each object); ``obj_at``,
    ``obj_size``, ``header_size``: each object's offset in the stream, size and header size
    field; ``ends``: where each container's data ends in the stream."""
    if obj_type in (CAN_MESSAGE, CAN_MESSAGE2):        # channel H, flags B, dlc B, id L, data 8s
        bus_flags, code = _field(rec, 2, "u1"), _field(rec, 3, "u1")
        np.right_shift(bus_flags, 7, out=flags)         # 0x80: remote
        flags *= REMOTE
        flags |= (~bus_flags & 1) * RX                  # 0x01: sent
        dlc[:] = code
        np.minimum(code, 8, out=length)
        if len(rec) and int(bus_flags.max()) >= 0x80:
            length[bus_flags >= 0x80] = 0
        return _field(rec, 4, "<u4"), rec[:, 8:16], length
    if obj_type == CAN_ERROR_EXT:                       # channel H, length H, flags L, ecc B, pos B, dlc B, x,
        code = _field(rec, 10, "u1")                    # frame length L, id L, ext flags H, 2x, data 8s
        flags[:] = ERROR | RX
        dlc[:] = code
        np.minimum(code, 8, out=length)
        return _field(rec, 16, "<u4"), rec[:, 24:32], length
    if obj_type == CAN_FD_MESSAGE:                      # channel H, flags B, dlc B, id L, frame length L,
        bus_flags, fd_flags = _field(rec, 2, "u1"), _field(rec, 13, "u1")  # bit count B, FD flags B, valid B,
        remote = (bus_flags & 0x80) != 0                                   # 5x, data 64s
        flags[:] = (np.where(remote, REMOTE, 0) | np.where(bus_flags & 0x01, 0, RX) | np.where(fd_flags & 1, FD, 0)
                    | np.where(fd_flags & 2, BRS, 0) | np.where(fd_flags & 4, ESI, 0))
        length[:] = np.where(remote, 0, np.minimum(_field(rec, 14, "u1"), 64))
        dlc[:] = _fd_dlc(_field(rec, 3, "u1"))
        return _field(rec, 4, "<u4"), rec[:, 20:84], length
    # CAN_FD_MESSAGE_64: channel B, dlc B, valid B, tx count B, id L, frame length L, flags L, 2 bit rates L,
    # 2 time offsets L, bit count H, direction B, ext data offset B, crc L; then the data
    fd_flags, valid = _field(rec, 12, "<u4"), _field(rec, 2, "u1").astype(np.int64)
    remote = (fd_flags & 0x0010) != 0
    flags[:] = (np.where(remote, REMOTE, 0) | np.where(_field(rec, 34, "u1") != 0, 0, RX)
                | np.where(fd_flags & 0x1000, FD, 0) | np.where(fd_flags & 0x2000, BRS, 0)
                | np.where(fd_flags & 0x4000, ESI, 0))
    ext_offset = _field(rec, 35, "u1").astype(np.int64)
    field = np.minimum(valid, np.where(ext_offset != 0, ext_offset, obj_size) - np.asarray(header_size, np.int64) - 40)
    # python-can slices the data of the container parse that holds the object's end
    container_end = ends[np.minimum(np.searchsorted(ends, obj_at + obj_size), ends.size - 1)]
    avail = np.clip(np.minimum(field, container_end - (obj_at + headers + 40)), 0, None)
    dlc[:] = _fd_dlc(_field(rec, 1, "u1"))
    length[:] = np.where(remote, 0, valid)
    return _field(rec, 4, "<u4"), rec[:, 40:], avail

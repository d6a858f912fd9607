"""The decoded output: columns gathered chunk by chunk (``Spool``: the chunk arrays held in
memory up to a byte budget, spilled to raw files on disk past it), then assembled into an
``.npz`` (zip64, stored, zipfile's archive laid out in advance and written straight from the
held arrays, each column's CRC-32 taken as it was spooled) or one CSV per table, each written
to its temporary of ``host_tools.outputs`` (``OutputSet.open``; replaced when the whole decode
succeeded; docs/decoded-format.md).
"""

from __future__ import annotations

import contextlib
import csv
import functools
import io
import os
import shutil
import sys
import tempfile
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from zlib_ng import zlib_ng

from host_tools.exceptions import CommandError
from host_tools.outputs import OutputSet

SPOOL_BLOCK_ROWS = 1 << 20    # rows per block when reading spilled columns back and writing CSV
# Column bytes held in memory before they are spilled to disk: a 10-min 200 Hz classic log's
# output (35 MiB; 64 MiB is ~18 min with the raw IMU messages, ~1 h without) is written straight
# from memory. Peak RSS of decode_log on 0.5 / 1 / 4 h logs (spool session 4, load ~2.5):
# budget 64 MiB 271/284/291 MiB, 128 MiB 274/354/379, 256 MiB 276/392/481 (all on disk, before:
# 1 / 4 h 224/232). Past the budget every byte goes to disk whatever the budget.
SPOOL_MEMORY_BYTES = 64 << 20
_IOV_MAX = os.sysconf("SC_IOV_MAX")    # buffers one os.writev takes
# Bytes of spilled rows read back at a time into one reused buffer to write the .npz: no fresh
# memory for them, below numpy's 4 MiB for huge pages (a write of tens of MB of fresh huge-page
# memory, SPOOL_BLOCK_ROWS of a column, was measured 3-14x slower now and then), and in the cache
# when written.
_READ_BACK_BYTES = 1 << 20


class Spool:
    """Output columns appended chunk by chunk: the arrays themselves are held in memory until
    they total ``memory_bytes``, then every held array is spilled (appended, C-order bytes)
    to its column's raw file in a temporary folder made in ``directory`` at the first spill,
    and holding starts again. So memory stays bounded whatever the log's length, and a log
    whose output fits the budget touches the disk once, when the output is written. Each
    column's CRC-32 is taken as its rows are appended (``crc32``), so that the .npz's is known
    before it is written.

    A context manager: on exit the temporary folder (if any) is removed. Writing the spill
    files fails as ``CommandError`` (one line: a full disk, a file size limit).
    """

    def __init__(self, directory: Path, prefix: str = ".spool.", memory_bytes: int | None = None):
        self.directory, self.prefix = Path(directory), prefix
        self.memory_bytes = SPOOL_MEMORY_BYTES if memory_bytes is None else memory_bytes
        self.columns: dict[str, tuple[np.dtype, tuple[int, ...], int]] = {}  # dtype, row shape, rows
        self._held: dict[str, list[np.ndarray]] = {}   # the rows after the spilled ones, in order
        self._held_bytes = 0
        self._spilled: dict[str, int] = {}             # rows in the column's raw file
        self._crc: dict[str, int] = {}                 # CRC-32 of the column's bytes so far
        self._files: dict[str, Path] = {}
        self._dir: Path | None = None

    def __enter__(self) -> Spool:
        return self

    def __exit__(self, *exc) -> None:
        self._held.clear()
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def append(self, key: str, values: np.ndarray) -> None:
        """Add rows to column ``key``. The array is held, not copied (unless it is a view of
        a buffer more than twice its size, which it would keep alive), the buffer it keeps
        alive counted in the budget: it is made read-only, so that a later write to it fails
        instead of changing the output."""
        values = np.ascontiguousarray(values)
        dtype, tail, rows = self.columns.get(key, (values.dtype, values.shape[1:], 0))
        if values.dtype != dtype or values.shape[1:] != tail:
            raise ValueError(f"spool {key}: {values.dtype}{values.shape[1:]} after {dtype}{tail}")
        self.columns[key] = (dtype, tail, rows + len(values))
        self._held.setdefault(key, [])
        if not len(values):
            return
        alive = _alive_bytes(values)
        if alive > 2 * values.nbytes:
            values = values.copy()
            alive = values.nbytes
        values.flags.writeable = False
        self._crc[key] = zlib_ng.crc32(values, self._crc.get(key, 0))   # (while the rows are in the cache)
        self._held[key].append(values)
        self._held_bytes += alive
        if self._held_bytes > self.memory_bytes:
            self._spill()

    def ensure(self, key: str, dtype, tail: tuple[int, ...] = ()) -> None:
        """Declare an (empty) column so that it is written even when no row comes."""
        if key not in self.columns:
            self.columns[key] = (np.dtype(dtype), tail, 0)
            self._held[key] = []

    def pieces(self, key: str, start: int = 0, stop: int | None = None,
               reuse_bytes: int | None = None) -> Iterator[np.ndarray]:
        """Rows ``start`` to ``stop`` (default: all) of a column, in pieces of any length
        (the spilled rows read back ``SPOOL_BLOCK_ROWS`` at a time, then the held arrays).
        With ``reuse_bytes``, the spilled rows are read back about that many bytes at a time
        into one buffer, reused: each such piece is valid only until the next one is drawn."""
        dtype, tail, total = self.columns[key]
        stop = total if stop is None else stop
        spilled = self._spilled.get(key, 0)
        if start < min(stop, spilled):
            row_bytes = dtype.itemsize * int(np.prod(tail, dtype=np.int64))
            rows = SPOOL_BLOCK_ROWS if reuse_bytes is None else max(reuse_bytes // max(row_bytes, 1), 1)
            buffer = None
            with open(self._file(key), "rb") as f:
                f.seek(start * row_bytes)
                for first in range(start, min(stop, spilled), rows):
                    count = min(rows, min(stop, spilled) - first)
                    block = np.empty((count, *tail), dtype) if buffer is None else buffer[:count]
                    if reuse_bytes is not None:
                        buffer = block             # (the first block is the longest)
                    f.readinto(memoryview(block).cast("B"))
                    yield block
        first = spilled
        for held in self._held[key]:
            if first >= stop:
                break
            low, high = max(start - first, 0), min(stop - first, len(held))
            if low < high:
                yield held[low:high]
            first += len(held)

    def blocks(self, key: str, rows: int = SPOOL_BLOCK_ROWS, start: int = 0,
               stop: int | None = None) -> Iterator[np.ndarray]:
        """Rows ``start`` to ``stop`` (default: all) of a column, exactly ``rows`` at a time
        (the last block shorter), so that blocks of columns of one table line up."""
        gathered: list[np.ndarray] = []
        count = 0
        for piece in self.pieces(key, start, stop):
            while len(piece):
                taken, piece = piece[: rows - count], piece[rows - count:]
                gathered.append(taken)
                count += len(taken)
                if count == rows:
                    yield _joined(gathered)
                    gathered, count = [], 0
        if gathered:
            yield _joined(gathered)

    def in_memory(self, key: str) -> bool:
        """Whether every row of column ``key`` is held in memory (none spilled)."""
        return key not in self._spilled

    def crc32(self, key: str) -> int:
        """The CRC-32 of column ``key``'s bytes (its rows in order, C order), as the zip format
        computes it (zlib-ng's ``crc32``, taken as each array was appended)."""
        return self._crc.get(key, 0)

    def release(self, key: str) -> None:
        """Drop column ``key`` (it has been written): its held arrays are freed and its spill
        file removed at once (its dirty pages dropped, never written back), not at the end."""
        del self.columns[key], self._held[key]
        self._spilled.pop(key, None)
        self._crc.pop(key, None)
        if key in self._files:
            self._files.pop(key).unlink()

    def _file(self, key: str) -> Path:
        if key not in self._files:
            self._files[key] = self._dir / f"{len(self._files)}.bin"
        return self._files[key]

    def _spill(self) -> None:
        """Append every held array to its column's raw file; nothing is held afterwards."""
        try:
            if self._dir is None:
                self._dir = Path(tempfile.mkdtemp(dir=self.directory, prefix=self.prefix))
        except OSError as exc:
            raise CommandError(f"{self.directory}: cannot write there: {exc.strerror or exc}") from None
        with _writing(f"the decode's spill files in {self._dir}"):
            for key, held in self._held.items():
                if held:
                    with open(self._file(key), "ab") as f:
                        for values in held:
                            f.write(values)
                    self._spilled[key] = self._spilled.get(key, 0) + sum(len(v) for v in held)
                    held.clear()
        self._held_bytes = 0


def _alive_bytes(values: np.ndarray) -> int:
    """The bytes of the buffer ``values`` keeps alive: its own, or those of the one it views."""
    base = values.base
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    if base is None:
        return values.nbytes
    try:
        return memoryview(base).nbytes
    except TypeError:
        return sys.maxsize   # (a buffer of unknown size: copied)


def _joined(pieces: list[np.ndarray]) -> np.ndarray:
    return pieces[0] if len(pieces) == 1 else np.concatenate(pieces)


@contextlib.contextmanager
def _writing(what: str) -> Iterator[None]:
    """An ``OSError`` while writing (a full disk: ENOSPC; a file size limit: EFBIG) as one line."""
    try:
        yield
    except OSError as exc:
        raise CommandError(f"cannot write {what}: {exc.strerror or exc}; nothing written") from None


def imu_columns() -> dict[str, tuple[str, tuple[int, ...]]]:
    """dtype and trailing shape of every spooled IMU column (imu_time_s is derived)."""
    return {"imu_sample_counter": ("int64", ()), "imu_rx_time_s": ("float64", ()),
            "imu_dtheta_rad": ("float64", (3,)), "imu_dvel_mps": ("float64", (3,)),
            "imu_gyro_sat": ("bool", (3,)), "imu_accel_sat": ("bool", (3,)),
            "gimbal_outer_deg": ("float64", ()), "gimbal_inner_deg": ("float64", ())}


def _column_blocks(spool: Spool, key: str, rate_hz: float, exact: bool = True) -> Iterator[np.ndarray]:
    """The spooled column ``key`` in blocks (``Spool.blocks``; with ``exact=False`` in pieces
    of any length, ``Spool.pieces``, the spilled rows read back into one reused buffer of
    ``_READ_BACK_BYTES``: each valid until the next is drawn); ``imu_time_s`` derived from the
    counter."""
    rows = spool.blocks if exact else functools.partial(spool.pieces, reuse_bytes=_READ_BACK_BYTES)
    if key == "imu_time_s":
        for block in rows("imu_sample_counter"):
            yield (block + 1) / rate_hz
    else:
        yield from rows(key)


def _output_keys(spool: Spool) -> list[str]:
    imu = ["imu_sample_counter", "imu_time_s", *(k for k in imu_columns() if k != "imu_sample_counter")]
    return imu + [k for k in spool.columns if k not in imu]


def _shape(spool: Spool, key: str) -> tuple[np.dtype, tuple[int, ...]]:
    if key == "imu_time_s":
        return np.dtype(np.float64), (spool.columns["imu_sample_counter"][2],)
    dtype, tail, rows = spool.columns[key]
    return dtype, (rows, *tail)


def write_npz(path: Path, scalars: dict[str, np.ndarray], spool: Spool, rate_hz: float,
              outputs: OutputSet) -> Path:
    """An ``np.load``-able .npz (stored, zip64) of ``scalars`` and every spooled column, written
    to the temporary of ``path`` in ``outputs``; ``spool`` is used up (each column released
    once written). A failed write is a ``CommandError``.

    The archive is the one zipfile writes (``ZipFile.open(name, "w", force_zip64=True)``
    member by member; tested byte for byte), but laid out first, every member's CRC-32 known
    before it is written (``_Member``), so that it is written once, in order, in a few large
    ``os.writev`` calls straight from the spool's arrays (the spilled ones block by block as
    they are read back), into a file whose whole size was reserved (``OutputSet.open``):
    zipfile writes each local header twice, with a seek back, and its data a block at a time.
    """
    when = time.localtime()[:6]
    members = [_Member.of_bytes(f"{key}.npy", when, _npy_file(np.asarray(value))) for key, value in scalars.items()]
    members += [_Member.of_column(spool, key, rate_hz, when) for key in _output_keys(spool)]
    end = 0
    for member in members:
        member.info.header_offset = end
        end += len(member.local_header) + member.info.file_size
    central = _central_directory([m.info for m in members], end)
    with _writing(f"the output in {path.parent}"), outputs.open(path, size=end + len(central)) as f:
        gathered: list[memoryview | bytes] = []
        for member in members:
            gathered += [member.local_header, member.npy_header]
            if isinstance(member.pieces, list):
                gathered += [_bytes_of(piece) for piece in member.pieces]
            else:                                   # spilled rows, read back as they are written
                _write_all(f.fileno(), gathered)
                gathered = []
                for piece in member.pieces():
                    _write_all(f.fileno(), [_bytes_of(piece)])
            member.pieces = []
            if member.column not in (None, "imu_sample_counter"):   # imu_time_s, next, is derived from it
                spool.release("imu_sample_counter" if member.column == "imu_time_s" else member.column)
        _write_all(f.fileno(), [*gathered, central])
    return path


class _Member:
    """One ``.npy`` member of the .npz: its ``ZipInfo`` (stored, as ``ZipFile.open(name, "w")``
    makes it, its CRC-32 set) and local header (``ZipInfo.FileHeader``, zip64), the ``.npy``
    bytes before its data, and its data: a list of the arrays held in memory, or a function
    giving the spilled rows read back; ``column``, the spooled column it is (none: a scalar)."""

    def __init__(self, name: str, when: tuple, npy_header: bytes, pieces, data_bytes: int, crc: int,
                 column: str | None = None):
        self.info = zipfile.ZipInfo(name, date_time=when)
        self.info.external_attr = 0o600 << 16          # (as zipfile's _open_to_write sets it)
        self.info.file_size = self.info.compress_size = len(npy_header) + data_bytes
        self.info.CRC = crc
        self.local_header = self.info.FileHeader(True)
        self.npy_header, self.pieces, self.column = npy_header, pieces, column

    @classmethod
    def of_bytes(cls, name: str, when: tuple, data: bytes) -> _Member:
        return cls(name, when, data, [], 0, zlib_ng.crc32(data))

    @classmethod
    def of_column(cls, spool: Spool, key: str, rate_hz: float, when: tuple) -> _Member:
        """The spooled column ``key`` (its CRC combined from the spool's), or ``imu_time_s``,
        derived from the counter (its CRC computed here: held, the derived arrays are kept;
        spilled, they are derived again as they are written)."""
        dtype, shape = _shape(spool, key)
        header = _npy_header(dtype, shape)
        data_bytes = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
        held = spool.in_memory("imu_sample_counter" if key == "imu_time_s" else key)

        def pieces() -> Iterator[np.ndarray]:
            return _column_blocks(spool, key, rate_hz, exact=False)
        data = list(pieces()) if held else pieces
        if key == "imu_time_s":
            crc = zlib_ng.crc32(header)
            for piece in data if held else pieces():
                crc = zlib_ng.crc32(piece, crc)
        else:
            crc = zlib_ng.crc32_combine(zlib_ng.crc32(header), spool.crc32(key), data_bytes)
        return cls(f"{key}.npy", when, header, data, data_bytes, crc, column=key)


def _npy_file(value: np.ndarray) -> bytes:
    """The ``.npy`` file of ``value``: ``np.save``'s bytes (tested), from numpy's public header
    functions (half the time of ``write_array``: ~1 ms for a decode's 112 scalars)."""
    if value.dtype.hasobject:
        raise ValueError(f"{value.dtype}: an object array is not written (np.save's allow_pickle=False)")
    buffer = io.BytesIO()
    header = np.lib.format.header_data_from_array_1_0(value)
    np.lib.format.write_array_header_1_0(buffer, header)
    return buffer.getvalue() + value.tobytes("A")    # ("A": Fortran order exactly when the header says so)


def _npy_header(dtype: np.dtype, shape: tuple[int, ...]) -> bytes:
    """The ``.npy`` header (version 2.0) of a C-order array of ``dtype`` and ``shape``."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_2_0(buffer, {"descr": np.lib.format.dtype_to_descr(dtype),
                                                  "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def _bytes_of(piece: np.ndarray) -> memoryview:
    """The bytes of a C-contiguous array, without a copy."""
    return memoryview(piece.reshape(-1).view(np.uint8))


def _write_all(fd: int, buffers: list[memoryview | bytes]) -> None:
    """``os.writev`` until every byte is written (a write may be short; IOV_MAX buffers a call)."""
    first = 0
    while first < len(buffers):
        done = os.writev(fd, buffers[first:first + _IOV_MAX])
        while first < len(buffers) and done >= len(buffers[first]):
            done -= len(buffers[first])
            first += 1
        if done:
            buffers[first] = memoryview(buffers[first])[done:]


def _central_directory(infos: list[zipfile.ZipInfo], start: int) -> bytes:
    """zipfile's central directory and end records for ``infos`` (zip64 where needed), as
    they follow the members' data, which ends at byte ``start``.

    zipfile has no public way to add a member already written: the infos are appended to
    ``ZipFile.filelist`` and ``NameToInfo`` (undocumented, what ``_ZipWriteFile.close``
    does; CPython 3.11 zipfile.py), and the ``ZipFile`` closed on an in-memory file that
    starts at ``start``. Tested: the archive is byte for byte the one zipfile writes.
    """
    buffer = _BytesAt(start)
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        for info in infos:
            archive.filelist.append(info)
            archive.NameToInfo[info.filename] = info
    return buffer.getvalue()


class _BytesAt(io.BytesIO):
    """An in-memory file whose first byte is at position ``start`` (``tell`` and ``seek``)."""

    def __init__(self, start: int):
        super().__init__()
        self.start = start

    def tell(self) -> int:
        return self.start + super().tell()

    def seek(self, position: int, whence: int = io.SEEK_SET) -> int:
        if whence == io.SEEK_SET:
            position -= self.start
        return self.start + super().seek(position, whence)


_IMU_CSV = (("imu_sample_counter", ["sample_counter"]), ("imu_time_s", ["time_s"]),
            ("imu_rx_time_s", ["rx_time_s"]),
            ("imu_dtheta_rad", ["dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad"]),
            ("imu_dvel_mps", ["dvel_x_mps", "dvel_y_mps", "dvel_z_mps"]),
            ("imu_gyro_sat", ["gyro_sat_x", "gyro_sat_y", "gyro_sat_z"]),
            ("imu_accel_sat", ["accel_sat_x", "accel_sat_y", "accel_sat_z"]),
            ("gimbal_outer_deg", ["gimbal_outer_deg"]), ("gimbal_inner_deg", ["gimbal_inner_deg"]))


def _write_table_csv(outputs: OutputSet, path: Path, header: list[str], keys: list[str], spool: Spool,
                     rate_hz: float) -> Path:
    with outputs.open(path, "w", newline="") as f:
        f.write(",".join(header) + "\n")
        streams = [_column_blocks(spool, key, rate_hz) for key in keys]
        for blocks in zip(*streams):
            columns = [b.reshape(len(b), -1) for b in blocks]
            formats = [("%d" if c.dtype.kind in "biu" else "%.17g") for c in columns for _ in range(c.shape[1])]
            np.savetxt(f, np.hstack([c.astype(np.float64) for c in columns]), fmt=formats, delimiter=",")
    return path


def write_csvs(path: Path, scalars: dict[str, np.ndarray], spool: Spool, rate_hz: float,
               outputs: OutputSet) -> list[Path]:
    """OUT.imu.csv, OUT.gaps.csv, OUT.<Message>.csv and OUT.summary.csv (the scalars), each
    written to its temporary in ``outputs`` (``OutputSet.open``; which holds the first three
    already; the per-message ones are added here). A failed write is a ``CommandError``."""
    with _writing(f"the output in {path.parent}"):
        return _write_csvs(path, scalars, spool, rate_hz, outputs)


def _write_csvs(path: Path, scalars: dict[str, np.ndarray], spool: Spool, rate_hz: float,
                outputs: OutputSet) -> list[Path]:
    base = path.with_suffix("")
    imu, gaps, summary = (base.with_name(f"{base.name}.{table}.csv") for table in ("imu", "gaps", "summary"))
    _write_table_csv(outputs, imu, [h for _, hs in _IMU_CSV for h in hs], [k for k, _ in _IMU_CSV], spool, rate_hz)
    with outputs.open(gaps, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["start_counter", "length", "reason", "run"])
        writer.writerows(zip(scalars["gap_start_counter"].tolist(), scalars["gap_length"].tolist(),
                             scalars["gap_reason"].tolist(), scalars["gap_run"].tolist()))
    written = [imu, gaps]
    messages: dict[str, list[str]] = {}
    for key in spool.columns:
        if key.startswith("msg."):
            _, name, signal = key.split(".", 2)
            messages.setdefault(name, []).append(signal)
    for name, signals in messages.items():
        ordered = ["time_s"] + [s for s in signals if s != "time_s"]
        table = outputs.add(base.with_name(f"{base.name}.{name}.csv"), "-o")
        _write_table_csv(outputs, table, ordered, [f"msg.{name}.{s}" for s in ordered], spool, rate_hz)
        written.append(table)
    with outputs.open(summary, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["key", "value"])
        for key, value in scalars.items():
            if value.ndim == 0:
                writer.writerow([key, value.item()])
        for frame_id, count in zip(scalars["unknown_ids"].tolist(), scalars["unknown_counts"].tolist()):
            writer.writerow([f"unknown.0x{frame_id:X}", count])
        for key in ("imu_run_start", "reboot_frame_index", "reboot_time_s"):
            writer.writerow([key, " ".join(map(str, scalars[key].tolist()))])
    written.append(summary)
    return written

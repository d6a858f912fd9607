"""The decoded output: columns gathered chunk by chunk (``Spool``: the chunk arrays held in
memory up to a byte budget, spilled to raw files on disk past it), then assembled into an
``.npz`` (zip64, stored, written straight from the held arrays) or one CSV per table, each
written to its temporary of ``host_tools.outputs`` (replaced when the whole decode
succeeded; docs/decoded-format.md).
"""

from __future__ import annotations

import contextlib
import csv
import shutil
import sys
import tempfile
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


class Spool:
    """Output columns appended chunk by chunk: the arrays themselves are held in memory until
    they total ``memory_bytes``, then every held array is spilled (appended, C-order bytes)
    to its column's raw file in a temporary folder made in ``directory`` at the first spill,
    and holding starts again. So memory stays bounded whatever the log's length, and a log
    whose output fits the budget touches the disk once, when the output is written.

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
        self._held[key].append(values)
        self._held_bytes += alive
        if self._held_bytes > self.memory_bytes:
            self._spill()

    def ensure(self, key: str, dtype, tail: tuple[int, ...] = ()) -> None:
        """Declare an (empty) column so that it is written even when no row comes."""
        if key not in self.columns:
            self.columns[key] = (np.dtype(dtype), tail, 0)
            self._held[key] = []

    def pieces(self, key: str, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        """Rows ``start`` to ``stop`` (default: all) of a column, in pieces of any length
        (the spilled rows read back ``SPOOL_BLOCK_ROWS`` at a time, then the held arrays)."""
        dtype, tail, total = self.columns[key]
        stop = total if stop is None else stop
        spilled = self._spilled.get(key, 0)
        if start < min(stop, spilled):
            row_bytes = dtype.itemsize * int(np.prod(tail, dtype=np.int64))
            with open(self._file(key), "rb") as f:
                f.seek(start * row_bytes)
                for first in range(start, min(stop, spilled), SPOOL_BLOCK_ROWS):
                    block = np.empty((min(SPOOL_BLOCK_ROWS, min(stop, spilled) - first), *tail), dtype)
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

    def release(self, key: str) -> None:
        """Drop column ``key`` (it has been written): its held arrays are freed and its spill
        file removed at once (its dirty pages dropped, never written back), not at the end."""
        del self.columns[key], self._held[key]
        self._spilled.pop(key, None)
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


@contextlib.contextmanager
def _zip_crc32_of_zlib_ng() -> Iterator[None]:
    """zipfile computing its CRC-32 with zlib-ng's ``crc32`` instead of zlib's, while the
    ``.npz`` is written.

    zipfile has no parameter for it: ``_ZipWriteFile.write`` calls its module global
    ``zipfile.crc32`` (``zlib.crc32``; CPython 3.11 zipfile.py) on every block it stores,
    so the global is swapped for the duration of the write and restored after. Both compute
    the one CRC-32 of the zip format (ISO-HDLC, the same signature and values: tested), so
    the archive is the same, and another thread using zipfile meanwhile gets the same
    checksums; zlib-ng's is ~13x faster (1.5 ms against 19.5 ms for a 37 MB .npz, best of 10).
    """
    saved = zipfile.crc32
    zipfile.crc32 = zlib_ng.crc32
    try:
        yield
    finally:
        zipfile.crc32 = saved


def imu_columns() -> dict[str, tuple[str, tuple[int, ...]]]:
    """dtype and trailing shape of every spooled IMU column (imu_time_s is derived)."""
    return {"imu_sample_counter": ("int64", ()), "imu_rx_time_s": ("float64", ()),
            "imu_dtheta_rad": ("float64", (3,)), "imu_dvel_mps": ("float64", (3,)),
            "imu_gyro_sat": ("bool", (3,)), "imu_accel_sat": ("bool", (3,)),
            "gimbal_outer_deg": ("float64", ()), "gimbal_inner_deg": ("float64", ())}


def _column_blocks(spool: Spool, key: str, rate_hz: float, exact: bool = True) -> Iterator[np.ndarray]:
    """The spooled column ``key`` in blocks (``Spool.blocks``; with ``exact=False`` in pieces
    of any length, ``Spool.pieces``); ``imu_time_s`` derived from the counter."""
    rows = spool.blocks if exact else spool.pieces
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


def write_npz(path: Path, scalars: dict[str, np.ndarray], spool: Spool, rate_hz: float) -> Path:
    """An ``np.load``-able .npz (stored, zip64) at ``path`` (a temporary of ``host_tools.outputs``),
    each spooled column written piece by piece straight from its arrays (no copy) and then
    released from ``spool`` (which is used up), the CRC by zlib-ng (``_zip_crc32_of_zlib_ng``).
    A failed write is a ``CommandError``."""
    with _writing(f"the output in {path.parent}"), _zip_crc32_of_zlib_ng(), \
            zipfile.ZipFile(path, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        for key, value in scalars.items():
            with archive.open(f"{key}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(value), allow_pickle=False)
        for key in _output_keys(spool):
            dtype, shape = _shape(spool, key)
            header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
            with archive.open(f"{key}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array_header_2_0(f, header)
                for piece in _column_blocks(spool, key, rate_hz, exact=False):
                    f.write(piece)
            if key != "imu_sample_counter":    # imu_time_s, next, is derived from it
                spool.release("imu_sample_counter" if key == "imu_time_s" else key)
    return path


_IMU_CSV = (("imu_sample_counter", ["sample_counter"]), ("imu_time_s", ["time_s"]),
            ("imu_rx_time_s", ["rx_time_s"]),
            ("imu_dtheta_rad", ["dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad"]),
            ("imu_dvel_mps", ["dvel_x_mps", "dvel_y_mps", "dvel_z_mps"]),
            ("imu_gyro_sat", ["gyro_sat_x", "gyro_sat_y", "gyro_sat_z"]),
            ("imu_accel_sat", ["accel_sat_x", "accel_sat_y", "accel_sat_z"]),
            ("gimbal_outer_deg", ["gimbal_outer_deg"]), ("gimbal_inner_deg", ["gimbal_inner_deg"]))


def _write_table_csv(path: Path, header: list[str], keys: list[str], spool: Spool, rate_hz: float) -> Path:
    with open(path, "w", newline="") as f:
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
    written to its temporary in ``outputs`` (which holds the first three already; the
    per-message ones are added here). A failed write is a ``CommandError``."""
    with _writing(f"the output in {path.parent}"):
        return _write_csvs(path, scalars, spool, rate_hz, outputs)


def _write_csvs(path: Path, scalars: dict[str, np.ndarray], spool: Spool, rate_hz: float,
                outputs: OutputSet) -> list[Path]:
    base = path.with_suffix("")
    imu, gaps, summary = (base.with_name(f"{base.name}.{table}.csv") for table in ("imu", "gaps", "summary"))
    _write_table_csv(outputs.temporary(imu), [h for _, hs in _IMU_CSV for h in hs], [k for k, _ in _IMU_CSV],
                     spool, rate_hz)
    with open(outputs.temporary(gaps), "w", newline="") as f:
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
        _write_table_csv(outputs.temporary(table), ordered, [f"msg.{name}.{s}" for s in ordered], spool, rate_hz)
        written.append(table)
    with open(outputs.temporary(summary), "w", newline="") as f:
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

"""The decoded output: columns spooled to disk chunk by chunk (``Spool``), then assembled
into an ``.npz`` (zip64, stored, streamed in blocks) or one CSV per table, each written
to its temporary of ``host_tools.outputs`` (replaced when the whole decode succeeded;
docs/decoded-format.md).
"""

from __future__ import annotations

import csv
import shutil
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from host_tools.outputs import OutputSet

SPOOL_BLOCK_ROWS = 1 << 20    # rows per block when assembling the output


class Spool:
    """Columns appended chunk by chunk to raw files (C-order bytes) in a temporary directory."""

    def __init__(self, directory: Path):
        self.dir = directory
        self.columns: dict[str, tuple[np.dtype, tuple[int, ...], int]] = {}  # dtype, row shape, rows
        self._files: dict[str, Path] = {}

    def raw_file(self, key: str) -> Path:
        if key not in self._files:
            self._files[key] = self.dir / f"{len(self._files)}.bin"
        return self._files[key]

    def append(self, key: str, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values)
        dtype, tail, rows = self.columns.get(key, (values.dtype, values.shape[1:], 0))
        if values.dtype != dtype or values.shape[1:] != tail:
            raise ValueError(f"spool {key}: {values.dtype}{values.shape[1:]} after {dtype}{tail}")
        with open(self.raw_file(key), "ab") as f:
            f.write(values.tobytes())
        self.columns[key] = (dtype, tail, rows + len(values))

    def ensure(self, key: str, dtype, tail: tuple[int, ...] = ()) -> None:
        """Declare an (empty) column so that it is written even when no row comes."""
        if key not in self.columns:
            self.columns[key] = (np.dtype(dtype), tail, 0)
            self.raw_file(key).touch()

    def blocks(self, key: str, rows: int = SPOOL_BLOCK_ROWS, start: int = 0,
               stop: int | None = None) -> Iterator[np.ndarray]:
        """Rows ``start`` to ``stop`` (default: all) of a column, ``rows`` at a time."""
        dtype, tail, total = self.columns[key]
        stop = total if stop is None else stop
        row_bytes = dtype.itemsize * int(np.prod(tail, dtype=np.int64))
        with open(self.raw_file(key), "rb") as f:
            f.seek(start * row_bytes)
            for first in range(start, stop, rows):
                count = min(rows, stop - first)
                yield np.frombuffer(f.read(count * row_bytes), dtype=dtype).reshape((-1, *tail))


def imu_columns() -> dict[str, tuple[str, tuple[int, ...]]]:
    """dtype and trailing shape of every spooled IMU column (imu_time_s is derived)."""
    return {"imu_sample_counter": ("int64", ()), "imu_rx_time_s": ("float64", ()),
            "imu_dtheta_rad": ("float64", (3,)), "imu_dvel_mps": ("float64", (3,)),
            "imu_gyro_sat": ("bool", (3,)), "imu_accel_sat": ("bool", (3,)),
            "gimbal_outer_deg": ("float64", ()), "gimbal_inner_deg": ("float64", ())}


def _column_blocks(spool: Spool, key: str, rate_hz: float) -> Iterator[np.ndarray]:
    """The spooled column ``key`` block by block; ``imu_time_s`` derived from the counter."""
    if key == "imu_time_s":
        for block in spool.blocks("imu_sample_counter"):
            yield (block + 1) / rate_hz
    else:
        yield from spool.blocks(key)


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
    each spooled column streamed in blocks."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        for key, value in scalars.items():
            with archive.open(f"{key}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(value), allow_pickle=False)
        for key in _output_keys(spool):
            dtype, shape = _shape(spool, key)
            header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
            with archive.open(f"{key}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array_header_2_0(f, header)
                if key == "imu_time_s":
                    for block in _column_blocks(spool, key, rate_hz):
                        f.write(block.tobytes())
                else:
                    with open(spool.raw_file(key), "rb") as raw:
                        shutil.copyfileobj(raw, f, 16 << 20)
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
    per-message ones are added here)."""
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

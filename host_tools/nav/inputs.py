"""The navigation's input: the decoded IMU stream (``docs/decoded-format.md``), checked.

:func:`load_stream` reads a ``rins-host decode`` npz, :func:`stream_from_arrays` checks
decoded arrays (the caller decodes a raw log first: navigation reads decoded data only,
and never loads the DBC: the caller names the DBC version it speaks). Both refuse, with
one line, data without IMU samples, without encoder angles, from another DBC version,
or holding a non-finite value (naming the key and the row).
:func:`contiguous_chunks` turns the stream into gap-free chunks by the gap rule below,
so every model sees one sample per sample interval.

Sample timing (``firmware_sim/imu.py``, ``docs/decoded-format.md``): sample k's
increments cover [k / rate, (k + 1) / rate) and its encoder angles are latched at the
end of that interval, its time (k + 1) / rate (:func:`sample_time_s`).

Gap rule (lost, CRC-failed or incomplete samples, found from the sample counter): a
gap of at most ``max_gap_samples`` is bridged by holding the last rate, i.e. each
missing sample repeats the last received angle and velocity increments; the encoder
angles are interpolated linearly in time across the gap. A longer gap is refused
(:class:`GapTooLong`). Every bridged gap is reported with its effect: the hold assumes
that the gimbal kept turning as in the last received sample; the difference between
that gimbal rotation and the one the encoders show across the gap is the attitude error
the bridge injects (rad; the earth rate and the sensor errors are held correctly, to
first order). Zero rotation is never assumed.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from host_tools.exceptions import CommandError, UsageError, no_such_file
from host_tools.nav.error_forcing import gimbal_rotation_p

#: Default largest gap bridged by the hold rule, samples.
DEFAULT_MAX_GAP_SAMPLES = 10
#: Default chunk length, samples (memory per chunk about 100 MB at most).
DEFAULT_CHUNK_SAMPLES = 1 << 19

_REQUIRED_IMU_KEYS = ("imu_rate_hz", "imu_sample_counter", "imu_dtheta_rad", "imu_dvel_mps")
_ENCODER_KEYS = ("gimbal_outer_deg", "gimbal_inner_deg")


def sample_time_s(sample_counter, rate_hz: float):
    """Time of sample k on the device's simulation clock: the end of its interval, (k + 1) / rate."""
    return (np.asarray(sample_counter) + 1.0) / rate_hz


def output_mask(chunk: "ImuChunk", output_every: int) -> np.ndarray:
    """The received samples whose time is a multiple of ``output_every`` sample intervals."""
    return chunk.real & ((chunk.sample_counter + 1) % output_every == 0)


def output_every_samples(rate_hz: float, output_interval_s: float) -> int:
    """Samples between two output samples (at least 1)."""
    return max(1, int(round(rate_hz * output_interval_s)))


class GapTooLong(CommandError):
    """A gap in the IMU stream longer than the gap rule bridges."""


@dataclass
class ImuStream:
    """A decoded IMU stream: arrays in memory or :class:`FileColumn` (read chunk by chunk).

    Arrays: ``sample_counter`` (N,) int64 unwrapped; ``dtheta_rad``, ``dvel_mps`` (N, 3)
    platform frame; ``outer_deg``, ``inner_deg`` (N,) unwrapped encoder angles.
    ``gap_reasons`` maps a gap's first missing counter to its decode reason.
    """

    rate_hz: float
    sample_counter: np.ndarray
    dtheta_rad: np.ndarray
    dvel_mps: np.ndarray
    outer_deg: np.ndarray
    inner_deg: np.ndarray
    gap_reasons: dict[int, str] = field(default_factory=dict)
    dbc_version: str = ""
    source: str = ""
    run: int = 1                # which run of the device (the decode splits the stream at a reboot)
    runs: int = 1
    decode_stopped_at: str = ""  # the decode stopped early there (a cut or corrupt log)

    def __len__(self) -> int:
        return len(self.sample_counter)

    def slices(self, chunk_samples: int = DEFAULT_CHUNK_SAMPLES, first: int = 0) -> Iterator["ImuChunk"]:
        """The stream from row ``first`` on as consecutive :class:`ImuChunk` views."""
        for start in range(first, len(self), chunk_samples):
            stop = start + chunk_samples
            yield ImuChunk(self.sample_counter[start:stop], self.dtheta_rad[start:stop],
                           self.dvel_mps[start:stop], self.outer_deg[start:stop],
                           self.inner_deg[start:stop])


@dataclass
class ImuChunk:
    """Consecutive received samples (the counter may jump at gaps); ``real`` marks received ones."""

    sample_counter: np.ndarray
    dtheta_rad: np.ndarray
    dvel_mps: np.ndarray
    outer_deg: np.ndarray
    inner_deg: np.ndarray
    real: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.sample_counter)


@dataclass(frozen=True)
class GapReport:
    """One bridged gap and its effect.

    ``held_rotation_rad``: magnitude of the rotation the hold rule assumed (all of it);
    ``encoder_rotation_rad``: the gimbal rotation the encoders show over the missing
    intervals; ``attitude_effect_rad``: norm of the difference between the gimbal
    rotation the hold assumed and the encoders' (platform frame), the attitude error the
    bridge injects.
    """

    start_counter: int
    length: int
    duration_s: float
    reason: str
    held_rotation_rad: float
    encoder_rotation_rad: float
    attitude_effect_rad: float


_CHECK_ROWS = 1 << 20   # rows per block of the checks (bounded temporaries on long files)


#: Largest magnitude of one sample's increment, far beyond what the DBC's signals can carry
#: (ImuFd: 0.215 rad, 2.15 m/s): a larger one is a damaged file, not an IMU sample.
MAX_INCREMENT = {"imu_dtheta_rad": 1.0, "imu_dvel_mps": 100.0}


def _check_finite(name: str, values: np.ndarray, bound: float = np.inf) -> None:
    """Refuse the first non-finite value (or one beyond ``bound`` in magnitude), naming its row (and column)."""
    for start in range(0, len(values), _CHECK_ROWS):
        block = values[start:start + _CHECK_ROWS]
        bad = ~np.isfinite(block) | (np.abs(block) > bound)
        if bad.any():
            first = np.argwhere(bad)[0]
            where = f"row {start + int(first[0])}" + (f", column {int(first[1])}" if values.ndim > 1 else "")
            value = float(block[tuple(first)])
            what = "non-finite value" if not np.isfinite(value) else f"impossible value {value:g} (|x| > {bound:g})"
            raise UsageError(f"{what} in {name} at {where}")


def _check_increasing(source: str, counter: np.ndarray) -> None:
    for start in range(0, len(counter) - 1, _CHECK_ROWS):
        steps = np.diff(counter[start:start + _CHECK_ROWS + 1])
        if (steps <= 0).any():
            row = start + int(np.argmax(steps <= 0)) + 1
            raise UsageError(f"{source}: imu_sample_counter does not increase at row {row}")


def _as(values, dtype):
    """An array (or a FileColumn, kept on file) with the given dtype."""
    return values.astype(dtype) if isinstance(values, FileColumn) else np.asarray(values, dtype=dtype)


def stream_from_arrays(data, source: str = "<arrays>", *, host_dbc_version: str, run: int = 1) -> ImuStream:
    """Check decoded arrays (a mapping with the keys of ``docs/decoded-format.md``) and wrap them.

    Parameters
    ----------
    data : mapping
        The decoded arrays (ndarray or :class:`FileColumn`).
    source : str
        Where they come from, for the messages.
    host_dbc_version : str
        "major.minor" of the DBC this host speaks; ``data["dbc_version"]`` must equal it.
    run : int
        Which run of the device, counted from 1, when the decode split the stream at
        reboots (``imu_run_start``).

    Raises
    ------
    UsageError
        One line: no IMU data, no encoder angles, a DBC version other than
        ``host_dbc_version``, a non-finite or impossible value (key and row named), counters
        not increasing, a run that is not there.
    """
    keys = set(data.keys())
    missing = [k for k in _REQUIRED_IMU_KEYS if k not in keys]
    if missing or len(data["imu_sample_counter"]) == 0:
        raise UsageError(f"{source}: no IMU data"
                         + (f" (missing {', '.join(missing)})" if missing else " (0 samples)"))
    if any(k not in keys for k in _ENCODER_KEYS):
        raise UsageError(f"{source}: no encoder angles (gimbal_outer_deg/gimbal_inner_deg missing)")
    ours = host_dbc_version
    theirs = str(data["dbc_version"]) if "dbc_version" in keys else ""
    if theirs != ours:
        raise UsageError(f"{source}: decoded with DBC version {theirs or '(none)'!r}, "
                         f"this host speaks {ours!r}")
    rate_hz = float(np.asarray(data["imu_rate_hz"]))
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise UsageError(f"{source}: imu_rate_hz = {rate_hz!r}: must be a positive number")
    counter = _as(data["imu_sample_counter"], np.int64)
    arrays = {k: _as(data[k], np.float64) for k in ("imu_dtheta_rad", "imu_dvel_mps") + _ENCODER_KEYS}
    n = len(counter)
    for name, values in arrays.items():
        want = (n, 3) if name.startswith("imu_") else (n,)
        if values.shape != want:
            raise UsageError(f"{source}: {name} has shape {values.shape}, expected {want}")
    starts = [int(x) for x in np.atleast_1d(np.asarray(data["imu_run_start"]))] if "imu_run_start" in keys else [0]
    if not 1 <= run <= len(starts):
        raise UsageError(f"{source}: --run {run}: the file holds {len(starts)} run(s) of the device")
    if len(starts) > 1:
        rows = slice(starts[run - 1], starts[run] if run < len(starts) else n)
        counter = np.asarray(counter[rows])
        arrays = {k: np.asarray(v[rows]) for k, v in arrays.items()}
        if len(counter) == 0:
            raise UsageError(f"{source}: run {run} of the device holds no IMU sample")
    for name, values in arrays.items():
        _check_finite(f"{source}: {name}", values, MAX_INCREMENT.get(name, np.inf))
    _check_increasing(source, counter)
    reasons: dict[int, str] = {}
    if "gap_start_counter" in keys:
        gap_runs = np.asarray(data["gap_run"]).tolist() if "gap_run" in keys else None
        for i, (start, reason) in enumerate(zip(np.asarray(data["gap_start_counter"]).tolist(),
                                                np.asarray(data.get("gap_reason", [])).tolist())):
            if gap_runs is None or gap_runs[i] == run - 1:
                reasons[int(start)] = str(reason)
    stopped = str(np.asarray(data["decode_stopped_at"])) if "decode_stopped_at" in keys else ""
    return ImuStream(rate_hz, counter, arrays["imu_dtheta_rad"], arrays["imu_dvel_mps"],
                     arrays["gimbal_outer_deg"], arrays["gimbal_inner_deg"], reasons, theirs, source,
                     run, len(starts), stopped)


def load_decoded(path: str | os.PathLike) -> dict:
    """The arrays of a decoded npz (``rins-host decode``'s output; stored columns are read on
    demand, see :func:`npz_arrays`), unchecked."""
    where = os.fspath(path)
    if not Path(where).is_file():
        raise no_such_file(where)
    try:
        return npz_arrays(where)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise UsageError(f"{where}: not a readable npz: {exc}") from None


def load_stream(path: str | os.PathLike, *, host_dbc_version: str, run: int = 1) -> ImuStream:
    """Read a decoded npz (:func:`load_decoded`) and check it (:func:`stream_from_arrays`)."""
    where = os.fspath(path)
    data = load_decoded(where)
    try:               # the npz's columns are read from the file here
        return stream_from_arrays(data, where, host_dbc_version=host_dbc_version, run=run)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise UsageError(f"{where}: not a readable npz: {exc}") from None


class FileColumn:
    """One array of an npz member stored uncompressed, read from the file block by block.

    Slicing reads just that block (``np.fromfile`` at its offset), so a 24-hour decoded
    file is never held in memory; ``np.asarray(column)`` reads it all (small files, tests).
    """

    def __init__(self, path: str, offset: int, dtype: np.dtype, shape: tuple[int, ...],
                 target: np.dtype | None = None):
        self.path, self.offset, self.dtype, self.shape = path, offset, np.dtype(dtype), shape
        self.target = np.dtype(target) if target is not None else self.dtype
        self.ndim = len(shape)
        self._row = int(np.prod(shape[1:], dtype=np.int64))

    def __len__(self) -> int:
        return self.shape[0]

    def astype(self, dtype) -> "FileColumn":
        """The same column converted to ``dtype`` as it is read."""
        return FileColumn(self.path, self.offset, self.dtype, self.shape, dtype)

    def __getitem__(self, rows: slice | int) -> np.ndarray:
        if isinstance(rows, (int, np.integer)):          # one row, as numpy indexes it
            index = int(rows) + (len(self) if rows < 0 else 0)
            if not 0 <= index < len(self):
                raise IndexError(f"row {int(rows)} out of range for {len(self)} rows")
            return self[index:index + 1][0]
        if not isinstance(rows, slice) or rows.step not in (None, 1):
            raise TypeError("FileColumn supports contiguous row slices and single rows only")
        start, stop, _ = rows.indices(len(self))
        count = max(0, stop - start) * self._row
        block = np.fromfile(self.path, dtype=self.dtype, count=count,
                            offset=self.offset + start * self._row * self.dtype.itemsize)
        return block.reshape((-1,) + self.shape[1:]).astype(self.target, copy=False)

    def __array__(self, dtype=None, copy=None):
        whole = self[:]
        return whole if dtype is None else whole.astype(dtype, copy=False)


def npz_arrays(path: str) -> dict:
    """The arrays of an npz: members stored uncompressed (as ``rins-host decode`` writes
    them) with more than one dimension or element as :class:`FileColumn` (read on
    demand), the others read."""
    arrays: dict = {}
    with zipfile.ZipFile(path) as archive, open(path, "rb") as raw:
        for info in archive.infolist():
            if not info.filename.endswith(".npy"):
                continue
            column = _file_column(raw, path, info) if info.compress_type == zipfile.ZIP_STORED else None
            if column is None:
                with archive.open(info) as member:
                    column = np.lib.format.read_array(member, allow_pickle=False)
            arrays[info.filename[:-4]] = column
    return arrays


def _file_column(raw, path: str, info: zipfile.ZipInfo) -> FileColumn | None:
    """Locate one stored .npy member (local header: 30 bytes, then name and extra field)."""
    raw.seek(info.header_offset)
    local = raw.read(30)
    name_len, extra_len = int.from_bytes(local[26:28], "little"), int.from_bytes(local[28:30], "little")
    raw.seek(info.header_offset + 30 + name_len + extra_len)
    version = np.lib.format.read_magic(raw)
    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                   else np.lib.format.read_array_header_2_0)
    shape, fortran, dtype = read_header(raw)
    if dtype.hasobject or fortran or len(shape) == 0:
        return None
    return FileColumn(path, raw.tell(), dtype, shape)


class _Bridge:
    """The gap rule applied across chunk boundaries (state: the last two received samples)."""

    def __init__(self, rate_hz: float, max_gap_samples: int, gap_reasons: dict[int, str]):
        self.dt = 1.0 / rate_hz
        self.max_gap = max_gap_samples
        self.reasons = gap_reasons
        self.last: ImuChunk | None = None          # the last received sample
        self.before_last_deg = (0.0, 0.0)          # encoder angles of the one before it
        self.reports: list[GapReport] = []

    def start(self, first: ImuChunk) -> ImuChunk:
        self.last = ImuChunk(first.sample_counter[:1], first.dtheta_rad[:1], first.dvel_mps[:1],
                             first.outer_deg[:1], first.inner_deg[:1])
        self.before_last_deg = (float(first.outer_deg[0]), float(first.inner_deg[0]))
        return self.last

    def fill(self, chunk: ImuChunk) -> ImuChunk:
        """Return ``chunk`` with missing samples inserted (``real`` False there)."""
        last = self.last
        outer = np.concatenate([[self.before_last_deg[0]], last.outer_deg, chunk.outer_deg])
        inner = np.concatenate([[self.before_last_deg[1]], last.inner_deg, chunk.inner_deg])
        self.before_last_deg = (float(outer[-2]), float(inner[-2]))
        self.last = ImuChunk(chunk.sample_counter[-1:], chunk.dtheta_rad[-1:], chunk.dvel_mps[-1:],
                             chunk.outer_deg[-1:], chunk.inner_deg[-1:])
        counter = np.concatenate([last.sample_counter, chunk.sample_counter])
        steps = np.diff(counter)
        if (steps == 1).all():
            return ImuChunk(chunk.sample_counter, chunk.dtheta_rad, chunk.dvel_mps,
                            chunk.outer_deg, chunk.inner_deg, np.ones(len(chunk), bool))
        dtheta = np.concatenate([last.dtheta_rad, chunk.dtheta_rad])
        dvel = np.concatenate([last.dvel_mps, chunk.dvel_mps])
        for j in np.flatnonzero(steps > 1):
            # angles: [j] before the held sample, [j + 1] the held sample, [j + 2] after the gap
            self._report(int(counter[j]), int(steps[j]) - 1, dtheta[j], outer[j:j + 3], inner[j:j + 3])
        # each received sample j+1 is preceded by steps[j]-1 copies of sample j (rate hold)
        src = np.repeat(np.arange(len(steps)), steps)
        ends = np.cumsum(steps) - 1
        src[ends] += 1
        real = np.zeros(len(src), bool)
        real[ends] = True
        filled_counter = counter[0] + 1 + np.arange(len(src), dtype=np.int64)
        return ImuChunk(filled_counter, dtheta[src], dvel[src],
                        np.interp(filled_counter, counter, outer[1:]),
                        np.interp(filled_counter, counter, inner[1:]), real)

    def _report(self, held_counter: int, length: int, dtheta_held, outer_deg, inner_deg):
        start = held_counter + 1
        if length > self.max_gap:
            raise GapTooLong(f"gap of {length} samples ({length * self.dt:.3f} s) at sample counter "
                             f"{start} ({self.reasons.get(start, 'missing')}): longer than the "
                             f"{self.max_gap}-sample hold rule bridges (--max-gap)")
        outer, inner = np.radians(outer_deg), np.radians(inner_deg)
        d_outer, d_inner = np.diff(outer), np.diff(inner)
        mid_inner = inner[:-1] + 0.5 * d_inner
        rotation = gimbal_rotation_p(d_outer, d_inner, mid_inner)
        held_gimbal = length * rotation[0]
        # the encoders' gimbal rotation over the missing intervals: length of the length+1 intervals
        encoder_gimbal = rotation[1] * length / (length + 1.0)
        self.reports.append(GapReport(start, length, length * self.dt, self.reasons.get(start, "missing"),
                                      float(np.linalg.norm(dtheta_held) * length),
                                      float(np.linalg.norm(encoder_gimbal)),
                                      float(np.linalg.norm(held_gimbal - encoder_gimbal))))


def contiguous_chunks(chunks, rate_hz: float, max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES,
                      gap_reasons: dict[int, str] | None = None):
    """Split off the first sample and yield gap-free chunks by the gap rule.

    Returns ``(first, iterator, reports)``: ``first`` is the first received sample (an
    :class:`ImuChunk` of length 1: the initial attitude comes from its encoder angles
    and its increments seed the coning and sculling terms), ``iterator`` yields the
    following samples as gap-free chunks (``real`` marks received ones), and
    ``reports`` is the list of :class:`GapReport` that fills as the iterator runs.
    """
    bridge = _Bridge(rate_hz, max_gap_samples, gap_reasons or {})
    chunks = iter(chunks)
    head = next(chunks, None)
    if head is None or len(head) == 0:
        raise UsageError("no IMU data")
    first = bridge.start(head)

    def rest():
        if len(head) > 1:
            yield bridge.fill(ImuChunk(head.sample_counter[1:], head.dtheta_rad[1:], head.dvel_mps[1:],
                                       head.outer_deg[1:], head.inner_deg[1:]))
        for chunk in chunks:
            if len(chunk):
                yield bridge.fill(chunk)

    return first, rest(), bridge.reports

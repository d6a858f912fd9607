"""Decode a CAN log: integrity per message, the IMU stream reassembled by sample counter,
the gap table, written as ``docs/decoded-format.md`` describes (npz or csv).

Streaming, so memory does not grow with the log: frames are read in chunks of
``CHUNK_FRAMES`` (``host_tools.canbus.logs.read_log``), grouped by ID, checked and decoded with
numpy (``host_tools.contract.e2e``, ``host_tools.contract.layouts``), and every output column
is appended to a spool file on disk; the output is assembled from the spool files at
the end, block by block.

Integrity rule per message (the DBC's E2E rule; the counter rule is
``host_tools.contract.e2e.CounterCheck``, the one ``inspect`` uses too): a frame of a
known ID with the wrong length, or whose Crc fails, is excluded and counted
(``length_errors``, ``crc_errors``). Among the frames that pass, a Counter that is not
the previous intact one + 1 (mod its width) is a ``counter_errors`` event; a repeated
Counter (the same value again) is excluded as a stale repetition, any other jump
(frames lost or corrupt in between) keeps the frame, whose CRC proves it intact.

IMU reassembly:

- classic: ImuClassicX/Y/Z and ImuClassicGimbal of one sample share Counter = low 12
  bits of the sample counter. Each message's 12-bit counters are unwrapped to the
  full counter as the smallest value, consistent with the 12 bits, that keeps the
  stream increasing and is at least the ``SampleCounter`` of the latest ImuSync seen
  minus ``SYNC_WINDOW_SAMPLES`` (ImuSync names the latest sample sent, so later frames
  are newer). Frames before the first ImuSync are placed by continuity and anchored
  to it. A sample is kept only when all four frames are present and intact;
- fd: ImuFd carries the full 32-bit counter (unwrapped the same way past 2**32);
- a missing sample is never filled: it is a row of the gap table, with reason
  ``crc`` (a frame of it failed its CRC), ``counter`` (some but not all of its
  frames present, e.g. a counter mismatch) or ``lost`` (no frame of it arrived).

Sample time: ``imu_time_s = (counter + 1) / rate``, the end of sample k's interval
``[k / rate, (k + 1) / rate)`` (the DBC comment on ImuSync.SampleCounter).
"""

from __future__ import annotations

import bisect
import csv
import shutil
import tempfile
import zipfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from host_tools.canbus.logs import LogReadError, read_log
from host_tools.contract.dbc import allowed_values, load_database
from host_tools.contract.e2e import batch_crc_ok, check_counters, crc_ok, out_of_order
from host_tools.contract.layouts import MessageLayout, database_layouts
from host_tools.device.observer import REBOOT_DROP_SAMPLES
from host_tools.exceptions import CommandError, UsageError
from host_tools.outputs import OutputSet

CHUNK_FRAMES = 200_000
SYNC_WINDOW_SAMPLES = 64      # frames of samples up to this far before an ImuSync may still follow it
EXTENDED_KEY = 1 << 31        # grouping key flag of 29-bit IDs (never one of the DBC's 11-bit IDs)
HOLD_SAMPLES = 4096           # a sample this far behind the newest one is final even if a stream stalls
SPOOL_BLOCK_ROWS = 1 << 20    # rows per block when assembling the output

IMU_FORMATS = {
    "classic": ("ImuClassicX", "ImuClassicY", "ImuClassicZ", "ImuClassicGimbal"),
    "fd": ("ImuFd",),
}


@dataclass
class MessageIntegrity:
    """Frame counts of one message: received, and excluded or flagged by the E2E rule."""

    frames: int = 0
    length_errors: int = 0
    crc_errors: int = 0
    counter_errors: int = 0
    repeated: int = 0
    range_errors: int = 0       # CRC good, but a value outside the DBC's value table or range
    kept: int = 0


@dataclass
class DecodeSummary:
    """What ``decode_log`` found; ``lines()`` is the printed summary."""

    source_log: str
    outputs: list[Path] = field(default_factory=list)
    frames_read: int = 0
    error_frames: int = 0
    integrity: dict[str, MessageIntegrity] = field(default_factory=dict)
    unknown: dict[int, int] = field(default_factory=dict)
    imu_format: str = ""
    imu_rate_hz: float = float("nan")
    samples: int = 0
    first_sample: int | None = None
    last_sample: int | None = None
    gaps: int = 0
    missing_by_reason: dict[str, int] = field(default_factory=dict)
    stopped_at: str = ""
    warnings: list[str] = field(default_factory=list)
    reboots: list[tuple[int, float, int, int]] = field(default_factory=list)  # frame, time, counter before, after
    backward_steps: int = 0     # frames whose timestamp is before the previous frame's of the same message

    def lines(self) -> list[str]:
        out = [f"{self.source_log}: {self.frames_read} frames"
               + (f", {self.error_frames} error frames" if self.error_frames else "")]
        out.append(f"  {'message':<18}{'frames':>10}{'kept':>10}{'crc err':>9}{'counter err':>12}{'bad len':>9}"
                   f"{'bad value':>10}")
        for name, c in self.integrity.items():
            if c.frames:
                out.append(f"  {name:<18}{c.frames:>10}{c.kept:>10}{c.crc_errors:>9}{c.counter_errors:>12}"
                           f"{c.length_errors:>9}{c.range_errors:>10}")
        if self.unknown:
            listed = ", ".join(f"0x{i:X} ({n})" for i, n in sorted(self.unknown.items()))
            out.append(f"  unknown IDs: {listed}")
        if self.imu_format:
            span = "" if self.first_sample is None else f" (counter {self.first_sample}..{self.last_sample})"
            reasons = ", ".join(f"{r} {n}" for r, n in self.missing_by_reason.items() if n) or "none"
            out.append(f"  IMU ({self.imu_format}, {self.imu_rate_hz:g} Hz): {self.samples} samples{span}, "
                       f"{self.gaps} gaps, missing samples: {reasons}")
        else:
            out.append("  no IMU frames in this log")
        for frame, time_s, before, after in self.reboots[:5]:
            out.append(f"  device reboot at frame {frame} (t={time_s:.6f} s): ImuSync counter {before} -> {after}; "
                       "the IMU stream is split there (imu_run_start)")
        if len(self.reboots) > 5:
            out.append(f"  ... {len(self.reboots)} device reboots in all ({len(self.reboots) + 1} runs)")
        out += [f"  warning: {w}" for w in self.warnings]
        out += [f"  wrote {p}" for p in self.outputs]
        return out


class _Spool:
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


NO_SYNC = np.iinfo(np.int64).min // 4


def full_counters(low: np.ndarray, modulus: int, previous_full: int | None,
                  previous_sync: np.ndarray, next_sync: np.ndarray,
                  sync_slot: np.ndarray | None = None) -> np.ndarray:
    """Full sample counters of one message's frames (in log order, increasing) from their
    counters modulo ``modulus``.

    ``previous_sync`` / ``next_sync``: SampleCounter of the latest ImuSync before and the
    first after each frame (``NO_SYNC`` when none). ImuSync names the latest sample sent,
    so a frame between two syncs has a counter in ``[previous - W, next + W]`` (W =
    ``SYNC_WINDOW_SAMPLES``, for frames queued out of order). A frame is resolved as the
    largest counter <= ``next + W`` with its low bits when that interval is shorter than
    ``modulus``, or when an unbroken run of frames (each the previous + 1) joins it to
    the last frame before the next sync (``sync_slot``: which sync precedes each frame,
    frames of one slot lie between the same two syncs). The others follow by continuity
    from the frame before (each step the forward distance mod ``modulus``, a whole turn
    when the value repeats), raised by whole turns where they fall below
    ``previous - W`` (more than ``modulus`` samples lost together with the syncs).
    """
    low = np.asarray(low, dtype=np.int64)
    n = low.size
    if n == 0:
        return low.copy()
    has_previous, has_next = previous_sync != NO_SYNC, next_sync != NO_SYNC
    upper = next_sync + SYNC_WINDOW_SAMPLES
    steps = np.mod(np.diff(low), modulus)
    steps[steps == 0] = modulus
    narrow = has_previous & (next_sync - previous_sync + 2 * SYNC_WINDOW_SAMPLES < modulus)
    slot = np.zeros(n, np.int64) if sync_slot is None else np.asarray(sync_slot)
    run = np.concatenate([[0], np.cumsum(steps != 1)])
    last_of_slot = np.searchsorted(slot, slot, side="right") - 1
    resolvable = has_next & (narrow | (run == run[last_of_slot]))
    resolved = upper - np.mod(upper - low, modulus)
    distance = np.concatenate([[0], np.cumsum(steps)])  # from frame 0 to frame i
    anchor = np.maximum.accumulate(np.where(resolvable, np.arange(n), -1))
    if previous_full is not None:
        first = previous_full + (int(np.mod(low[0] - previous_full, modulus)) or modulus)
    elif resolvable.any():
        k = int(np.argmax(resolvable))
        first = int(resolved[k] - distance[k])
    else:
        first = int(low[0])
    full = np.where(anchor >= 0, resolved[np.maximum(anchor, 0)] + distance - distance[np.maximum(anchor, 0)],
                    first + distance)
    return raise_to_bound(full, np.where(has_previous, previous_sync - SYNC_WINDOW_SAMPLES, NO_SYNC), modulus)


def _not_stale(low: np.ndarray, modulus: int, previous_low: int | None) -> np.ndarray:
    """Bool mask of the frames to keep: a Counter at most ``SYNC_WINDOW_SAMPLES`` behind
    the last kept one (mod ``modulus``) is an old frame sent again, not a turn ahead."""
    keep = np.ones(low.size, dtype=bool)
    for _ in range(SYNC_WINDOW_SAMPLES):  # each pass drops the first frame of every stale run
        kept = np.flatnonzero(keep)
        before = np.concatenate([[low[kept[0]] - 1 if previous_low is None else previous_low], low[kept[:-1]]]) \
            if kept.size else kept
        behind = np.mod(before - low[kept], modulus)
        stale = (behind >= 1) & (behind <= SYNC_WINDOW_SAMPLES)
        if not stale.any():
            break
        first_of_run = stale & ~np.concatenate([[False], stale[:-1]])
        keep[kept[first_of_run]] = False
    return keep


def raise_to_bound(full: np.ndarray, lower_bound: np.ndarray, modulus: int) -> np.ndarray:
    """Raise each full counter by whole turns of ``modulus`` to reach its lower bound (a
    non-decreasing bound such as the latest ImuSync), the raise kept for every later
    counter: a turn lost once (more than ``modulus`` samples missing) stays lost."""
    if full.size == 0:
        return full
    turns = np.maximum(0, -((full - lower_bound) // modulus))  # ceil((bound - full) / modulus)
    return full + np.maximum.accumulate(turns) * modulus


@dataclass
class _MessageState:
    last_counter: int | None = None   # raw Counter of the last CRC-good frame (for counter_errors)
    last_full: int | None = None      # unwrapped IMU counter of the last kept frame
    last_low: int | None = None       # its Counter as sent (mod the Counter's width)
    last_time_s: float = -np.inf      # timestamp of the message's last frame


class _ImuAssembler:
    """Joins the frames of one IMU format into complete samples; records why others are missing."""

    def __init__(self, fmt: str, layouts: dict[str, MessageLayout]):
        self.fmt = fmt
        self.names = IMU_FORMATS[fmt]
        self.counter_modulus = 1 << layouts[self.names[0]].signal("Counter").length
        self.pending: dict[str, dict[str, np.ndarray]] = {n: {} for n in self.names}
        self.newest = -1
        self.partial: list[np.ndarray] = []   # counters of samples with some but not all frames
        self.crc: list[np.ndarray] = []       # counters that a CRC-failed frame probably belonged to
        self.angle_last: tuple[float, float, float, float] | None = None  # wrapped, unwrapped (outer, inner)

    def add(self, name: str, full: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        if full.size == 0:
            return
        table = dict(columns, full=full)
        old = self.pending[name]
        self.pending[name] = table if not old else {k: np.concatenate([old[k], table[k]]) for k in table}
        self.newest = max(self.newest, int(full[-1]))

    def take(self, final: bool) -> dict[str, np.ndarray] | None:
        """Complete samples that can no longer gain a frame (all when ``final``), as IMU columns."""
        lasts = [int(t["full"][-1]) for t in self.pending.values() if t]
        if not lasts:
            return None
        bound = self.newest if final else max(min(lasts) if len(lasts) == len(self.names) else -1,
                                              self.newest - HOLD_SAMPLES)
        ready = {}
        for name, table in self.pending.items():
            if not table:
                ready[name] = {"full": np.empty(0, np.int64)}
                continue
            n = int(np.searchsorted(table["full"], bound, side="right"))
            ready[name] = {k: v[:n] for k, v in table.items()}
            self.pending[name] = {k: v[n:] for k, v in table.items()} if n < len(table["full"]) else {}
        counters = [ready[n]["full"] for n in self.names]
        complete = counters[0]
        for c in counters[1:]:
            complete = np.intersect1d(complete, c, assume_unique=True)
        seen = np.unique(np.concatenate(counters))
        self.partial.append(np.setdiff1d(seen, complete, assume_unique=True))
        if complete.size == 0:
            return None
        rows = {n: {k: v[np.searchsorted(ready[n]["full"], complete)] for k, v in ready[n].items()}
                for n in self.names}
        return self._columns(complete, rows)

    def _columns(self, counter: np.ndarray, rows: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        rx_time = np.max([rows[n]["time_s"] for n in self.names], axis=0)
        if self.fmt == "classic":
            axes = [rows[n] for n in self.names[:3]]
            gimbal = rows[self.names[3]]
            dtheta = np.stack([a["dTheta"] for a in axes], axis=1)
            dvel = np.stack([a["dVel"] for a in axes], axis=1)
            gyro_sat = np.stack([a["GyroSat"] for a in axes], axis=1).astype(bool)
            accel_sat = np.stack([a["AccelSat"] for a in axes], axis=1).astype(bool)
        else:
            gimbal = rows["ImuFd"]
            dtheta = np.stack([gimbal[f"dTheta{a}"] for a in "XYZ"], axis=1)
            dvel = np.stack([gimbal[f"dVel{a}"] for a in "XYZ"], axis=1)
            gyro_sat = np.stack([gimbal[f"GyroSat{a}"] for a in "XYZ"], axis=1).astype(bool)
            accel_sat = np.stack([gimbal[f"AccelSat{a}"] for a in "XYZ"], axis=1).astype(bool)
        outer, inner = self._unwrap_angles(gimbal["OuterAngle"], gimbal["InnerAngle"])
        return {"imu_sample_counter": counter, "imu_rx_time_s": rx_time, "imu_dtheta_rad": dtheta,
                "imu_dvel_mps": dvel, "imu_gyro_sat": gyro_sat, "imu_accel_sat": accel_sat,
                "gimbal_outer_deg": outer, "gimbal_inner_deg": inner}

    def _unwrap_angles(self, outer: np.ndarray, inner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Encoder angles wrapped to [0, 360) made continuous (steps taken as the shorter way
        round), carried across chunks; the first angle stays in [0, 360)."""
        out = []
        for i, angle in enumerate((outer, inner)):
            if self.angle_last is None:
                prev_wrapped, prev_unwrapped = angle[0], angle[0]
            else:
                prev_wrapped, prev_unwrapped = self.angle_last[i], self.angle_last[2 + i]
            steps = np.diff(np.concatenate([[prev_wrapped], angle]))
            steps = np.mod(steps + 180.0, 360.0) - 180.0
            out.append(prev_unwrapped + np.cumsum(steps))
        self.angle_last = (outer[-1], inner[-1], out[0][-1], out[1][-1])
        return out[0], out[1]


def _gap_rows(counters: Iterable[np.ndarray], crc: np.ndarray, partial: np.ndarray):
    """(start, length, reason) of every run of missing samples between the first and
    the last sample heard of (kept, partial or CRC-failed), one reason per run."""
    special = np.union1d(crc, partial)
    previous = None

    def missing(first: int, last: int):
        if last < first:
            return
        inside = special[(special >= first) & (special <= last)]
        cursor = first
        for k in inside.tolist():
            if k > cursor:
                yield cursor, k - cursor, "lost"
            yield k, 1, "crc" if k in crc_set else "counter"
            cursor = k + 1
        if cursor <= last:
            yield cursor, last - cursor + 1, "lost"

    crc_set = set(crc.tolist())
    for block in counters:
        if block.size == 0:
            continue
        if previous is None and special.size and special[0] < block[0]:
            previous = int(special[0]) - 1
        edges = np.concatenate([[block[0] if previous is None else previous], block])
        jumps = np.nonzero(np.diff(edges) > 1)[0]
        for j in jumps.tolist():
            yield from missing(int(edges[j]) + 1, int(edges[j + 1]) - 1)
        previous = int(block[-1])
    if previous is not None and special.size and special[-1] > previous:
        yield from missing(previous + 1, int(special[-1]))


def _merge_runs(rows):
    """Merge adjacent runs of the same reason."""
    run = None
    for start, length, reason in rows:
        if run and run[2] == reason and run[0] + run[1] == start:
            run = (run[0], run[1] + length, reason)
            continue
        if run:
            yield run
        run = (start, length, reason)
    if run:
        yield run


class LogDecoder:
    """Decodes one log to the spool; ``decode_log`` drives it and writes the output."""

    def __init__(self, db, source_log: str, spool: _Spool, keep_imu_messages: bool = True):
        extended = {m.frame_id for m in db.messages if m.is_extended_frame}
        self.layouts = {frame_id | EXTENDED_KEY if frame_id in extended else frame_id: layout
                        for frame_id, layout in database_layouts(db).items()}
        self.by_name = {layout.name: layout for layout in self.layouts.values()}
        self.spool = spool
        self.keep_imu_messages = keep_imu_messages
        self.summary = DecodeSummary(source_log=source_log,
                                     integrity={m.name: MessageIntegrity() for m in db.messages})
        self.state = {m.name: _MessageState() for m in db.messages}
        self.imu: _ImuAssembler | None = None
        self.latest_sync: int | None = None
        self.carry: dict[str, tuple[dict[str, np.ndarray], np.ndarray]] = {}
        self.frame_index = 0
        self.allowed = {m.name: allowed_values(m) for m in db.messages}
        self.messages = list(db.messages)
        sync = self.by_name["ImuSync"]
        self.sync_key, self.sync_length = sync.frame_id, sync.length
        self.sync_counter = sync.signal("SampleCounter")
        self.imu_counter = {self.by_name[n].frame_id: self.by_name[n].signal("Counter")
                            for names in IMU_FORMATS.values() for n in names}
        self.runs: list[tuple[int, _ImuAssembler | None]] = []   # (first IMU row, assembler) of each ended run
        self.run_start_row = 0
        self._last_sync: tuple[int, int] | None = None   # (frame index, SampleCounter) of the last intact ImuSync

    # -- per chunk ------------------------------------------------------------
    def consume(self, frames: Iterable[can.Message]) -> None:
        """Group the frames by ID and process them ``CHUNK_FRAMES`` at a time; the frames
        read before the iterator raises (a bad log) are processed before it propagates."""
        groups: dict[int, tuple[list, list, list]] = {}
        index, in_chunk, chunk_frames = self.frame_index, 0, CHUNK_FRAMES
        try:
            for msg in frames:
                index += 1
                if msg.is_error_frame:
                    self.summary.error_frames += 1
                    continue
                key = msg.arbitration_id | EXTENDED_KEY if msg.is_extended_id else msg.arbitration_id
                if key == self.sync_key and self._rebooted(msg, index - 1):
                    self.frame_index = index - 1
                    groups = self._split_run(groups, index - 1)
                    in_chunk = sum(len(g[0]) for g in groups.values())
                group = groups.get(key)
                if group is None:
                    group = groups[key] = ([], [], [])
                group[0].append(index - 1)
                group[1].append(msg.timestamp)
                group[2].append(msg.data)
                in_chunk += 1
                if in_chunk >= chunk_frames:
                    self.frame_index = index
                    self._process(groups)
                    groups, in_chunk = {}, 0
        finally:
            self.frame_index = index
            if groups:
                self._process(groups)

    # -- device reboots -------------------------------------------------------
    def _rebooted(self, msg: can.Message, position: int) -> bool:
        """True when this ImuSync is intact and its SampleCounter is well behind the last
        intact one's (the device started counting again: a reboot, or a log appended to itself)."""
        if len(msg.data) != self.sync_length or not crc_ok(msg.arbitration_id, msg.data):
            return False
        counter = int(self.sync_counter.raw(np.frombuffer(bytes(msg.data), np.uint8).reshape(1, -1))[0])
        previous, self._last_sync = self._last_sync, (position, counter)
        if previous is None or counter + REBOOT_DROP_SAMPLES >= previous[1]:
            return False
        self.summary.reboots.append((position, float(msg.timestamp), previous[1], counter))
        self._previous_sync = previous
        return True

    def _split_run(self, groups: dict[int, tuple[list, list, list]], position: int):
        """End the device's run before the reboot found at frame ``position``; return the
        frames of this chunk that belong to the next run.

        Between the last ImuSync of the old run and the first of the new one, an IMU frame
        belongs to the new run when its Counter is nearer (backwards) to the new sync's
        counter than (forwards) to the old one's; every frame from the first such frame on
        is the new run's. (Frames of the old run carried from an earlier chunk stay old.)
        """
        (_, new), (old_position, old) = self._last_sync, self._previous_sync
        split = position
        for key, signal in self.imu_counter.items():
            index, _, datas = groups.get(key, ([], [], []))
            start = bisect.bisect_right(index, old_position)
            rows = [i for i in range(start, len(index)) if len(datas[i]) * 8 >= signal.start + signal.length]
            if not rows:
                continue
            payloads = np.stack([np.frombuffer(bytes(datas[i]), np.uint8)[: (signal.start + signal.length + 7) // 8]
                                 for i in rows])
            low = signal.raw(payloads).astype(np.int64)
            modulus = 1 << signal.length
            newer = np.mod(new - low, modulus) < np.mod(low - old, modulus)
            if newer.any():
                split = min(split, index[rows[int(np.argmax(newer))]])
        before: dict[int, tuple[list, list, list]] = {}
        after: dict[int, tuple[list, list, list]] = {}
        for key, (index, times, datas) in groups.items():
            cut = bisect.bisect_left(index, split)
            if cut:
                before[key] = (index[:cut], times[:cut], datas[:cut])
            if cut < len(index):
                after[key] = (index[cut:], times[cut:], datas[cut:])
        if before:
            self._process(before)
        self.finish()
        self.runs.append((self.run_start_row, self.imu))
        self.run_start_row = self.spool.columns["imu_sample_counter"][2]
        self.state = {m.name: _MessageState() for m in self.messages}
        self.imu, self.latest_sync, self.carry = None, None, {}
        return after

    def _process(self, groups: dict[int, tuple[list, list, list]]) -> None:
        """One chunk: integrity and decoding per message, the IMU stream, the spool."""
        self.summary.frames_read = self.frame_index
        good: dict[str, dict[str, np.ndarray]] = {}
        bad_crc_index: dict[str, np.ndarray] = {}
        for key, (index, times, datas) in groups.items():
            layout = self.layouts.get(key)
            if layout is None:
                frame_id = key & 0x1FFFFFFF
                self.summary.unknown[frame_id] = self.summary.unknown.get(frame_id, 0) + len(index)
                continue
            good[layout.name], bad_crc_index[layout.name] = self._check_and_decode(layout, index, times, datas)
        self._imu(good, bad_crc_index)
        for name, table in good.items():
            if self.keep_imu_messages or name not in IMU_FORMATS["classic"] + IMU_FORMATS["fd"]:
                self.spool.append(f"msg.{name}.time_s", table["time_s"])
                for signal in self.by_name[name].signals:
                    self.spool.append(f"msg.{name}.{signal.name}", table[signal.name])

    def _check_and_decode(self, layout: MessageLayout, index: list, times: list, datas: list):
        counts = self.summary.integrity[layout.name]
        counts.frames += len(index)
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        right_length = lengths == layout.length
        counts.length_errors += int(np.count_nonzero(~right_length))
        if not right_length.all():
            datas = [d for d, ok in zip(datas, right_length) if ok]
        state = self.state[layout.name]
        every_time = np.asarray(times, dtype=np.float64)
        self.summary.backward_steps += int(np.count_nonzero(np.diff(every_time, prepend=state.last_time_s) < 0))
        state.last_time_s = float(every_time[-1])
        index = np.asarray(index, dtype=np.int64)[right_length]
        times = every_time[right_length]
        payloads = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(-1, layout.length)
        crc_good = batch_crc_ok(layout.frame_id, payloads)
        counts.crc_errors += int(np.count_nonzero(~crc_good))
        bad_index = index[~crc_good]
        payloads, index, times = payloads[crc_good], index[crc_good], times[crc_good]
        in_range = _within_tables(layout, payloads, self.allowed[layout.name])
        if not in_range.all():   # passed the CRC by chance: corrupt all the same (never in the timeline)
            counts.range_errors += int(np.count_nonzero(~in_range))
            payloads, index, times = payloads[in_range], index[in_range], times[in_range]
        counter_signal = layout.signal("Counter")
        counter = counter_signal.decode(payloads)
        modulus = 1 << counter_signal.length
        check = check_counters(counter, modulus, previous=state.last_counter)
        repeated = check.repeated
        if counter.size:
            state.last_counter = int(counter[-1])
        counts.counter_errors += int(np.count_nonzero(check.errors))
        counts.repeated += int(np.count_nonzero(repeated))
        keep = ~repeated
        counts.kept += int(np.count_nonzero(keep))
        table = layout.decode(payloads[keep])
        table["time_s"] = times[keep]
        table["_index"] = index[keep]
        return table, bad_index

    def _imu(self, good: dict[str, dict[str, np.ndarray]], bad_crc_index: dict[str, np.ndarray],
             final: bool = False) -> None:
        sync = good.get("ImuSync")
        sync_index = sync["_index"] if sync is not None else np.empty(0, np.int64)
        sync_counter = sync["SampleCounter"] if sync is not None else np.empty(0, np.int64)
        if sync_counter.size:  # an ImuSync older than one before it (a stale re-send) bounds nothing
            newest = np.maximum.accumulate(np.concatenate([[-1 if self.latest_sync is None else self.latest_sync],
                                                           sync_counter]))[:-1]
            sync_index, sync_counter = sync_index[sync_counter > newest], sync_counter[sync_counter > newest]
        if sync_counter.size:
            rates = np.unique(sync["ImuRate"])
            if np.isnan(self.summary.imu_rate_hz):
                self.summary.imu_rate_hz = float(sync["ImuRate"][0])
            if rates.size > 1 or rates[0] != self.summary.imu_rate_hz:
                self._warn_once(f"ImuRate changes within the log ({', '.join(map(str, rates))} Hz); "
                                f"times use {self.summary.imu_rate_hz:g} Hz")
        if self.imu is None and not self._choose_format(good):
            self._advance_sync(sync_counter)
            return
        # the syncs known so far: the latest of earlier chunks (placed before every frame), then this chunk's
        earlier = self.latest_sync is not None
        known_index = np.concatenate([[-1] if earlier else [], sync_index]).astype(np.int64)
        known_counter = np.concatenate([[self.latest_sync] if earlier else [], sync_counter]).astype(np.int64)
        for name in self.imu.names:
            table, bad = self._with_carry(name, good.get(name), bad_crc_index.get(name))
            if table is None:
                continue
            previous_sync = np.searchsorted(known_index, table["_index"]) - 1
            has_next = previous_sync + 1 < known_index.size
            if not final and table["_index"].size <= CHUNK_FRAMES:
                # frames after the last ImuSync wait for the next one, which bounds them from above
                n = int(np.count_nonzero(has_next))
                if n < table["_index"].size:
                    last = table["_index"][n - 1] if n else -1
                    self.carry[name] = ({k: v[n:] for k, v in table.items()}, bad[bad > last])
                    table, bad = {k: v[:n] for k, v in table.items()}, bad[bad <= last]
                    previous_sync, has_next = previous_sync[:n], has_next[:n]
            if table["_index"].size == 0:
                continue
            size = max(known_counter.size, 1)
            padded = known_counter if known_counter.size else np.zeros(1, np.int64)
            bounds = (np.where(previous_sync >= 0, padded[np.clip(previous_sync, 0, size - 1)], NO_SYNC),
                      np.where(has_next, padded[np.clip(previous_sync + 1, 0, size - 1)], NO_SYNC),
                      previous_sync)
            if not known_counter.size:
                self._warn_once("no ImuSync before the IMU frames: the sample counter is unwrapped by "
                                "continuity only")
            state = self.state[name]
            full, table = self._place(table, state, bounds, has_next)
            if bad.size:
                # a CRC-failed frame most likely held the sample after the kept frame before it
                before = np.searchsorted(table["_index"], bad) - 1
                previous = np.where(before >= 0, full[np.maximum(before, 0)] if full.size else -1,
                                    -1 if state.last_full is None else state.last_full)
                self.imu.crc.append(previous[previous >= 0] + 1)
            if full.size:
                state.last_full, state.last_low = int(full[-1]), int(table["Counter"][-1])
            self.imu.add(name, full, {k: v for k, v in table.items() if k != "_index"})
        self._advance_sync(sync_counter)
        self._emit(self.imu.take(final=final))

    def _place(self, table: dict[str, np.ndarray], state: _MessageState, bounds, has_next: np.ndarray):
        """Full sample counters of one message's frames (``full_counters``) and the frames kept.

        A stale frame (an old frame sent again) is dropped: between two ImuSync close enough
        to place it for certain, by its placement (not newer than a frame already placed);
        elsewhere also by a Counter a little behind the frame before (``_not_stale``; after
        a loss of 4032 to 4095 samples without syncs that drops up to a sync interval of
        good frames too, which then show as a gap). Placing again without the dropped
        frames keeps the continuity right.
        """
        low = table["Counter"].astype(np.int64)
        previous, following, _ = bounds
        between_close_syncs = ((previous != NO_SYNC) & has_next &
                               (following - previous + 2 * SYNC_WINDOW_SAMPLES < self.imu.counter_modulus))
        keep = _not_stale(low, self.imu.counter_modulus, state.last_low) | between_close_syncs
        floor = -1 if state.last_full is None else state.last_full
        for _ in range(8):
            full = full_counters(low[keep], self.imu.counter_modulus, state.last_full,
                                 *(b[keep] for b in bounds))
            newer = full > np.maximum.accumulate(np.concatenate([[floor], full]))[:-1]
            if newer.all():
                break
            keep[np.flatnonzero(keep)[~newer]] = False
        else:  # still not increasing after 8 passes: keep the increasing ones
            keep[np.flatnonzero(keep)[~newer]] = False
            full = full[newer]
        return full, {k: v[keep] for k, v in table.items()}

    def _choose_format(self, good: dict[str, dict[str, np.ndarray]]) -> bool:
        """Pick the IMU format from the first chunk with IMU frames (the one with more frames)."""
        present = {fmt: sum(len(good[n]["time_s"]) for n in names if n in good)
                   for fmt, names in IMU_FORMATS.items()}
        if not any(present.values()):
            return False
        fmt = max(present, key=present.get)
        self.imu = _ImuAssembler(fmt, self.by_name)
        self.summary.imu_format = fmt
        other = "fd" if fmt == "classic" else "classic"
        if present[other]:
            self.summary.warnings.append(f"both IMU formats in the log: the IMU table is {fmt}, "
                                         f"{other} frames are decoded per message only")
        return True

    def _with_carry(self, name: str, table: dict[str, np.ndarray] | None, bad: np.ndarray | None):
        """This chunk's good frames (and CRC-failed frame indices) behind those carried over."""
        bad = np.empty(0, np.int64) if bad is None else bad
        carried, carried_bad = self.carry.pop(name, (None, np.empty(0, np.int64)))
        if carried is not None and table is not None:
            table = {k: np.concatenate([carried[k], table[k]]) for k in table}
        elif carried is not None:
            table = carried
        return table, np.concatenate([carried_bad, bad])

    def _advance_sync(self, sync_counter: np.ndarray) -> None:
        if sync_counter.size:
            self.latest_sync = int(sync_counter[-1])

    def _warn_once(self, text: str) -> None:
        if text not in self.summary.warnings:
            self.summary.warnings.append(text)

    def _emit(self, columns: dict[str, np.ndarray] | None) -> None:
        if columns is None:
            return
        counter = columns["imu_sample_counter"]
        if self.summary.first_sample is None:
            self.summary.first_sample = int(counter[0])
        self.summary.last_sample = int(counter[-1])
        for key, values in columns.items():
            self.spool.append(key, values)

    def finish(self) -> None:
        """Process the frames still carried (no ImuSync after them) and the last samples."""
        if self.imu is not None:
            self._imu({}, {}, final=True)


def _within_tables(layout: MessageLayout, payloads: np.ndarray, allowed: dict) -> np.ndarray:
    """Bool mask of the payloads whose every value is one the DBC allows (``contract.dbc.allowed_values``)."""
    ok = np.ones(len(payloads), bool)
    if not len(payloads):
        return ok
    for name, rule in allowed.items():
        values = layout.signal(name).decode(payloads)
        if isinstance(rule, tuple):
            ok &= (values >= rule[0]) & (values <= rule[1])
        else:
            ok &= np.isin(values, np.fromiter(rule, np.int64))
    return ok


def _imu_columns() -> dict[str, tuple[str, tuple[int, ...]]]:
    """dtype and trailing shape of every spooled IMU column (imu_time_s is derived)."""
    return {"imu_sample_counter": ("int64", ()), "imu_rx_time_s": ("float64", ()),
            "imu_dtheta_rad": ("float64", (3,)), "imu_dvel_mps": ("float64", (3,)),
            "imu_gyro_sat": ("bool", (3,)), "imu_accel_sat": ("bool", (3,)),
            "gimbal_outer_deg": ("float64", ()), "gimbal_inner_deg": ("float64", ())}


def output_paths(out_path: str | Path) -> list[Path]:
    """The files ``decode_log`` writes for ``out_path`` whatever the log holds: OUT.npz, or
    OUT.imu.csv, OUT.gaps.csv, OUT.summary.csv (OUT.<Message>.csv come on top, per message)."""
    out_path = Path(out_path)
    if out_path.suffix.lower() not in (".npz", ".csv"):
        raise UsageError(f"-o {out_path}: the output must end in .npz or .csv")
    if out_path.suffix.lower() == ".npz":
        return [out_path]
    base = out_path.with_suffix("")
    return [base.with_name(f"{base.name}.{table}.csv") for table in ("imu", "gaps", "summary")]


def decode_log(log_path: str | Path, out_path: str | Path, db, keep_imu_messages: bool = True,
               outputs: OutputSet | None = None) -> DecodeSummary:
    """Decode ``log_path`` into ``out_path`` (``.npz``, or ``.csv`` for one CSV per table).

    A log that stops early (``LogReadError``) is decoded up to there, the outputs are
    written and ``summary.stopped_at`` says where and why; a log of which no frame could
    be read is a ``CommandError`` and nothing is written. The files go through
    ``outputs`` (``host_tools.outputs``: temporaries, replaced on success; the caller
    has added ``output_paths(out_path)``); without it, one is made and committed here.
    """
    out_path = Path(out_path)
    if outputs is None:
        with OutputSet(inputs=[log_path]) as own:
            for path in output_paths(out_path):
                own.add(path, "-o")
            return decode_log(log_path, out_path, db, keep_imu_messages, own)
    try:
        spool_dir = tempfile.TemporaryDirectory(dir=out_path.parent, prefix=f".{out_path.name}.")
    except OSError as exc:
        raise CommandError(f"{out_path.parent}: cannot write there: {exc.strerror or exc}") from None
    with spool_dir as tmp:
        spool = _Spool(Path(tmp))
        for key, (dtype, tail) in _imu_columns().items():
            spool.ensure(key, dtype, tail)
        decoder = LogDecoder(db, str(log_path), spool, keep_imu_messages)
        try:
            decoder.consume(read_log(log_path))
        except LogReadError as exc:
            decoder.summary.stopped_at = str(exc)
        decoder.finish()
        decoder.runs.append((decoder.run_start_row, decoder.imu))
        summary = decoder.summary
        if summary.frames_read == 0:
            why = f": {summary.stopped_at}" if summary.stopped_at else " (an empty log)"
            raise CommandError(f"{log_path}: no frame could be read{why}; nothing written")
        if summary.backward_steps:
            summary.warnings.append(f"timestamps go back {summary.backward_steps} times within a message: the "
                                    "frames are out of order (a reversed, shuffled or merged log?); decoded in "
                                    "file order")
        jumbled = out_of_order((name, c.frames, c.counter_errors) for name, c in summary.integrity.items())
        if jumbled:
            summary.warnings.append(f"the Counter breaks its sequence in most frames of {', '.join(jumbled)}: the "
                                    "frames are out of order (a reversed or shuffled log?), or not this device's")
        gaps = _gap_table(spool, decoder.runs)
        summary.samples = spool.columns["imu_sample_counter"][2]
        summary.gaps = len(gaps[0])
        summary.missing_by_reason = {r: int(gaps[1][gaps[2] == r].sum()) for r in ("lost", "crc", "counter")}
        scalars = _scalars(db, summary, gaps)
        scalars["imu_run_start"] = np.array([row for row, _ in decoder.runs], np.int64)
        scalars["reboot_frame_index"] = np.array([r[0] for r in summary.reboots], np.int64)
        scalars["reboot_time_s"] = np.array([r[1] for r in summary.reboots], np.float64)
        if out_path.suffix.lower() == ".npz":
            _write_npz(outputs.temporary(out_path), scalars, spool, summary.imu_rate_hz)
            summary.outputs = [out_path]
        else:
            summary.outputs = _write_csvs(out_path, scalars, spool, summary.imu_rate_hz, outputs)
    return summary


def _gap_table(spool: _Spool, runs: list[tuple[int, _ImuAssembler | None]]):
    """(start counter, length, reason, run) of every gap, run by run (counters restart at a reboot)."""
    rows = []
    ends = [start for start, _ in runs[1:]] + [spool.columns["imu_sample_counter"][2]]
    for run, ((start, imu), stop) in enumerate(zip(runs, ends)):
        if imu is None:
            continue
        crc = np.unique(np.concatenate(imu.crc)) if imu.crc else np.empty(0, np.int64)
        partial = np.unique(np.concatenate(imu.partial)) if imu.partial else np.empty(0, np.int64)
        counters = spool.blocks("imu_sample_counter", start=start, stop=stop)
        rows += [(*r, run) for r in _merge_runs(_gap_rows(counters, crc, partial))]
    return (np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], np.int64),
            np.array([r[2] for r in rows], "<U7"), np.array([r[3] for r in rows], np.int64))


def _scalars(db, summary: DecodeSummary, gaps) -> dict[str, np.ndarray]:
    out = {"imu_rate_hz": np.float64(summary.imu_rate_hz), "imu_format": np.array(summary.imu_format),
           "gap_start_counter": gaps[0], "gap_length": gaps[1], "gap_reason": gaps[2], "gap_run": gaps[3]}
    for name, c in summary.integrity.items():
        for key in ("frames", "crc_errors", "counter_errors", "length_errors", "repeated", "range_errors"):
            out[f"integrity.{name}.{key}"] = np.int64(getattr(c, key))
    ids = sorted(summary.unknown)
    out["unknown_ids"] = np.array(ids, np.int64)
    out["unknown_counts"] = np.array([summary.unknown[i] for i in ids], np.int64)
    out["error_frames"] = np.int64(summary.error_frames)
    out["dbc_version"] = np.array(db.version or "")
    out["source_log"] = np.array(summary.source_log)
    out["decode_stopped_at"] = np.array(summary.stopped_at)
    return out


def _column_blocks(spool: _Spool, key: str, rate_hz: float) -> Iterator[np.ndarray]:
    """The spooled column ``key`` block by block; ``imu_time_s`` derived from the counter."""
    if key == "imu_time_s":
        for block in spool.blocks("imu_sample_counter"):
            yield (block + 1) / rate_hz
    else:
        yield from spool.blocks(key)


def _output_keys(spool: _Spool) -> list[str]:
    imu = ["imu_sample_counter", "imu_time_s", *(k for k in _imu_columns() if k != "imu_sample_counter")]
    return imu + [k for k in spool.columns if k not in imu]


def _shape(spool: _Spool, key: str) -> tuple[np.dtype, tuple[int, ...]]:
    if key == "imu_time_s":
        return np.dtype(np.float64), (spool.columns["imu_sample_counter"][2],)
    dtype, tail, rows = spool.columns[key]
    return dtype, (rows, *tail)


def _write_npz(path: Path, scalars: dict[str, np.ndarray], spool: _Spool, rate_hz: float) -> Path:
    """An ``np.load``-able .npz (stored, zip64) at ``path`` (a temporary), each spooled column
    streamed in blocks."""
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


def _write_table_csv(path: Path, header: list[str], keys: list[str], spool: _Spool, rate_hz: float) -> Path:
    with open(path, "w", newline="") as f:
        f.write(",".join(header) + "\n")
        streams = [_column_blocks(spool, key, rate_hz) for key in keys]
        for blocks in zip(*streams):
            columns = [b.reshape(len(b), -1) for b in blocks]
            formats = [("%d" if c.dtype.kind in "biu" else "%.17g") for c in columns for _ in range(c.shape[1])]
            np.savetxt(f, np.hstack([c.astype(np.float64) for c in columns]), fmt=formats, delimiter=",")
    return path


def _write_csvs(path: Path, scalars: dict[str, np.ndarray], spool: _Spool, rate_hz: float,
                outputs: OutputSet) -> list[Path]:
    """OUT.imu.csv, OUT.gaps.csv, OUT.<Message>.csv and OUT.summary.csv (the scalars), each
    written to its temporary in ``outputs`` (the per-message ones added here)."""
    imu, gaps, summary = output_paths(path)
    base = path.with_suffix("")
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


def decode_to_arrays(log_path: str | Path, db=None) -> dict[str, np.ndarray]:
    """Decode a log and return the decoded-format arrays in memory (for ``nav`` on a log).

    Unlike ``rins-host decode`` the whole result is held in memory; a log that stops
    early raises ``CommandError`` naming where (use ``rins-host decode`` to keep what was read).
    """
    db = load_database() if db is None else db
    with tempfile.TemporaryDirectory(prefix="rins-decode-") as tmp:
        out = Path(tmp) / "decoded.npz"
        summary = decode_log(log_path, out, db)
        if summary.stopped_at:
            raise CommandError(f"{log_path}: {summary.stopped_at}; `rins-host decode {log_path} -o OUT.npz` "
                               "keeps what was read, and nav reads that")
        with np.load(out, allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}

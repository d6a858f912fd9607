"""Decode a CAN log: integrity per message, the IMU stream reassembled by sample counter,
the gap table, written as ``docs/decoded-format.md`` describes (npz or csv).

Streaming, so memory does not grow with the log: frames come as arrays, block by block
(``host_tools.canbus.blocks.open_log``: numpy readers for .blf and .log, python-can's
reader for the other formats), are processed in chunks of ``CHUNK_FRAMES``, grouped by
ID, checked and decoded with numpy (``host_tools.contract.e2e``,
``host_tools.contract.layouts``), and every output column is appended to the spool
(``output``: held in memory up to a budget, spilled to disk past it); the output is
written from the spool at the end. Counter unwrapping is ``counters``, the IMU reassembly and gap table ``imu``.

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
  to it. An old frame sent again is dropped (``_place``), also when sent more than
  ``SYNC_WINDOW_SAMPLES`` late (outside the window of the syncs around it). A frame
  delivered out of order, 1 to ``SYNC_WINDOW_SAMPLES - 1`` samples behind the newest of
  its message and of a sample not yet received, takes its sample (``late_frames``). A
  sample is kept only when all four frames are present and intact;
- fd: ImuFd carries the full 32-bit counter (unwrapped the same way past 2**32);
- a missing sample is never filled: it is a row of the gap table, with reason
  ``crc`` (a frame of it failed its CRC), ``counter`` (some but not all of its
  frames present, e.g. a counter mismatch) or ``lost`` (no frame of it arrived).

Sample time: ``imu_time_s = (counter + 1) / rate``, the end of sample k's interval
``[k / rate, (k + 1) / rate)`` (the DBC comment on ImuSync.SampleCounter).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from host_tools.canbus.blocks import open_log
from host_tools.canbus.follow import Follow
from host_tools.canbus.frames import ERROR, EXTENDED, Damage, FrameBlock, LogReadError, concatenate
from host_tools.contract.compiled import CompiledDbc, compiled_dbc
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database
from host_tools.contract.e2e import batch_crc_ok, check_counters, counter_mod, out_of_order
from host_tools.contract.layouts import MessageLayout, rows_within_tables
from host_tools.device.observer import REBOOT_DROP_SAMPLES
from host_tools.exceptions import CommandError, UsageError
from host_tools.memory import keep_freed_memory
from host_tools.outputs import OutputSet
from host_tools.traffic.decode.counters import (
    NO_SYNC,
    SYNC_WINDOW_SAMPLES,
    between_close_syncs,
    consecutive_full_counters,
    full_counters,
    not_stale,
    outside_sync_window,
)
from host_tools.traffic.decode.imu import IMU_FORMATS, IMU_MESSAGES, ImuAssembler, gap_table
from host_tools.traffic.decode.output import Spool, imu_columns, write_csvs, write_npz

CHUNK_FRAMES = 200_000
FIRST_CHUNK_FRAMES = 16_384   # the first chunk of a log at least; each next one twice that, up to CHUNK_FRAMES
EXTENDED_KEY = 1 << 31        # grouping key flag of 29-bit IDs (never one of the DBC's 11-bit IDs)
FEW_KEYS = 16                 # IDs in a chunk found one pass each (more: one stable sort)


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
    damaged: list[Damage] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    reboots: list[tuple[int, float, int, int]] = field(default_factory=list)  # frame, time, counter before, after
    backward_steps: int = 0     # frames whose timestamp is before the previous frame's of the same message

    def damage_text(self) -> str:
        """One line on the damaged stretches skipped ("" when none)."""
        if not self.damaged:
            return ""
        kinds = sorted({d.what for d in self.damaged})
        first = self.damaged[0]
        return (f"skipped {len(self.damaged)} damaged {'/'.join(kinds)} stretch(es) and read on; "
                f"first at frame {first.frame_index}: {first.reason}")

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
        if self.damaged:
            out.append(f"  warning: {self.damage_text()}")
        out += [f"  wrote {p}" for p in self.outputs]
        return out


@dataclass
class _MessageState:
    last_counter: int | None = None   # raw Counter of the last CRC-good frame (for counter_errors)
    last_full: int | None = None      # unwrapped IMU counter of the last kept frame
    last_low: int | None = None       # its Counter as sent (mod the Counter's width)
    last_time_s: float = -np.inf      # timestamp of the message's last frame


class LogDecoder:
    """Decodes one log to the spool; ``decode_log`` drives it and writes the output."""

    def __init__(self, db, source_log: str, spool: Spool, keep_imu_messages: bool = True):
        db = _compiled(db)
        extended = {m.frame_id for m in db.messages if m.is_extended_frame}
        self.layouts = {frame_id | EXTENDED_KEY if frame_id in extended else frame_id: layout
                        for frame_id, layout in db.layouts.items()}
        self.by_name = {layout.name: layout for layout in self.layouts.values()}
        self.spool = spool
        self.keep_imu_messages = keep_imu_messages
        self.summary = DecodeSummary(source_log=source_log,
                                     integrity={m.name: MessageIntegrity() for m in db.messages})
        self.state = {m.name: _MessageState() for m in db.messages}
        self.imu: ImuAssembler | None = None
        self.latest_sync: int | None = None
        # IMU frames after the last ImuSync, held back for the next one: (payloads, frame indices, times)
        # of the intact ones (decoded in front of the next chunk's), and the CRC-failed frame indices
        self.carry: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.carry_bad: dict[str, np.ndarray] = {}
        self.frame_index = 0
        self.allowed = {m.name: m.allowed() for m in db.messages}
        self.messages = list(db.messages)
        sync = self.by_name["ImuSync"]
        self.sync_id, self.sync_length = sync.frame_id, sync.length
        self.sync_counter = sync.signal("SampleCounter")
        self.imu_counter = {self.by_name[n].frame_id: self.by_name[n].signal("Counter") for n in IMU_MESSAGES}
        self.runs: list[tuple[int, ImuAssembler | None]] = []   # (first IMU row, assembler) of each ended run
        self.run_start_row = 0
        self._last_sync: tuple[int, int] | None = None   # (frame index, SampleCounter) of the last intact ImuSync
        self._pending: list[tuple[FrameBlock, range | np.ndarray]] = []
        self._in_chunk = 0
        self._chunk_at_least = FIRST_CHUNK_FRAMES
        self._chunk_keys: tuple[int, ...] = ()   # the grouping keys of the last chunk

    # -- per chunk ------------------------------------------------------------
    def consume(self, blocks: Iterable[FrameBlock]) -> None:
        """Process the frames of ``blocks`` ``CHUNK_FRAMES`` (error frames not counted) at a
        time, grouped by ID; the frames read before the iterator raises (a bad log) are
        processed before it propagates."""
        try:
            for block in blocks:
                # the frame indices: a range while they are consecutive (no array to build and join)
                index: range | np.ndarray = range(self.frame_index, self.frame_index + len(block))
                self.frame_index += len(block)
                error = block.has(ERROR)
                if error.any():
                    self.summary.error_frames += int(np.count_nonzero(error))
                    block, index = block.take(~error), np.arange(index.start, index.stop, dtype=np.int64)[~error]
                while len(block):
                    cut = self._reboot_cut(block, index)
                    if cut is None:
                        self._feed(block, index)
                        break
                    self._feed(block.take(slice(0, cut)), index[:cut])
                    self._end_run()
                    block, index = block.take(slice(cut, None)), index[cut:]
        finally:
            self.summary.frames_read = self.frame_index
            self._flush()

    def _feed(self, block: FrameBlock, index: range | np.ndarray) -> None:
        """Gather frames into chunks of at most ``CHUNK_FRAMES``, processing each full one,
        and at the end of a block the frames gathered once they are at least the chunk size
        of the moment (``FIRST_CHUNK_FRAMES``, doubled at each chunk up to ``CHUNK_FRAMES``):
        the reader's blocks are processed as they come (no copy joining pieces of two), and
        the first ones without waiting for a whole chunk. (How the frames are cut into
        chunks does not change the output.)"""
        while len(block):
            room = CHUNK_FRAMES - self._in_chunk
            self._pending.append((block.take(slice(0, room)), index[:room]))
            self._in_chunk += len(self._pending[-1][1])
            block, index = block.take(slice(room, None)), index[room:]
            if self._in_chunk >= CHUNK_FRAMES:
                self._flush()
        if self._in_chunk >= self._chunk_at_least:
            self._flush()

    def _flush(self) -> None:
        if self._pending:
            self._chunk_at_least = min(2 * self._chunk_at_least, CHUNK_FRAMES)
            pending, self._pending, self._in_chunk = self._pending, [], 0
            self._process(*_joined(pending))

    # -- device reboots -------------------------------------------------------
    def _reboot_cut(self, block: FrameBlock, index: range | np.ndarray) -> int | None:
        """Where in ``block`` the device's next run starts, or None: an intact ImuSync whose
        SampleCounter is well behind the one before (a reboot, or a log appended to itself).

        Between the last ImuSync of the old run and the first of the new one, an IMU frame
        belongs to the new run when its Counter is nearer (backwards) to the new sync's
        counter than (forwards) to the old one's; the new run starts at the first such frame.
        Old frames before this block (a chunk boundary in between) stay in the old run.
        """
        rows = np.flatnonzero(block.arbitration_id == self.sync_id)
        rows = rows[(block.flags[rows] & EXTENDED == 0) & (block.length[rows] == self.sync_length)]
        if not rows.size or block.payload.shape[1] < self.sync_length:
            return None
        payloads = np.ascontiguousarray(block.payload[rows, : self.sync_length])
        intact = batch_crc_ok(self.sync_id, payloads)
        rows, counters = rows[intact], self.sync_counter.raw(payloads[intact]).astype(np.int64)
        if not rows.size:
            return None
        before = np.concatenate([[counters[0] if self._last_sync is None else self._last_sync[1]], counters[:-1]])
        drops = np.flatnonzero(counters + REBOOT_DROP_SAMPLES < before)
        if not drops.size:
            self._last_sync = (int(index[rows[-1]]), int(counters[-1]))
            return None
        at = int(drops[0])
        old, new = int(before[at]), int(counters[at])
        start = int(rows[at - 1]) + 1 if at else 0
        cut = int(rows[at])
        for frame_id, signal in self.imu_counter.items():
            width = (signal.start + signal.length + 7) // 8
            span = np.flatnonzero((block.arbitration_id[start:cut] == frame_id) & (block.length[start:cut] >= width))
            if span.size and block.payload.shape[1] >= width:
                low = signal.raw(np.ascontiguousarray(block.payload[start + span, :width])).astype(np.int64)
                modulus = 1 << signal.length
                newer = np.mod(new - low, modulus) < np.mod(low - old, modulus)
                if newer.any():
                    cut = min(cut, start + int(span[int(np.argmax(newer))]))
        self.summary.reboots.append((int(index[rows[at]]), float(block.timestamp_s[rows[at]]), old, new))
        self._last_sync = (int(index[rows[at]]), new)
        return cut

    def _end_run(self) -> None:
        """The device's run ended (a reboot follows): finish its IMU stream, start afresh."""
        self._flush()
        self.finish()
        self.runs.append((self.run_start_row, self.imu))
        self.run_start_row = self.spool.columns["imu_sample_counter"][2]
        self.state = {m.name: _MessageState() for m in self.messages}
        self.imu, self.latest_sync, self.carry, self.carry_bad = None, None, {}, {}

    def _process(self, block: FrameBlock, index: range | np.ndarray) -> None:
        """One chunk: integrity and decoding per message, the IMU stream, the spool."""
        keys = block.arbitration_id   # uint32: 29-bit IDs, and bit 31 for the extended ones
        extended = block.has(EXTENDED)
        if extended.any():
            keys = keys.copy()
            keys[extended] |= np.uint32(EXTENDED_KEY)
        frames = _ChunkFrames(block, index)
        good: dict[str, dict[str, np.ndarray]] = {}
        bad_crc_index: dict[str, np.ndarray] = {}
        carried: dict[str, int] = {}    # rows in front of a message's table that an earlier chunk held back
        groups = _rows_by_key(keys, self._chunk_keys)
        self._chunk_keys = tuple(key for key, _ in groups)
        for key, rows in groups:
            layout = self.layouts.get(key)
            if layout is None:
                frame_id = key & 0x1FFFFFFF
                self.summary.unknown[frame_id] = self.summary.unknown.get(frame_id, 0) + len(rows)
                continue
            good[layout.name], bad_crc_index[layout.name], carried[layout.name] = self._check_and_decode(
                layout, frames, rows)
        self._imu(good, bad_crc_index)
        for name, table in good.items():
            if self.keep_imu_messages or name not in IMU_MESSAGES:
                rows = slice(carried[name], None)
                self.spool.append(f"msg.{name}.time_s", table["time_s"][rows])
                for signal in self.by_name[name].signals:
                    self.spool.append(f"msg.{name}.{signal.name}", table[signal.name][rows])

    def _check_and_decode(self, layout: MessageLayout, frames: _ChunkFrames, rows: np.ndarray):
        """The E2E checks of one message's frames of a chunk (at ``rows`` of ``frames``); the table
        of the frames kept, behind those an earlier chunk held back (``carry``), their number, and
        the CRC-failed frame indices.

        The frames are gathered once, into arrays with room in front for the held-back ones; the
        checks look at this chunk's rows of them. Only when a check drops a frame (rare) are the
        rows kept gathered again.
        """
        counts = self.summary.integrity[layout.name]
        counts.frames += len(rows)
        state = self.state[layout.name]
        right_length = frames.right_length(rows, layout.length)
        if right_length is not None:   # some frame of the wrong length: excluded before everything else
            counts.length_errors += int(np.count_nonzero(~right_length))
            self._count_backward(state, frames.block.timestamp_s[rows])
            rows = rows[right_length]
        held = self.carry.pop(layout.name, None)
        payloads, index, times = frames.gather(rows, layout.length, held)
        carried = 0 if held is None else len(held[1])
        if right_length is None:
            self._count_backward(state, times[carried:])
        new_payloads, new_index = payloads[carried:], index[carried:]
        valid = batch_crc_ok(layout.frame_id, new_payloads)
        intact = int(np.count_nonzero(valid))
        counts.crc_errors += len(valid) - intact
        bad_index = new_index[~valid] if intact < len(valid) else new_index[:0]
        if self.allowed[layout.name]:
            in_range = rows_within_tables(layout, new_payloads, self.allowed[layout.name])
            out_of_range = int(np.count_nonzero(valid & ~in_range))   # passed the CRC by chance: corrupt
            counts.range_errors += out_of_range
            valid &= in_range
            intact -= out_of_range
        every_row = intact == len(valid)
        counter_signal = layout.signal("Counter")
        counter = counter_signal.decode(payloads)   # held-back rows too: the table's Counter when all are kept
        valid_counter = counter[carried:] if every_row else counter[carried:][valid]
        check = check_counters(valid_counter, 1 << counter_signal.length, previous=state.last_counter)
        if valid_counter.size:
            state.last_counter = int(valid_counter[-1])
        errors = int(np.count_nonzero(check.errors))
        counts.counter_errors += errors
        keep = valid
        if errors:   # (a repeated Counter is an error: none repeated without one)
            repeated = check.repeated
            counts.repeated += int(np.count_nonzero(repeated))
            if repeated.any():
                keep = valid.copy()
                keep[np.flatnonzero(valid)[repeated]] = False
                every_row = False
        counts.kept += int(np.count_nonzero(keep))
        if every_row:
            return _decoded(layout, payloads, index, times, {"Counter": counter}), bad_index, carried
        payloads, index, times = frames.gather(rows[keep], layout.length, held)   # (the rare chunk: again)
        return _decoded(layout, payloads, index, times), bad_index, carried

    def _count_backward(self, state: _MessageState, times: np.ndarray) -> None:
        """Count the frames of one message whose timestamp is before the one before it."""
        if times.size:
            self.summary.backward_steps += int(times[0] < state.last_time_s) + int(np.count_nonzero(times[1:] < times[:-1]))
            state.last_time_s = float(times[-1])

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
            table = good.get(name)
            held = self.carry.pop(name, None)   # (left only when this chunk has no frame of the message)
            if table is None and held is not None:
                table = _decoded(self.by_name[name], *held)
            bad = np.concatenate([self.carry_bad.pop(name, np.empty(0, np.int64)),
                                  bad_crc_index.get(name, np.empty(0, np.int64))])
            if table is None:
                continue
            # the number of frames (in index order) before the first known sync, between each two, after the last
            between = np.diff(np.searchsorted(table["_index"], known_index), prepend=0, append=table["_index"].size)
            if not final and between[-1] <= CHUNK_FRAMES:
                # frames after the last ImuSync wait for the next one, which bounds them from above
                # (up to a chunk of them, whatever the chunk they came in: no sync for longer is continuity)
                n = table["_index"].size - int(between[-1])
                if n < table["_index"].size:
                    last = table["_index"][n - 1] if n else -1
                    self.carry[name] = (table["_payload"][n:], table["_index"][n:], table["time_s"][n:])
                    self.carry_bad[name] = bad[bad > last]
                    table, bad = {k: v[:n] for k, v in table.items()}, bad[bad <= last]
                    between = np.append(between[:-1], 0)
            if table["_index"].size == 0:
                continue
            if not known_counter.size:
                self._warn_once("no ImuSync before the IMU frames: the sample counter is unwrapped by "
                                "continuity only")
            state = self.state[name]
            full, table, late_full, late_table = self._place(table, state, (known_counter, between))
            if bad.size:
                # a CRC-failed frame most likely held the sample after the kept frame before it
                before = np.searchsorted(table["_index"], bad) - 1
                previous = np.where(before >= 0, full[np.maximum(before, 0)] if full.size else -1,
                                    -1 if state.last_full is None else state.last_full)
                self.imu.crc.append(previous[previous >= 0] + 1)
            if full.size:
                state.last_full, state.last_low = int(full[-1]), int(table["Counter"][-1])
            self.imu.add(name, full, {k: v for k, v in table.items() if not k.startswith("_")})
            if late_full.size:
                self.imu.add_late(name, late_full, {k: v for k, v in late_table.items() if not k.startswith("_")})
        self._advance_sync(sync_counter)
        for columns in self.imu.take(final=final):
            self._emit(columns)

    def _place(self, table: dict[str, np.ndarray], state: _MessageState, syncs: tuple[np.ndarray, np.ndarray]):
        """Full sample counters of one message's frames (``full_counters``) and the frames kept;
        ``syncs``: the counters of the known syncs, and the number of frames before the first,
        between each two and after the last.

        A stale frame (an old frame sent again) is dropped: between two ImuSync close enough
        to place it for certain, by its placement (outside the syncs' window ``[previous -
        W, next + W]``, ``outside_sync_window``: sent more than W samples late; or not newer
        than a frame already placed); elsewhere also by a Counter a little behind the frame
        before (``not_stale``; after a loss of 4032 to 4095 samples without syncs that drops
        up to a sync interval of good frames too, which then show as a gap). Placing again
        without the dropped frames keeps the continuity right.

        Returns the full counters and rows of the frames kept, in log order (increasing),
        then those of the dropped frames that are late instead (``late_frames``: delivered
        after newer ones, their sample not among the frames kept), in log order.
        """
        low = table["Counter"].astype(np.int64, copy=False)
        modulus = self.imu.counter_modulus
        floor = -1 if state.last_full is None else state.last_full
        known_counter, between = syncs
        full = consecutive_full_counters(low, modulus, floor, known_counter, between)
        if full is not None:   # the usual frames: nothing stale, nothing dropped (the same as below)
            return full, table, full[:0], {}
        # each frame's bounds: the counters of the known syncs before and after it (NO_SYNC: none),
        # and which sync precedes it (-1: none)
        bounds = (np.repeat(np.concatenate([[NO_SYNC], known_counter]), between),
                  np.repeat(np.concatenate([known_counter, [NO_SYNC]]), between),
                  np.repeat(np.arange(-1, known_counter.size), between))
        previous, following, _ = bounds
        keep = not_stale(low, modulus, state.last_low)
        if not keep.all():
            keep |= between_close_syncs(previous, following, modulus)
        full = self._placed(keep, low, state, bounds)
        last = keep.size - 1 - int(np.argmax(keep[::-1]))   # the last frame kept
        if full.size and not _within_last_window(int(full[-1]), previous[last], following[last], modulus):
            # a frame outside its syncs' window was raised a turn, and every frame after it with it
            late = outside_sync_window(low, modulus, previous, following) & keep
            if late.any():
                keep &= ~late
                full = self._placed(keep, low, state, bounds)
        for attempt in range(8):   # at most 8 placements; then the increasing ones are kept
            newer = _newer_than_before(full, floor)
            if newer is None:
                break
            keep[np.flatnonzero(keep)[~newer]] = False
            full = self._placed(keep, low, state, bounds) if attempt < 7 else full[newer]
        late, late_full = late_frames(keep, low, full, floor, modulus)
        return (full, dict(zip(table, _rows_of(keep, *table.values()))), late_full,
                {k: v[late] for k, v in table.items()})

    def _placed(self, keep: np.ndarray, low: np.ndarray, state: _MessageState, bounds) -> np.ndarray:
        """``full_counters`` of the frames of ``keep``."""
        kept_low, *kept_bounds = _rows_of(keep, low, *bounds)
        return full_counters(kept_low, self.imu.counter_modulus, state.last_full, *kept_bounds)

    def _choose_format(self, good: dict[str, dict[str, np.ndarray]]) -> bool:
        """Pick the IMU format from the first chunk with IMU frames (the one with more frames)."""
        present = {fmt: sum(len(good[n]["time_s"]) for n in names if n in good)
                   for fmt, names in IMU_FORMATS.items()}
        if not any(present.values()):
            return False
        fmt = max(present, key=present.get)
        self.imu = ImuAssembler(fmt, self.by_name)
        self.summary.imu_format = fmt
        other = "fd" if fmt == "classic" else "classic"
        if present[other]:
            self.summary.warnings.append(f"both IMU formats in the log: the IMU table is {fmt}, "
                                         f"{other} frames are decoded per message only")
        return True

    def _advance_sync(self, sync_counter: np.ndarray) -> None:
        if sync_counter.size:
            self.latest_sync = int(sync_counter[-1])

    def _warn_once(self, text: str) -> None:
        if text not in self.summary.warnings:
            self.summary.warnings.append(text)

    def _emit(self, columns: dict[str, np.ndarray]) -> None:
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
               follow: Follow | None = None, python_can: bool = False,
               outputs: OutputSet | None = None) -> DecodeSummary:
    """Decode ``log_path`` into ``out_path`` (``.npz``, or ``.csv`` for one CSV per table).

    The log is read block by block (``host_tools.canbus.blocks.open_log``: the vectorised
    readers for .blf and .log, python-can's for the rest, or python-can's for all with
    ``python_can``); ``follow`` decodes a log still being written. A log that stops early
    (``LogReadError``) is decoded up to there, the outputs are written and
    ``summary.stopped_at`` says where and why; damaged stretches the reader skipped are
    in ``summary.damaged``; a log of which no frame could be read is a ``CommandError``
    and nothing is written. At a device reboot the IMU stream is split (``imu_run_start``).
    The files go through ``outputs`` (``host_tools.outputs``: temporaries, replaced on
    success; the caller has added ``output_paths(out_path)``); without it, one is made here.
    From the first decode on, the process keeps the memory it frees for reuse
    (``host_tools.memory.keep_freed_memory``: its chunks' arrays, not fresh pages each time).
    """
    out_path = Path(out_path)
    if outputs is None:
        with OutputSet(inputs=[log_path]) as own:
            for path in output_paths(out_path):
                own.add(path, "-o")
            return decode_log(log_path, out_path, db, keep_imu_messages, follow, python_can, own)
    keep_freed_memory()
    reader = open_log(log_path, follow=follow, python_can=python_can)
    db = _compiled(db)
    with Spool(out_path.parent, prefix=f".{out_path.name}.") as spool:
        for key, (dtype, tail) in imu_columns().items():
            spool.ensure(key, dtype, tail)
        decoder = LogDecoder(db, str(log_path), spool, keep_imu_messages)
        try:
            decoder.consume(reader)
        except LogReadError as exc:
            decoder.summary.stopped_at = str(exc)
        decoder.summary.damaged = list(reader.damaged)
        decoder.finish()
        decoder.runs.append((decoder.run_start_row, decoder.imu))
        summary = decoder.summary
        if summary.frames_read == 0:
            why = f": {summary.stopped_at}" if summary.stopped_at else " (it holds no CAN frame)"
            raise CommandError(f"{log_path}: no frame could be read{why}; nothing written")
        _order_warnings(summary)
        gaps = _gaps_by_run(spool, decoder.runs)
        summary.samples = spool.columns["imu_sample_counter"][2]
        summary.gaps = len(gaps[0])
        summary.missing_by_reason = {r: int(gaps[1][gaps[2] == r].sum()) for r in ("lost", "crc", "counter")}
        scalars = _scalars(db, summary, gaps)
        scalars["imu_run_start"] = np.array([row for row, _ in decoder.runs], np.int64)
        scalars["reboot_frame_index"] = np.array([r[0] for r in summary.reboots], np.int64)
        scalars["reboot_time_s"] = np.array([r[1] for r in summary.reboots], np.float64)
        if out_path.suffix.lower() == ".npz":
            write_npz(out_path, scalars, spool, summary.imu_rate_hz, outputs)
            summary.outputs = [out_path]
        else:
            summary.outputs = write_csvs(out_path, scalars, spool, summary.imu_rate_hz, outputs)
    return summary


def _order_warnings(summary: DecodeSummary) -> None:
    """Warn about frames out of order: timestamps going back, Counters broken in most frames."""
    if summary.backward_steps:
        summary.warnings.append(f"timestamps go back {summary.backward_steps} times within a message: the frames "
                                "are out of order (a reversed, shuffled or merged log?); decoded in file order, IMU frames "
                                f"up to {SYNC_WINDOW_SAMPLES - 1} samples late in their samples")
    jumbled = out_of_order((name, c.frames, c.counter_errors) for name, c in summary.integrity.items())
    if jumbled:
        summary.warnings.append(f"the Counter breaks its sequence in most frames of {', '.join(jumbled)}: the "
                                "frames are out of order (a reversed or shuffled log?), or not this device's")


def _gaps_by_run(spool: Spool, runs: list[tuple[int, ImuAssembler | None]]):
    """The gap table run by run (the sample counter restarts at a reboot), with each gap's run."""
    ends = [start for start, _ in runs[1:]] + [spool.columns["imu_sample_counter"][2]]
    parts = []
    for run, ((start, imu), stop) in enumerate(zip(runs, ends)):
        table = gap_table(spool.blocks("imu_sample_counter", start=start, stop=stop), imu)
        parts.append((*table, np.full(len(table[0]), run, np.int64)))
    return tuple(np.concatenate([part[k] for part in parts]) for k in range(4))


def _rows_by_key(keys: np.ndarray, expected: tuple[int, ...] = ()) -> list[tuple[int, np.ndarray]]:
    """(key, the rows that have it, in order) of every key, in order of first appearance.
    A few small keys (11-bit IDs) one pass each (first the ``expected`` ones, e.g. the last
    chunk's: when they are every key there, without counting the keys first); else one stable sort."""
    if 0 < len(expected) <= FEW_KEYS:
        groups = _rows_of_keys(keys, expected)
        if sum(len(rows) for _, rows in groups) == keys.size:
            return groups
    if keys.size and 0 <= keys.min() and keys.max() < 1 << 16:
        unique = np.flatnonzero(np.bincount(keys.astype(np.uint16)))   # (counted twice as fast as uint32)
        if unique.size <= FEW_KEYS:
            return _rows_of_keys(keys, unique.tolist())
    order = np.argsort(keys, kind="stable")
    ordered = keys[order]
    first = np.flatnonzero(np.concatenate([[True], ordered[1:] != ordered[:-1]]))
    ends = np.append(first[1:], len(keys))
    return [(int(ordered[first[k]]), order[first[k]: ends[k]])
            for k in np.argsort(order[first], kind="stable").tolist()]


def _rows_of_keys(keys: np.ndarray, candidates) -> list[tuple[int, np.ndarray]]:
    """``_rows_by_key`` for the ``candidates`` among ``keys`` (one pass each; those absent left out)."""
    groups = [(int(key), np.flatnonzero(keys == key)) for key in candidates]
    return sorted(((key, rows) for key, rows in groups if rows.size), key=lambda group: int(group[1][0]))


def _decoded(layout: MessageLayout, payloads: np.ndarray, index: np.ndarray, times: np.ndarray,
             decoded: dict[str, np.ndarray] | None = None):
    """{signal: values} of one message's intact frames, with their ``time_s``, frame ``_index``
    and ``_payload`` (the signals in ``decoded`` as they are there)."""
    table = layout.decode(payloads, decoded=decoded)
    table["time_s"], table["_index"], table["_payload"] = times, index, payloads
    return table


class _ChunkFrames:
    """The frames of one chunk, gathered message by message (``gather``)."""

    def __init__(self, block: FrameBlock, index: range | np.ndarray):
        self.block, self.index = block, index
        n = len(index)
        self.first_index = index.start if isinstance(index, range) else int(index[0]) if n else 0
        # frame indices increase: consecutive ones are the first + the row (an addition, no gather)
        self.consecutive = isinstance(index, range) or n == 0 or int(index[-1]) - self.first_index == n - 1
        self.length = int(block.length[0]) if n and block.length.min() == block.length.max() else None
        self._items: dict[int, np.ndarray] = {}

    def right_length(self, rows: np.ndarray, length: int) -> np.ndarray | None:
        """None when every frame at ``rows`` is ``length`` bytes long, else the bool mask of those that are."""
        if self.length == length:
            return None
        right = self.block.length[rows] == length
        return None if right.all() else right

    def gather(self, rows: np.ndarray, length: int, held: tuple[np.ndarray, np.ndarray, np.ndarray] | None):
        """(payloads (first ``length`` bytes, C-contiguous), frame indices, times) of the frames at
        ``rows``, behind the ``held`` ones (the same three), each gathered into one new array."""
        h = 0 if held is None else len(held[1])
        payloads = np.empty((h + len(rows), length), np.uint8)
        index, times = np.empty(h + len(rows), np.int64), np.empty(h + len(rows), np.float64)
        if h:
            payloads[:h], index[:h], times[:h] = held
        if len(rows):   # (mode "clip": no copy of out made for the bounds check; rows are in bounds)
            items, into = self._payload_items(length), payloads.view(f"V{length}")[h:, 0]
            if items.strides[0] == length:
                np.take(items, rows, out=into, mode="clip")
            else:   # (np.take would copy the whole strided source first)
                into[...] = items[rows]
            if self.consecutive:
                np.add(rows, self.first_index, out=index[h:])
            else:
                np.take(self.index, rows, out=index[h:], mode="clip")
            np.take(self.block.timestamp_s, rows, out=times[h:], mode="clip")
        return payloads, index, times

    def _payload_items(self, length: int) -> np.ndarray:
        """Each frame's first ``length`` payload bytes as one item (a view, 1-D, of ``np.void``)."""
        items = self._items.get(length)
        if items is None:
            part = self.block.payload[:, :length]
            if part.strides[1] != 1:
                part = np.ascontiguousarray(part)
            items = self._items[length] = part.view(f"V{length}")[:, 0]
        return items


def late_frames(keep: np.ndarray, low: np.ndarray, full: np.ndarray, floor: int,
                modulus: int) -> tuple[np.ndarray, np.ndarray]:
    """The frames ``_place`` dropped that were delivered late, not sent again: (their rows,
    their full counters).

    A dropped frame whose Counter is 1 to ``SYNC_WINDOW_SAMPLES - 1`` behind the newest frame
    kept before it (``full`` of the frames of ``keep``, in log order; ``floor``: the newest of
    earlier chunks, -1 for none) holds that sample, unless a kept frame (or a late one before
    it) already does: a frame queued out of order by the sender, or reordered on its way
    (a starved SMP Linux guest hands vcan frames to the sockets out of order, docs/vcan.md).
    ``ImuAssembler`` holds back that many samples, so the sample is not yet final.
    """
    dropped = np.flatnonzero(~keep)
    if not dropped.size:
        return dropped, full[:0]
    before = np.searchsorted(np.flatnonzero(keep), dropped) - 1       # the kept frame just before each
    newest = np.where(before >= 0, full[np.maximum(before, 0)] if full.size else floor, floor)
    behind = counter_mod(newest - low[dropped], modulus)
    late_full = newest - behind
    late = (newest >= 0) & (behind >= 1) & (behind < SYNC_WINDOW_SAMPLES) & ~np.isin(late_full, full)
    late[late] = _first_of_each(late_full[late])
    return dropped[late], late_full[late]


def _first_of_each(values: np.ndarray) -> np.ndarray:
    """Bool mask of the first occurrence of each value."""
    first = np.zeros(values.size, bool)
    first[np.unique(values, return_index=True)[1]] = True
    return first


def _newer_than_before(full: np.ndarray, floor: int) -> np.ndarray | None:
    """None when each full counter is newer than all before it (and than ``floor``), else the
    bool mask of those that are."""
    if not full.size or (full[0] > floor and (full[1:] > full[:-1]).all()):
        return None
    return full > np.maximum.accumulate(np.concatenate([[floor], full]))[:-1]


def _within_last_window(last_full: int, previous_sync: int, next_sync: int, modulus: int) -> bool:
    """Whether the last frame placed (``last_full``, between syncs ``previous_sync`` and
    ``next_sync``) is between close syncs and not above ``next + W``: then no frame was raised
    a turn (``full_counters`` raises every frame after a raised one, and a raised frame between
    close syncs lands above ``next + W``), so none is outside its syncs' window."""
    return bool(between_close_syncs(previous_sync, next_sync, modulus)) and last_full <= next_sync + SYNC_WINDOW_SAMPLES


def _rows_of(mask: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """``arrays`` at the rows of ``mask``; the arrays themselves when that is every row (the
    usual chunk: no copy)."""
    return arrays if mask.all() else tuple(a[mask] for a in arrays)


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
    out["decode_damaged"] = np.int64(len(summary.damaged))
    return out


def _compiled(db) -> CompiledDbc:
    """A cantools database or an already compiled one, compiled (see ``contract.compiled``)."""
    return db if isinstance(db, CompiledDbc) else CompiledDbc.from_database(db)


def _joined(pieces: list[tuple[FrameBlock, range | np.ndarray]]) -> tuple[FrameBlock, range | np.ndarray]:
    """One block (and its frame indices: a range when they are consecutive) of the pieces of a chunk."""
    if len(pieces) == 1:
        return pieces[0]
    indices = [i for _, i in pieces]
    if all(isinstance(i, range) for i in indices) and all(a.stop == b.start for a, b in zip(indices, indices[1:])):
        index: range | np.ndarray = range(indices[0].start, indices[-1].stop)
    else:
        index = np.concatenate([np.asarray(i, dtype=np.int64) for i in indices])
    return concatenate([b for b, _ in pieces]), index


def decode_to_arrays(log_path: str | Path, db=None, keep_imu_messages: bool = True) -> dict[str, np.ndarray]:
    """Decode a log and return the decoded-format arrays in memory (for ``nav`` on a log);
    ``keep_imu_messages``: as ``decode_log``'s (False: ``decode --no-raw-imu``'s arrays).

    Unlike ``rins-host decode`` the whole result is held in memory; a log that stops
    early raises ``CommandError`` naming where (use ``rins-host decode`` to keep what was read).
    """
    db = compiled_dbc(DEFAULT_DBC_PATH, load_database) if db is None else db
    with tempfile.TemporaryDirectory(prefix="rins-decode-") as tmp:
        out = Path(tmp) / "decoded.npz"
        summary = decode_log(log_path, out, db, keep_imu_messages)
        if summary.stopped_at:
            raise CommandError(f"{log_path}: {summary.stopped_at}; `rins-host decode {log_path} -o OUT.npz` "
                               "keeps what was read, and nav reads that")
        with np.load(out, allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}

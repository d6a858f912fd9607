"""What a device sent, per message: rates, period jitter, counters, CRCs, gaps, bus load.

``TrafficStats`` is fed one CAN stream in arrival order (a log as the blocks of arrays
``host_tools.canbus.blocks.open_log`` reads, ``add_block``; or live from a bus, frame by
frame) and keeps constant memory: frames are buffered in chunks of ``CHUNK_FRAMES``, then
checked and decoded with numpy per message (CRC: ``host_tools.contract.e2e.batch_crc_ok``;
Counter and value tables: ``host_tools.contract.layouts``) and folded into per-message
accumulators. A log's frames never become ``can.Message`` objects, and a log gives the same
figures fed either way (the chunks fall on the same frames).

Definitions (per message of the DBC):

- *rate*: (frames - 1) / (last - first timestamp), Hz, on the clock of the
  timestamps. Log timestamps are the recorder's wall clock: for an emulator running
  faster than real time these are wall rates (the report says so when the device's
  sample counter and wall time disagree, see ``host_tools.device.observer.DeviceClock``);
- *period jitter*: the standard deviation and the 99th percentile of
  |period - mean period| (the periods go into log-spaced histogram bins, 0.23 %
  wide, so the percentile is exact to that);
- *corrupt*: frames with a wrong length or a Crc that fails the DBC's rule;
- *counter errors*: intact frames whose Counter is not the previous intact one + 1
  (mod 2^bits), the rule ``decode`` applies too (``host_tools.contract.e2e.CounterCheck``,
  AUTOSAR E2E): a corrupt frame keeps no slot;
- *lost*: frames missing from the intact stream by the counter (a jump of k > 1 from
  the newest Counter is k - 1 lost frames, for jumps up to half the counter's range;
  beyond that it is only a counter error), so a corrupt frame between two intact ones is
  counted as lost too; but a frame that arrives *late*, less than ``LATE_WINDOW`` (64,
  or half the counter's range if less) behind the newest Counter and with a Counter the
  stream skipped, takes its slot back: it was delivered out of order, not lost
  (``LossTracker``; a late frame is still a counter error by the E2E rule). A Counter
  further behind starts the stream again from it;
- *gaps*: the number of places where frames were lost (a gap whose every frame came
  late is none);
- *bus load*: the bus time of every frame seen, worst-case bit stuffing counted
  (``host_tools.traffic.busload.frame_time_s``), over the span of the timestamps; compared
  with the DBC's budget (``host_tools.traffic.busload.bus_budget``) for the IMU format and
  rate the device reported. With a device faster than real time the wall-clock load
  is that many times the real-time one, so the load per second of device time is
  given too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can
import numpy as np

from host_tools.canbus.frames import BRS, ERROR, EXTENDED, FD, REMOTE, FrameBlock, concatenate
from host_tools.contract.e2e import batch_crc_ok, check_counters, out_of_order
from host_tools.contract.layouts import allowed_values, database_layouts, rows_within_tables
from host_tools.device.observer import DeviceObserver
from host_tools.traffic.busload import (
    BUDGET_FRACTION,
    DEFAULT_BITRATE,
    DEFAULT_DATA_BITRATE,
    bus_budget,
    frame_time_s,
    total_load,
)
from host_tools.traffic.decode.counters import SYNC_WINDOW_SAMPLES

CHUNK_FRAMES = 8192
LATE_WINDOW = SYNC_WINDOW_SAMPLES   # a frame this far behind the newest of its message is not late but out of sequence
_PERIOD_EDGES_S = np.logspace(-6, 2, 8 * 1000 + 1)   # 1 us .. 100 s, 1000 bins per decade
_PERIOD_CENTRES_S = np.sqrt(_PERIOD_EDGES_S[:-1] * _PERIOD_EDGES_S[1:])
CLOCK_STEP_BACK_S = 1.0      # a stream step back this large is the clock going back, not reordering
SPEED_NOTE_TOLERANCE = 0.05   # |device time / wall time - 1| beyond which the report warns


@dataclass
class MessageStats:
    """Accumulated figures of one DBC message (see the module docstring)."""

    name: str
    frame_id: int
    length: int
    cycle_s: float | None
    counter_modulus: int
    frames: int = 0
    bus_time_s: float = 0.0      # worst-case bus time of its frames
    corrupt: int = 0
    wrong_length: int = 0        # of the corrupt frames, those of the wrong length (the rest failed the CRC)
    out_of_table: int = 0        # of the corrupt: CRC good, a value outside the DBC's value tables or range
    backward_steps: int = 0      # periods < 0 (the clock stepped back), left out of the rates and jitter
    largest_step_back_s: float = 0.0
    counter_errors: int = 0
    first_s: float | None = None
    last_s: float | None = None
    _prev_counter: int | None = None
    losses: LossTracker = field(init=False, repr=False)
    _period_hist: np.ndarray = field(default_factory=lambda: np.zeros(len(_PERIOD_CENTRES_S), np.int64))
    _period_n: int = 0
    _period_mean: float = 0.0
    _period_m2: float = 0.0      # sum of squared deviations from the mean (Chan et al.'s merge)

    def __post_init__(self) -> None:
        self.losses = LossTracker(self.counter_modulus)

    @property
    def lost(self) -> int:
        return self.losses.lost

    @property
    def gaps(self) -> int:
        return self.losses.gaps

    @property
    def late(self) -> int:
        return self.losses.late

    @property
    def rate_hz(self) -> float | None:
        """Frames per second: 1 / mean period (= (frames - 1) / (last - first) while time runs forward)."""
        if not self._period_n or self._period_mean <= 0:
            return None
        return 1.0 / self._period_mean

    @property
    def mean_period_s(self) -> float | None:
        return self._period_mean if self._period_n else None

    @property
    def jitter_std_s(self) -> float | None:
        if self._period_n < 2:
            return None
        return float(np.sqrt(self._period_m2 / self._period_n))

    @property
    def jitter_p99_s(self) -> float | None:
        """99th percentile of |period - mean period|, to the histogram's bin width."""
        if self._period_n < 2:
            return None
        deviation = np.abs(_PERIOD_CENTRES_S - self.mean_period_s)
        order = np.argsort(deviation)
        cumulative = np.cumsum(self._period_hist[order])
        return float(deviation[order][np.searchsorted(cumulative, 0.99 * cumulative[-1])])

    def add_periods(self, periods_s: np.ndarray) -> None:
        back = periods_s < 0
        if back.any():               # the clock stepped back: no period there
            self.backward_steps += int(back.sum())
            self.largest_step_back_s = max(self.largest_step_back_s, float(-periods_s.min()))
            periods_s = periods_s[~back]
        if periods_s.size == 0:
            return
        n_a, n_b = self._period_n, periods_s.size
        mean_b = float(periods_s.mean())
        delta = mean_b - self._period_mean
        self._period_n = n_a + n_b
        self._period_mean += delta * n_b / self._period_n
        self._period_m2 += float(np.square(periods_s - mean_b).sum()) + delta * delta * n_a * n_b / self._period_n
        clipped = np.clip(periods_s, _PERIOD_EDGES_S[0], _PERIOD_EDGES_S[-1] * 0.999999)
        self._period_hist += np.histogram(clipped, bins=_PERIOD_EDGES_S)[0]

    def add_counters(self, counters: np.ndarray, intact: np.ndarray) -> None:
        """Fold the Counter values of consecutive frames by the counter rule
        (:class:`~host_tools.contract.e2e.CounterCheck`: intact frames only)."""
        counters = np.asarray(counters, dtype=np.int64)[np.asarray(intact, dtype=bool)]
        if counters.size == 0:
            return
        check = check_counters(counters, self.counter_modulus, previous=self._prev_counter)
        self.counter_errors += int(np.count_nonzero(check.errors))
        self.losses.add(counters, check.errors)
        self._prev_counter = int(counters[-1])


class LossTracker:
    """Lost frames and gaps of one message's intact Counters, late frames given back
    (the module docstring's *lost*).

    ``newest`` is the newest Counter; ``holes`` the Counters skipped within ``window`` of it
    (each with its gap), which a late frame may still fill.
    """

    def __init__(self, modulus: int):
        self.modulus = modulus
        self.window = min(LATE_WINDOW, modulus // 2)
        self.newest: int | None = None
        self.lost = self.gaps = self.late = 0
        self.holes: dict[int, int] = {}        # a skipped Counter a late frame may still fill -> its gap
        self.unfilled: dict[int, int] = {}     # a gap with holes in ``holes`` -> its Counters that have not come
        self.tracked: dict[int, int] = {}      # and -> its holes in ``holes``
        self._next_gap = 0

    def add(self, counters: np.ndarray, breaks: np.ndarray) -> None:
        """Fold consecutive intact Counters; ``breaks``: those that are not the one before + 1
        (``CounterCheck.errors``; the first one's, against the Counter before them, is not used).
        Each run of Counters in sequence is looked at frame by frame only until its frame is
        the newest (the usual chunk: its first frame), then taken at once (``_advance``)."""
        # runs of Counters each the one before + 1: [starts[k], starts[k + 1])
        starts = [0, *(np.flatnonzero(breaks[1:]) + 1).tolist(), counters.size]
        for first, end in zip(starts[:-1], starts[1:]):
            for i in range(first, end):
                counter = int(counters[i])
                self._add_one(counter)
                if self.newest == counter:     # the rest of the run: each the newest + 1
                    self._advance(end - i - 1)
                    break

    def _add_one(self, counter: int) -> None:
        if self.newest is None:
            self.newest = counter
            return
        step = (counter - self.newest) % self.modulus
        if step == 0:                                 # the newest again
            return
        if step <= self.modulus // 2:                 # ahead: step - 1 frames skipped
            before = self.newest
            self._advance(step)
            if step > 1:
                self.lost += step - 1
                self.gaps += 1
                gap, self._next_gap = self._next_gap, self._next_gap + 1
                kept = range(max(1, step - self.window + 1), step)   # those a late frame may still fill
                self.holes.update({(before + k) % self.modulus: gap for k in kept})
                self.unfilled[gap], self.tracked[gap] = step - 1, len(kept)
            return
        if (self.modulus - step) >= self.window:      # too far behind: the stream starts again from it
            self.newest, self.holes, self.unfilled, self.tracked = counter, {}, {}, {}
            return
        gap = self.holes.pop(counter, None)           # behind, within the window: late, or a repeat
        if gap is None:
            return
        self.lost -= 1
        self.late += 1
        self.unfilled[gap] -= 1
        if not self.unfilled[gap]:
            self.gaps -= 1                            # every frame of the gap came late
        self._untrack(gap)

    def _advance(self, frames: int) -> None:
        """The newest moves on ``frames`` Counters (a run in sequence, or a jump), and the holes
        it leaves ``window`` or more behind on the way are forgotten (counted from where it
        was: after more than ``modulus`` frames it is back where it started, and a hole it
        passed must not come back)."""
        if frames <= 0:
            return
        if self.holes:
            behind = {h: (self.newest - h) % self.modulus for h in self.holes}
            for hole in [h for h, d in behind.items() if d + frames >= self.window]:
                self._untrack(self.holes.pop(hole))
        self.newest = (self.newest + frames) % self.modulus

    def _untrack(self, gap: int) -> None:
        self.tracked[gap] -= 1
        if not self.tracked[gap]:
            del self.tracked[gap], self.unfilled[gap]


@dataclass
class InspectReport:
    """The figures of one stream: per message, unknown IDs, clocks, timeline."""

    messages: list[MessageStats]
    unknown: dict[int, int]
    error_frames: int
    remote_frames: int
    frames: int
    first_s: float | None
    last_s: float | None
    observer: DeviceObserver
    bus_time_s: float
    bitrate: float
    data_bitrate: float
    db: object
    forward_span_s: float = 0.0      # the timestamps' steps added up, but for steps back of CLOCK_STEP_BACK_S or more

    @property
    def span_s(self) -> float:
        """Wall time the stream covers, s: its forward steps (a clock stepping back adds nothing)."""
        return self.forward_span_s

    def notes(self) -> list[str]:
        """Warnings about the stream itself: the clock stepping back, reboots, out-of-table values."""
        lines = []
        back = [m for m in self.messages if m.backward_steps]
        if back:
            largest = max(m.largest_step_back_s for m in back)
            lines.append(f"note: the wall clock steps back {sum(m.backward_steps for m in back)} times within a "
                         f"message (largest {largest:.3f} s): frames out of order, or the recorder's clock set back; "
                         "rates, periods and jitter count only the forward steps")
        for wall_s, before, after in self.observer.clock.reboots[:5]:
            lines.append(f"note: device reboot at t={wall_s:.3f} s (sample counter {before} -> {after}): "
                         "device time starts again; the outage is left out of the device's speed")
        if len(self.observer.clock.reboots) > 5:
            lines.append(f"note: {len(self.observer.clock.reboots)} device reboots in all")
        jumbled = out_of_order((m.name, m.frames, m.counter_errors) for m in self.messages)
        if jumbled:
            lines.append(f"note: the Counter breaks its sequence in most frames of {', '.join(jumbled)}: the frames "
                         "are out of order (a reversed or shuffled log?), or not this device's")
        late = [m for m in self.messages if m.late]
        if late:
            lines.append(f"note: {sum(m.late for m in late)} frames arrived after later frames of their message "
                         f"({', '.join(f'{m.name} {m.late}' for m in late)}): delivered out of order, not lost "
                         "(counter errors by the E2E rule all the same)")
        odd = sum(m.out_of_table for m in self.messages)
        if odd:
            lines.append(f"note: {odd} frames passed the CRC with values out of the DBC's value tables or ranges: "
                         "counted as corrupt, left out of the timeline")
        return lines

    def by_name(self, name: str) -> MessageStats:
        return next(m for m in self.messages if m.name == name)

    def speed_note(self) -> str | None:
        """A warning line when the device's sample counter ran at another pace than wall time."""
        ratio = self.observer.clock.speed_ratio()
        if ratio is None or abs(ratio - 1.0) <= SPEED_NOTE_TOLERANCE:
            return None
        return (f"note: the device's sample counter advanced {self.observer.clock.device_span_s():.3f} s "
                f"in {self.observer.clock.wall_span_s():.3f} s of wall time ({ratio:.2f}x): the device runs "
                f"faster or slower than real time, so rates and periods below are wall-clock figures")

    def format_table(self) -> list[str]:
        """One line per message that appears in the stream (frames, rates, integrity)."""
        header = (f"{'message':<17}{'id':>6}{'frames':>9}{'rate_hz':>9}{'dbc_hz':>8}{'jit_std_ms':>11}"
                  f"{'jit_p99_ms':>11}{'corrupt':>8}{'cnt_err':>8}{'lost':>7}{'gaps':>6}")
        lines = [header]
        for m in self.messages:
            if not m.frames:
                continue
            lines.append(
                f"{m.name:<17}{m.frame_id:>#6x}{m.frames:>9}{_fmt(m.rate_hz, 1):>9}"
                f"{_fmt(1.0 / m.cycle_s if m.cycle_s else None, 1):>8}{_fmt_ms(m.jitter_std_s):>11}"
                f"{_fmt_ms(m.jitter_p99_s):>11}{m.corrupt:>8}{m.counter_errors:>8}{m.lost:>7}{m.gaps:>6}"
            )
        return lines

    def measured_load(self) -> float | None:
        """Fraction of the bus time the frames took, over the span of their timestamps."""
        return self.bus_time_s / self.span_s if self.span_s > 0 else None

    def _fd_seen(self) -> bool:
        return any(m.frames for m in self.messages if m.name == "ImuFd")

    def budget_load(self) -> float:
        """The DBC's cyclic load for the IMU format seen and the rate ImuSync reported."""
        rows = bus_budget(self.db, self.bitrate, self.data_bitrate, imu_rate_hz=self.observer.clock.rate_hz,
                          imu_format="fd" if self._fd_seen() else "classic")
        return total_load(rows)

    def format_load(self) -> list[str]:
        rates = f"{self.bitrate / 1e3:g} kbit/s" + (f", FD data {self.data_bitrate / 1e6:g} Mbit/s"
                                                     if self._fd_seen() else "")
        measured = self.measured_load()
        lines = [f"bus load at {rates} (worst-case stuffing): measured "
                 f"{'-' if measured is None else f'{measured:.1%}'} of wall time; "
                 f"DBC budget {self.budget_load():.1%} (limit {BUDGET_FRACTION:.0%})"]
        ratio = self.observer.clock.speed_ratio()
        if measured is not None and ratio and abs(ratio - 1.0) > SPEED_NOTE_TOLERANCE:
            lines.append(f"  per second of device time: {measured / ratio:.1%} "
                         f"(the device ran {ratio:.2f}x real time)")
        return lines

    def format_unknown(self) -> str:
        if not self.unknown:
            return "unknown IDs: none"
        listed = ", ".join(f"0x{i:03X} ({n} frames)" for i, n in sorted(self.unknown.items()))
        return f"unknown IDs: {listed}"


def _fmt(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _fmt_ms(value_s: float | None) -> str:
    return "-" if value_s is None else f"{value_s * 1e3:.3f}"


class TrafficStats:
    """Fold a CAN stream, in arrival order, into an ``InspectReport``.

    Call it (or ``on_message_received``) with each frame, or ``add_block`` with each
    block of a log; ``report()`` flushes and returns the figures (it may be called again
    after more frames).

    Parameters
    ----------
    db : cantools.database.can.Database
        The DBC.
    chunk_frames : int
        Frames buffered before they are folded in one vectorised pass.
    bitrate, data_bitrate : float
        Nominal and CAN FD data-phase bit rates for the bus load, bit/s.
    observer : DeviceObserver, optional
        The device's clock and timeline for the report. Give the one a
        :class:`~host_tools.device.link.DeviceLink` already feeds (one clock, one timeline,
        each status frame decoded once); without it, this builds its own and feeds it.
    """

    def __init__(self, db, chunk_frames: int = CHUNK_FRAMES, bitrate: float = DEFAULT_BITRATE,
                 data_bitrate: float = DEFAULT_DATA_BITRATE, observer: DeviceObserver | None = None):
        self.db = db
        self.bitrate, self.data_bitrate = bitrate, data_bitrate
        self._frame_time_s: dict[int, float] = {}    # by (length, FD, extended, BRS) packed in one int
        self._unknown_bus_time_s = 0.0
        self.chunk_frames = chunk_frames
        self._feeds_observer = observer is None
        self.observer = DeviceObserver(db) if observer is None else observer
        self._stats: dict[int, MessageStats] = {}
        self._messages = {}
        for message in sorted(db.messages, key=lambda m: m.frame_id):
            counter = message.get_signal_by_name("Counter")
            self._messages[message.frame_id] = message
            self._stats[message.frame_id] = MessageStats(
                name=message.name, frame_id=message.frame_id, length=message.length,
                cycle_s=message.cycle_time / 1000.0 if message.cycle_time else None,
                counter_modulus=1 << counter.length,
            )
        self._observed_ids = {db.get_message_by_name(n).frame_id
                              for n in (*DeviceObserver.CLOCK_MESSAGES, "DeviceStatus")}
        self._pending: list[can.Message] = []     # frames fed one by one, not yet in a block
        self._queue: list[FrameBlock] = []         # blocks not yet folded (less than a chunk of frames)
        self._queued = 0
        self._unknown: dict[int, int] = {}
        self._error_frames = 0
        self._remote_frames = 0
        self._frames = 0
        self._first_s: float | None = None
        self._last_s: float | None = None
        self._forward_span_s = 0.0
        self._allowed = {m.frame_id: allowed_values(m) for m in db.messages}
        self._layouts = database_layouts(db)
        self._known_ids = np.array(sorted(self._stats), np.uint32)

    def __call__(self, msg: can.Message) -> None:
        self._pending.append(msg)
        if len(self._pending) + self._queued >= self.chunk_frames:
            self._flush(whole_chunks_only=True)

    on_message_received = __call__

    def add_block(self, block: FrameBlock) -> None:
        """Frames read from a log as arrays (``host_tools.canbus.blocks.open_log``), folded
        exactly as if fed one by one, in the same chunks of ``chunk_frames``."""
        if self._pending:
            self._queue.append(FrameBlock.from_messages(self._pending))
            self._pending = []
        self._queue.append(block)
        self._queued += len(block)
        if self._queued >= self.chunk_frames:
            self._flush(whole_chunks_only=True)

    def _flush(self, whole_chunks_only: bool = False) -> None:
        """Fold the frames received so far, ``chunk_frames`` at a time (the last chunk
        short unless ``whole_chunks_only``, which keeps the rest for later)."""
        if self._pending:
            self._queue.append(FrameBlock.from_messages(self._pending))
            self._pending = []
        if not self._queue:
            return
        frames = concatenate(self._queue)
        end = len(frames) - len(frames) % self.chunk_frames if whole_chunks_only else len(frames)
        for start in range(0, end, self.chunk_frames):
            self._fold(frames.take(slice(start, min(start + self.chunk_frames, end))))
        self._queue = [frames.take(slice(end, None))] if end < len(frames) else []
        self._queued = len(frames) - end

    def _fold(self, frames: FrameBlock) -> None:
        """One chunk: the stream's span, error/remote/unknown frames, each message's figures,
        then the observer with the intact frames it reads, in stream order."""
        self._frames += len(frames)
        times = frames.timestamp_s
        steps = np.diff(times if self._last_s is None else np.concatenate(([self._last_s], times)))
        # frames of different senders arrive a little out of order; a step back of a second or
        # more is the clock (or the file) going back, and covers no time
        self._forward_span_s += float(steps[steps > -CLOCK_STEP_BACK_S].sum())
        if self._first_s is None:
            self._first_s = float(times[0])
        self._last_s = float(times[-1])
        error = frames.has(ERROR)
        remote = frames.has(REMOTE) & ~error
        self._error_frames += int(np.count_nonzero(error))
        self._remote_frames += int(np.count_nonzero(remote))
        data = ~(error | remote)
        known = data & ~frames.has(EXTENDED) & np.isin(frames.arbitration_id, self._known_ids)
        bus_time_s = self._bus_times_s(frames)
        unknown = np.flatnonzero(data & ~known)
        if unknown.size:
            ids, first, counts = np.unique(frames.arbitration_id[unknown], return_index=True, return_counts=True)
            for k in np.argsort(first, kind="stable").tolist():   # in order of first appearance
                frame_id = int(ids[k])
                self._unknown[frame_id] = self._unknown.get(frame_id, 0) + int(counts[k])
            # added frame by frame, as a running sum (the same rounding wherever the chunks fall)
            self._unknown_bus_time_s = float(np.cumsum(np.concatenate(([self._unknown_bus_time_s],
                                                                         bus_time_s[unknown])))[-1])
        rows = np.flatnonzero(known)
        order = np.argsort(frames.arbitration_id[rows], kind="stable")
        ids = frames.arbitration_id[rows[order]]
        starts = np.flatnonzero(np.concatenate(([True], ids[1:] != ids[:-1]))) if ids.size else ids
        observed = []
        for first, last in zip(starts.tolist(), [*starts[1:].tolist(), ids.size]):
            frame_id = int(ids[first])
            mine = rows[order[first:last]]
            intact = self._fold_message(frame_id, frames, mine, bus_time_s[mine])
            if frame_id in self._observed_ids:
                observed.append(mine[intact])
        if self._feeds_observer and observed:
            self.observer.on_intact_frames(frames, np.sort(np.concatenate(observed)))

    def _fold_message(self, frame_id: int, frames: FrameBlock, rows: np.ndarray, bus_time_s: np.ndarray) -> np.ndarray:
        """Fold the frames ``rows`` of one message; returns which of them are intact."""
        stats = self._stats[frame_id]
        n = rows.size
        stats.frames += n
        stats.bus_time_s += float(np.cumsum(bus_time_s)[-1])   # frame by frame, as sum() of floats adds
        times = frames.timestamp_s[rows]
        if stats.last_s is not None:
            stats.add_periods(np.diff(np.concatenate(([stats.last_s], times))))
        else:
            stats.first_s = float(times[0])
            stats.add_periods(np.diff(times))
        stats.last_s = float(times[-1])
        right_length = frames.length[rows] == stats.length
        intact = np.zeros(n, bool)
        counters = np.zeros(n, np.int64)
        good = np.flatnonzero(right_length)
        if good.size:
            payloads = frames.payload_rows(rows[good], stats.length)
            crc_good = batch_crc_ok(frame_id, payloads)
            layout = self._layouts[frame_id]
            allowed = self._allowed[frame_id]
            if allowed and crc_good.any():
                inside = rows_within_tables(layout, payloads[crc_good], allowed)
                stats.out_of_table += int(np.count_nonzero(~inside))   # passed the CRC by chance: corrupt,
                crc_good[np.flatnonzero(crc_good)[~inside]] = False      # kept out of the timeline
            intact[good] = crc_good
            counters[good[crc_good]] = layout.signal("Counter").decode(payloads[crc_good])
        stats.corrupt += int(n - intact.sum())
        stats.wrong_length += int(n - right_length.sum())
        stats.add_counters(counters, intact)
        return intact

    def _bus_times_s(self, frames: FrameBlock) -> np.ndarray:
        """Worst-case bus time of each frame, s. A frame of more than 8 bytes is CAN FD even
        when the log lost the flag (python-can's CSV does), and one over 64 bytes (a damaged
        record) is counted as the longest FD frame."""
        length = np.minimum(frames.length, 64)
        keys = (length * 8 + (frames.has(FD) | (frames.length > 8)) * 4 + frames.has(EXTENDED) * 2
                + frames.has(BRS))
        unique, inverse = np.unique(keys, return_inverse=True)
        for key in unique.tolist():
            if key not in self._frame_time_s:
                self._frame_time_s[key] = frame_time_s(key // 8, bool(key & 4), self.bitrate, self.data_bitrate,
                                                       extended_id=bool(key & 2), bitrate_switch=bool(key & 1))
        return np.array([self._frame_time_s[key] for key in unique.tolist()], np.float64)[inverse.reshape(-1)]

    def report(self) -> InspectReport:
        self._flush()
        return InspectReport(
            messages=list(self._stats.values()), unknown=dict(self._unknown),
            error_frames=self._error_frames, remote_frames=self._remote_frames, frames=self._frames,
            first_s=self._first_s, last_s=self._last_s, observer=self.observer,
            bus_time_s=self._unknown_bus_time_s + sum(m.bus_time_s for m in self._stats.values()),
            bitrate=self.bitrate, data_bitrate=self.data_bitrate, db=self.db,
            forward_span_s=self._forward_span_s,
        )


def format_report(report: InspectReport, source: str) -> list[str]:
    """The report as text lines: what ``rins-host inspect`` prints (and ``monitor`` at its end)."""
    lines = [f"{source}: {report.frames} frames over {report.span_s:.3f} s"]
    lines.extend(report.notes())
    note = report.speed_note()
    if note:
        lines.append(note)
    lines.extend(report.format_table())
    lines.append(report.format_unknown())
    lines.extend(report.format_load())
    if report.error_frames or report.remote_frames:
        lines.append(f"error frames: {report.error_frames}, remote frames: {report.remote_frames}")
    lines.append("state timeline:")
    lines.extend(f"  {line}" for line in report.observer.timeline.format_lines())
    lines.append(f"faults seen: {', '.join(report.observer.timeline.faults_seen()) or 'none'}")
    return lines

"""The device's state timeline, from its own frames: which motion ran when, dwells, faults.

Two clocks are kept apart:

- *device time*: the device's simulation clock, read from its IMU sample counter. The
  DBC (ImuSync.SampleCounter) defines sample time = SampleCounter / ImuRate; a status
  frame is placed at the time of the latest IMU sample received before it. This is
  the clock an emulator running faster than real time runs on, and the clock of the
  decoded IMU table (``docs/decoded-format.md``, ``imu_time_s``).
- *wall time*: the frame's timestamp (the receiving host's or the log's clock).

DeviceStatus (10 Hz) gives State, Phase, Motion, StepIndex, Attitude and the fault
bits; a new segment starts whenever one of (State, Phase, Motion, StepIndex) changes,
so segment boundaries are known to one status period (100 ms of device time).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from host_tools.contract.e2e import crc_ok
from host_tools.contract.layouts import MessageLayout, allowed_values, within_tables

if TYPE_CHECKING:   # annotations only: decode imports this module, and python-can costs its start-up
    import can

    from host_tools.canbus.frames import FrameBlock

#: The DeviceStatus fault bits, in DBC order.
FAULT_SIGNALS = ("FaultWatchdog", "FaultTravelLimit", "FaultImuSaturation", "FaultTxFailure", "FaultBusOff")
CLASSIC_COUNTER_MODULUS = 1 << 12  # ImuClassic* Counter: low 12 bits of the sample counter
#: A full sample counter this far behind the latest one: the device started counting again
#: (a reboot, or a log appended to itself), not an old sample arriving late.
REBOOT_DROP_SAMPLES = 128
STEADY_WINDOW = 1024   # frames one numpy pass of DeviceClock.on_counters looks at ...
ONE_BY_ONE = 16        # ... and frames it takes one by one from one the pass cannot vouch for


class DeviceClock:
    """Device time from the IMU sample counter (DBC: sample time = SampleCounter / ImuRate).

    Fed with the full counter (ImuSync.SampleCounter, ImuFd.Counter) and the 12-bit
    classic counter (ImuClassicGimbal.Counter), which is unwrapped against the last
    full counter. ``time_s`` is None until a rate and a counter are known.
    """

    def __init__(self) -> None:
        self.rate_hz: float | None = None
        self.sample_counter: int | None = None
        self._first: tuple[float, int] | None = None  # (wall_s, counter) of the first sample of this run
        self._last: tuple[float, int] | None = None
        self.reboots: list[tuple[float, int, int]] = []   # (wall_s, counter before, counter after)
        self._earlier_runs = (0, 0.0)                    # samples and wall s of the runs before a reboot

    def on_full_counter(self, counter: int, wall_s: float, rate_hz: float | None = None) -> None:
        """Take a full sample counter.

        Parameters
        ----------
        counter : int
            ImuSync.SampleCounter or ImuFd.Counter.
        wall_s : float
            The frame's timestamp, s.
        rate_hz : float, optional
            ImuSync.ImuRate, Hz (sets the rate when given).
        """
        if rate_hz:
            self.rate_hz = float(rate_hz)
        counter = int(counter)
        if self.sample_counter is not None and counter + REBOOT_DROP_SAMPLES < self.sample_counter:
            self.reboots.append((wall_s, self.sample_counter, counter))
            samples, wall = self._earlier_runs
            self._earlier_runs = (samples + self._last[1] - self._first[1], wall + self._last[0] - self._first[0])
            self.sample_counter, self._first = None, None     # device time starts again
        self._set(counter, wall_s)

    def on_classic_counter(self, low_bits: int, wall_s: float) -> None:
        """Take a 12-bit classic counter (ImuClassicGimbal.Counter), unwrapped against the
        latest full counter: the nearer of ahead and behind; ignored before any full counter.

        Parameters
        ----------
        low_bits : int
            The low 12 bits of the sample counter.
        wall_s : float
            The frame's timestamp, s.
        """
        if self.sample_counter is None:
            return  # no full counter yet: a 12-bit counter alone cannot be placed
        step = (int(low_bits) - self.sample_counter) % CLASSIC_COUNTER_MODULUS
        if step > CLASSIC_COUNTER_MODULUS // 2:
            step -= CLASSIC_COUNTER_MODULUS   # nearer behind than ahead: an older sample
        self._set(self.sample_counter + step, wall_s)

    def on_counters(self, full: np.ndarray, counters: np.ndarray, wall_s: np.ndarray, rate_hz: np.ndarray) -> None:
        """``on_full_counter`` (where ``full``) or ``on_classic_counter`` for each frame in order,
        in numpy passes over up to STEADY_WINDOW frames (``_steady``); a frame a pass cannot
        vouch for, and the ONE_BY_ONE after it, go frame by frame.

        Parameters
        ----------
        full : numpy.ndarray
            Bool, per frame: a full counter (ImuSync, ImuFd), else a classic one (ImuClassicGimbal).
        counters : numpy.ndarray
            The frames' counters (full, or the 12 low bits).
        wall_s : numpy.ndarray
            The frames' timestamps, s.
        rate_hz : numpy.ndarray
            ImuSync.ImuRate, Hz; 0 where the frame gives none.
        """
        full = np.asarray(full, bool)
        counts = np.asarray(counters, np.int64)
        walls = np.asarray(wall_s, np.float64)
        rates = np.asarray(rate_hz, np.int64)
        start, n = 0, counts.size
        while start < n:
            stop = min(n, start + STEADY_WINDOW)
            if self.sample_counter is not None:
                start += self._steady(full[start:stop], counts[start:stop], walls[start:stop], rates[start:stop])
            if start < stop:
                for k in range(start, min(n, start + ONE_BY_ONE)):
                    if full[k]:
                        self.on_full_counter(int(counts[k]), float(walls[k]), int(rates[k]) or None)
                    else:
                        self.on_classic_counter(int(counts[k]), float(walls[k]))
                start = min(n, start + ONE_BY_ONE)

    def _steady(self, full: np.ndarray, counts: np.ndarray, walls: np.ndarray, rates: np.ndarray) -> int:
        """Take the frames up to the first one that would be ignored (an older sample) or is a
        reboot; return how many were taken. Until then every frame sets the counter: a full
        one to itself, a classic one to the counter before plus its step from the low bits of
        the one before (which are the counter before's), so within the stretch after each full
        counter the counters are it plus the running sum of the steps."""
        modulus = CLASSIC_COUNTER_MODULUS
        before_low = np.concatenate(([self.sample_counter % modulus], counts[:-1] % modulus))
        steps = (counts - before_low) % modulus
        steps[steps > modulus // 2] -= modulus          # nearer behind than ahead: an older sample
        summed = np.cumsum(steps)                       # (a full counter's own step cancels out below)
        last_full = np.maximum.accumulate(np.where(full, np.arange(counts.size), -1))
        base = np.where(last_full >= 0, (counts - summed)[np.maximum(last_full, 0)], self.sample_counter)
        value = base + summed
        before = np.concatenate(([self.sample_counter], value[:-1]))
        bad = np.flatnonzero(np.where(full, counts < before, steps < 0))
        taken = int(bad[0]) if bad.size else counts.size
        if taken:
            given = np.flatnonzero(full[:taken] & (rates[:taken] != 0))
            if given.size:
                self.rate_hz = float(rates[given[-1]])
            self._set(int(value[taken - 1]), float(walls[taken - 1]))
        return taken

    def _set(self, counter: int, wall_s: float) -> None:
        if self.sample_counter is not None and counter < self.sample_counter:
            return  # an older sample arriving late (or a counter from before a reset) never moves time back
        self.sample_counter = counter
        if self._first is None:
            self._first = (wall_s, counter)
        self._last = (wall_s, counter)

    @property
    def time_s(self) -> float | None:
        """Device time of the latest sample, s (counter / rate)."""
        if self.rate_hz is None or self.sample_counter is None:
            return None
        return self.sample_counter / self.rate_hz

    def device_span_s(self) -> float | None:
        """Device time elapsed between the first and the latest sample seen, s (the runs
        between reboots added up)."""
        if self.rate_hz is None or self._first is None:
            return None
        return (self._earlier_runs[0] + self._last[1] - self._first[1]) / self.rate_hz

    def wall_span_s(self) -> float | None:
        """Wall time over the same runs, s (the outage of a reboot left out)."""
        return None if self._first is None else self._earlier_runs[1] + self._last[0] - self._first[0]

    def speed_ratio(self) -> float | None:
        """Device time per wall time over the samples seen (1.0 for a real-time device)."""
        device, wall = self.device_span_s(), self.wall_span_s()
        if device is None or not wall or wall <= 0:
            return None
        return device / wall


@dataclass
class StatusSegment:
    """A stretch of constant (State, Phase, Motion, StepIndex).

    Times in s: ``start_s``/``end_s`` on the device clock (None when the device sent no
    IMU counter yet), ``start_wall_s``/``end_wall_s`` on the wall clock. ``end`` is the
    time of the first status frame of the next segment, or of the last frame seen.
    """

    state: str
    phase: str
    motion: str | None
    step_index: int
    attitude: str
    sequence_id: str
    start_s: float | None
    start_wall_s: float
    end_s: float | None = None
    end_wall_s: float | None = None

    @property
    def duration_s(self) -> float | None:
        """Duration on the device clock, s (None without device time)."""
        if self.start_s is None or self.end_s is None:
            return None
        return self.end_s - self.start_s

    @property
    def duration_wall_s(self) -> float:
        return (self.end_wall_s if self.end_wall_s is not None else self.start_wall_s) - self.start_wall_s


@dataclass(frozen=True)
class FaultEvent:
    """A fault bit that rose (``active``) or cleared, at device time ``time_s`` / wall ``wall_s``."""

    fault: str
    active: bool
    time_s: float | None
    wall_s: float


class StateTimeline:
    """Segments and fault events from a stream of decoded DeviceStatus frames."""

    def __init__(self) -> None:
        self.segments: list[StatusSegment] = []
        self.faults: list[FaultEvent] = []
        self.last_status: dict | None = None
        self.status_frames = 0          # DeviceStatus frames added so far
        self._fault_bits = dict.fromkeys(FAULT_SIGNALS, 0)

    def add_status(self, signals: dict, wall_s: float, device_s: float | None) -> None:
        """Add one DeviceStatus.

        Parameters
        ----------
        signals : dict
            Its signals, decoded with choices (State, Phase, Motion, ... as names).
        wall_s : float
            The frame's timestamp, s.
        device_s : float or None
            Device time of the latest IMU sample before it, s (None before any).
        """
        state, phase = str(signals["State"]), str(signals["Phase"])
        motion = str(signals["Motion"]) if phase == "ROTATING" else None
        step = int(signals["StepIndex"])
        current = self.segments[-1] if self.segments else None
        if current is not None:
            current.end_s, current.end_wall_s = device_s, wall_s
        if current is None or (current.state, current.phase, current.motion, current.step_index) != (
            state, phase, motion, step
        ):
            self.segments.append(StatusSegment(
                state=state, phase=phase, motion=motion, step_index=step,
                attitude=str(signals["Attitude"]), sequence_id=str(signals["SequenceId"]),
                start_s=device_s, start_wall_s=wall_s, end_s=device_s, end_wall_s=wall_s,
            ))
        for name in FAULT_SIGNALS:
            bit = int(signals[name])
            if bit != self._fault_bits[name]:
                self.faults.append(FaultEvent(name, bool(bit), device_s, wall_s))
                self._fault_bits[name] = bit
        self.last_status = signals
        self.status_frames += 1

    @property
    def state(self) -> str | None:
        """The latest State reported, or None before the first DeviceStatus."""
        return None if self.last_status is None else str(self.last_status["State"])

    def motions(self) -> list[StatusSegment]:
        """The motions performed (Phase ROTATING), in order, one segment per motion.

        A motion during which the State changed (RUNNING -> STOPPING: STOP finishes the
        motion in progress) is one motion: its segments are joined, State the first one's.
        """
        merged: list[StatusSegment] = []
        previous = None
        for seg in self.segments:
            if seg.phase == "ROTATING":
                if previous is not None and (previous.motion, previous.step_index) == (seg.motion, seg.step_index):
                    merged[-1] = replace(merged[-1], end_s=seg.end_s, end_wall_s=seg.end_wall_s)
                else:
                    merged.append(replace(seg))
            previous = seg if seg.phase == "ROTATING" else None
        return merged

    def dwells(self) -> list[StatusSegment]:
        """The dwells (Phase DWELL), in order."""
        return [s for s in self.segments if s.phase == "DWELL"]

    def faults_seen(self) -> list[str]:
        """Names of the faults that were active at some point, in the order they first rose."""
        seen: list[str] = []
        for event in self.faults:
            if event.active and event.fault not in seen:
                seen.append(event.fault)
        return seen

    def format_lines(self) -> list[str]:
        """A table of the segments, times in s on the device clock ("-" where it was not yet known).

        Without any device time (no IMU frames) the wall clock is used, from the first frame.
        """
        if not self.segments:
            return ["no DeviceStatus frame: no state timeline"]
        device = any(seg.start_s is not None for seg in self.segments)
        lines = [f"{'start_s':>10} {'end_s':>10} {'dur_s':>8}  state     phase     step motion"
                 f"  ({'device' if device else 'wall'} clock)"]
        t0 = 0.0 if device else self.segments[0].start_wall_s
        for seg in self.segments:
            if device:
                start, end, dur = seg.start_s, seg.end_s, seg.duration_s
            else:
                start, end, dur = seg.start_wall_s - t0, seg.end_wall_s - t0, seg.duration_wall_s
            lines.append(f"{_fmt_s(start):>10} {_fmt_s(end):>10} {_fmt_s(dur):>8}  {seg.state:<9} "
                         f"{seg.phase:<9} {seg.step_index:>4} {seg.motion or '-'}")
        for event in self.faults:
            when = event.time_s if device else event.wall_s - t0
            lines.append(f"{_fmt_s(when):>10}  fault {event.fault} {'raised' if event.active else 'cleared'}")
        return lines


def _fmt_s(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def is_intact(message, msg: can.Message) -> bool:
    """Whether a frame has its DBC message's length, a Crc that passes the rule, and only
    values the DBC allows (a frame that passed the CRC by chance is corrupt all the same).

    Parameters
    ----------
    message : cantools.database.can.Message
        The DBC message of the frame's ID.
    msg : can.Message
        The frame.

    Returns
    -------
    bool
    """
    if len(msg.data) != message.length or not crc_ok(msg.arbitration_id, msg.data):
        return False
    allowed = _allowed(message)
    return not allowed or within_tables(message.decode(msg.data, decode_choices=False, scaling=False), allowed)


_ALLOWED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _allowed(message) -> dict:
    """``allowed_values`` of a cantools message, computed once per message."""
    if message not in _ALLOWED:
        _ALLOWED[message] = allowed_values(message)
    return _ALLOWED[message]


class DeviceObserver:
    """Feeds a device's frames (live or from a log) into a ``DeviceClock`` and a ``StateTimeline``.

    Frames failing their CRC are ignored here (``inspect`` counts them). Only the
    messages that carry time or state are decoded (cantools), so this keeps up with
    an emulator running faster than real time. One per link: ``DeviceLink`` owns it and
    ``TrafficStats`` takes it.

    Parameters
    ----------
    db : cantools.database.can.Database
        The DBC.

    Attributes
    ----------
    clock : DeviceClock
    timeline : StateTimeline
    """

    CLOCK_MESSAGES = ("ImuSync", "ImuFd", "ImuClassicGimbal")
    COUNTER_SIGNAL = {"ImuSync": "SampleCounter", "ImuFd": "Counter", "ImuClassicGimbal": "Counter"}

    def __init__(self, db) -> None:
        self.clock = DeviceClock()
        self.timeline = StateTimeline()
        self._by_id = {
            db.get_message_by_name(name).frame_id: db.get_message_by_name(name)
            for name in (*self.CLOCK_MESSAGES, "DeviceStatus")
        }
        self._layouts: dict[int, MessageLayout] = {}   # batch layouts of the clock messages, made when needed
        self._classic_id = db.get_message_by_name("ImuClassicGimbal").frame_id
        self._status_id = db.get_message_by_name("DeviceStatus").frame_id

    def on_message(self, msg: can.Message) -> None:
        """Take one frame (any ID); those of the observed messages that are intact are used."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        message = self._by_id.get(msg.arbitration_id)
        if message is not None and is_intact(message, msg):
            self.on_intact_message(msg)

    def on_intact_message(self, msg: can.Message) -> None:
        """A frame of one of the observed messages whose length and CRC the caller checked."""
        message = self._by_id[msg.arbitration_id]
        name = message.name
        if name == "DeviceStatus":
            signals = message.decode(msg.data, decode_choices=True)
            self.timeline.add_status(signals, msg.timestamp, self.clock.time_s)
            return
        raw = message.decode(msg.data, decode_choices=False, scaling=False)
        self._on_counter(name, raw[self.COUNTER_SIGNAL[name]], msg.timestamp,
                         raw["ImuRate"] if name == "ImuSync" else None)

    def on_intact_frames(self, block: FrameBlock, rows: np.ndarray) -> None:
        """The frames ``rows`` (increasing indices) of ``block``, each of an observed message
        and intact, taken in order as ``on_intact_message`` takes them one by one; their
        counters are decoded in one batch per message (``contract.layouts``), so no
        ``can.Message`` is built, and the clock counters between two DeviceStatus frames go to
        the clock together (``DeviceClock.on_counters``)."""
        if not rows.size:
            return
        ids = block.arbitration_id[rows]
        counter = np.zeros(rows.size, np.int64)
        rate = np.zeros(rows.size, np.int64)
        statuses = {}
        for frame_id, message in self._by_id.items():
            mine = np.flatnonzero(ids == frame_id)
            if not mine.size:
                continue
            if frame_id not in self._layouts:
                self._layouts[frame_id] = MessageLayout.from_cantools(message)
            layout = self._layouts[frame_id]
            payloads = block.payload_rows(rows[mine], layout.length)
            if message.name == "DeviceStatus":
                choices = {s.name: s.choices for s in message.signals if s.choices}
                statuses = dict(zip(mine.tolist(), layout.decode_rows(payloads, choices)))
                continue
            counter[mine] = layout.signal(self.COUNTER_SIGNAL[message.name]).decode(payloads)
            if message.name == "ImuSync":
                rate[mine] = layout.signal("ImuRate").decode(payloads)
        status = ids == self._status_id
        full = ids != self._classic_id
        walls = block.timestamp_s[rows]
        bounds = [0, *(np.flatnonzero(status[1:] != status[:-1]) + 1).tolist(), rows.size]
        for first, end in zip(bounds[:-1], bounds[1:]):
            if status[first]:
                for k, wall_s in enumerate(walls[first:end].tolist(), start=first):
                    self.timeline.add_status(statuses[k], wall_s, self.clock.time_s)
            else:   # the clock counters between two DeviceStatus frames: numpy passes
                self.clock.on_counters(full[first:end], counter[first:end], walls[first:end], rate[first:end])

    def _on_counter(self, name: str, counter: int, wall_s: float, rate_hz: int | None) -> None:
        if name == "ImuClassicGimbal":
            self.clock.on_classic_counter(counter, wall_s)
        else:
            self.clock.on_full_counter(counter, wall_s, rate_hz)

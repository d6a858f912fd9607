"""What ``rins-host monitor`` shows: a live picture of one device's CAN stream, per interval.

``LiveMonitor`` is a python-can listener (fed live from a bus), or takes a replayed log's
blocks of arrays (``add_block``), with the same figures.
It keeps inspect's cumulative figures (``TrafficStats``: the final report is exactly
``rins-host inspect``'s) and, on each ``snapshot()``, turns their change since the last
snapshot into the figures of the interval:

- per message: frames per second on the stream's clock (the receiving host's, or the
  log's when replayed), the same per second of *device* time (the device's sample
  counter, ``DeviceClock``; equal for a real-time device), the DBC's cycle rate, and
  the CRC, length and counter errors, lost frames and gaps, new in the interval and in
  all; a cyclic message more than ``RATE_TOLERANCE`` off its DBC rate (per device
  second; the host's own messages per second of the stream's clock, on which the host
  sends them) or with new errors is out of budget;
- the bus load of the interval (worst-case stuffing, ``busload.frame_time_s``) per
  second of device time, against the DBC's budget and ``BUDGET_FRACTION``;
- the device: DeviceStatus (state, attitude, motion, step, cycle, fault bits),
  GimbalStatus (rates, turns), Identity, and the encoder angles of the newest sample;
- the IMU's mean rates over the last ``window_s`` of device time (``imu_window``):
  the gyro's in deg/h after removing the earth rate and the gimbal rate, the
  accelerometer's in micro-g after removing gravity, i.e. what is left is the sensor
  errors (bias in a dwell; bias plus scale and misalignment terms during a motion).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field

import can
import numpy as np

from host_tools.canbus.frames import ERROR, EXTENDED, REMOTE, FrameBlock
from host_tools.contract.e2e import batch_crc_ok
from host_tools.contract.layouts import database_layouts
from host_tools.device.observer import CLASSIC_COUNTER_MODULUS, FAULT_SIGNALS
from host_tools.earth import dcm_body_to_nav_deg, dcm_platform_to_body, normal_gravity, omega_ie_n
from host_tools.error_config import Site
from host_tools.traffic.busload import BUDGET_FRACTION
from host_tools.traffic.inspect import InspectReport, TrafficStats

RATE_TOLERANCE = 0.10          # a cyclic message this far off its DBC rate (per device second) is flagged
RATE_WINDOW_S = 2.0            # rates, speed and load over at least this much stream time ...
RATE_CYCLES = 10               # ... and at least this many cycles of the message (1 Hz: 10 device seconds)
HISTORY_S = 120.0              # snapshots kept for those windows
DEFAULT_WINDOW_S = 5.0         # device time over which the IMU's mean rates are taken
MAX_WINDOW_SAMPLES = 2048      # kept per IMU message: half the 12-bit classic counter, so counters are unique
STANDARD_GRAVITY_MPS2 = 9.80665
RAD_S_TO_DEG_H = math.degrees(1.0) * 3600.0
CLASSIC_AXES = ("ImuClassicX", "ImuClassicY", "ImuClassicZ")
FD_COUNTER_MODULUS = 1 << 32   # ImuFd.Counter: the full 32-bit sample counter


@dataclass(frozen=True)
class MessageRow:
    """One message's figures for the interval (rates) and in all (error counts)."""

    name: str
    frame_id: int
    frames: int
    rate_hz: float | None          # frames per second of the stream's clock, in the interval
    device_rate_hz: float | None   # frames per second of device time, in the interval
    dbc_hz: float | None
    crc_errors: int
    length_errors: int
    counter_errors: int
    lost: int
    gaps: int
    new_errors: int                # CRC + length + counter errors and lost frames new in the interval
    off_rate: bool                 # cyclic and more than RATE_TOLERANCE off its DBC rate
    checked_hz: float | None = None  # the rate compared with the DBC's (device clock; the host's: stream clock)

    @property
    def out_of_budget(self) -> bool:
        return self.off_rate or self.new_errors > 0


@dataclass(frozen=True)
class ImuWindow:
    """Mean IMU rates over ``samples`` consecutive samples (``span_s`` of device time), platform axes."""

    samples: int
    span_s: float
    gyro_residual_deg_h: np.ndarray     # (3,) measured - earth rate - gimbal rate
    accel_residual_ug: np.ndarray       # (3,) measured specific force - gravity, micro-g
    saturated: bool


@dataclass(frozen=True)
class Snapshot:
    """Everything the monitor shows at one refresh."""

    frames: int
    stream_span_s: float
    interval_s: float
    speed_ratio: float | None          # device time / stream time over the interval
    device_time_s: float | None
    rows: list[MessageRow]
    bus_load: float | None             # of the interval, per second of device time
    budget_load: float
    status: dict | None
    gimbal: dict | None                # GimbalStatus signals
    angles_deg: tuple[float, float] | None   # encoder (outer, inner) of the newest IMU sample
    identity: dict | None
    imu: ImuWindow | None
    faults_seen: list[str]
    unknown_ids: int
    problems: list[str] = field(default_factory=list)

    @property
    def load_over_budget(self) -> bool:
        return self.bus_load is not None and self.bus_load > max(self.budget_load * (1 + RATE_TOLERANCE),
                                                                 BUDGET_FRACTION)


@dataclass(frozen=True)
class _Mark:
    """The cumulative figures at one snapshot: stream and device clocks, bus time, per message
    (frames, corrupt, counter errors, lost, timestamp of the last frame)."""

    stream_s: float | None
    device_s: float | None
    bus_time_s: float
    messages: dict

    def speed_to(self, later: _Mark) -> float | None:
        """Device time per stream time from this mark to ``later``."""
        if later.stream_s is None or self.stream_s is None or later.stream_s <= self.stream_s:
            return None
        return (later.device_s - self.device_s) / (later.stream_s - self.stream_s)


class LiveMonitor(can.Listener):
    """Fold a CAN stream into inspect's report and per-interval snapshots (see the module doc).

    Thread-safe: frames arrive on a Notifier's (or replay) thread, snapshots are taken
    from another. ``site`` places the IMU for the earth rate and gravity (latitude,
    vehicle attitude; the default is ``error_config.Site()``).
    """

    def __init__(self, db, *, bitrate: float, data_bitrate: float, window_s: float = DEFAULT_WINDOW_S,
                 site: Site | None = None):
        self.db = db
        self.stats = TrafficStats(db, bitrate=bitrate, data_bitrate=data_bitrate)
        self.window_s = window_s
        self.site = site or Site()
        self.error: Exception | None = None
        self._lock = threading.Lock()
        self._layouts = database_layouts(db)
        self._ids = {m.name: m.frame_id for m in db.messages}
        imu_names = (*CLASSIC_AXES, "ImuClassicGimbal", "ImuFd")
        self._imu_frames = {self._ids[n]: deque(maxlen=MAX_WINDOW_SAMPLES) for n in imu_names}
        self._latest: dict[int, bytes] = {}
        self._latest_ids = {self._ids[n] for n in ("GimbalStatus", "Identity")}
        self._host_ids = {m.frame_id for m in db.messages if "Host" in m.senders}   # sent on the host's clock
        self._history: deque[_Mark] = deque()   # cumulative figures at each snapshot, HISTORY_S long

    # ---- receiving ---------------------------------------------------------------------
    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self.stats(msg)
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                return
            frames = self._imu_frames.get(msg.arbitration_id)
            if frames is not None:
                frames.append(bytes(msg.data))
            elif msg.arbitration_id in self._latest_ids:
                self._latest[msg.arbitration_id] = bytes(msg.data)

    __call__ = on_message_received

    def add_block(self, block: FrameBlock) -> None:
        """Frames read from a log as arrays (``host_tools.canbus.blocks.open_log``), taken
        exactly as if fed one by one: inspect's figures by ``TrafficStats.add_block`` (the same
        chunks), and of each IMU message the newest frames the window keeps, of GimbalStatus
        and Identity the newest one, as bytes (a frame longer than ``MAX_DATA_BYTES`` keeps its
        first ones: the wrong length all the same)."""
        ids = block.arbitration_id
        data = (block.flags & (ERROR | REMOTE | EXTENDED)) == 0
        with self._lock:
            self.stats.add_block(block)
            for frame_id, frames in self._imu_frames.items():
                frames.extend(_frame_bytes(block, np.flatnonzero(data & (ids == frame_id))[-frames.maxlen:]))
            for frame_id in self._latest_ids:
                newest = _frame_bytes(block, np.flatnonzero(data & (ids == frame_id))[-1:])
                if newest:
                    self._latest[frame_id] = newest[0]

    def on_error(self, exc: Exception) -> None:
        """The bus failed while receiving: remember it (the monitor ends with it)."""
        self.error = exc

    def report(self) -> InspectReport:
        """inspect's report of everything received so far."""
        with self._lock:
            return self.stats.report()

    # ---- one refresh -------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        with self._lock:
            report = self.stats.report()
            latest = {i: self._decode_latest(i) for i in self._latest}
            imu = self._imu_window(report.observer.clock.rate_hz)
        clock = report.observer.clock
        now = _Mark(report.last_s, clock.time_s, report.bus_time_s,
                    {m.frame_id: (m.frames, m.corrupt, m.counter_errors, m.lost, m.last_s) for m in report.messages})
        previous = self._history[-1] if self._history else None
        if now.stream_s is not None and (previous is None or now.stream_s > previous.stream_s):
            self._history.append(now)
        while len(self._history) > 2 and now.stream_s - self._history[1].stream_s > HISTORY_S:
            self._history.popleft()
        base = self._mark_before(now, RATE_WINDOW_S)
        speed = base.speed_to(now) if base is not None else None
        rows = [self._row(m, now, previous, speed) for m in report.messages if m.frames]
        load = None
        if base is not None and now.stream_s > base.stream_s:
            load = (now.bus_time_s - base.bus_time_s) / (now.stream_s - base.stream_s) / (speed or 1.0)
        snap = Snapshot(
            frames=report.frames, stream_span_s=report.span_s,
            interval_s=0.0 if base is None else now.stream_s - base.stream_s, speed_ratio=speed,
            device_time_s=clock.time_s, rows=rows, bus_load=load, budget_load=report.budget_load(),
            status=report.observer.timeline.last_status, gimbal=latest.get(self._ids["GimbalStatus"]),
            angles_deg=imu[1] if imu else None, identity=latest.get(self._ids["Identity"]),
            imu=imu[0] if imu else None, faults_seen=report.observer.timeline.faults_seen(),
            unknown_ids=sum(report.unknown.values()),
        )
        snap.problems.extend(_problems(snap))
        return snap

    def _mark_before(self, now: _Mark, window_s: float) -> _Mark | None:
        """The newest earlier mark at least ``window_s`` of stream time before ``now`` (else the oldest)."""
        older = [m for m in self._history if m is not now and m.device_s is not None and now.device_s is not None]
        if not older:
            return None
        for mark in reversed(older):
            if now.stream_s - mark.stream_s >= window_s:
                return mark
        return older[0]

    def _row(self, m, now: _Mark, previous: _Mark | None, speed: float | None) -> MessageRow:
        """Rates over at least RATE_CYCLES cycles of the message (between frame timestamps); errors
        new since the previous snapshot."""
        dbc_hz = 1.0 / m.cycle_s if m.cycle_s else None
        window_s = RATE_WINDOW_S if not (dbc_hz and speed) else max(RATE_WINDOW_S, RATE_CYCLES / (dbc_hz * speed))
        base = self._mark_before(now, window_s)
        rate = device_rate = None
        settled = False
        if base is not None and m.frame_id in base.messages:
            frames0, _, _, _, last0 = base.messages[m.frame_id]
            if last0 is not None and m.last_s > last0:
                rate = (m.frames - frames0) / (m.last_s - last0)
                # the device's speed over the same window as the rate: a device whose speed wanders
                # (an emulator on a busy machine) keeps its DBC rate per device second
                window_speed = base.speed_to(now) or speed
                device_rate = rate / window_speed if window_speed else None
                settled = now.stream_s - base.stream_s >= window_s * 0.999
        # the device's messages keep its clock; the host's (HostHeartbeat) keep the wall clock
        measured = rate if m.frame_id in self._host_ids else device_rate
        off = bool(settled and dbc_hz and measured is not None and abs(measured / dbc_hz - 1.0) > RATE_TOLERANCE)
        _, corrupt0, counter0, lost0, _ = (previous.messages.get(m.frame_id) if previous else None) or (0, 0, 0, 0, 0)
        if previous is now:
            corrupt0, counter0, lost0 = m.corrupt, m.counter_errors, m.lost
        new_errors = (m.corrupt - corrupt0) + (m.counter_errors - counter0) + (m.lost - lost0)
        return MessageRow(m.name, m.frame_id, m.frames, rate, device_rate, dbc_hz,
                          crc_errors=m.corrupt - m.wrong_length - m.out_of_table, length_errors=m.wrong_length,
                          counter_errors=m.counter_errors, lost=m.lost, gaps=m.gaps,
                          new_errors=new_errors, off_rate=off, checked_hz=measured)

    def _decode_latest(self, frame_id: int) -> dict | None:
        data = self._latest[frame_id]
        message = self.db.get_message_by_frame_id(frame_id)
        if len(data) != message.length or not batch_crc_ok(frame_id, np.frombuffer(data, np.uint8)[None])[0]:
            return None
        return message.decode(data, decode_choices=True)

    # ---- the IMU window ----------------------------------------------------------------
    def _payloads(self, name: str, newest: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The newest ``newest`` intact frames of IMU message ``name``: (counter, signals)."""
        layout = self._layouts[self._ids[name]]
        frames = [d for d in list(self._imu_frames[layout.frame_id])[-newest:] if len(d) == layout.length]
        if not frames:
            return np.zeros(0, np.int64), {}
        payloads = np.frombuffer(b"".join(frames), np.uint8).reshape(-1, layout.length)
        payloads = payloads[batch_crc_ok(layout.frame_id, payloads)]
        signals = layout.decode(payloads)
        return signals["Counter"].astype(np.int64), signals

    def _imu_window(self, rate_hz: float | None):
        """(ImuWindow, (outer, inner) deg of the newest sample), or None without IMU frames or rate."""
        if not rate_hz:
            return None
        n = max(2, min(MAX_WINDOW_SAMPLES, round(self.window_s * rate_hz)))
        fd = self._imu_frames[self._ids["ImuFd"]]
        classic = self._imu_frames[self._ids["ImuClassicGimbal"]]
        if len(fd) >= len(classic):
            counter, s = self._payloads("ImuFd", n)
            if len(counter) < 2:
                return None
            dtheta = np.column_stack([s[f"dTheta{a}"] for a in "XYZ"])
            dvel = np.column_stack([s[f"dVel{a}"] for a in "XYZ"])
            sat = any(s[f"{k}Sat{a}"].any() for k in ("Gyro", "Accel") for a in "XYZ")
            outer, inner = s["OuterAngle"], s["InnerAngle"]
        else:
            parts = [self._payloads(name, n) for name in ("ImuClassicGimbal", *CLASSIC_AXES)]
            index = [{int(c): i for i, c in enumerate(counter)} for counter, _ in parts]
            common = set(index[0]).intersection(*index[1:])
            if len(common) < 2:
                return None
            counter = np.array(sorted(common), dtype=np.int64)
            counter = counter[_sample_order(counter, CLASSIC_COUNTER_MODULUS)]
            pick = [np.array([where[int(c)] for c in counter]) for where in index]
            g = parts[0][1]
            outer, inner = g["OuterAngle"][pick[0]], g["InnerAngle"][pick[0]]
            axes = [(s, p) for (_, s), p in zip(parts[1:], pick[1:])]
            dtheta = np.column_stack([s["dTheta"][p] for s, p in axes])
            dvel = np.column_stack([s["dVel"][p] for s, p in axes])
            sat = any(s[k][p].any() for s, p in axes for k in ("GyroSat", "AccelSat"))
        modulus = CLASSIC_COUNTER_MODULUS if len(fd) < len(classic) else FD_COUNTER_MODULUS
        window = imu_residuals(counter, dtheta, dvel, outer, inner, rate_hz, self.site, modulus)
        if window is None:
            return None
        window = ImuWindow(window.samples, window.span_s, window.gyro_residual_deg_h,
                           window.accel_residual_ug, bool(sat))
        return window, (float(outer[-1]), float(inner[-1]))


def _frame_bytes(block: FrameBlock, rows: np.ndarray) -> list[bytes]:
    """``block.data(i)`` of each frame ``i`` in ``rows``, by slicing one ``bytes`` of their rows."""
    width = block.payload.shape[1]
    flat = block.payload_rows(rows, width).tobytes()
    return [flat[k * width: k * width + n] for k, n in enumerate(np.minimum(block.length[rows], width).tolist())]


def _sample_order(counter: np.ndarray, modulus: int) -> np.ndarray:
    """Indices putting sorted, unique counters of a window shorter than half the modulus
    in sample order: the counter wrapped where the largest step (wrap included) lies."""
    steps = np.append(np.diff(counter), counter[0] + modulus - counter[-1])
    start = (int(np.argmax(steps)) + 1) % len(counter)
    return np.roll(np.arange(len(counter)), -start)


def imu_residuals(counter: np.ndarray, dtheta_rad: np.ndarray, dvel_mps: np.ndarray, outer_deg: np.ndarray,
                  inner_deg: np.ndarray, rate_hz: float, site: Site, modulus: int) -> ImuWindow | None:
    """Mean gyro and accelerometer residuals over consecutive samples (rins-model.md sections 2-4).

    The gyros measure w_ip^p = C_n^p w_ie^n + w_bp^p on a static vehicle, with the
    gimbal rate w_bp^p = Rx(beta)^T e_z alpha_dot + e_x beta_dot (section 3) and
    C_p^n = C_b^n Rz(alpha) Rx(beta); the accelerometers f^p = C_n^p (0, 0, g) (ENU).
    Per sample k the expected increment uses the encoder angles latched at the ends of its
    interval (samples k-1 and k): their change, and their mean for the projections (the end
    angle alone lags half a sample: 1300 ug of gravity at 30 deg/s and 200 Hz), so only
    samples whose predecessor is present count.
    Returns None with fewer than one such sample. Samples in sample order.
    """
    keep = np.flatnonzero(np.diff(counter) % modulus == 1) + 1      # sample k with k-1 just before it
    if len(keep) == 0:
        return None
    dt = 1.0 / rate_hz
    alpha = np.unwrap(np.radians(outer_deg))
    beta = np.unwrap(np.radians(inner_deg))
    d_alpha, d_beta = np.diff(alpha)[keep - 1], np.diff(beta)[keep - 1]
    a, b = (alpha[keep] + alpha[keep - 1]) / 2, (beta[keep] + beta[keep - 1]) / 2   # mid-interval angles
    gimbal = np.column_stack([d_beta, np.sin(b) * d_alpha, np.cos(b) * d_alpha])
    C_n_p = np.swapaxes(dcm_body_to_nav_deg(site.heading_deg, site.pitch_deg, site.roll_deg)
                        @ dcm_platform_to_body(a, b), -1, -2)
    earth = C_n_p @ omega_ie_n(site.latitude_rad) * dt
    gravity = C_n_p @ np.array([0.0, 0.0, normal_gravity(site.latitude_rad, site.height_m)])
    span_s = len(keep) * dt
    gyro = (dtheta_rad[keep] - gimbal - earth).sum(axis=0) / span_s
    accel = dvel_mps[keep].sum(axis=0) / span_s - gravity.mean(axis=0)
    return ImuWindow(len(keep), span_s, gyro * RAD_S_TO_DEG_H, accel / STANDARD_GRAVITY_MPS2 * 1e6, False)


def _problems(snap: Snapshot) -> list[str]:
    """Short texts for what is out of budget in a snapshot (the non-terminal line lists them)."""
    out = []
    for row in snap.rows:
        if row.new_errors > 0:   # (less than none when frames counted lost came late)
            out.append(f"{row.name} +{row.new_errors} errors")
        if row.off_rate:
            out.append(f"{row.name} at {row.checked_hz:.1f} Hz (DBC {row.dbc_hz:g})")
    if snap.load_over_budget:
        out.append(f"bus load {snap.bus_load:.1%} over budget {snap.budget_load:.1%}")
    if snap.status is not None:
        if str(snap.status["State"]) == "FAULT":
            out.append("device in FAULT")
        out.extend(f"{name} active" for name in FAULT_SIGNALS if int(snap.status[name]))
    if snap.imu is not None and snap.imu.saturated:
        out.append("IMU saturated")
    return out

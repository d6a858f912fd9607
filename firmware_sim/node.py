"""The gimbal controller node: one CAN node on any python-can bus, on the simulation clock.

The loop works in ticks of whole IMU samples (``clock.samples_per_tick``). Tick k covers
the simulation interval ``(t_k, t_k+1]``::

    at t_k      receive every frame that arrived, validate it (protocol.HostFrameReceiver),
                apply it to the state machine at t_k (a control loop), send its CommandAck
    plan        advance the state machine to each periodic frame due in (t_k, t_k+1]
                (DeviceStatus, GimbalStatus, ImuSync, DeviceDiag, Identity at their DBC
                GenMsgCycleTime, on simulation time) and to t_k+1; generate and quantise
                the IMU samples whose intervals make up the tick (imu.ImuSimulator)
    t_k+1       wait for the wall deadline of t_k+1 (clock.SimClock), send the tick's
                frames in time order (a sample is sent at the end of its interval, before
                a periodic frame due at the same time)

A paced node that finds itself behind schedule (a stall) plans all the ticks already
due as one block (``clock.SimClock.ticks_due``), so it catches up on the absolute
schedule at a fraction of the per-tick cost.

A send the bus refuses is retried ``SEND_ATTEMPTS`` times (``FULL_SPEED_SEND_ATTEMPTS``
at full speed), each waiting at most ``SEND_TIMEOUT_S`` for room, then counted
(DeviceDiag.TxFailures, DeviceStatus.FaultTxFailure) and dropped: at full speed a slow
receiver paces the node (a ``virtual`` bus with ``rx_queue_size`` blocks the sender),
and a receiver that stops reading costs lost frames that the host's counters show,
never unbounded memory. Bus errors on
receive are counted too; :meth:`FirmwareNode.run` never raises for bus trouble.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from . import FIRMWARE_VERSION
from .clock import SimClock, samples_per_tick
from .config import FirmwareConfig
from .imu import ImuSimulator
from .protocol import (
    DEFAULT_DBC_PATH,
    ClassicImuEncoder,
    Command,
    DeviceFrameEncoder,
    FdImuEncoder,
    HostFrame,
    HostFrameReceiver,
    ImuRaw,
    RxVerdict,
    dbc_version,
    load_database,
)
from .quantize import IncrementQuantizer
from .sequences import BUILTIN_SEQUENCES
from .states import Ack, GimbalController
from .vehicle import TruthRecorder

SEND_ATTEMPTS = 50
SEND_TIMEOUT_S = 0.002
FULL_SPEED_SEND_ATTEMPTS = 1000
"""At full speed (speed None) the node has no deadline to keep, so it waits up to about
2 s for a slow receiver before it drops a frame: the receiver paces it."""
SEND_RETRY_SLEEP_S = 0.0005
MAX_CATCH_UP_TICKS = 20
"""Paced ticks planned as one block at most when catching up after a stall."""
MAX_RX_PER_TICK = 10_000
"""Frames handled per tick at most; the rest of a flood waits for the next tick."""

PERIODIC_MESSAGES = ("DeviceStatus", "GimbalStatus", "ImuSync", "DeviceDiag", "Identity")

_UNITS_PER_SAMPLE = 1000
"""Internal time unit: 1/(1000 * rate_hz) s, so sample edges (k/rate) and the DBC cycle
times (whole ms) are both integers and the schedule never drifts."""


def _saturating(value: int, bits: int) -> int:
    return min(value, (1 << bits) - 1)


@dataclass
class NodeStats:
    """Counters of the node (DeviceDiag's, unsaturated, and per-message sends)."""
    rx_frames: int = 0
    rx_crc_errors: int = 0
    rx_counter_errors: int = 0
    rx_invalid_frames: int = 0
    rx_bus_errors: int = 0
    tx_failures: int = 0
    acks_sent: int = 0
    sent: collections.Counter = field(default_factory=collections.Counter)   # by message name
    state: str = "BOOT"
    attitude: str = "A"
    sim_time_s: float = 0.0        # end of the last tick whose frames were all sent (or dropped)
    samples_sent: int = 0


class _ImuStream:
    """IMU samples of a tick as frames: simulator, quantisers with carry, block encoder."""

    def __init__(self, db, config: FirmwareConfig, fd: bool, seed: int, truth_interval_s: float | None) -> None:
        self.fd = fd
        self.simulator = ImuSimulator(config, seed=seed)
        self.truth = (None if truth_interval_s is None else
                      TruthRecorder(self.simulator.vehicle, config.imu.rate_hz, truth_interval_s))
        if fd:
            self.encoder = FdImuEncoder(db)
            gyro_bits = accel_bits = 32
        else:
            self.encoder = ClassicImuEncoder(db)
            gyro_bits, accel_bits = self.encoder.dtheta.length, self.encoder.dvel.length
        self.gyro_q = IncrementQuantizer(self.encoder.dtheta_lsb_rad, gyro_bits)
        self.accel_q = IncrementQuantizer(self.encoder.dvel_lsb_mps, accel_bits)

    def frames(self, trajectory, first_sample: int, n_samples: int) -> tuple[list[list[can.Message]], bool]:
        """``result[i]`` = the frames of sample first+i; and whether any value saturated."""
        block = self.simulator.generate(trajectory, first_sample, n_samples)
        if self.truth is not None:
            self.truth.record(block.sample_counter)
        dtheta, gyro_sat = self.gyro_q.quantize(block.dtheta_rad)
        dvel, accel_sat = self.accel_q.quantize(block.dvel_mps)
        raw = ImuRaw(block.sample_counter, dtheta, dvel, gyro_sat, accel_sat, block.outer_deg, block.inner_deg)
        saturated = bool(gyro_sat.any() or accel_sat.any())
        if self.fd:
            frame_id = self.encoder.frame_id
            return [[can.Message(arbitration_id=frame_id, data=p, is_extended_id=False, is_fd=True,
                                 bitrate_switch=True)] for p in self.encoder.encode(raw)], saturated
        ids = self.encoder.frame_ids
        return [[can.Message(arbitration_id=i, data=p, is_extended_id=False) for i, p in zip(ids, payloads)]
                for payloads in self.encoder.encode(raw)], saturated


class FirmwareNode:
    """The emulated gimbal controller on ``bus`` (see the module docstring).

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus; FD-capable when ``fd``.
    config : FirmwareConfig
        The TOML config (docs/config.md).
    fd : bool or None
        IMU as one ImuFd frame per sample (True) or ImuClassic* frames (False);
        None takes ``config.imu.format``.
    speed : float or None
        1.0 real time, k = k times real time, None = as fast as the bus accepts.
    seed : int
        Seed of every random sensor error: the same seed gives the same frames bit for bit.
    boot_time_s : float
        Simulation time spent in BOOT at start and after RESET.
    dbc_path : path
        The contract (default ``dbc/rins_gimbal.dbc``).
    truth_interval_s : float or None
        Record the true trajectory every this many seconds (:attr:`truth`,
        ``vehicle.TruthRecorder``); None records none.
    """

    def __init__(self, bus: can.BusABC, config: FirmwareConfig, *, fd: bool | None = None,
                 speed: float | None = 1.0, seed: int = 0, boot_time_s: float = 0.5,
                 dbc_path: str | Path = DEFAULT_DBC_PATH, truth_interval_s: float | None = None) -> None:
        self.bus = bus
        self.config = config
        self.fd = (config.imu.format == "fd") if fd is None else bool(fd)
        self.db = load_database(dbc_path)
        self.rate_hz = config.imu.rate_hz
        self.clock = SimClock(speed)
        self._send_attempts = FULL_SPEED_SEND_ATTEMPTS if speed is None else SEND_ATTEMPTS
        self.samples_per_tick = samples_per_tick(self.rate_hz, speed)
        self._tick_s = self.samples_per_tick / self.rate_hz
        self.controller = GimbalController(config.gimbal, config.watchdog, boot_time_s=boot_time_s)
        self._imu = _ImuStream(self.db, config, self.fd, seed, truth_interval_s)
        self.truth = self._imu.truth
        self._encoder = DeviceFrameEncoder(self.db)
        self._receiver = HostFrameReceiver(self.db)
        self._periodic = [(name, self.db.get_message_by_name(name).cycle_time * self.rate_hz)
                          for name in PERIODIC_MESSAGES]       # cycle in internal units
        self._next_due = {name: cycle for name, cycle in self._periodic}
        self._next_sample = 0
        self._names = {m.frame_id: m.name for m in self.db.messages}
        self._dbc_major, self._dbc_minor = dbc_version(self.db)
        self._stats = NodeStats()
        self._diag = collections.Counter()      # DeviceDiag counts since boot
        self._tx_failed_since_status = False
        self._saturated_since_status = False
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._run_stop = self._stop_event               # the event of the running run()

    # --- public ------------------------------------------------------------------------
    @property
    def state(self) -> str:
        """Name of the current state (BOOT, IDLE, RUNNING, STOPPING, HOMING, FAULT)."""
        return self.controller.state.name

    @property
    def stats(self) -> NodeStats:
        """A copy of the counters, with the state, attitude and simulation time."""
        with self._lock:
            s = NodeStats(**{k: v for k, v in vars(self._stats).items() if k != "sent"})
            s.sent = collections.Counter(self._stats.sent)
        s.state, s.attitude = self.controller.state.name, self.controller.attitude.name
        return s

    def run(self, stop_event: threading.Event) -> None:
        """Run the node until ``stop_event`` is set (blocking)."""
        self._run_stop = stop_event
        self.clock.start(self.controller.now_s)
        while not stop_event.is_set():
            # the watchdog's wall clock: when the node last read the bus. Heartbeats read now are
            # stamped now, and silence is never judged past what the node has read (a node that
            # stalls itself, on a loaded machine, does not blame the host for it)
            self.controller.set_wall_time(time.perf_counter())
            self._receive()
            ticks = self.clock.ticks_due(self.controller.now_s, self._tick_s, MAX_CATCH_UP_TICKS)
            frames, t_end_s = self._plan_tick(ticks * self.samples_per_tick)
            self.clock.wait_until(t_end_s, stop_event,
                                  missed_s=[t_end_s - i * self._tick_s for i in range(ticks - 1, 0, -1)])
            for msg in frames:           # the whole tick, also when stopping (no retries then)
                self._send(msg, attempts=1 if stop_event.is_set() else self._send_attempts)
            with self._lock:
                self._stats.sim_time_s = t_end_s
                self._stats.samples_sent = self._next_sample

    def start(self) -> "FirmwareNode":
        """Run :meth:`run` in a daemon thread."""
        if self._thread is not None:
            raise RuntimeError("FirmwareNode already started")
        self._stop_event.clear()
        self._thread = threading.Thread(target=self.run, args=(self._stop_event,), name="rins-fw-node",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the thread started by :meth:`start` and wait for it (up to ``timeout_s``)."""
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise RuntimeError(f"FirmwareNode did not stop within {timeout_s} s")
            self._thread = None

    def __enter__(self) -> "FirmwareNode":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- receive -------------------------------------------------------------------------
    def _receive(self) -> None:
        for _ in range(MAX_RX_PER_TICK):
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError):
                self._count("rx_bus_errors")
                return
            if msg is None:
                return
            self._handle(msg)

    def _handle(self, msg: can.Message) -> None:
        self._count("rx_frames")
        verdict, frame = self._receiver.check(msg)
        if verdict is RxVerdict.INVALID:
            self._count("rx_invalid_frames")
        elif verdict is RxVerdict.CRC_ERROR:
            self._count("rx_crc_errors")
        elif verdict is RxVerdict.COUNTER_ERROR:
            self._count("rx_counter_errors")
        else:
            self._apply(frame)

    def _apply(self, frame: HostFrame) -> None:
        c, s = self.controller, frame.signals
        if frame.name == "HostHeartbeat":
            c.heartbeat()
            return
        code = 0
        if frame.name == "HostCommand":
            code = s["CommandCode"]
            ack = c.command(code, s["SequenceId"], s["Argument"])
        elif frame.name == "SeqUploadBegin":
            ack = c.upload_begin(s["SequenceLength"], s["StartAttitude"])
        elif frame.name == "SeqUploadStep":
            ack = c.upload_step(s["StepIndex"], s["MotionCode"])
        elif frame.name == "SeqUploadCommit":
            ack = c.upload_commit(s["SequenceLength"], s["Checksum"])
        else:                  # a frame no handler here takes: invalid, never taken for another one
            self._count("rx_invalid_frames")
            return
        self._send(self._ack_frame(frame, code, ack))
        self._count("acks_sent")
        if ack.accepted and code == Command.REQUEST_IDENTITY:
            self._send(self._identity_frame())
        elif ack.accepted and code == Command.RESET:
            self._receiver.reset()
            self._diag.clear()

    def _ack_frame(self, frame: HostFrame, code: int, ack: Ack) -> can.Message:
        return self._encoder.encode("CommandAck", {
            "Result": 0 if ack.accepted else 1, "AckedId": frame.frame_id, "AckedCounter": frame.counter,
            "RejectReason": int(ack.reason), "RejectStep": ack.step, "CommandCode": code})

    # --- plan one tick ---------------------------------------------------------------------
    def _plan_tick(self, n: int) -> tuple[list[can.Message], float]:
        """Plan the next ``n`` samples (one tick, or several to catch up after a stall)."""
        first = self._next_sample
        end_units = (first + n) * _UNITS_PER_SAMPLE
        due = []
        for name, cycle in self._periodic:
            t = self._next_due[name]
            while t <= end_units:
                due.append((t, name))
                t += cycle
            self._next_due[name] = t
        due.sort()
        periodic: list[list] = []
        gimbal_at = []                        # GimbalStatus needs only the trajectory: one batch
        for t_units, name in due:
            if name == "GimbalStatus":
                gimbal_at.append(len(periodic))
                periodic.append([t_units, None])
                continue
            self.controller.advance(self._seconds(t_units))
            periodic.append([t_units, self._periodic_frame(name, t_units)])
        t_end_s = self._seconds(end_units)
        self.controller.advance(t_end_s)
        if gimbal_at:
            times_s = np.array([self._seconds(periodic[i][0]) for i in gimbal_at])
            for i, frame in zip(gimbal_at, self._gimbal_frames(times_s)):
                periodic[i][1] = frame
        samples, saturated = self._imu.frames(self.controller.trajectory, first, n)
        self._saturated_since_status |= saturated
        self.controller.trajectory.discard_before(t_end_s)
        self._next_sample = first + n
        frames = []
        p = 0
        for i, sample_frames in enumerate(samples):
            sample_end = (first + i + 1) * _UNITS_PER_SAMPLE
            while p < len(periodic) and periodic[p][0] < sample_end:
                frames.append(periodic[p][1])
                p += 1
            frames.extend(sample_frames)
        frames.extend(msg for _, msg in periodic[p:])
        return frames, t_end_s

    def _seconds(self, units: int) -> float:
        return units / (_UNITS_PER_SAMPLE * self.rate_hz)

    def _periodic_frame(self, name: str, t_units: int) -> can.Message:
        if name == "DeviceStatus":
            return self._status_frame()
        if name == "ImuSync":
            return self._encoder.encode("ImuSync", {
                "ImuFormat": int(self.fd), "ImuRate": self.rate_hz,
                "SampleCounter": (t_units // _UNITS_PER_SAMPLE - 1) & 0xFFFFFFFF}, strict=False)
        if name == "DeviceDiag":
            d = self._diag
            return self._encoder.encode("DeviceDiag", {
                "RxCrcErrors": _saturating(d["rx_crc_errors"], 12),
                "RxCounterErrors": _saturating(d["rx_counter_errors"], 12),
                "RxInvalidFrames": _saturating(d["rx_invalid_frames"], 12),
                "TxFailures": _saturating(d["tx_failures"], 16)})
        return self._identity_frame()

    def _status_frame(self) -> can.Message:
        s = self.controller.status()
        try:
            bus_off = self.bus.state == can.BusState.ERROR
        except (can.CanError, NotImplementedError, AttributeError, OSError):
            bus_off = False
        frame = self._encoder.encode("DeviceStatus", {
            "State": int(s.state), "Attitude": int(s.attitude), "Motion": s.motion, "Phase": int(s.phase),
            "StepIndex": s.step_index, "SequenceId": s.sequence_id, "SequenceLength": s.sequence_length,
            "CycleCount": s.cycle_count, "FaultWatchdog": int(s.fault_watchdog), "FaultTravelLimit": 0,
            "FaultImuSaturation": int(self._saturated_since_status),
            "FaultTxFailure": int(self._tx_failed_since_status), "FaultBusOff": int(bus_off)}, strict=False)
        self._saturated_since_status = self._tx_failed_since_status = False
        return frame

    def _gimbal_frames(self, times_s: np.ndarray) -> list[can.Message]:
        """GimbalStatus at each of ``times_s``: rates (deg/s; |rate| <= 100 by the config) and
        turns = floor(unwrapped / 360), clipped to the signal's range."""
        alpha, beta, alpha_dot, beta_dot, _, _ = self.controller.trajectory.kinematics(times_s)
        turns = np.clip(np.floor(np.degrees(np.stack([alpha, beta])) / 360.0 + 1e-9), -512, 511).astype(int)
        rates = np.degrees(np.stack([alpha_dot, beta_dot]))
        return [self._encoder.encode("GimbalStatus", {
            "OuterRate": rates[0, i], "InnerRate": rates[1, i],
            "OuterTurns": int(turns[0, i]), "InnerTurns": int(turns[1, i])}, strict=False)
            for i in range(len(times_s))]

    def _identity_frame(self) -> can.Message:
        major, minor, patch = FIRMWARE_VERSION
        return self._encoder.encode("Identity", {
            "ImuFormat": int(self.fd), "DbcVersionMajor": self._dbc_major, "DbcVersionMinor": self._dbc_minor,
            "FwVersionMajor": major, "FwVersionMinor": minor, "FwVersionPatch": patch,
            "BuiltinSequences": len(BUILTIN_SEQUENCES)})

    # --- send ----------------------------------------------------------------------------
    def _send(self, msg: can.Message, attempts: int = SEND_ATTEMPTS) -> bool:
        for attempt in range(attempts):
            if attempt and self._run_stop.is_set():
                break                                   # stopping: no more retries
            try:
                self.bus.send(msg, timeout=SEND_TIMEOUT_S)
            except (can.CanError, OSError, ValueError):
                time.sleep(SEND_RETRY_SLEEP_S)
                continue
            with self._lock:
                self._stats.sent[self._names[msg.arbitration_id]] += 1
            return True
        self._count("tx_failures")
        self._tx_failed_since_status = True
        return False

    def _count(self, what: str) -> None:
        with self._lock:
            setattr(self._stats, what, getattr(self._stats, what) + 1)
        self._diag[what] += 1

"""One session of driving a device through a rotation sequence, as a bench engineer does it.

The steps, each a method of :class:`DeviceSession`, in the order ``run``, ``demo`` and
``compare`` take them:

    prepare   Identity (checked against the host's DBC), heartbeat on, the device brought
              to IDLE (CLEAR_FAULT from FAULT once the motion a fault finishes has ended,
              STOP from RUNNING), SET_RATE / SET_DWELL
    upload    SeqUploadBegin, the steps, SeqUploadCommit (each acknowledged)
    start     START_SEQUENCE; refused at this attitude (WRONG_START_ATTITUDE): HOME, wait
              for IDLE, START again
    watch     hold until enough device time passed (or the caller's event), a fault, or
              a stalled device (no new IMU sample for ``timeout_s`` of wall time)
    stop      STOP, then wait for IDLE (the device finishes the motion in progress)

Which faults count against the session is decided in one place, :meth:`DeviceSession.count_faults`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

from host_tools.device.link import Ack, CommandRejected, DeviceLink, Identity
from host_tools.exceptions import CommandError

MOTION_DEG = 180.0          # every motion turns one gimbal by 180 degrees
SLOWEST_RATE_DPS = 1.0      # assumed for the stop timeout when the device never reported its rate
                            # (the firmware's lowest rate, MIN_RATE_DPS: a motion takes at most 180 s)
STATES = ("IDLE", "RUNNING", "STOPPING", "HOMING", "FAULT")   # every State but BOOT
WATCH_POLL_S = 0.02         # how often watch looks at the device's clock and state, s of wall time


class DeviceSession:
    """The steps of one run on one :class:`~host_tools.device.link.DeviceLink` (module docstring).

    Parameters
    ----------
    link : DeviceLink
        The attached link to the device.
    timeout_s : float
        Wall time to wait for the Identity, each state and each IMU sample while watching.
    rate_dps, dwell_s : float, optional
        Gimbal rate (deg/s) and dwell (s) to set in :meth:`prepare`; None leaves the device's.
    say : callable, optional
        Called with each line worth telling the user (default: silent).

    Attributes
    ----------
    notes : list of str
        What the session had to do or could not do (a FAULT cleared, a HOME, a failed STOP).
    started : bool
        START_SEQUENCE was accepted.
    faults : list of str
        The faults that count against the session (:meth:`count_faults`).
    start_device_s, end_device_s : float or None
        Device time at the start and at the end of the run, s.
    start_wall_s, end_wall_s : float
        ``time.monotonic()`` at those moments, s.
    interrupted : bool
        The user interrupted (Ctrl-C) the session; the caller sets it.
    """

    def __init__(self, link: DeviceLink, *, timeout_s: float, rate_dps: float | None = None,
                 dwell_s: float | None = None, say: Callable[[str], None] | None = None) -> None:
        self.link = link
        self.timeout_s = timeout_s
        self.rate_dps, self.dwell_s = rate_dps, dwell_s
        self.say = say or (lambda line: None)
        self.notes: list[str] = []
        self.started = False
        self._start_ack: Ack | None = None
        self.interrupted = False
        self.faults: list[str] = []
        self.fault_mark = 0          # timeline.faults before the device was brought to IDLE (not counted)
        self.start_device_s: float | None = None
        self.end_device_s: float | None = None
        self.start_wall_s = self.end_wall_s = time.monotonic()

    # --- the steps ---------------------------------------------------------------------
    def prepare(self) -> Identity:
        """Identity check, heartbeat, device to IDLE, rate and dwell set; returns the Identity."""
        link = self.link
        identity = link.wait_identity(self.timeout_s)
        link.check_identity(identity)
        self.say(f"device: {identity.describe()}")
        link.start_heartbeat()
        self._bring_to_idle()
        if self.rate_dps is not None:
            link.set_rate(self.rate_dps)
        if self.dwell_s is not None:
            link.set_dwell(self.dwell_s)
        return identity

    def _bring_to_idle(self) -> None:
        link = self.link
        status = link.wait_state(STATES, self.timeout_s)
        state, ack = str(status["State"]), None
        if state == "FAULT":
            self.notes.append("the device was in FAULT at the start: sent CLEAR_FAULT")
            self._wait_holding()
            ack = link.host_command("CLEAR_FAULT")
        elif state == "RUNNING":
            self.notes.append("the device was RUNNING at the start: sent STOP")
            ack = link.host_command("STOP")
        link.wait_state(("IDLE",), self.stop_timeout_s(), after=ack)
        self.fault_mark = len(link.timeline.faults)   # what the device had before is not this session's

    def _wait_holding(self) -> None:
        """Wait for the motion a fault lets finish: CLEAR_FAULT is taken only holding (docs/firmware.md),
        and a host that comes to a device just faulted (its last host died) finds it still rotating."""
        def holding() -> bool:
            status = self.link.timeline.last_status
            return status is not None and str(status["Phase"]) != "ROTATING"

        self.link.wait_for(holding, self.stop_timeout_s(), "the motion in progress to end before CLEAR_FAULT")

    def upload(self, motion_codes: Sequence[int], start_attitude: str) -> None:
        """Upload a sequence (each frame acknowledged; a rejection names the step)."""
        self.link.upload(motion_codes, start_attitude)

    def start(self, sequence_id: int) -> None:
        """START_SEQUENCE (HOME first when the device refuses the start attitude)."""
        link = self.link
        try:
            self._start_ack = link.start_sequence(sequence_id)
        except CommandRejected as exc:
            if exc.ack.reason != "WRONG_START_ATTITUDE":
                raise
            self.notes.append("START_SEQUENCE refused at this attitude: sent HOME and started again")
            ack = link.host_command("HOME")
            link.wait_state(("IDLE",), self.stop_timeout_s(), after=ack)
            self._start_ack = link.start_sequence(sequence_id)
        self.started = True
        self.start_device_s, self.start_wall_s = link.clock.time_s, time.monotonic()

    def watch(self, *, duration_s: float | None = None, until: threading.Event | None = None,
              progress: Callable[[float], None] | None = None) -> bool:
        """Hold until the run is over; True when it ended on a fault (then :attr:`faults`).

        Parameters
        ----------
        duration_s : float, optional
            Device time to run from the start (from the first device time known when the
            clock was not known at the start), s; None: no limit.
        until : threading.Event, optional
            Ends the watch when set (e.g. a recorder that has what it needs).
        progress : callable, optional
            Called with the device time (s, 0 before it is known) on every look.

        Raises
        ------
        CommandError
            The bus failed while receiving, or no new IMU sample came for ``timeout_s``.
        """
        link = self.link
        last_counter, last_progress = link.clock.sample_counter, time.monotonic()
        while True:
            now_s = link.clock.time_s
            if progress is not None:
                progress(now_s or 0.0)
            if until is not None:
                if until.wait(WATCH_POLL_S):
                    return False
            else:
                time.sleep(WATCH_POLL_S)
            now_s = link.clock.time_s
            if self.start_device_s is None and now_s is not None:
                self.start_device_s, self.start_wall_s = now_s, time.monotonic()
            if duration_s and now_s is not None and now_s - self.start_device_s >= duration_s:
                return False
            if link.rx_error is not None:
                raise CommandError(f"the bus failed while receiving: {link.rx_error}")
            if link.timeline.state == "FAULT":
                self.count_faults()
                return True
            if link.clock.sample_counter != last_counter:
                last_counter, last_progress = link.clock.sample_counter, time.monotonic()
            elif time.monotonic() - last_progress > self.timeout_s:
                raise CommandError(f"no new IMU sample from the device for {self.timeout_s:.1f} s")

    def end(self) -> None:
        """Mark the end of the run (device and wall time), before anything is stopped."""
        self.end_device_s, self.end_wall_s = self.link.clock.time_s, time.monotonic()

    def stop(self) -> None:
        """STOP, then wait for IDLE; nothing is sent when the device is IDLE or in FAULT.

        A failure is a note (the device may still be moving), never an exception.
        """
        link = self.link
        try:
            if self._start_ack is not None:      # a status that shows the start, not one from before
                link.wait_state(STATES, self.timeout_s, after=self._start_ack)
            if link.timeline.state not in ("IDLE", "FAULT"):
                ack = link.host_command("STOP")
                wait_s = self.stop_timeout_s()
                self.say(f"STOP accepted: waiting up to {wait_s:.0f} s for the motion in progress to end "
                         "(a motion is never cut short)")
                link.wait_state(("IDLE",), wait_s, after=ack)
        except KeyboardInterrupt:
            self.interrupted = True
            self.notes.append("interrupted again while stopping: the device may still be moving")
        except CommandError as exc:
            self.notes.append(f"could not stop the gimbal, it may still be moving: {exc}")
        self.count_faults()

    # --- accounting ----------------------------------------------------------------------
    def count_faults(self) -> list[str]:
        """Decide which faults count against the session and keep them in :attr:`faults`.

        The fault bits that rose after :meth:`prepare` brought the device to IDLE ("FAULT"
        when the State is FAULT with no bit set): a fault the device had before, which the
        session cleared itself (CLEAR_FAULT), does not count. The first faults counted are kept.
        """
        if not self.faults:
            seen = self.faults_raised()
            if not seen and self.link.timeline.state == "FAULT":
                seen = ["FAULT"]
            self.faults = seen
        return self.faults

    def faults_raised(self) -> list[str]:
        """Names of the fault bits that rose after the device was brought to IDLE, in order."""
        names: list[str] = []
        for event in self.link.timeline.faults[self.fault_mark:]:
            if event.active and event.fault not in names:
                names.append(event.fault)
        return names

    def faults_before(self) -> list[str]:
        """Names of the fault bits the device showed before the session brought it to IDLE."""
        return sorted({e.fault for e in self.link.timeline.faults[:self.fault_mark] if e.active})

    def stop_timeout_s(self) -> float:
        """One motion's time at the slowest rate known, plus ``timeout_s``, s."""
        rate = self.rate_dps or self.link.gimbal_rate_dps or SLOWEST_RATE_DPS
        return MOTION_DEG / rate + self.timeout_s

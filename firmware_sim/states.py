"""The gimbal controller's state machine, on the simulation clock.

States (DBC value table State) and what moves them:

    BOOT     --boot timer-->                       IDLE (holding; attitude A at power-on)
    IDLE     --START_SEQUENCE(id)-->               RUNNING (step 0's motion starts at once)
    IDLE     --HOME (not at A / wound)-->          HOMING
    RUNNING  --STOP while rotating-->              STOPPING (finishes the motion)
    RUNNING  --STOP while dwelling-->              IDLE (at once)
    HOMING   --STOP-->                             STOPPING
    STOPPING --motion end-->                       IDLE
    HOMING   --last homing motion ends-->          IDLE
    RUNNING, STOPPING, HOMING --watchdog-->        FAULT (FaultWatchdog; a motion in
                                                   progress is finished, then HOLD)
    FAULT    --CLEAR_FAULT (holding)-->            IDLE
    FAULT    --STOP-->                             FAULT (accepted: the motion in progress
                                                   ends, then HOLD, as the fault does anyway)
    any      --RESET (not rotating)-->             BOOT
    FAULT    --RESET (rotating)-->                 BOOT when the motion in progress ends

The watchdog trips when the host has been silent (no valid HostHeartbeat, and no START
or HOME accepted) for ``heartbeat_timeout_s`` on BOTH clocks: simulation time and wall
time (:meth:`GimbalController.advance`'s ``wall_s``). For real firmware the two are one
clock. An emulator faster than real time (``--speed 10``, ``max``) is bounded by the wall
clock, so a host whose heartbeats arrive at their DBC cycle (100 ms of wall time) is never
faulted whatever the speed, and a host that stops is faulted once ``heartbeat_timeout_s``
of wall time has passed; one slower than real time is bounded by simulation time.

A running sequence repeats until stopped: step i is motion i then a dwell of
``dwell_s``; CycleCount counts completed periods. Every command is answered with an
:class:`Ack`; a rejected one changes nothing. Where a command is accepted is the table
:data:`COMMAND_TABLE` (command -> states -> reject reason), checked before the command's
handler runs; a code that is no :class:`~firmware_sim.protocol.Command` is UNKNOWN_COMMAND,
never another command. The machine plans the gimbal's motion
onto a :class:`~firmware_sim.trajectory.GimbalTrajectory` as it goes: a motion is
appended whole when it starts (a motion is never cut short), a hold grows with time.

Times are simulation-clock seconds. The owner (``node.FirmwareNode``) calls
:meth:`GimbalController.advance` up to a time before it applies the frames received
by then, so commands take effect at tick boundaries (a control loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import MAX_RATE_DPS, MIN_RATE_DPS, GimbalConfig, WatchdogConfig
from .gimbal import Attitude, Motion, TravelLimits, Winding, first_travel_violation, homing_motions
from .protocol import MOTION_NONE, NO_STEP, Command, Phase, RejectReason, State
from .sequences import BUILTIN_SEQUENCES, UPLOADED_ID, Rejection, Sequence, UploadSession
from .trajectory import GimbalTrajectory

MAX_DWELL_S = 86_400.0
SET_RATE_LSB_DPS = 0.001     # HostCommand.Argument of SET_RATE (DBC comment)
SET_DWELL_LSB_S = 0.001      # HostCommand.Argument of SET_DWELL (DBC comment)


@dataclass(frozen=True)
class Ack:
    """The answer to one host frame (DBC CommandAck: Result, RejectReason, RejectStep)."""
    accepted: bool
    reason: RejectReason = RejectReason.NONE
    step: int = NO_STEP

    @classmethod
    def reject(cls, reason: RejectReason | Rejection, step: int = NO_STEP) -> "Ack":
        if isinstance(reason, Rejection):
            return cls(False, reason.reason, reason.step)
        return cls(False, reason, step)


ACCEPTED = Ack(True)


@dataclass(frozen=True)
class CommandRule:
    """Where a host frame is accepted (a row of the table in docs/firmware.md).

    Attributes
    ----------
    states : frozenset of State
        The states in which it is accepted.
    holding_only : bool
        Also rejected (WRONG_STATE) while the gimbal is rotating.
    deferred_in : frozenset of State
        States where, while rotating, it is accepted all the same and acts when the
        motion ends (a motion is never cut short).
    """
    states: frozenset[State]
    holding_only: bool = False
    deferred_in: frozenset[State] = frozenset()

    def reject_reason(self, state: State, phase: Phase) -> RejectReason | None:
        """Why the frame is rejected in ``state``/``phase``, or None when it is accepted there.

        Outside its states: FAULT_ACTIVE in FAULT, WRONG_STATE in any other state.
        """
        if state not in self.states:
            return RejectReason.FAULT_ACTIVE if state == State.FAULT else RejectReason.WRONG_STATE
        if self.holding_only and phase == Phase.ROTATING and state not in self.deferred_in:
            return RejectReason.WRONG_STATE
        return None


EVERY_STATE = frozenset(State)
COMMAND_TABLE: dict[Command, CommandRule] = {
    Command.START_SEQUENCE: CommandRule(frozenset({State.IDLE})),
    Command.STOP: CommandRule(frozenset({State.IDLE, State.RUNNING, State.STOPPING, State.HOMING, State.FAULT})),
    Command.HOME: CommandRule(frozenset({State.IDLE})),
    Command.CLEAR_FAULT: CommandRule(frozenset({State.FAULT}), holding_only=True),
    Command.SET_RATE: CommandRule(frozenset({State.IDLE})),
    Command.SET_DWELL: CommandRule(frozenset({State.IDLE})),
    Command.REQUEST_IDENTITY: CommandRule(EVERY_STATE),
    Command.RESET: CommandRule(EVERY_STATE, holding_only=True, deferred_in=frozenset({State.FAULT})),
}
"""command -> the states where it is accepted -> the reject reason elsewhere (docs/firmware.md,
"Commands and reject reasons"). The argument checks come after (BAD_ARGUMENT, the sequence's)."""

UPLOAD_RULE = CommandRule(frozenset({State.IDLE}))
"""SeqUploadBegin, SeqUploadStep and SeqUploadCommit: accepted in IDLE only."""


@dataclass(frozen=True)
class StatusSnapshot:
    """What DeviceStatus reports (raw DBC values)."""
    state: State
    attitude: Attitude
    motion: int
    phase: Phase
    step_index: int
    sequence_id: int
    sequence_length: int
    cycle_count: int
    fault_watchdog: bool


class GimbalController:
    """State machine + motion planner of the gimbal controller (see the module docstring).

    Parameters
    ----------
    gimbal : GimbalConfig
        Rate (deg/s), dwell (s), acceleration (deg/s^2) and travel limits (deg).
    watchdog : WatchdogConfig
        ``heartbeat_timeout_s``: silence of the host heartbeat that trips the watchdog
        while RUNNING, STOPPING or HOMING.
    boot_time_s : float
        Time spent in BOOT after power-on or RESET.
    t0_s : float
        Power-on time on the simulation clock.
    """

    def __init__(self, gimbal: GimbalConfig, watchdog: WatchdogConfig, *,
                 boot_time_s: float = 0.5, t0_s: float = 0.0) -> None:
        self.config = gimbal
        self.heartbeat_timeout_s = watchdog.heartbeat_timeout_s
        self.boot_time_s = float(boot_time_s)
        self.limits = TravelLimits(gimbal.outer_travel_limit_deg, gimbal.inner_travel_limit_deg)
        self.trajectory = GimbalTrajectory(0.0, 0.0, t0_s)
        self.winding = Winding()          # at rest, or at the start of the motion in progress
        self.now_s = float(t0_s)
        self._wall_now_s: float | None = None    # wall-clock time of now_s (None: simulation time only)
        self._boot()

    # --- lifecycle ---------------------------------------------------------------------
    def _boot(self) -> None:
        """Power-on or RESET: RAM state cleared; the gimbal stays where it is."""
        self.state = State.BOOT
        self.phase = Phase.HOLD
        self.motion: Motion | None = None
        self.rate_dps = self.config.rate_dps
        self.dwell_s = self.config.dwell_s
        self.sequence: Sequence | None = None
        self.sequence_id = UPLOADED_ID
        self.step_index = 0
        self.cycle_count = 0
        self.uploaded: Sequence | None = None
        self.upload: UploadSession | None = None
        self.fault_watchdog = False
        self._homing_plan: list[Motion] = []
        self._reset_at_motion_end = False   # RESET accepted in FAULT while rotating
        self._mark_alive()
        self._timer_s: float | None = self.now_s + self.boot_time_s

    @property
    def attitude(self) -> Attitude:
        """The attitude last reached (the start attitude of a motion in progress)."""
        return self.winding.attitude

    def status(self) -> StatusSnapshot:
        if self.sequence is not None:
            seq_id, seq_len, step = self.sequence_id, len(self.sequence), self.step_index
        else:
            seq_id, seq_len, step = UPLOADED_ID, len(self.uploaded) if self.uploaded else 0, 0
        return StatusSnapshot(self.state, self.attitude,
                              self.motion.code if self.motion is not None else MOTION_NONE,
                              self.phase, step, seq_id, seq_len, self.cycle_count % 256,
                              self.fault_watchdog)

    # --- time ----------------------------------------------------------------------------
    def _watchdog_deadline_s(self) -> float | None:
        """Simulation time at which the watchdog trips, if the wall clock agrees (see advance)."""
        if self.state in (State.RUNNING, State.STOPPING, State.HOMING):
            return self._last_alive_s + self.heartbeat_timeout_s
        return None

    def _wall_silence_over(self) -> bool:
        """True when the host has been silent for the timeout on the wall clock too (or no wall clock)."""
        if self._wall_now_s is None or self._last_alive_wall_s is None:
            return True
        return self._wall_now_s - self._last_alive_wall_s >= self.heartbeat_timeout_s

    def _mark_alive(self) -> None:
        """The host showed it is alive now (a heartbeat, or an accepted START/HOME)."""
        self._last_alive_s = self.now_s
        self._last_alive_wall_s = self._wall_now_s

    def set_wall_time(self, wall_s: float | None) -> None:
        """The wall-clock time (s, any fixed epoch) of ``now_s``: the owner sets it before it
        applies host frames, so a heartbeat is stamped on both clocks."""
        self._wall_now_s = wall_s

    def advance(self, t_s: float, wall_s: float | None = None) -> None:
        """Run the timers (boot, motion end, dwell end, watchdog) up to ``t_s`` and make
        the trajectory cover it. Events at the same time: the watchdog first.

        ``wall_s`` is the wall-clock time at which simulation time ``t_s`` happens (None:
        the simulation clock is the only clock, as on real firmware). The watchdog trips
        at its simulation deadline, or, if the wall clock had not reached its own by then,
        at the first ``advance`` whose ``wall_s`` has (within that call's step).
        """
        if t_s < self.now_s:
            raise ValueError(f"advance: time goes backwards ({t_s} < {self.now_s})")
        if wall_s is not None:
            self._wall_now_s = wall_s
        while True:
            watchdog = self._watchdog_deadline_s()
            timer = self._timer_s
            if (watchdog is not None and watchdog <= t_s and (timer is None or watchdog <= timer)
                    and self._wall_silence_over()):
                self.now_s = max(self.now_s, watchdog)
                self._trip_watchdog()
            elif timer is not None and timer <= t_s:
                self.now_s = max(self.now_s, timer)
                self._timer_s = None
                self._on_timer()
            else:
                break
        self.now_s = t_s
        self.trajectory.hold_until(t_s)

    def _on_timer(self) -> None:
        if self.state == State.BOOT:
            self.state = State.IDLE
        elif self.phase == Phase.ROTATING:
            self._on_motion_end()
        elif self.phase == Phase.DWELL:
            self._on_dwell_end()

    def _on_motion_end(self) -> None:
        self.winding = self.winding.after(self.motion)
        self.motion = None
        self.phase = Phase.HOLD
        if self._reset_at_motion_end:
            self._boot()
        elif self.state == State.RUNNING:
            if self.dwell_s > 0:
                self.phase = Phase.DWELL
                self._timer_s = self.now_s + self.dwell_s
            else:
                self._on_dwell_end()
        elif self.state == State.HOMING and self._homing_plan:
            self._start_motion(self._homing_plan.pop(0))
        elif self.state in (State.STOPPING, State.HOMING):
            self._go_idle()
        # FAULT: the motion that was in progress at the trip is done; hold.

    def _on_dwell_end(self) -> None:
        self.step_index += 1
        if self.step_index == len(self.sequence):
            self.step_index = 0
            self.cycle_count += 1
        self._start_motion(self.sequence.motions[self.step_index])

    def _start_motion(self, motion: Motion) -> None:
        self.trajectory.hold_until(self.now_s)
        self._timer_s = self.trajectory.rotate(motion.axis, motion.delta_rad, math.radians(self.rate_dps),
                                               math.radians(self.config.accel_dps2))
        self.motion = motion
        self.phase = Phase.ROTATING

    def _go_idle(self) -> None:
        self.state = State.IDLE
        self.phase = Phase.HOLD
        self.sequence = None
        self.step_index = 0
        self._homing_plan = []
        self._timer_s = None

    def _trip_watchdog(self) -> None:
        """rins-fw safety rule: finish the motion in progress, hold, FAULT until CLEAR_FAULT."""
        self.fault_watchdog = True
        self.state = State.FAULT
        self.sequence = None
        self.step_index = 0
        self._homing_plan = []
        if self.phase == Phase.DWELL:
            self.phase = Phase.HOLD
            self._timer_s = None

    def heartbeat(self) -> None:
        """A valid HostHeartbeat arrived (at ``now_s``, and at the wall time set last)."""
        self._mark_alive()

    # --- host frames ---------------------------------------------------------------------
    def command(self, code: int, sequence_id: int = 0, argument: int = 0) -> Ack:
        """HostCommand at ``now_s``: checked against :data:`COMMAND_TABLE`, then run.

        Parameters
        ----------
        code : int
            HostCommand.CommandCode; a value that is no :class:`Command` is UNKNOWN_COMMAND.
        sequence_id : int
            HostCommand.SequenceId (START_SEQUENCE).
        argument : int
            HostCommand.Argument, raw (SET_RATE: 0.001 deg/s, SET_DWELL: 1 ms).

        Returns
        -------
        Ack
            Accepted, or the reject reason (a rejected command changes nothing).
        """
        try:
            command = Command(code)
        except ValueError:
            return Ack.reject(RejectReason.UNKNOWN_COMMAND)
        reason = COMMAND_TABLE[command].reject_reason(self.state, self.phase)
        if reason is not None:
            return Ack.reject(reason)
        return self._HANDLERS[command](self, sequence_id, argument)

    def _identity(self, sequence_id: int, argument: int) -> Ack:
        return ACCEPTED                           # the node sends the Identity frame

    def _reset(self, sequence_id: int, argument: int) -> Ack:
        if self.phase == Phase.ROTATING:            # in FAULT (COMMAND_TABLE): at the motion's end
            self._reset_at_motion_end = True
        else:
            self._boot()
        return ACCEPTED

    def _clear_fault(self, sequence_id: int, argument: int) -> Ack:
        self.fault_watchdog = False
        self._go_idle()
        return ACCEPTED

    def _set_rate(self, sequence_id: int, argument: int) -> Ack:
        rate_dps = argument * SET_RATE_LSB_DPS
        if not MIN_RATE_DPS <= rate_dps <= MAX_RATE_DPS:
            return Ack.reject(RejectReason.BAD_ARGUMENT)
        self.rate_dps = rate_dps
        return ACCEPTED

    def _set_dwell(self, sequence_id: int, argument: int) -> Ack:
        dwell_s = argument * SET_DWELL_LSB_S
        if dwell_s > MAX_DWELL_S:
            return Ack.reject(RejectReason.BAD_ARGUMENT)
        self.dwell_s = dwell_s
        return ACCEPTED

    def _stop(self, sequence_id: int, argument: int) -> Ack:
        if self.state in (State.IDLE, State.STOPPING, State.FAULT):
            return ACCEPTED                       # stopped, stopping, or holding after the motion: idempotent
        if self.phase == Phase.ROTATING:
            self.state = State.STOPPING
            self._homing_plan = []
        else:
            self._go_idle()
        return ACCEPTED

    def _start_sequence(self, sequence_id: int, argument: int) -> Ack:
        if sequence_id == UPLOADED_ID:
            if self.uploaded is None:
                return Ack.reject(RejectReason.NO_SEQUENCE)
            sequence = self.uploaded
        elif sequence_id in BUILTIN_SEQUENCES:
            sequence = BUILTIN_SEQUENCES[sequence_id]
        else:
            return Ack.reject(RejectReason.UNKNOWN_SEQUENCE)
        if sequence.start != self.attitude:
            return Ack.reject(RejectReason.WRONG_START_ATTITUDE)
        bad = first_travel_violation(sequence.motions, self.winding, self.limits)
        if bad is not None:
            return Ack.reject(RejectReason.TRAVEL_LIMIT, min(bad, NO_STEP))
        self.state = State.RUNNING
        self.sequence = sequence
        self.sequence_id = sequence_id
        self.step_index = 0
        self.cycle_count = 0
        self._mark_alive()
        self._start_motion(sequence.motions[0])
        return ACCEPTED

    def _home(self, sequence_id: int, argument: int) -> Ack:
        plan = homing_motions(self.winding, self.limits)
        if plan:
            self.state = State.HOMING
            self._mark_alive()
            self._homing_plan = plan[1:]
            self._start_motion(plan[0])
        return ACCEPTED

    def _upload_gate(self, needs_session: bool) -> Ack | None:
        """Why an upload frame cannot be taken now (:data:`UPLOAD_RULE`), or None."""
        reason = UPLOAD_RULE.reject_reason(self.state, self.phase)
        if reason is not None:
            return Ack.reject(reason)
        if needs_session and self.upload is None:
            return Ack.reject(RejectReason.UPLOAD_NOT_OPEN)
        return None

    def upload_begin(self, length: int, start_attitude: int) -> Ack:
        bad = self._upload_gate(needs_session=False) or UploadSession.check_begin(length, start_attitude)
        if bad:
            return bad if isinstance(bad, Ack) else Ack.reject(bad)
        self.upload = UploadSession(length, Attitude(start_attitude))
        return ACCEPTED

    def upload_step(self, index: int, motion_code: int) -> Ack:
        gate = self._upload_gate(needs_session=True)
        if gate:
            return gate
        bad = self.upload.add_step(index, motion_code)
        return Ack.reject(bad) if bad else ACCEPTED

    def upload_commit(self, length: int, checksum: int) -> Ack:
        gate = self._upload_gate(needs_session=True)
        if gate:
            return gate
        result = self.upload.commit(length, checksum, self.limits)
        if isinstance(result, Rejection):
            return Ack.reject(result)
        self.uploaded = result
        self.upload = None
        return ACCEPTED

    _HANDLERS = {
        Command.START_SEQUENCE: _start_sequence,
        Command.STOP: _stop,
        Command.HOME: _home,
        Command.CLEAR_FAULT: _clear_fault,
        Command.SET_RATE: _set_rate,
        Command.SET_DWELL: _set_dwell,
        Command.REQUEST_IDENTITY: _identity,
        Command.RESET: _reset,
    }
    """What each command does once :data:`COMMAND_TABLE` lets it through (every Command has one)."""

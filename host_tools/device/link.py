"""The device client: commands and acknowledgements, upload, heartbeat, identity.

Everything here follows the DBC (``dbc/rins_gimbal.dbc``) and nothing else:

- every host frame (HostCommand, SeqUpload*, HostHeartbeat) carries its own 4-bit
  Counter, +1 per frame of that message, and its Crc sealed by ``host_tools.contract.e2e``;
- every command frame is answered by exactly one CommandAck naming AckedId,
  AckedCounter and CommandCode; ``DeviceLink.command`` waits for that one ack (other
  acks, acks that fail their CRC, and an ack with the same id and counter for another
  command, e.g. a late answer to a previous session's frame, are not it) and raises
  ``CommandError`` on a rejection or when none comes within the timeout (naming the
  command waited for);
- a device ignores the first frame of a message whose Counter is out of step with the
  last one it received (a new host session starts its counters at 0) and takes its
  counter as the new reference (firmware_sim.protocol.HostFrameReceiver; AUTOSAR E2E
  receivers resynchronise the same way). So before the first command of each message
  in a session the link sends one frame whose effect is nil or a harmless rejection
  (``COUNTER_SYNC_FRAMES``), without waiting for an answer: afterwards the device is in
  step with this host's counters, whatever the previous session left;
- a send the bus refuses (``can.CanError``) is retried a bounded number of times;
  then a ``CommandError`` (a recorder attached as a tap keeps recording);
- HostHeartbeat is sent at 10 Hz of wall time (its cycle time in the DBC) by a thread of
  its own while a run is in progress, whatever the device's speed: its watchdog times
  the host's silence on the wall clock too (docs/firmware.md, "Watchdog");
- the device's Identity gives DbcVersionMajor.Minor, compared with the VERSION of
  the host's own DBC before anything moves.

``DeviceLink`` is a ``can.Listener``: put it, alone, in a ``can.Notifier`` on the bus
(``DeviceLink.attach`` does). It hands every frame, received or sent, to its taps
(e.g. a ``host_tools.canbus.logs.LogRecorder``, ``host_tools.traffic.inspect.TrafficStats``) under
one lock, so the taps see one ordered stream and are never called from two threads. A frame
sent is queued for the taps, in counter order, and handed to them by the receiving thread
before the next frame it receives (and by :meth:`DeviceLink.close`): a sender never waits for
a tap, so a slow log writer or a receiver with a backlog cannot hold up the heartbeat (on a
loaded machine the heartbeat thread waited more than a second for the tap lock that the
busy receiving thread kept taking back; issue 12).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import can

from host_tools.contract.dbc import dbc_version
from host_tools.contract.e2e import seal, upload_checksum
from host_tools.device.observer import DeviceObserver, is_intact
from host_tools.exceptions import CommandError

ACK_TIMEOUT_S = 1.0
IDENTITY_TIMEOUT_S = 3.0
SEND_ATTEMPTS = 5           # a refused send is tried this many times in all
SEND_RETRY_DELAY_S = 0.05   # wait between two attempts (doubles each time)
HOST_COUNTER_MODULUS = 16   # the 4-bit Counter of every host message

#: Per command message, a frame that changes nothing whether the device takes it or drops
#: it for its counter: REQUEST_IDENTITY, and upload frames the device can only reject
#: (length 0; step index 255), sent to bring the device's counter reference in step.
COUNTER_SYNC_FRAMES = {
    "HostCommand": {"CommandCode": "REQUEST_IDENTITY", "SequenceId": 0, "Argument": 0},
    "SeqUploadBegin": {"SequenceLength": 0, "StartAttitude": 0},
    "SeqUploadStep": {"StepIndex": 255, "MotionCode": 255},
    "SeqUploadCommit": {"SequenceLength": 0, "Checksum": 0},
}


@dataclass(frozen=True)
class Ack:
    """A decoded CommandAck."""

    acked_id: int
    acked_counter: int
    accepted: bool
    reason: str
    step: int | None
    command_code: str
    wall_s: float
    status_frames_before: int   # DeviceStatus frames received before this ack (see wait_state)


@dataclass(frozen=True)
class Identity:
    """A decoded Identity frame."""

    dbc_version: tuple[int, int]
    firmware_version: tuple[int, int, int]
    imu_format: str
    builtin_sequences: int

    def describe(self) -> str:
        fw = ".".join(str(v) for v in self.firmware_version)
        return (f"firmware {fw}, DBC {self.dbc_version[0]}.{self.dbc_version[1]}, "
                f"IMU {self.imu_format.lower()}, {self.builtin_sequences} built-in sequences")


class NoAnswer(CommandError):
    """The device did not answer in time (no Identity, CommandAck or state within the timeout)."""


class CommandRejected(CommandError):
    """The device answered a command with Result REJECTED."""

    def __init__(self, what: str, ack: Ack):
        step = f" at step {ack.step}" if ack.step is not None else ""
        super().__init__(f"the device rejected {what}: {ack.reason}{step}")
        self.ack = ack


class DeviceLink(can.Listener):
    """A client of one device on one bus (see the module docstring).

    Parameters
    ----------
    bus : can.BusABC
        The bus the device is on.
    db : cantools.database.can.Database
        The host's DBC.
    ack_timeout_s : float
        Wall time to wait for each CommandAck, s.
    send_attempts : int
        Tries of a send that the bus refuses, in all.
    taps : iterable of callable
        Called with every frame received or sent, in order, under one lock.

    Attributes
    ----------
    observer : DeviceObserver
        The device's clock and state timeline (``clock``, ``timeline``), fed by this link.
    identity : Identity or None
        The latest Identity frame.
    """

    def __init__(self, bus: can.BusABC, db, *, ack_timeout_s: float = ACK_TIMEOUT_S,
                 send_attempts: int = SEND_ATTEMPTS, taps: Iterable[Callable[[can.Message], None]] = ()):
        self.bus = bus
        self.db = db
        self.ack_timeout_s = ack_timeout_s
        self.send_attempts = max(1, send_attempts)
        self.taps = list(taps)
        self.observer = DeviceObserver(db)
        self.identity: Identity | None = None
        self.send_retries = 0          # sends that failed once and were tried again
        self.gimbal_rate_dps = 0.0     # largest |rate| GimbalStatus reported
        self.rx_error: Exception | None = None
        self._messages = {m.frame_id: m for m in db.messages}
        self._handlers = {"CommandAck": self._on_ack, "Identity": self._on_identity,
                          "GimbalStatus": self._on_gimbal_status}
        self._ids = {m.name: m.frame_id for m in db.messages}
        ack_codes = db.get_message_by_name("CommandAck").get_signal_by_name("CommandCode").choices or {}
        self._upload_ack_code = str(ack_codes.get(0, 0))     # CommandAck.CommandCode of an upload frame's ack
        self._tx_counters: dict[int, int] = {}
        self._counters_synced: set[str] = set()
        self._tap_lock = threading.Lock()
        self._sent_untapped: collections.deque[can.Message] = collections.deque()   # sent, not yet tapped
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._acks: list[Ack] = []
        self._notifier: can.Notifier | None = None
        self._heartbeat: threading.Thread | None = None
        self._heartbeat_stop = threading.Event()
        self.heartbeat_error: Exception | None = None

    # ---- receiving -------------------------------------------------------------
    def attach(self) -> DeviceLink:
        """Start receiving: a ``can.Notifier`` on the bus with this link as its listener."""
        self._notifier = can.Notifier(self.bus, [self], timeout=0.05)
        return self

    def close(self) -> None:
        """Stop the heartbeat and the receiving thread (the bus stays open)."""
        self.stop_heartbeat()
        if self._notifier is not None:
            self._notifier.stop(timeout=2.0)
            self._notifier = None
        self._tap(None)        # the frames sent since the last one received

    def __enter__(self) -> DeviceLink:
        return self.attach()

    def __exit__(self, *exc) -> None:
        self.close()

    def _tap(self, msg: can.Message | None) -> None:
        """Hand the frames sent and not yet tapped, then ``msg`` (received; None: none), to the taps."""
        with self._tap_lock:
            while self._sent_untapped:
                sent = self._sent_untapped.popleft()
                for tap in self.taps:
                    tap(sent)
            if msg is not None:
                for tap in self.taps:
                    tap(msg)

    def on_message_received(self, msg: can.Message) -> None:
        self._tap(msg)
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        message = self._messages.get(msg.arbitration_id)
        if message is None:
            return
        handler = self._handlers.get(message.name)
        with self._cond:
            self.observer.on_message(msg)
            if handler is not None and is_intact(message, msg):
                handler(message.decode(msg.data), msg.timestamp)
            self._cond.notify_all()

    def on_error(self, exc: Exception) -> None:
        """The bus failed while receiving: remember it, so that waits fail with it."""
        with self._cond:
            self.rx_error = exc
            self._cond.notify_all()

    def _on_ack(self, s: dict, wall_s: float) -> None:
        self._acks.append(Ack(
            acked_id=int(s["AckedId"]), acked_counter=int(s["AckedCounter"]),
            accepted=str(s["Result"]) == "ACCEPTED", reason=str(s["RejectReason"]),
            step=None if int(s["RejectStep"]) == 255 else int(s["RejectStep"]),
            command_code=str(s["CommandCode"]), wall_s=wall_s,
            status_frames_before=self.timeline.status_frames,
        ))

    def _on_identity(self, s: dict, wall_s: float) -> None:
        self.identity = Identity(
            dbc_version=(int(s["DbcVersionMajor"]), int(s["DbcVersionMinor"])),
            firmware_version=(int(s["FwVersionMajor"]), int(s["FwVersionMinor"]), int(s["FwVersionPatch"])),
            imu_format=str(s["ImuFormat"]), builtin_sequences=int(s["BuiltinSequences"]),
        )

    def _on_gimbal_status(self, s: dict, wall_s: float) -> None:
        self.gimbal_rate_dps = max(self.gimbal_rate_dps, abs(float(s["OuterRate"])), abs(float(s["InnerRate"])))

    @property
    def timeline(self):
        return self.observer.timeline

    @property
    def clock(self):
        return self.observer.clock

    def wait_for(self, predicate: Callable[[], object], timeout_s: float, what: str):
        """Wait until ``predicate()`` is truthy (checked on every frame); return its value.

        Parameters
        ----------
        predicate : callable
            Called under the link's lock after every frame.
        timeout_s : float
            Wall time to wait, s.
        what : str
            What is waited for, for the message.

        Raises
        ------
        CommandError
            "no WHAT within T s" on timeout, or naming the bus error that stopped reception.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                value = predicate()
                if value:
                    return value
                if self.rx_error is not None:
                    raise CommandError(f"the bus failed while waiting for {what}: {self.rx_error}")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise NoAnswer(f"no {what} within {timeout_s:.1f} s")
                self._cond.wait(min(remaining, 0.1))

    # ---- sending ---------------------------------------------------------------
    def send(self, name: str, signals: dict) -> tuple[int, int]:
        """Encode, count, seal and send one host frame.

        A send the bus refuses is tried ``send_attempts`` times in all (with a growing
        pause). Once sent, the frame is queued for the taps in counter order (the receiving
        thread hands it to them before the next frame received; :meth:`close` at the end).

        Parameters
        ----------
        name : str
            The host message (HostCommand, SeqUpload*, HostHeartbeat).
        signals : dict
            Its signals but Crc and Counter (physical values or choice names).

        Returns
        -------
        tuple of int
            (frame_id, counter) of the frame sent.

        Raises
        ------
        CommandError
            The bus refused it ``send_attempts`` times.
        """
        frame_id = self._ids[name]
        message = self._messages[frame_id]
        with self._send_lock:
            counter = self._tx_counters.get(frame_id, -1) + 1
            counter %= HOST_COUNTER_MODULUS
            data = bytearray(message.encode({"Crc": 0, "Counter": counter, **signals}))
            msg = can.Message(arbitration_id=frame_id, data=seal(frame_id, data), is_extended_id=False,
                              is_fd=message.is_fd, is_rx=False)
            delay = SEND_RETRY_DELAY_S
            for attempt in range(1, self.send_attempts + 1):
                try:
                    self.bus.send(msg, timeout=0.1)
                    break
                except Exception as exc:  # noqa: BLE001 - can.CanError, and interface plugins' own (OSError, ...)
                    if attempt == self.send_attempts:
                        raise CommandError(
                            f"the bus refused {name} {self.send_attempts} times: {exc}"
                        ) from None
                    self.send_retries += 1
                    time.sleep(delay)
                    delay *= 2
            self._tx_counters[frame_id] = counter
            msg.timestamp = time.time()
            self._sent_untapped.append(msg)   # under the send lock: in counter order; never waits for a tap
        return frame_id, counter

    def sync_counters(self, name: str) -> None:
        """Once per session and message, send its ``COUNTER_SYNC_FRAMES`` frame (no wait)."""
        if name not in self._counters_synced:
            self.send(name, COUNTER_SYNC_FRAMES[name])
            self._counters_synced.add(name)

    def command(self, name: str, signals: dict, what: str) -> Ack:
        """Send a command frame and wait for its CommandAck.

        Parameters
        ----------
        name : str
            HostCommand or a SeqUpload* message.
        signals : dict
            Its signals but Crc and Counter.
        what : str
            The command, for the messages.

        Returns
        -------
        Ack
            The accepting CommandAck (AckedId, AckedCounter and CommandCode of this frame).

        Raises
        ------
        CommandRejected
            The device answered REJECTED (its reason and step).
        NoAnswer
            No ack within ``ack_timeout_s``.
        CommandError
            The bus failed.
        """
        self.sync_counters(name)
        with self._cond:
            self._acks.clear()
        frame_id, counter = self.send(name, signals)
        code = str(signals["CommandCode"]) if name == "HostCommand" else self._upload_ack_code

        def matching():
            return next((a for a in self._acks
                         if (a.acked_id, a.acked_counter, a.command_code) == (frame_id, counter, code)), None)

        ack = self.wait_for(matching, self.ack_timeout_s, f"CommandAck for {what} (counter {counter})")
        if not ack.accepted:
            raise CommandRejected(what, ack)
        return ack

    def host_command(self, code: str, sequence_id: int = 0, argument: int = 0) -> Ack:
        """HostCommand with CommandCode ``code`` (a name of its value table)."""
        return self.command("HostCommand", {"CommandCode": code, "SequenceId": sequence_id,
                                            "Argument": argument}, code)

    # ---- the device's protocol -------------------------------------------------
    def wait_identity(self, timeout_s: float = IDENTITY_TIMEOUT_S) -> Identity:
        """The device's Identity (sent at 1 Hz): the first one, or the latest seen."""
        return self.wait_for(lambda: self.identity, timeout_s, "Identity frame from the device")

    def check_identity(self, identity: Identity) -> None:
        """Refuse a device whose DBC version differs from the host's DBC VERSION."""
        host = dbc_version(self.db)
        if identity.dbc_version != host:
            device = f"{identity.dbc_version[0]}.{identity.dbc_version[1]}"
            raise CommandError(
                f"DBC version mismatch: the device speaks DBC {device}, this host's DBC is "
                f"{host[0]}.{host[1]} ({self.db.version!r}); nothing was sent to it"
            )

    def wait_state(self, states: Sequence[str], timeout_s: float, after: Ack | None = None) -> dict:
        """Wait for a DeviceStatus whose State is one of ``states``.

        Parameters
        ----------
        states : sequence of str
            State names (the DBC's value table).
        timeout_s : float
            Wall time to wait, s.
        after : Ack, optional
            Only a status frame received after that CommandAck counts: the device applies
            a command before it sends its next status, so that status already shows the
            command's effect (a HOME just acked still shows IDLE before).

        Returns
        -------
        dict
            The signals of that DeviceStatus (choices as names).
        """
        def reached():
            status = self.timeline.last_status
            if status is None or (after is not None and self.timeline.status_frames <= after.status_frames_before):
                return None
            return status if str(status["State"]) in states else None

        return self.wait_for(reached, timeout_s, f"DeviceStatus with State {' or '.join(states)}")

    def set_rate(self, rate_dps: float) -> Ack:
        """SET_RATE: Argument = gimbal rate in 0.001 deg/s (DBC comment of HostCommand.Argument)."""
        return self.host_command("SET_RATE", argument=round(rate_dps * 1000.0))

    def set_dwell(self, dwell_s: float) -> Ack:
        """SET_DWELL: Argument = dwell time in ms."""
        return self.host_command("SET_DWELL", argument=round(dwell_s * 1000.0))

    def start_sequence(self, sequence_id: int) -> Ack:
        return self.command("HostCommand", {"CommandCode": "START_SEQUENCE", "SequenceId": sequence_id,
                                            "Argument": 0}, f"START_SEQUENCE {self.sequence_name(sequence_id)}")

    def sequence_name(self, sequence_id: int) -> str:
        choices = self.db.get_message_by_name("HostCommand").get_signal_by_name("SequenceId").choices
        return str(choices.get(sequence_id, sequence_id))

    def upload(self, motion_codes: Sequence[int], start_attitude: str) -> None:
        """Upload a sequence: SeqUploadBegin, one SeqUploadStep per motion, SeqUploadCommit.

        Each frame waits for its CommandAck (:meth:`command`); a rejection names the step
        (RejectStep).

        Parameters
        ----------
        motion_codes : sequence of int
            The motion codes (0..15) in step order.
        start_attitude : str
            The attitude (A..D) the sequence starts from.
        """
        n = len(motion_codes)
        self.command("SeqUploadBegin", {"SequenceLength": n, "StartAttitude": start_attitude},
                     f"SeqUploadBegin ({n} steps from {start_attitude})")
        for index, code in enumerate(motion_codes):
            self.command("SeqUploadStep", {"StepIndex": index, "MotionCode": code},
                         f"SeqUploadStep {index}")
        self.command("SeqUploadCommit", {"SequenceLength": n, "Checksum": upload_checksum(motion_codes)},
                     "SeqUploadCommit")

    # ---- heartbeat -------------------------------------------------------------
    def start_heartbeat(self, period_s: float | None = None) -> None:
        """Send HostHeartbeat every ``period_s`` of wall time (default: its DBC cycle time) from a thread.

        Wall time whatever the device's speed: the device's watchdog times the host's
        silence on the wall clock as well as on its own (docs/firmware.md, "Watchdog"),
        so the DBC's 10 Hz keeps an emulator at any speed fed.
        """
        if self._heartbeat is not None:
            return
        period = period_s or self.db.get_message_by_name("HostHeartbeat").cycle_time / 1000.0
        self._heartbeat_stop.clear()
        self._heartbeat = threading.Thread(target=self._heartbeat_loop, args=(period,),
                                           name="rins-host-heartbeat", daemon=True)
        self._heartbeat.start()

    def _heartbeat_loop(self, period_s: float) -> None:
        """One heartbeat per period, on absolute deadlines (no drift; no burst after a stall)."""
        next_wall_s = time.monotonic()
        while not self._heartbeat_stop.is_set():
            try:
                self.send("HostHeartbeat", {})
            except CommandError as exc:  # the bus refused it SEND_ATTEMPTS times: keep trying each period
                self.heartbeat_error = exc
            now_wall_s = time.monotonic()
            next_wall_s = max(next_wall_s + period_s, now_wall_s)
            self._heartbeat_stop.wait(max(0.0, next_wall_s - now_wall_s))

    def stop_heartbeat(self) -> None:
        if self._heartbeat is not None:
            self._heartbeat_stop.set()
            self._heartbeat.join(timeout=2.0)
            self._heartbeat = None

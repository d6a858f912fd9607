"""rins-host run: drive a device through a rotation sequence and record everything it sends."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from host_tools.canbus.buses import BUS_EXAMPLES, add_bus_arguments, close_bus, open_bus, stop_on_signals
from host_tools.canbus.logs import LogRecorder, log_suffix
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_user_database
from host_tools.device.link import IDENTITY_TIMEOUT_S, CommandRejected, DeviceLink
from host_tools.exceptions import CommandError, UsageError
from host_tools.sequences.motions import format_sequence, resolve_sequence
from host_tools.traffic.inspect import TrafficStats

NAME = "run"
HELP = "drive a device: check its identity, upload and start a sequence, record, stop, summarise"

MOTION_DEG = 180.0          # every motion turns one gimbal by 180 degrees
SLOWEST_RATE_DPS = 1.0      # assumed for the stop timeout when the device never reported its rate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument("--sequence", required=True, metavar="NAME_OR_STEPS",
                        help="a built-in sequence (OPT8, OPT16, FLIP_Z) or steps 'Az+ Dz+ Ax+ ...' "
                             "(closed and chained; uploaded before the start)")
    parser.add_argument("--rate", type=float, metavar="DEG_S", help="gimbal rate to set (SET_RATE), deg/s")
    parser.add_argument("--dwell", type=float, metavar="S", help="dwell after every motion to set (SET_DWELL), s")
    parser.add_argument("--duration", type=float, metavar="D",
                        help="run for D s of DEVICE time, counted by the device's IMU sample counter "
                             "(ImuSync), so it also holds for an emulator running faster than real time; "
                             "default: until Ctrl-C")
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="LOG",
                        help="log of every frame (.asc .blf .log .csv, .mf4 with the extra)")
    parser.add_argument("--timeout", type=float, default=IDENTITY_TIMEOUT_S, metavar="S",
                        help=f"wait at most S s for the Identity frame, each CommandAck and each state "
                             f"(default {IDENTITY_TIMEOUT_S})")
    parser.add_argument("--dbc", type=Path, default=DEFAULT_DBC_PATH, help="the host's DBC (default: %(default)s)")
    parser.epilog = (
        "The device's Identity is checked against the DBC's VERSION before anything moves.\n"
        "HostHeartbeat is sent at 10 Hz throughout (of host time, or of device time when the\n"
        "device runs faster than real time). Ctrl-C (or SIGTERM) stops the gimbal\n"
        "(STOP, then wait for IDLE) and keeps the log.\n\n"
        "examples:\n"
        "  rins-host run --interface socketcan --channel vcan0 --sequence OPT8 --duration 600 -o opt8.blf\n"
        "  rins-host run --interface remote --channel ws://127.0.0.1:54701/ \\\n"
        "      --sequence 'Az+ Dz- ' --rate 30 --dwell 2 --duration 60 -o flip.asc\n"
        "  rins-host run --bus-config bench.ini --sequence OPT16 -o opt16.log   (until Ctrl-C)\n\n"
        "buses:\n" + BUS_EXAMPLES
    )


def _check_values(args) -> None:
    for name, value, low_ok in (("--rate", args.rate, False), ("--dwell", args.dwell, True),
                                ("--duration", args.duration, False), ("--timeout", args.timeout, False)):
        if value is not None and not (value >= 0 if low_ok else value > 0):
            raise UsageError(f"{name} {value:g}: must be {'>= 0' if low_ok else '> 0'}")


def run(args) -> int:
    db = load_user_database(args.dbc)
    sequence_id, motions = resolve_sequence(args.sequence, db)   # before anything is opened or sent
    _check_values(args)
    log_suffix(args.output)
    bus = open_bus(args)
    try:
        recorder = LogRecorder(args.output)
    except BaseException:
        close_bus(bus)
        raise
    stats = TrafficStats(db)
    link = DeviceLink(bus, db, ack_timeout_s=args.timeout, taps=[recorder, stats])
    session = _Session(link, args, sequence_id, motions)
    failure = None
    try:
        with stop_on_signals():
            link.attach()
            session.drive()
    except CommandError as exc:
        failure = exc
    finally:
        link.close()
        recorder.stop()
        close_bus(bus)
    if session.started:
        session.print_summary(stats, recorder)
    if failure is not None:
        raise CommandError(f"{failure} (the log so far is kept in {args.output})", failure.exit_status)
    if session.faults:
        raise CommandError(f"the device reported {', '.join(session.faults)} during the run "
                           f"(log kept in {args.output})")
    return 130 if session.interrupted else 0


class _Session:
    """The steps of one run, and what the summary needs to know about them."""

    def __init__(self, link: DeviceLink, args, sequence_id: int, motions):
        self.link, self.args = link, args
        self.sequence_id, self.motions = sequence_id, motions
        self.notes: list[str] = []
        self.interrupted = False
        self.started = False        # START_SEQUENCE was accepted: the summary has something to say
        self.faults: list[str] = []
        self.start_device_s: float | None = None
        self.end_device_s: float | None = None
        self.start_wall = self.end_wall = time.monotonic()   # wall clock at start_device_s, end_device_s

    def say(self, line: str) -> None:
        print(line, flush=True)

    def drive(self) -> None:
        link, args = self.link, self.args
        identity = link.wait_identity(args.timeout)
        link.check_identity(identity)
        self.say(f"device: {identity.describe()}")
        link.start_heartbeat()
        self._bring_to_idle()
        if args.rate is not None:
            link.set_rate(args.rate)
        if args.dwell is not None:
            link.set_dwell(args.dwell)
        if self.motions is not None:
            link.upload([m.code for m in self.motions], self.motions[0].start)
            self.say(f"uploaded {len(self.motions)} steps: {format_sequence(self.motions)}")
        moving = False
        try:
            self._start()
            moving = self.started = True
            self.start_device_s, self.start_wall = link.clock.time_s, time.monotonic()
            name = link.sequence_name(self.sequence_id) if self.motions is None else "the uploaded sequence"
            self.say(f"running {name}"
                     + (f" for {args.duration:g} s of device time" if args.duration else " until Ctrl-C"))
            self._record()
        except KeyboardInterrupt:
            self.interrupted = True
            self.say("interrupted: stopping the gimbal")
        finally:
            self.end_device_s, self.end_wall = link.clock.time_s, time.monotonic()
            if moving or self.interrupted:
                self._stop()

    def _bring_to_idle(self) -> None:
        link = self.link
        status = link.wait_state(("IDLE", "RUNNING", "STOPPING", "HOMING", "FAULT"), self.args.timeout)
        state, ack = str(status["State"]), None
        if state == "FAULT":
            self.notes.append("the device was in FAULT at the start: sent CLEAR_FAULT")
            ack = link.host_command("CLEAR_FAULT")
        elif state == "RUNNING":
            self.notes.append("the device was RUNNING at the start: sent STOP")
            ack = link.host_command("STOP")
        link.wait_state(("IDLE",), self._stop_timeout_s(), after=ack)

    def _start(self) -> None:
        try:
            self.link.start_sequence(self.sequence_id)
        except CommandRejected as exc:
            if exc.ack.reason != "WRONG_START_ATTITUDE":
                raise
            self.notes.append("START_SEQUENCE refused at this attitude: sent HOME and started again")
            ack = self.link.host_command("HOME")
            self.link.wait_state(("IDLE",), self._stop_timeout_s(), after=ack)
            self.link.start_sequence(self.sequence_id)

    def _record(self) -> None:
        """Hold until --duration s of device time passed, a fault, or a stalled device."""
        link, args = self.link, self.args
        t0 = self.start_device_s
        last_counter, last_progress = link.clock.sample_counter, time.monotonic()
        while True:
            time.sleep(0.02)
            now_s = link.clock.time_s
            if t0 is None and now_s is not None:
                t0 = self.start_device_s = now_s
                self.start_wall = time.monotonic()
            if args.duration and now_s is not None and now_s - t0 >= args.duration:
                return
            if link.rx_error is not None:
                raise CommandError(f"the bus failed while receiving: {link.rx_error}")
            if link.timeline.state == "FAULT":
                self.faults = link.timeline.faults_seen() or ["FAULT"]
                return
            if link.clock.sample_counter != last_counter:
                last_counter, last_progress = link.clock.sample_counter, time.monotonic()
            elif time.monotonic() - last_progress > args.timeout:
                raise CommandError(f"no new IMU sample from the device for {args.timeout:.1f} s")

    def _stop_timeout_s(self) -> float:
        """One motion's time at the slowest rate known, plus the command timeout."""
        rate = self.args.rate or self.link.gimbal_rate_dps or SLOWEST_RATE_DPS
        return MOTION_DEG / rate + self.args.timeout

    def _stop(self) -> None:
        """STOP, then wait for IDLE (the device finishes the motion in progress)."""
        try:
            if self.link.timeline.state not in ("IDLE", "FAULT"):
                ack = self.link.host_command("STOP")
                self.link.wait_state(("IDLE",), self._stop_timeout_s(), after=ack)
        except KeyboardInterrupt:
            self.interrupted = True
            self.notes.append("interrupted again while stopping: the device may still be moving")
        except CommandError as exc:
            self.notes.append(f"could not stop the gimbal, it may still be moving: {exc}")
        self.faults = self.faults or self.link.timeline.faults_seen()

    def print_summary(self, stats: TrafficStats, recorder: LogRecorder) -> None:
        report = stats.report()
        timeline = self.link.timeline
        t0 = self.start_device_s or 0.0
        elapsed = None if self.end_device_s is None or self.start_device_s is None else self.end_device_s - t0
        print(f"log: {recorder.path} ({recorder.frames_written} frames)")
        if elapsed is not None:
            print(f"ran {elapsed:.3f} s of device time in {self.end_wall - self.start_wall:.3f} s of wall time")
        for note in self.notes:
            print(f"note: {note}")
        motions = timeline.motions()
        print(f"motions performed: {len(motions)} (times in s of device time from START_SEQUENCE)")
        if motions:
            print(f"  {'step':>4} {'motion':<6} {'start_s':>9} {'end_s':>9} {'dwell_s':>8}  state")
            for motion in motions:
                dwell = _dwell_after(timeline, motion)
                print(f"  {motion.step_index:>4} {motion.motion:<6} {_rel(motion.start_s, t0):>9} "
                      f"{_rel(motion.end_s, t0):>9} {_dur(dwell):>8}  {motion.state}")
        print("frames per message:")
        for line in report.format_table():
            print(f"  {line}")
        lost = sum(m.lost for m in report.messages)
        corrupt = sum(m.corrupt for m in report.messages)
        print(f"lost frames: {lost}, corrupt frames: {corrupt}; {report.format_unknown()}")
        if self.link.send_retries:
            print(f"sends retried after a bus error: {self.link.send_retries}")
        if self.link.heartbeat_error:
            print(f"note: heartbeats were lost: {self.link.heartbeat_error}")
        print(f"faults seen: {', '.join(timeline.faults_seen()) or 'none'}")
        final = timeline.state or "unknown"
        print(f"device state at the end: {final}")


def _dwell_after(timeline, motion):
    """The DWELL segment that starts where ``motion`` ended, if any."""
    return next((s for s in timeline.dwells() if s.start_wall_s == motion.end_wall_s), None)


def _rel(value_s: float | None, t0: float) -> str:
    return "-" if value_s is None else f"{value_s - t0:.3f}"


def _dur(segment) -> str:
    if segment is None or segment.duration_s is None:
        return "-"
    return f"{segment.duration_s:.3f}"

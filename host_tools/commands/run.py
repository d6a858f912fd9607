"""rins-host run: drive a device through a rotation sequence and record everything it sends."""

from __future__ import annotations

import argparse
from pathlib import Path

from host_tools.arguments import number
from host_tools.canbus.buses import BUS_EXAMPLES, add_bus_arguments, close_bus, open_bus
from host_tools.canbus.logs import LogRecorder, log_suffix
from host_tools.canbus.rotated import earlier_parts
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_user_database
from host_tools.device.link import IDENTITY_TIMEOUT_S, DeviceLink
from host_tools.device.session import DeviceSession
from host_tools.durations import duration_arg
from host_tools.error_config import DWELL_RANGE_S, GIMBAL_RATE_RANGE_DPS
from host_tools.exceptions import CommandError
from host_tools.outputs import OutputSet
from host_tools.sequences.motions import format_sequence, resolve_sequence
from host_tools.stop_signals import stop_on_signals
from host_tools.traffic.inspect import TrafficStats

NAME = "run"
HELP = "drive a device: check its identity, upload and start a sequence, record, stop, summarise"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument("--sequence", required=True, metavar="NAME_OR_STEPS",
                        help="a built-in sequence (OPT8, OPT16, FLIP_Z) or steps 'Az+ Dz+ Ax+ ...' "
                             "(closed and chained; uploaded before the start)")
    parser.add_argument("--rate", type=number(float, *GIMBAL_RATE_RANGE_DPS), metavar="DEG_S",
                        help="gimbal rate to set (SET_RATE), deg/s")
    parser.add_argument("--dwell", type=number(float, *DWELL_RANGE_S), metavar="S",
                        help="dwell after every motion to set (SET_DWELL), s")
    parser.add_argument("--duration", type=duration_arg("--duration"), metavar="D",
                        help="run for D of DEVICE time (90s, 10m, 1.5h, 3d; a bare number is seconds), "
                             "counted by the device's IMU sample counter (ImuSync), so it also holds for an "
                             "emulator running faster than real time; default: until Ctrl-C")
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="LOG",
                        help="log of every frame (.asc .blf .log .csv, .mf4 with the extra)")
    parser.add_argument("--timeout", type=duration_arg("--timeout"), default=IDENTITY_TIMEOUT_S, metavar="D",
                        help=f"wait at most D of WALL time for the Identity frame, each CommandAck and each "
                             f"state (a bare number is seconds; default {IDENTITY_TIMEOUT_S:g} s)")
    parser.add_argument("--dbc", type=Path, default=DEFAULT_DBC_PATH, help="the host's DBC (default: %(default)s)")
    parser.epilog = (
        "The device's Identity is checked against the DBC's VERSION before anything moves.\n"
        "HostHeartbeat is sent at 10 Hz of wall time throughout, whatever the device's speed\n"
        "(its watchdog times silence on the wall clock too). Ctrl-C (or SIGTERM) stops the gimbal\n"
        "(STOP, then wait for IDLE) and keeps the log.\n\n"
        "examples:\n"
        "  rins-host run --interface socketcan --channel vcan0 --sequence OPT8 --duration 600 -o opt8.blf\n"
        "  rins-host run --interface remote --channel ws://127.0.0.1:54701/ \\\n"
        "      --sequence 'Az+ Dz- ' --rate 30 --dwell 2 --duration 60 -o flip.asc\n"
        "  rins-host run --bus-config bench.ini --sequence OPT16 -o opt16.log   (until Ctrl-C)\n\n"
        "buses:\n" + BUS_EXAMPLES
    )


def run(args) -> int:
    db = load_user_database(args.dbc)
    sequence_id, motions = resolve_sequence(args.sequence, db)   # before anything is opened or sent
    log_suffix(args.output)
    outputs = OutputSet(inputs=[args.dbc])
    outputs.add(args.output, "-o", replaces=earlier_parts(args.output))   # a set's parts: not read with it
    try:
        return _run(args, db, sequence_id, motions, outputs)
    finally:
        outputs.discard()      # the log was committed at its first frame, or nothing is kept


def _run(args, db, sequence_id: int, motions, outputs: OutputSet) -> int:
    """The run itself: the log replaces an earlier one from the first frame received on
    (a bus with no device leaves an earlier log as it was)."""
    bus = open_bus(args)
    try:
        recorder = LogRecorder(outputs.temporary(args.output), name=args.output,
                               on_first_frame=lambda: outputs.commit_now(args.output))
    except BaseException:
        close_bus(bus)
        raise
    link = DeviceLink(bus, db, ack_timeout_s=args.timeout, taps=[recorder])
    stats = TrafficStats(db, observer=link.observer)
    link.taps.append(stats)
    session = DeviceSession(link, timeout_s=args.timeout, rate_dps=args.rate, dwell_s=args.dwell,
                            say=_say)
    failure = None
    try:
        with stop_on_signals():
            link.attach()
            _drive(session, args, sequence_id, motions)
    except CommandError as exc:
        failure = exc
    finally:
        link.close()
        recorder.stop()
        close_bus(bus)
    if recorder.write_error is not None and failure is None:
        error = recorder.write_error
        failure = CommandError(f"cannot write {args.output}: {error.strerror or error}; the log stopped there")
    if session.started:
        _print_summary(session, stats, recorder)
    if failure is not None:
        kept = (f"the log so far is kept in {args.output}" if recorder.frames_written
                else f"nothing was recorded; {args.output} is as it was")
        raise CommandError(f"{failure} ({kept})", failure.exit_status)
    if session.faults:
        raise CommandError(f"the device reported {', '.join(session.faults)} during the run "
                           f"(log kept in {args.output})")
    return 130 if session.interrupted else 0


def _say(line: str) -> None:
    print(line, flush=True)


def _drive(session: DeviceSession, args, sequence_id: int, motions) -> None:
    """prepare, upload, start, watch for --duration, stop (also on Ctrl-C once started)."""
    session.prepare()
    if motions is not None:
        session.upload([m.code for m in motions], motions[0].start)
        _say(f"uploaded {len(motions)} steps: {format_sequence(motions)}")
    try:
        session.start(sequence_id)
        name = session.link.sequence_name(sequence_id) if motions is None else "the uploaded sequence"
        _say(f"running {name}" + (f" for {args.duration:g} s of device time" if args.duration else " until Ctrl-C"))
        session.watch(duration_s=args.duration)
    except KeyboardInterrupt:
        session.interrupted = True
        _say("interrupted: stopping the gimbal")
    finally:
        session.end()
        if session.started or session.interrupted:
            session.stop()


def _print_summary(session: DeviceSession, stats: TrafficStats, recorder: LogRecorder) -> None:
    report = stats.report()
    timeline = session.link.timeline
    t0 = session.start_device_s or 0.0
    elapsed = None if session.end_device_s is None or session.start_device_s is None else session.end_device_s - t0
    print(f"log: {recorder.name} ({recorder.frames_written} frames)")
    if elapsed is not None:
        print(f"ran {elapsed:.3f} s of device time in {session.end_wall_s - session.start_wall_s:.3f} s of wall time")
    for note in session.notes:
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
    if session.link.send_retries:
        print(f"sends retried after a bus error: {session.link.send_retries}")
    if session.link.heartbeat_error:
        print(f"note: heartbeats were lost: {session.link.heartbeat_error}")
    print(f"faults seen: {', '.join(session.faults_raised()) or 'none'}")
    if session.faults_before():
        print(f"faults before this run (cleared at its start, not counted): {', '.join(session.faults_before())}")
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

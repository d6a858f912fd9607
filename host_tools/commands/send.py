"""rins-host send: one HostCommand with its counter and CRC, and the CommandAck that answers it."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

from host_tools.canbus.buses import BUS_EXAMPLES, add_bus_arguments, close_bus, open_bus
from host_tools.contract.dbc import DEFAULT_DBC_PATH, builtin_sequence_ids, load_user_database
from host_tools.device.link import IDENTITY_TIMEOUT_S, CommandRejected, DeviceLink, NoAnswer
from host_tools.durations import duration_arg, format_duration
from host_tools.exceptions import CommandError, UsageError
from host_tools.stop_signals import stop_on_signals

NAME = "send"
HELP = "send one command (HOME, STOP, CLEAR_FAULT, ...) with the right counter and CRC; print its CommandAck"

#: exit status when the device did not answer (no Identity, no CommandAck); 0 = ACCEPTED, 1 = REJECTED
NO_ANSWER_EXIT = 2
MOVING_COMMANDS = ("START_SEQUENCE", "HOME")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("device_command", metavar="COMMAND", type=str.upper,
                        help="a CommandCode of the DBC: START_SEQUENCE, STOP, HOME, CLEAR_FAULT, SET_RATE, "
                             "SET_DWELL, REQUEST_IDENTITY, RESET")
    parser.add_argument("argument", nargs="?", metavar="ARG",
                        help="START_SEQUENCE: OPT8, OPT16, FLIP_Z or UPLOADED (the sequence last uploaded); "
                             "SET_RATE: gimbal rate, deg/s; SET_DWELL: dwell, a duration (2, 500ms, 1.5s)")
    add_bus_arguments(parser)
    parser.add_argument("--timeout", type=duration_arg("--timeout"), default=IDENTITY_TIMEOUT_S, metavar="D",
                        help=f"wall time to wait for the device's Identity and for the CommandAck "
                             f"(default {IDENTITY_TIMEOUT_S:g} s)")
    parser.add_argument("--keep-alive", type=duration_arg("--keep-alive"), metavar="D",
                        help="after an accepted command, keep sending HostHeartbeat at 10 Hz for D of wall "
                             "time (Ctrl-C ends it): the device's watchdog faults a moving gimbal whose host "
                             "falls silent, so START_SEQUENCE and HOME need it (or another host) to keep going")
    parser.add_argument("--dbc", type=Path, default=DEFAULT_DBC_PATH, help="the host's DBC (default: %(default)s)")
    parser.epilog = (
        "The frame carries its own 4-bit Counter and its CRC-8 (the DBC's E2E rule); the\n"
        "device drops a first frame whose counter is out of step, so send first sends one\n"
        "REQUEST_IDENTITY (harmless) to bring it in step, waits for the device's Identity\n"
        "(and refuses a DBC version other than its own), sends COMMAND and waits for the\n"
        "one CommandAck naming its ID and counter.\n"
        "exit status: 0 ACCEPTED, 1 REJECTED (the reason is printed), 2 no answer (or a\n"
        "usage error).\n\n"
        "examples:\n"
        "  rins-host send HOME --interface socketcan --channel vcan0 --keep-alive 30s\n"
        "  rins-host send CLEAR_FAULT -i remote -c ws://127.0.0.1:54701/\n"
        "  rins-host send SET_RATE 45 --bus-config bench.ini\n"
        "  rins-host send START_SEQUENCE OPT8 --bus-config bench.ini:gimbal --keep-alive 10m\n\n"
        "buses:\n" + BUS_EXAMPLES
    )


def command_signals(db, command: str, argument: str | None) -> dict:
    """HostCommand's signals for ``command ARG`` (UsageError on a bad command or argument)."""
    message = db.get_message_by_name("HostCommand")
    codes = [str(name) for name in message.get_signal_by_name("CommandCode").choices.values()]
    if command not in codes:
        raise UsageError(f"unknown command {command!r}: one of {', '.join(codes)}")
    sequence_id, value = 0, 0
    if command == "START_SEQUENCE":
        if argument is None:
            raise UsageError("START_SEQUENCE needs a sequence: OPT8, OPT16, FLIP_Z or UPLOADED")
        ids = {"UPLOADED": 0, **builtin_sequence_ids(db)}
        if argument.upper() not in ids:
            raise UsageError(f"START_SEQUENCE {argument!r}: one of {', '.join(ids)}")
        sequence_id = ids[argument.upper()]
    elif command == "SET_RATE":
        value = _lsb_argument(message, command, argument, "deg/s", float_arg, 0.001)
    elif command == "SET_DWELL":
        value = _lsb_argument(message, command, argument, "s", duration_arg("SET_DWELL", allow_zero=True), 0.001)
    elif argument is not None:
        raise UsageError(f"{command} takes no argument (got {argument!r})")
    return {"CommandCode": command, "SequenceId": sequence_id, "Argument": value}


def float_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise UsageError(f"{text!r}: must be a finite number > 0")
    return value


def _lsb_argument(message, command: str, text: str | None, unit: str, parse, lsb: float) -> int:
    """The Argument (an integer count of ``lsb``) of SET_RATE / SET_DWELL (DBC comment of Argument)."""
    if text is None:
        raise UsageError(f"{command} needs a value in {unit}")
    try:
        value = parse(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"{command}: {exc}") from None
    raw = round(value / lsb)
    limit = (1 << message.get_signal_by_name("Argument").length) - 1
    if raw > limit:
        raise UsageError(f"{command} {text}: beyond the Argument's range ({limit * lsb:g} {unit})")
    return raw


def run(args) -> int:
    db = load_user_database(args.dbc)
    signals = command_signals(db, args.device_command, args.argument)   # before the bus is opened
    bus = open_bus(args)
    link = DeviceLink(bus, db, ack_timeout_s=args.timeout)
    try:
        with stop_on_signals():
            link.attach()
            return _exchange(link, args, signals)
    except NoAnswer as exc:
        raise CommandError(str(exc), NO_ANSWER_EXIT) from None
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        return 130
    finally:
        link.close()
        close_bus(bus)


def _exchange(link: DeviceLink, args, signals: dict) -> int:
    link.sync_counters("HostCommand")       # REQUEST_IDENTITY: a device in step answers with its Identity
    identity = link.wait_identity(args.timeout)
    link.check_identity(identity)
    what = args.device_command + (f" {args.argument}" if args.argument is not None else "")
    try:
        ack = link.command("HostCommand", signals, what)
    except CommandRejected as exc:
        print(_ack_line(exc.ack, what), flush=True)
        return 1
    print(_ack_line(ack, what), flush=True)
    if args.device_command == "REQUEST_IDENTITY":
        print(f"device: {identity.describe()}")
    if args.keep_alive:
        _keep_alive(link, args.keep_alive)
    elif args.device_command in MOVING_COMMANDS:
        print(f"note: no HostHeartbeat after this: the device's watchdog will fault the {args.device_command} "
              "once its timeout passes (use --keep-alive D, or `rins-host run`)", flush=True)
    return 0


def _ack_line(ack, what: str) -> str:
    result = "ACCEPTED" if ack.accepted else f"REJECTED ({ack.reason}" + (
        f" at step {ack.step})" if ack.step is not None else ")")
    return f"{what}: {result}; CommandAck for 0x{ack.acked_id:03X} counter {ack.acked_counter}"


def _keep_alive(link: DeviceLink, duration_s: float) -> None:
    """HostHeartbeat for ``duration_s`` of wall time; the device's state once a second."""
    print(f"keeping the device alive (HostHeartbeat 10 Hz) for {format_duration(duration_s)}; Ctrl-C ends it",
          flush=True)
    link.start_heartbeat()
    end = time.monotonic() + duration_s
    tick = threading.Event()
    last = None
    while (left := end - time.monotonic()) > 0:
        tick.wait(min(left, 1.0))
        state = link.timeline.state
        if state != last:
            print(f"device state: {state}", flush=True)
            last = state
    link.stop_heartbeat()

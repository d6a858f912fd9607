"""Open a python-can bus from the command line: the one place every command does it.

``add_bus_arguments(parser)`` adds ``--interface --channel --bitrate --fd --bus-config``;
``open_bus(args)`` turns them into a ``can.BusABC``. Explicit options win over the
file given by ``--bus-config`` (a python-can config file, section ``[default]``, see
python-can's "Configuration" page); without ``--bus-config`` python-can's own config
files and environment variables are ignored, so a command line means what it says.

A bad interface, channel or option is a ``CommandError`` with one line naming it
(python-can raises several exception types for that; they are all caught here).
"""

from __future__ import annotations

import argparse
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

import can

from host_tools.arguments import number
from host_tools.exceptions import CommandError, UsageError

#: Bit rates a CAN controller runs at, bit/s: nominal (ISO 11898-1 up to 1 Mbit/s) and
#: the CAN FD data phase (transceivers go to 8-12 Mbit/s).
BITRATE_RANGE_BPS = (1_000, 1_000_000)
DATA_BITRATE_RANGE_BPS = (1_000, 16_000_000)

BUS_EXAMPLES = (
    "  --interface virtual --channel bench        in-process (tests, with the emulator as a thread)\n"
    "  --interface socketcan --channel vcan0      Linux SocketCAN (vcan or a real adapter)\n"
    "  --interface remote --channel ws://127.0.0.1:54701/   python-can-remote server\n"
    "  --bus-config bench.ini                     python-can config file ([default] section)\n"
)


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the bus options shared by every command that talks to a bus."""
    group = parser.add_argument_group("bus")
    group.add_argument("--interface", help="python-can interface: virtual, socketcan, remote, pcan, ...")
    group.add_argument("--channel", help="the interface's channel: vcan0, ws://127.0.0.1:PORT/, a virtual name")
    group.add_argument("--bitrate", type=number(int, *BITRATE_RANGE_BPS), help="nominal bit rate in bit/s (interfaces that set it)")
    group.add_argument("--data-bitrate", type=number(int, *DATA_BITRATE_RANGE_BPS),
                       help="CAN FD data-phase bit rate in bit/s (with --fd)")
    group.add_argument("--fd", action="store_true", help="open the bus in CAN FD mode")
    group.add_argument("--bus-config", metavar="FILE", type=Path,
                       help="python-can config file; its [default] section fills what the options leave out")


def bus_requested(args: argparse.Namespace) -> bool:
    """True when the command line names a bus (an interface or a bus config file)."""
    return bool(args.interface or args.bus_config)


def bus_config_from_args(args: argparse.Namespace) -> dict:
    """The keyword arguments for ``can.Bus`` from the parsed options (raises ``UsageError``)."""
    given: dict = {}
    if args.interface:
        given["interface"] = args.interface
    if args.channel:
        given["channel"] = args.channel
    if args.bitrate:
        given["bitrate"] = args.bitrate
    if args.fd:
        given["fd"] = True
    if args.data_bitrate:
        given["data_bitrate"] = args.data_bitrate
    if args.bus_config is not None:
        if not args.bus_config.is_file():
            raise UsageError(f"bus config file {args.bus_config} does not exist")
        try:
            config = dict(can.util.load_config(path=str(args.bus_config), config=given))
        except (ValueError, TypeError, can.CanInterfaceNotImplementedError) as exc:
            raise UsageError(f"bus config file {args.bus_config}: {exc}") from None
    else:
        config = given
    if not config.get("interface"):
        raise UsageError("no bus given: use --interface IFACE --channel CH (or --bus-config FILE)")
    if config.get("channel") is None:
        raise UsageError(f"no channel given for interface {config['interface']!r}: use --channel CH")
    return config


def open_bus(args: argparse.Namespace) -> can.BusABC:
    """Open the bus the options name; a failure is one ``CommandError`` line."""
    config = bus_config_from_args(args)
    interface = config.pop("interface")
    channel = config.pop("channel")
    what = f"{interface} bus on channel {channel!r}"
    if interface not in can.VALID_INTERFACES:
        raise UsageError(
            f"unknown interface {interface!r} (python-can knows: {', '.join(sorted(can.VALID_INTERFACES))})"
        )
    try:
        return can.Bus(interface=interface, channel=channel, ignore_config=True, **config)
    except Exception as exc:  # noqa: BLE001 - interface plugins raise their own types (can_remote: RemoteError, OSError)
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CommandError(f"cannot open the {what}: {reason}") from None


def close_bus(bus: can.BusABC) -> str | None:
    """Shut the bus down; return why that failed (one line), None when it did not.

    A bus whose peer went away (a python-can-remote server that stopped, an unplugged
    adapter) can fail even here; nothing is left to save, so this never raises.
    """
    try:
        bus.shutdown()
    except Exception as exc:  # noqa: BLE001 - each interface fails in its own way
        can.BusABC.shutdown(bus)   # mark it shut down, so its __del__ does not try (and fail) again
        return f"{type(exc).__name__}: {exc}"
    return None


@contextmanager
def stop_on_signals():
    """Within the block, SIGINT (Ctrl-C) and SIGTERM both raise KeyboardInterrupt.

    So a command holding a bus open (run, record, live inspect) stops the same clean
    way whether the user presses Ctrl-C or a supervisor sends SIGTERM; SIGINT is
    installed explicitly because a job a non-interactive shell starts in the
    background inherits SIGINT ignored. Only the main thread can install handlers;
    elsewhere the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, raise_interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

"""Open a python-can bus from the command line: the one place every command does it.

The options are python-can's own, from ``can.cli.add_bus_arguments`` (what ``can.logger``,
``can.player`` and ``can.viewer`` take, with the same names and meanings):
``-c/--channel``, ``-i/--interface``, ``-b/--bitrate``, ``--fd``, ``--data-bitrate``,
``--timing``, ``--filter`` and ``--bus-kwargs``; this module adds

- ``--bus-config FILE[:SECTION]``: a python-can config file (``can.util.load_file_config``);
  ``[default]`` is read, then ``[SECTION]`` over it;
- ``--bus-env``: python-can's environment variables ``CAN_INTERFACE``, ``CAN_CHANNEL``,
  ``CAN_BITRATE`` and ``CAN_CONFIG`` (a JSON object of further keyword arguments,
  ``can.util.load_environment_config``); opt-in, also by ``RINS_BUS_ENV=1`` in the
  environment (a bench shell exports it once).

What wins: the command line, then the file, then the environment. Nothing else is read:
python-can's own config files (``~/can.ini``, ...) and an environment not opted in are
ignored (``can.Bus(..., ignore_config=True)``), so a command line means what it says.

``open_bus(args)`` returns the ``can.BusABC``; a bad interface, channel or option is one
line (``UsageError`` before anything is opened, ``CommandError`` when opening fails).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
from pathlib import Path

import can
import can.cli

from host_tools.arguments import number
from host_tools.exceptions import CommandError, UsageError

ENV_OPT_IN = "RINS_BUS_ENV"        # =1: every command reads python-can's CAN_* variables, as with --bus-env
BUS_OPTIONS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing", "can_filters")
#: Bit rates a CAN controller runs at, bit/s: nominal (ISO 11898-1 up to 1 Mbit/s) and
#: the CAN FD data phase (transceivers go to 8-12 Mbit/s).
BITRATE_RANGE_BPS = (1_000, 1_000_000)
DATA_BITRATE_RANGE_BPS = (1_000, 16_000_000)

BUS_EXAMPLES = (
    "  -i virtual -c bench                        in-process (tests, with the emulator as a thread)\n"
    "  -i socketcan -c vcan0 [--fd]               Linux SocketCAN (vcan or a real adapter)\n"
    "  -i remote -c ws://127.0.0.1:54701/         python-can-remote server\n"
    "  -i pcan -c PCAN_USBBUS1 -b 500000 --bus-kwargs auto_reset=True   an adapter, with its own options\n"
    "  --bus-config bench.ini[:gimbal]            python-can config file ([default], then [gimbal])\n"
    "  --bus-env   (or RINS_BUS_ENV=1)            CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE, CAN_CONFIG\n"
)


class _Quiet:
    """Mixin for can.cli's --filter and --timing actions, which print what they parsed to stdout."""

    def __call__(self, *args, **kwargs):
        with contextlib.redirect_stdout(io.StringIO()):
            super().__call__(*args, **kwargs)


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add python-can's bus options (``can.cli.add_bus_arguments``) and --bus-config, --bus-env."""
    can.cli.add_bus_arguments(parser, filter_arg=True)
    group = next(g for g in parser._action_groups if g.title == "bus arguments")
    ranges = {"bitrate": BITRATE_RANGE_BPS, "data_bitrate": DATA_BITRATE_RANGE_BPS}
    for action in group._group_actions:
        if action.dest in ("can_filters", "timing"):
            action.__class__ = type(f"Quiet{type(action).__name__}", (_Quiet, type(action)), {})
        if action.dest in ranges:          # python-can's int, within what a controller runs at
            action.type = number(int, *ranges[action.dest])
    group.add_argument("--bus-config", metavar="FILE[:SECTION]", type=str,
                       help="python-can config file: [default], then [SECTION] over it, fill what the "
                            "command line leaves out")
    group.add_argument("--bus-env", action="store_true",
                       help=f"read python-can's CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE, CAN_CONFIG for what "
                            f"the command line and --bus-config leave out (also {ENV_OPT_IN}=1)")


def _env_opted_in(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "bus_env", False)) or os.environ.get(ENV_OPT_IN, "") not in ("", "0")


def bus_requested(args: argparse.Namespace) -> bool:
    """True when the command line names a bus (a bus option, a bus config file, or --bus-env)."""
    return any(name in args for name in ("interface", "channel")) or bool(
        getattr(args, "bus_config", None) or getattr(args, "bus_env", False))


def bus_from_environment(args: argparse.Namespace) -> bool:
    """True when the environment is opted in (--bus-env, RINS_BUS_ENV=1) and names an interface."""
    return _env_opted_in(args) and bool(can.util.load_environment_config().get("interface"))


def live_bus_wanted(args: argparse.Namespace, source: str | None, what: str) -> bool:
    """For a command that reads a bus or a ``source`` (a log): True for the bus. Either one must
    be given, not both (UsageError naming ``what``); an opted-in environment counts only alone."""
    live = bus_requested(args) or (source is None and bus_from_environment(args))
    if live == (source is not None):
        raise UsageError(f"give either {what} or a bus (-i IFACE -c CH), not both" if live
                         else f"give {what}, or a bus (-i IFACE -c CH)")
    return live


def _file_settings(spec: str) -> dict:
    """{option: value} of ``FILE[:SECTION]`` ([default], then [SECTION] over it)."""
    path, section = spec, None
    if not Path(spec).is_file() and ":" in spec:
        path, section = spec.rsplit(":", 1)
    if not Path(path).is_file():
        raise UsageError(f"--bus-config {spec}: no such file {path}")
    try:
        settings = can.util.load_file_config(path)
        if section:
            found = can.util.load_file_config(path, section)
            if not found:
                raise UsageError(f"--bus-config {spec}: {path} has no (or an empty) [{section}] section")
            settings.update(found)
    except (ValueError, OSError) as exc:   # configparser's errors are ValueErrors
        raise UsageError(f"--bus-config {spec}: {str(exc).splitlines()[0]}") from None
    return settings


def _environment_settings() -> dict:
    try:
        return can.util.load_environment_config()
    except ValueError as exc:              # CAN_CONFIG is not JSON
        raise UsageError(f"CAN_CONFIG: not a JSON object ({exc})") from None


def bus_settings(args: argparse.Namespace) -> dict:
    """The bus's keyword arguments for ``can.Bus``: command line > --bus-config > environment."""
    given = {name: getattr(args, name) for name in BUS_OPTIONS if name in args}
    given.update(getattr(args, "bus_kwargs", {}) or {})
    sources = [given]
    if getattr(args, "bus_config", None):
        sources.append(_file_settings(args.bus_config))
    if _env_opted_in(args):
        sources.append(_environment_settings())
    settings: dict = {}
    for source in sources:
        for key, value in source.items():
            if key not in settings:
                settings[key] = can.util.cast_from_string(value) if isinstance(value, str) else value
    if "fd" in settings:
        settings["fd"] = settings["fd"] not in (0, False, "0", "false", "False")
    return settings


def bus_bitrates(args: argparse.Namespace) -> tuple[float | None, float | None]:
    """(bitrate, data bitrate) the options name, bit/s, from any source; None where none does."""
    settings = bus_settings(args)
    return settings.get("bitrate"), settings.get("data_bitrate")


def bus_name(args: argparse.Namespace) -> str:
    """``interface channel`` of the bus the options name, for messages."""
    settings = bus_settings(args)
    return " ".join(str(settings[k]) for k in ("interface", "channel") if settings.get(k) is not None)


def open_bus(args: argparse.Namespace) -> can.BusABC:
    """Open the bus the options name; a failure is one line (``UsageError`` or ``CommandError``)."""
    config = bus_settings(args)
    interface, channel = config.pop("interface", None), config.pop("channel", None)
    if not interface:
        raise UsageError("no bus given: use -i/--interface IFACE -c/--channel CH (or --bus-config FILE, --bus-env)")
    if interface not in can.VALID_INTERFACES:
        raise UsageError(
            f"unknown interface {interface!r} (python-can knows: {', '.join(sorted(can.VALID_INTERFACES))})"
        )
    if channel is None:
        raise UsageError(f"no channel given for interface {interface!r}: use -c/--channel CH")
    try:
        return can.Bus(interface=interface, channel=channel, ignore_config=True, **config)
    except Exception as exc:  # noqa: BLE001 - interface plugins raise their own types (can_remote: RemoteError, OSError)
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CommandError(f"cannot open the {interface} bus on channel {channel!r}: {reason}") from None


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

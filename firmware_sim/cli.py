"""``rins-fw``: run the emulated gimbal controller on a python-can bus until SIGINT/SIGTERM.

Bad arguments, config or DBC: one line on stderr, exit 2. A bus that cannot be opened:
one line, exit 1. A clean stop (signal): bus shut down, exit 0.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import signal
import sys
import threading

from . import without_mf4  # noqa: F401 - first: python-can without asammdf and pandas

# isort: split
import can
import can.cli

from . import FIRMWARE_VERSION
from .config import ConfigError, load_statistical_config
from .node import FirmwareNode
from .protocol import DEFAULT_DBC_PATH, load_database
from .protocol.dbc import contract_problem

ENV_OPT_IN = "RINS_BUS_ENV"     # =1: read python-can's CAN_* environment variables, as with --bus-env

EPILOG = """\
examples:
  rins-fw --interface socketcan --channel vcan0 --fd
  rins-fw -i pcan -c PCAN_USBBUS1 -b 500000 --bus-kwargs auto_reset=True
  rins-fw --interface remote --channel ws://127.0.0.1:54701/ --speed max --seed 3
  rins-fw --bus-config bench.ini:gimbal --config config/navgrade.toml --speed 10
  rins-fw --interface virtual --channel rins --config config/errorfree.toml

--speed: 1 = real time (default), k = k times real time, max = as fast as the bus
accepts. The watchdog ([watchdog] heartbeat_timeout_s) counts the host's silence on
the simulation clock AND the wall clock, as heartbeats reach its bus: a host whose
heartbeats reach the bus at 10 Hz of wall time is never faulted at any speed; one that
stops is faulted after the timeout of wall time (of simulation time when slower than
real time). docs/firmware.md, "Watchdog", says what delays a heartbeat on its way.
Bus options: python-can's own (can.cli, as can.logger and can.player take them);
what wins: the command line, then --bus-config FILE[:SECTION], then the CAN_*
environment variables when opted in (--bus-env or RINS_BUS_ENV=1); nothing else.
"""


class _OneLineParser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump) and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


class UsageError(Exception):
    """A user's mistake in the arguments or files: exit 2."""


def _speed(text: str) -> float | None:
    if text == "max":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0 or 'max', got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a number > 0 or 'max', got {text!r}")
    return value


def _integer(minimum: int, what: str):
    """argparse type: an integer >= ``minimum``, else a one-line error naming ``what``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value
    return parse


_seed = _integer(0, "a non-negative integer")


def build_parser() -> argparse.ArgumentParser:
    p = _OneLineParser(prog="rins-fw", epilog=EPILOG,
                       description="Run the emulated RINS gimbal controller on a python-can bus until SIGINT/SIGTERM.",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    can.cli.add_bus_arguments(p, filter_arg=True)     # python-can's own bus options (as can.logger's)
    bus = next(g for g in p._action_groups if g.title == "bus arguments")
    bus.add_argument("--bus-config", metavar="FILE[:SECTION]",
                     help="python-can config file: [default], then [SECTION] over it, for what the "
                          "options leave out")
    bus.add_argument("--bus-env", action="store_true",
                     help=f"read CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE, CAN_CONFIG for what the options "
                          f"and --bus-config leave out (also {ENV_OPT_IN}=1)")
    p.add_argument("--config", metavar="FILE", help="emulator TOML config (docs/config.md)")
    p.add_argument("--speed", type=_speed, default=1.0, metavar="FACTOR|max", help="simulation speed (default 1)")
    p.add_argument("--seed", type=_seed, default=0,
                   help="seed of the random sensor errors: the noise, and the draw of errors given "
                        "as distributions, NAME_sigma / NAME_uniform (default 0)")
    p.add_argument("--dbc", metavar="PATH", default=str(DEFAULT_DBC_PATH), help="the DBC contract")
    p.add_argument("--truth-out", metavar="FILE.npz",
                   help="on stop, write the true trajectory (the host's `nav --truth` format) to FILE.npz")
    p.add_argument("--truth-interval", type=float, default=1.0, metavar="S",
                   help="row spacing of --truth-out, s, a whole number of IMU samples (default 1)")
    p.add_argument("--version", action="version", version="rins-fw " + ".".join(map(str, FIRMWARE_VERSION)))
    return p


def bus_kwargs(args: argparse.Namespace, fd: bool) -> dict:
    """python-can keyword arguments: the command line, then --bus-config FILE[:SECTION], then
    (opted in by --bus-env or RINS_BUS_ENV=1) python-can's CAN_* environment variables;
    nothing else (``can.Bus(..., ignore_config=True)``). No interface anywhere: virtual."""
    given = {k: getattr(args, k) for k in ("interface", "channel", "bitrate", "data_bitrate", "timing",
                                           "can_filters") if k in args}
    given.update(getattr(args, "bus_kwargs", {}) or {})
    if fd:
        given["fd"] = True
    sources = [given]
    if args.bus_config is not None:
        path, section = args.bus_config, None
        if not os.path.isfile(path) and ":" in path:
            path, section = path.rsplit(":", 1)
        if not os.path.isfile(path):
            raise UsageError(f"--bus-config {args.bus_config}: no such file")
        try:
            sources.append({**can.util.load_file_config(path),
                            **(can.util.load_file_config(path, section) if section else {})})
        except ValueError as exc:
            raise UsageError(f"--bus-config {args.bus_config}: {str(exc).splitlines()[0]}") from None
        if not any("interface" in source for source in sources):
            raise UsageError(f"--bus-config {args.bus_config}: no interface (give one there or with --interface)")
    if args.bus_env or os.environ.get(ENV_OPT_IN, "") not in ("", "0"):
        try:
            sources.append(can.util.load_environment_config())
        except ValueError as exc:
            raise UsageError(f"CAN_CONFIG: not a JSON object ({exc})") from None
    config: dict = {}
    for source in sources:
        for key, value in source.items():
            config.setdefault(key, can.util.cast_from_string(value) if isinstance(value, str) else value)
    config.setdefault("interface", "virtual")
    if config["interface"] not in can.VALID_INTERFACES:
        raise UsageError(f"unknown interface {config['interface']!r}")
    return config


def main(argv: list[str] | None = None) -> int:
    stop = threading.Event()

    def on_signal(signum, frame):  # noqa: ARG001 - signal handler signature
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _run(build_parser().parse_args(argv), stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run(args: argparse.Namespace, stop: threading.Event) -> int:
    try:
        statistical = load_statistical_config(args.config)
        config = statistical.draw(args.seed)   # errors given as distributions: one realisation
        fd = getattr(args, "fd", False) or config.imu.format == "fd"
        try:
            db = load_database(args.dbc)
        except Exception as exc:  # cantools raises many kinds for a bad file
            raise UsageError(f"--dbc {args.dbc}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        problem = contract_problem(db)
        if problem:
            raise UsageError(f"--dbc {args.dbc}: not the RINS gimbal contract: {problem}")
        kwargs = bus_kwargs(args, fd)
        if args.truth_out is not None:
            check_truth_out(args.truth_out, args.truth_interval, config.imu.rate_hz)
    except (ConfigError, UsageError) as exc:
        print(f"rins-fw: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus = can.Bus(**kwargs)
    except can.CanInterfaceNotImplementedError as exc:
        print(f"rins-fw: error: cannot open the bus ({kwargs.get('interface')}): {exc}", file=sys.stderr)
        return 2
    except (can.CanError, OSError, ValueError, TypeError, ImportError) as exc:
        print(f"rins-fw: error: cannot open the bus {kwargs}: {exc}", file=sys.stderr)
        return 1
    try:
        node = FirmwareNode(bus, config, fd=fd, speed=args.speed, seed=args.seed, dbc_path=args.dbc,
                            truth_interval_s=None if args.truth_out is None else args.truth_interval)
        gc.freeze()          # the imports' objects are permanent: no full collection walks them mid-run
        speed = "max" if args.speed is None else f"{args.speed:g}x"
        print(f"rins-fw {'.'.join(map(str, FIRMWARE_VERSION))}: {kwargs.get('interface')} "
              f"channel {kwargs.get('channel')}, IMU {'fd' if fd else 'classic'} {config.imu.rate_hz} Hz, "
              f"speed {speed}, seed {args.seed}, DBC {node.db.version} ({args.dbc})"
              + (f", {len(statistical.distributions)} error keys drawn from their distributions"
                 if statistical.distributions else "") + "; SIGINT/SIGTERM stops",
              file=sys.stderr, flush=True)
        try:
            node.run(stop)
        except (can.CanError, OSError, EOFError, ConnectionError) as exc:
            failure = exc       # the bus (or a python-can-remote server) went away under the node
        except Exception as exc:  # noqa: BLE001 - a bus library's own error type (can_remote's WebsocketClosed)
            if not type(exc).__module__.startswith(("can", "can_remote")):
                raise
            failure = exc
        else:
            failure = None
    finally:
        _shutdown_quietly(bus)
    if failure is not None:
        text = str(failure).splitlines()[0] if str(failure) else ""
        print(f"rins-fw: error: the bus failed ({type(failure).__name__}{': ' + text if text else ''}); "
              f"stopped at sim time {node.stats.sim_time_s:.3f} s", file=sys.stderr)
        return 1
    print(f"rins-fw: stopped at sim time {node.stats.sim_time_s:.3f} s", file=sys.stderr)
    if node.truth is not None:
        try:
            node.truth.write(args.truth_out)
        except OSError as exc:
            print(f"rins-fw: error: --truth-out {args.truth_out}: {exc.strerror or exc}", file=sys.stderr)
            return 1
        print(f"rins-fw: wrote the truth to {args.truth_out}", file=sys.stderr)
    return 0


def _shutdown_quietly(bus: can.BusABC) -> None:
    """Shut the bus down; a bus already gone (its server closed the connection) has nothing to close."""
    try:
        bus.shutdown()
        return
    except (can.CanError, OSError, EOFError, ConnectionError):
        pass
    except Exception as exc:  # noqa: BLE001 - a bus library's own error type, as above
        if not type(exc).__module__.startswith(("can", "can_remote")):
            raise
    can.BusABC.shutdown(bus)   # marks it shut down, so its __del__ does not try (and fail) again


def check_truth_out(path: str, interval_s: float, rate_hz: int) -> None:
    """--truth-out must be a .npz in an existing directory; the interval a whole number of samples."""
    if not path.endswith(".npz"):
        raise UsageError(f"--truth-out {path}: must end in .npz")
    if not os.path.isdir(os.path.dirname(path) or "."):
        raise UsageError(f"--truth-out {path}: no such directory")
    every = interval_s * rate_hz
    if not (math.isfinite(every) and interval_s > 0 and round(every) >= 1 and abs(every - round(every)) < 1e-9):
        raise UsageError(f"--truth-interval {interval_s:g}: must be a whole number of IMU samples (1/{rate_hz} s)")

if __name__ == "__main__":
    sys.exit(main())

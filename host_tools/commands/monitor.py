"""rins-host monitor: a live, refreshing view of a device's CAN stream (a bus, or a replayed log)."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np

from host_tools.arguments import number
from host_tools.canbus.blocks import open_log
from host_tools.canbus.buses import (
    BUS_EXAMPLES,
    add_bus_arguments,
    bus_bitrates,
    bus_name,
    close_bus,
    live_bus_wanted,
    open_bus,
)
from host_tools.canbus.frames import LogReadError
from host_tools.commands.inspect import reading_problem
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_user_database
from host_tools.device.observer import FAULT_SIGNALS
from host_tools.durations import duration_arg
from host_tools.error_config import load_error_config
from host_tools.exceptions import CommandError
from host_tools.stop_signals import on_stop_signals, stop_on_signals
from host_tools.traffic.busload import BUDGET_FRACTION, DEFAULT_BITRATE, DEFAULT_DATA_BITRATE
from host_tools.traffic.inspect import format_report
from host_tools.traffic.monitor import DEFAULT_WINDOW_S, RATE_TOLERANCE, LiveMonitor, Snapshot

NAME = "monitor"
HELP = "live view of a device: rates against the DBC, errors, bus load, state, gimbal, IMU mean rates"

TERMINAL_REFRESH_S = 0.25      # 4 Hz on a terminal
LINE_INTERVAL_S = 1.0          # one summary line per second otherwise
REPLAY_BLOCK_S = 0.002         # a replay sleeps only when the next frame is due this much later
REPLAY_MAX_WAIT_S = 0.5        # ... in waits of at most this (a frame due in a year: no overflow)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument("--replay", type=Path, metavar="LOG",
                        help="replay a log (any format decode reads) instead of listening to a bus")
    parser.add_argument("--speed", type=_speed, default=1.0, metavar="X|max",
                        help="with --replay: X times the log's own pace (default 1), or max")
    parser.add_argument("--duration", type=duration_arg("--duration"), metavar="D",
                        help="stop after D of WALL time (90s, 10m, 1.5h; default: until Ctrl-C, "
                             "or the end of the replayed log)")
    parser.add_argument("--interval", type=duration_arg("--interval"), metavar="D",
                        help=f"refresh interval, wall time (default {TERMINAL_REFRESH_S:g} s on a terminal, "
                             f"{LINE_INTERVAL_S:g} s per summary line otherwise)")
    parser.add_argument("--window", type=duration_arg("--window"), default=DEFAULT_WINDOW_S, metavar="D",
                        help=f"IMU mean rates over the last D of DEVICE time (default {DEFAULT_WINDOW_S:g} s)")
    parser.add_argument("--errors", metavar="TOML",
                        help="the emulator's config (docs/config.md): its [site] (latitude, vehicle attitude) "
                             "places the earth rate and gravity removed from the IMU rates (default: "
                             "latitude 37 deg, level, pointing north)")
    parser.add_argument("--plain", action="store_true",
                        help="summary lines even on a terminal (what a pipe or a file gets)")
    parser.add_argument("--dbc", type=Path, default=DEFAULT_DBC_PATH, help="the DBC (default: %(default)s)")
    parser.epilog = (
        "On a terminal: a view refreshed at 4 Hz (rich). Per message: frames, rate on the\n"
        "receiving clock, rate per second of device time (the device's sample counter) against\n"
        "the DBC's cycle rate, CRC / length / counter errors, lost frames and gaps (in all);\n"
        "bus load per device second against the DBC budget; DeviceStatus, GimbalStatus, the\n"
        "encoder angles; the IMU's mean rates over --window: gyro in deg/h after removing the\n"
        "earth rate and the gimbal rate, accelerometer in micro-g after removing gravity.\n"
        f"Red: out of budget (a cyclic message more than {RATE_TOLERANCE:.0%} off its DBC rate,\n"
        "new errors, load over budget, FAULT, a fault bit, IMU saturation).\n"
        "Without a terminal: one summary line per interval. Ctrl-C (or SIGTERM) at any moment\n"
        "ends it and prints the final report, the same as `rins-host inspect`'s.\n\n"
        "examples:\n"
        "  rins-host monitor --interface socketcan --channel vcan0\n"
        "  rins-host monitor -i remote -c ws://127.0.0.1:54701/ --window 10s\n"
        "  rins-host monitor --replay run.blf --speed 10\n\n"
        "buses:\n" + BUS_EXAMPLES
    )


def _speed(text: str) -> float | None:
    """--speed: 'max' (None) or a finite number > 0 (the arguments layer's check)."""
    return None if text == "max" else number(float, 0, low_open=True)(text)


def run(args) -> int:
    live_bus_wanted(args, args.replay, "--replay LOG")
    db = load_user_database(args.dbc)
    site = load_error_config(args.errors).site if args.errors else None
    reader = open_log(args.replay) if args.replay is not None else None   # UsageError: one line
    bitrate, data_bitrate = bus_bitrates(args)
    monitor = LiveMonitor(db, bitrate=bitrate or DEFAULT_BITRATE, data_bitrate=data_bitrate or DEFAULT_DATA_BITRATE,
                          window_s=args.window, site=site)
    terminal = sys.stdout.isatty() and not args.plain
    interval = args.interval or (TERMINAL_REFRESH_S if terminal else LINE_INTERVAL_S)
    source = str(args.replay) if args.replay else f"live on {bus_name(args)}"
    ended, stopped = "interrupted", None
    bus = notifier = None
    replay_done = threading.Event()      # also set by Ctrl-C, to end the view at once
    replay_stop = threading.Event()
    interrupted = threading.Event()
    replayer = None
    try:
        with stop_on_signals():          # from here on, Ctrl-C or SIGTERM ends with the report
            try:
                if args.replay is not None:
                    replayer = _Replay(reader, monitor, args.speed, replay_stop, replay_done)
                    replayer.start()
                else:
                    bus = open_bus(args)
                    notifier = can.Notifier(bus, [monitor], timeout=0.05)
                view = _TerminalView(source, args.replay is not None) if terminal else _LineView()
                with _end_on_signals(interrupted, replay_done):
                    ended = view.show(monitor, interval, args.duration, replay_done)
                if interrupted.is_set():
                    ended = "interrupted"
            except KeyboardInterrupt:
                ended = "interrupted"
    finally:
        replay_stop.set()
        if replayer is not None:
            replayer.join(timeout=5.0)
            stopped = replayer.failure
        if notifier is not None:
            notifier.stop(timeout=2.0)
        if bus is not None:
            close_bus(bus)
    for line in format_report(monitor.report(), source):
        print(line)
    if replayer is not None and replayer.error is not None:
        raise replayer.error
    if stopped:
        raise CommandError(f"{args.replay}: the log is damaged, figures above cover the frames read: {stopped}")
    if monitor.error is not None:
        raise CommandError(f"the bus failed while monitoring: {monitor.error}")
    return 130 if ended == "interrupted" else 0


def _end_on_signals(interrupted: threading.Event, wake: threading.Event):
    """Within the view, SIGINT and SIGTERM set ``interrupted`` and ``wake`` instead of raising
    KeyboardInterrupt: raised in the middle of a snapshot, it left a chunk of frames half
    counted, and the report showed lost frames and a counter error that never happened."""

    def end(signum, frame):
        interrupted.set()
        wake.set()

    return on_stop_signals(end)


class _Replay(threading.Thread):
    """Feed a log's blocks (``reader``, from ``open_log``) to the monitor at ``speed`` times the
    log's own pace (None: as fast as it reads): each frame when it is due on the log's clock
    from the first frame, those due within REPLAY_BLOCK_S of now together. ``failure``: what
    stopped the log or was skipped in it (``reading_problem``; None when the replay was
    stopped first), ``error``: the exception that ended reading otherwise."""

    def __init__(self, reader, monitor: LiveMonitor, speed: float | None, stop: threading.Event,
                 done: threading.Event):
        super().__init__(name="rins-monitor-replay", daemon=True)
        self.reader, self.monitor, self.speed, self.stop, self.done = reader, monitor, speed, stop, done
        self.failure: str | None = None
        self.error: Exception | None = None
        self._wall0 = self._log0 = None

    def run(self) -> None:
        try:
            for block in self.reader:
                if self.stop.is_set() or not self._feed(block):
                    return
            self.failure = reading_problem(self.reader, None)
        except LogReadError as exc:
            self.failure = reading_problem(self.reader, str(exc))
        except Exception as exc:     # raised again by the main thread (a thread's own would be lost)
            self.error = exc
        finally:
            self.done.set()

    def _feed(self, block) -> bool:
        """Hand ``block`` to the monitor, paced; False when stopped meanwhile."""
        if self.speed is None or not len(block):
            self.monitor.add_block(block)
            return True
        if self._wall0 is None:
            self._wall0, self._log0 = time.monotonic(), float(block.timestamp_s[0])
        with np.errstate(over="ignore", invalid="ignore"):   # a tiny speed: due at infinity
            due = self._wall0 + (block.timestamp_s - self._log0) / self.speed   # monotonic s
        start = 0
        while start < len(block):
            while (ahead := due[start] - time.monotonic()) > REPLAY_BLOCK_S:   # NaN: due now
                if self.stop.wait(min(ahead, REPLAY_MAX_WAIT_S)):
                    return False
            later = np.flatnonzero(due[start + 1:] - time.monotonic() > REPLAY_BLOCK_S)
            end = start + 1 + int(later[0]) if later.size else len(block)
            self.monitor.add_block(block.take(slice(start, end)))
            start = end
            if self.stop.is_set():
                return False
        return True


def _wait_interval(interval: float, end: float | None, done: threading.Event) -> bool:
    """Wait one interval; False when the duration is over or the replay has ended."""
    wait = interval if end is None else max(0.0, min(interval, end - time.monotonic()))
    if done.wait(wait):
        return False
    return end is None or time.monotonic() < end


class _LineView:
    """No terminal: one summary line per interval."""

    def show(self, monitor: LiveMonitor, interval: float, duration: float | None, done: threading.Event) -> str:
        end = None if duration is None else time.monotonic() + duration
        started = time.monotonic()
        while _wait_interval(interval, end, done):
            print(summary_line(monitor.snapshot(), time.monotonic() - started), flush=True)
            if monitor.error is not None:
                return "bus failed"
        print(summary_line(monitor.snapshot(), time.monotonic() - started), flush=True)
        return "done"


def summary_line(snap: Snapshot, wall_s: float) -> str:
    """One line: wall time, frames, device time and speed, state, gimbal, load, IMU, problems."""
    parts = [f"t={wall_s:.1f}s", f"frames={snap.frames}"]
    if snap.device_time_s is not None:
        parts.append(f"device_t={snap.device_time_s:.1f}s")
    if snap.speed_ratio is not None:
        parts.append(f"speed={snap.speed_ratio:.2f}x")
    s = snap.status
    if s is not None:
        motion = str(s["Motion"]) if str(s["Phase"]) == "ROTATING" else "-"
        parts.append(f"state={s['State']} att={s['Attitude']} phase={s['Phase']} motion={motion} "
                     f"step={s['StepIndex']} cycle={s['CycleCount']}")
    if snap.angles_deg is not None:
        parts.append(f"outer={snap.angles_deg[0]:.2f}deg inner={snap.angles_deg[1]:.2f}deg")
    if snap.gimbal is not None:
        g = snap.gimbal
        parts.append(f"rates={g['OuterRate']:.2f},{g['InnerRate']:.2f}deg/s turns={g['OuterTurns']},{g['InnerTurns']}")
    if snap.bus_load is not None:
        parts.append(f"load={snap.bus_load:.1%}/{snap.budget_load:.1%}")
    if snap.imu is not None:
        gyro = ",".join(f"{v:+.3f}" for v in snap.imu.gyro_residual_deg_h)
        accel = ",".join(f"{v:+.1f}" for v in snap.imu.accel_residual_ug)
        parts.append(f"gyro_dph={gyro} accel_ug={accel}")
    parts.append("problems: " + ("; ".join(snap.problems) or "none"))
    return " ".join(parts)


class _TerminalView:
    """A terminal: a rich Live view on the alternate screen, redrawn every interval."""

    def __init__(self, source: str, replay: bool):
        self.source, self.replay = source, replay

    def show(self, monitor: LiveMonitor, interval: float, duration: float | None, done: threading.Event) -> str:
        from rich.console import Console
        from rich.live import Live

        end = None if duration is None else time.monotonic() + duration
        started = time.monotonic()
        with Live(console=Console(), screen=True, auto_refresh=False) as live:
            while True:
                over = done.is_set()
                live.update(render(monitor.snapshot(), self.source, time.monotonic() - started,
                                   over and self.replay),
                            refresh=True)
                if monitor.error is not None:
                    return "bus failed"
                if over or (not _wait_interval(interval, end, done) and not done.is_set()):
                    return "done"


def render(snap: Snapshot, source: str, wall_s: float, log_over: bool = False):
    """The terminal picture of one snapshot (rich renderables); red marks what is out of budget."""
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    bad, warn = "bold red", "yellow"
    head = Text(f"rins-host monitor  {source}  {wall_s:.1f} s  {snap.frames} frames", style="bold")
    if snap.device_time_s is not None:
        head.append(f"  device t {snap.device_time_s:.1f} s")
    if snap.speed_ratio is not None:
        head.append(f" ({snap.speed_ratio:.2f}x real time)")
    if log_over:
        head.append("  [end of the log]", style=warn)

    s = snap.status
    device = _grid(Table, 2)
    if s is None:
        device.add_row("no DeviceStatus yet")
    else:
        state = str(s["State"])
        device.add_row("state", Text(state, style=bad if state == "FAULT" else "bold green"))
        device.add_row("attitude", str(s["Attitude"]))
        device.add_row("phase", str(s["Phase"]))
        device.add_row("motion", str(s["Motion"]) if str(s["Phase"]) == "ROTATING" else "-")
        device.add_row("step", f"{s['StepIndex']} of {s['SequenceLength']} ({s['SequenceId']})")
        device.add_row("cycle", str(s["CycleCount"]))
        active = [name for name in FAULT_SIGNALS if int(s[name])]
        device.add_row("faults", Text(", ".join(active) or "none", style=bad if active else ""))
    if snap.identity is not None:
        i = snap.identity
        device.add_row("identity", f"fw {i['FwVersionMajor']}.{i['FwVersionMinor']}.{i['FwVersionPatch']} "
                                   f"DBC {i['DbcVersionMajor']}.{i['DbcVersionMinor']}")

    gimbal = _grid(Table, 3)
    gimbal.add_row("", "outer", "inner")
    if snap.angles_deg is not None:
        gimbal.add_row("angle deg", f"{snap.angles_deg[0]:8.3f}", f"{snap.angles_deg[1]:8.3f}")
    if snap.gimbal is not None:
        g = snap.gimbal
        gimbal.add_row("rate deg/s", f"{g['OuterRate']:8.3f}", f"{g['InnerRate']:8.3f}")
        gimbal.add_row("turns", f"{g['OuterTurns']:8d}", f"{g['InnerTurns']:8d}")

    imu = _grid(Table, 3)
    if snap.imu is None:
        imu.add_row("no IMU samples yet")
    else:
        w = snap.imu
        imu.add_row("", "gyro deg/h", "accel ug")
        for k, axis in enumerate("xyz"):
            imu.add_row(axis, f"{w.gyro_residual_deg_h[k]:+10.4f}", f"{w.accel_residual_ug[k]:+10.1f}")
        imu.add_row("window", f"{w.samples} samples", f"{w.span_s:.2f} s")
        if w.saturated:
            imu.add_row(Text("SATURATED", style=bad))

    panels = Table.grid(padding=(0, 1))
    panels.add_row(Panel(device, title="device"), Panel(gimbal, title="gimbal"),
                   Panel(imu, title="IMU mean - earth - gimbal (platform axes)"))

    load = Text("bus load ")
    if snap.bus_load is None:
        load.append("-")
    else:
        load.append(f"{snap.bus_load:.1%}", style=bad if snap.load_over_budget else "bold")
        load.append(f" per device second (DBC budget {snap.budget_load:.1%}, limit {BUDGET_FRACTION:.0%})")

    table = Table(expand=False, pad_edge=False, box=None, header_style="bold")
    for column in ("message", "id", "frames", "rate_hz", "dev_hz", "dbc_hz", "crc", "len", "cnt", "lost", "gaps"):
        table.add_column(column, justify="left" if column == "message" else "right")
    for row in snap.rows:
        style = bad if row.out_of_budget else (warn if row.crc_errors + row.length_errors + row.counter_errors
                                               + row.lost else None)
        table.add_row(row.name, f"0x{row.frame_id:03X}", str(row.frames), _hz(row.rate_hz),
                      Text(_hz(row.device_rate_hz), style=bad if row.off_rate else ""), _hz(row.dbc_hz),
                      str(row.crc_errors), str(row.length_errors), str(row.counter_errors), str(row.lost),
                      str(row.gaps), style=style)
    problems = Text("problems: ")
    problems.append("; ".join(snap.problems) or "none", style=bad if snap.problems else "green")
    if snap.unknown_ids:
        problems.append(f"   unknown-ID frames: {snap.unknown_ids}", style=warn)
    return Group(head, panels, load, table, problems, Text("Ctrl-C: stop and print the report", style="dim"))


def _grid(table_class, columns: int):
    """A borderless grid whose cells never wrap (a label split over two rows reads badly)."""
    grid = table_class.grid(padding=(0, 1))
    for _ in range(columns):
        grid.add_column(no_wrap=True)
    return grid


def _hz(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"

"""Benchmark of `rins-host monitor --replay LOG --speed max` on a log: the old path beside the new.

The new path (the command today) reads the log's FrameBlocks (``canbus.blocks.open_log``, the
readers of decode and inspect) and folds each block whole (``LiveMonitor.add_block``). The
peer, measured in the same run on the same logs, is the replay as it was before: python-can's
reader (``canbus.logs.read_log``), every frame a ``can.Message`` handed to the monitor one by
one (``_PER_MESSAGE`` below puts that loop back into today's command). Both print the same
report, which is checked here line for line.

    .venv/bin/python bench/bench_replay.py              # 10-minute 200 Hz logs, best of 3
    .venv/bin/python bench/bench_replay.py --quick      # 2-minute logs, one run

Two tables: the replay alone in this process (reader and monitor, no start-up), in frames
per second; and the whole command as a process (start-up included), in seconds. The logs are
bench_decode's synthetic IMU streams at 200 Hz (classic: 4 frames a sample and ImuSync every
20 samples; FD: one ImuFd frame a sample), written by python-can's own writers. Prints
figures only; nothing here asserts a speed. The machine is shared: the load average is
printed beside the figures.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from bench_decode import best_process, load, write_log  # noqa: E402

# The command with the replay loop it had before (python-can's reader, one message at a time).
_PER_MESSAGE = """
import sys, time
from host_tools.canbus.frames import LogReadError
from host_tools.canbus.logs import read_log
from host_tools.cli import main
from host_tools.commands import monitor

def run(self):   # the replay loop before: each can.Message when due (--speed max: at once)
    try:
        wall0 = log0 = None
        for msg in read_log(self.reader):
            if self.stop.is_set():
                return
            if self.speed is not None:
                if wall0 is None:
                    wall0, log0 = time.monotonic(), msg.timestamp
                ahead = wall0 + (msg.timestamp - log0) / self.speed - time.monotonic()
                if ahead > monitor.REPLAY_BLOCK_S and self.stop.wait(ahead):
                    return
            self.monitor(msg)
    except LogReadError as exc:
        self.failure = str(exc)
    finally:
        self.done.set()

monitor.open_log = lambda path: path     # the thread gets the path, as it did
monitor._Replay.run = run
sys.exit(main(sys.argv[1:]))
"""


def _report(out: str, log: Path) -> str:
    """The report the command ends with (the summary lines before it carry wall times)."""
    return out[out.index(f"{log}: "):]


def _in_process(log: Path, repeats: int) -> tuple[float, float]:
    """Best seconds of the replay alone: python-can's reader + LiveMonitor per message, and
    open_log + LiveMonitor.add_block (each ending with the report, which folds the rest)."""
    from host_tools.canbus.blocks import open_log
    from host_tools.canbus.logs import read_log
    from host_tools.contract.dbc import load_database
    from host_tools.traffic.monitor import LiveMonitor

    db = load_database()
    old = new = float("inf")
    for _ in range(repeats):
        monitor = LiveMonitor(db, bitrate=1e6, data_bitrate=2e6)
        start = time.perf_counter()
        for msg in read_log(log):
            monitor(msg)
        monitor.report()
        old = min(old, time.perf_counter() - start)
        monitor = LiveMonitor(db, bitrate=1e6, data_bitrate=2e6)
        start = time.perf_counter()
        for block in open_log(log):
            monitor.add_block(block)
        monitor.report()
        new = min(new, time.perf_counter() - start)
    return old, new


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="2-minute logs, one run each")
    args = parser.parse_args()
    minutes, repeats = (2, 1) if args.quick else (10, 3)
    command = ["monitor", "--speed", "max", "--plain", "--interval", "1h", "--replay"]   # one snapshot, at the end
    with tempfile.TemporaryDirectory(prefix="bench_replay.") as tmp:
        logs = []
        for name, suffix, fmt in (("classic", ".blf", "classic"), ("classic", ".log", "classic"), ("fd", ".blf", "fd")):
            log = Path(tmp) / f"{name}{suffix}"
            logs.append((f"{name} {suffix}", log, write_log(log, minutes, fmt)))
        print(f"== monitor --replay of a {minutes:g}-minute IMU log (200 Hz), the replay alone in-process "
              f"(best of {repeats})")
        print(f"{'log':<13}{'frames':>9}{'old path frames/s':>19}{'new path frames/s':>19}{'ratio':>8}"
              f"  load average at the end")
        for label, log, frames in logs:
            old_s, new_s = _in_process(log, repeats)
            print(f"{label:<13}{frames:>9}{frames / old_s:>19,.0f}{frames / new_s:>19,.0f}{old_s / new_s:>7.1f}x"
                  f"  {load().removeprefix('load average ')}", flush=True)
        print(f"\n== rins-host {' '.join(command)} LOG, whole processes (best of {repeats}; start-up included)")
        print(f"{'log':<13}{'frames':>9}{'old path s':>12}{'new path s':>12}{'ratio':>8}{'same report':>13}"
              f"  load average at the end")
        for label, log, frames in logs:
            old_s, old_out = best_process([sys.executable, "-c", _PER_MESSAGE, *command, str(log)], repeats)
            new_s, new_out = best_process([sys.executable, "-m", "host_tools.cli", *command, str(log)], repeats)
            same = _report(old_out, log) == _report(new_out, log)
            print(f"{label:<13}{frames:>9}{old_s:>12.2f}{new_s:>12.2f}{old_s / new_s:>7.1f}x{str(same):>13}"
                  f"  {load().removeprefix('load average ')}", flush=True)


if __name__ == "__main__":
    main()

"""Benchmark: the batch decoder against cantools on the same frames, end-to-end decode
throughput from real log files, and peak memory of decode on a short and a long log.

    .venv/bin/python bench/bench_decode.py            # 1M frames, 10 min and 60 min logs
    .venv/bin/python bench/bench_decode.py --quick    # 200k frames, 2 and 10 min logs
    .venv/bin/python bench/bench_decode.py --memory-only --minutes 240   # a 4-hour log

Prints figures only; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from host_tools.canbus.logs import LogRecorder, read_log  # noqa: E402
from host_tools.contract.dbc import load_database  # noqa: E402
from host_tools.contract.layouts import MessageLayout  # noqa: E402
from host_tools.traffic.decode.decoder import decode_log  # noqa: E402
from tests.helpers.synth_frames import imu_payloads, imu_stream  # noqa: E402

RATE_HZ = 200
SAMPLES_PER_BLOCK = 96_000  # a multiple of 16 ImuSync periods (20 samples): its 4-bit Counter restarts at 0


def batch_vs_cantools(n_frames: int) -> None:
    db = load_database()
    print(f"== batch decoder vs cantools Message.decode(decode_choices=False), {n_frames} frames each")
    print(f"{'format':<8}{'cantools frames/s':>20}{'batch frames/s':>18}{'ratio':>9}")
    for fmt, per_sample in (("classic", 4), ("fd", 1)):
        payloads = imu_payloads(np.arange(n_frames // per_sample), fmt)
        messages = {name: db.get_message_by_name(name) for name in payloads}
        as_bytes = {name: [r.tobytes() for r in rows] for name, rows in payloads.items()}
        frames = sum(len(rows) for rows in payloads.values())
        start = time.perf_counter()
        for name, rows in as_bytes.items():
            decode = messages[name].decode
            for data in rows:
                decode(data, decode_choices=False)
        cantools_s = time.perf_counter() - start
        layouts = {name: MessageLayout.from_cantools(m) for name, m in messages.items()}
        batch_s = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            for name, rows in payloads.items():
                layouts[name].decode(rows)
            batch_s = min(batch_s, time.perf_counter() - start)
        print(f"{fmt:<8}{frames / cantools_s:>20,.0f}{frames / batch_s:>18,.0f}{cantools_s / batch_s:>8.0f}x")


def write_log(path: Path, minutes: float, fmt: str = "classic") -> int:
    """A synthetic IMU log of ``minutes`` at 200 Hz (plus ImuSync), written block by block."""
    total = int(minutes * 60 * RATE_HZ)
    written = 0
    with LogRecorder(path) as recorder:
        for first in range(0, total, SAMPLES_PER_BLOCK):
            for msg in imu_stream(min(SAMPLES_PER_BLOCK, total - first), fmt, first=first, seed=first):
                recorder.on_message_received(msg)
        written = recorder.frames_written
    return written


def end_to_end(minutes: float, directory: Path) -> None:
    db = load_database()
    print(f"== end-to-end decode of a {minutes:g}-minute classic IMU log (python-can reader included)")
    print(f"{'log':<6}{'frames':>10}{'read only frames/s':>20}{'decode frames/s':>18}{'decode s':>10}")
    for suffix in (".log", ".blf"):
        log = directory / f"e2e{suffix}"
        frames = write_log(log, minutes)
        start = time.perf_counter()
        for _ in read_log(log):
            pass
        read_s = time.perf_counter() - start
        start = time.perf_counter()
        summary = decode_log(log, directory / "e2e.npz", db)
        decode_s = time.perf_counter() - start
        assert summary.samples == int(minutes * 60 * RATE_HZ) and not summary.gaps
        print(f"{suffix:<6}{frames:>10}{frames / read_s:>20,.0f}{frames / decode_s:>18,.0f}{decode_s:>10.1f}")


# VmHWM (this process's own peak RSS): ru_maxrss would include the parent's RSS at fork,
# which Linux carries over exec into the child's maximum.
_MEASURE = """
import re, sys, time
from host_tools.contract.dbc import load_database
from host_tools.traffic.decode.decoder import decode_log
start = time.perf_counter()
summary = decode_log(sys.argv[1], sys.argv[2], load_database())
seconds = time.perf_counter() - start
with open("/proc/self/status") as status:
    peak_kib = re.search(r"VmHWM:\\s+(\\d+) kB", status.read()).group(1)
print(summary.frames_read, summary.samples, seconds, peak_kib)
"""


def peak_memory(minutes_list: list[float], directory: Path) -> None:
    print("== peak RSS of decode (own process), classic IMU logs (.blf), output .npz")
    print(f"{'log minutes':>12}{'frames':>11}{'samples':>10}{'decode s':>10}{'peak RSS MiB':>14}{'npz MiB':>10}")
    for minutes in minutes_list:
        log = directory / f"mem{minutes:g}.blf"
        out = directory / f"mem{minutes:g}.npz"
        write_log(log, minutes)
        result = subprocess.run([sys.executable, "-c", _MEASURE, str(log), str(out)], cwd=REPO,
                                capture_output=True, text=True, timeout=3600, check=True)
        frames, samples, seconds, rss_kib = result.stdout.split()
        print(f"{minutes:>12g}{int(frames):>11}{int(samples):>10}{float(seconds):>10.1f}"
              f"{int(rss_kib) / 1024:>14.0f}{out.stat().st_size / 2**20:>10.0f}")
        log.unlink()
        out.unlink()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="smaller sizes, for iterating")
    parser.add_argument("--memory-only", action="store_true", help="only the peak-memory table")
    parser.add_argument("--minutes", type=float, nargs="+", metavar="M",
                        help="log lengths of the peak-memory table (default 10 60; --quick 2 10)")
    args = parser.parse_args()
    n_frames, e2e_minutes, memory_minutes = (200_000, 2, [2, 10]) if args.quick else (1_000_000, 10, [10, 60])
    memory_minutes = args.minutes or memory_minutes
    with tempfile.TemporaryDirectory(prefix="bench_decode.") as tmp:
        if not args.memory_only:
            batch_vs_cantools(n_frames)
            end_to_end(e2e_minutes, Path(tmp))
        peak_memory(memory_minutes, Path(tmp))


if __name__ == "__main__":
    main()

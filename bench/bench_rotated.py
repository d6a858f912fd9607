"""Benchmark of decoding a rotated set (``record --rotate``): the same log as one file and as a
set, through the vectorised readers (what decode does now) and through python-can's reader
(what decode of a set did before), in-process, file to .npz.

    .venv/bin/python bench/bench_rotated.py                  # 5-minute 200 Hz logs, rotated at 2 MB
    .venv/bin/python bench/bench_rotated.py --minutes 2 --rotate-bytes 500000

The logs are synthetic classic IMU streams (4 frames a sample, ImuSync every 20 samples,
dated timestamps) written by the host's LogRecorder, the set by its rotating logger. Prints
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

from bench_decode import best_s, load  # noqa: E402

from host_tools.canbus.logs import LogRecorder  # noqa: E402
from host_tools.canbus.rotated import log_set  # noqa: E402
from host_tools.contract.dbc import load_database  # noqa: E402
from host_tools.traffic.decode.decoder import decode_log  # noqa: E402
from tests.helpers.synth_frames import imu_stream  # noqa: E402


def _write(path: Path, frames, rotate) -> None:
    with LogRecorder(path, rotate=rotate) as rec:
        for msg in frames:
            rec.on_message_received(msg)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--rotate-bytes", type=int, default=2_000_000)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    db = load_database()
    frames = list(imu_stream(int(args.minutes * 60 * 200), "classic", t0=time.time()))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print(f"== {args.minutes:g}-minute 200 Hz log ({len(frames)} frames), one file and rotated every "
              f"{args.rotate_bytes} bytes; decode to .npz, best of {args.repeats} ({load()})")
        for suffix in (".blf", ".log"):
            one, rotated = folder / f"one{suffix}", folder / f"set{suffix}"
            _write(one, frames, None)
            _write(rotated, frames, ("size", args.rotate_bytes))
            out = folder / "out.npz"
            cases = [("one file, vectorised", one, False), ("set, vectorised (now)", rotated, False),
                     ("set, python-can's reader (before)", rotated, True)]
            figures = {}
            for label, log, python_can in cases:
                seconds = best_s(lambda: decode_log(log, out, db, python_can=python_can), args.repeats)[0]
                figures[label] = seconds
                print(f"  {suffix} {label:<36} {seconds:7.2f} s  {len(frames) / seconds / 1e3:8.0f} k frames/s")
            files = len(log_set(rotated))
            ratio = figures["set, python-can's reader (before)"] / figures["set, vectorised (now)"]
            print(f"  {suffix} set of {files} files: vectorised {ratio:.1f}x python-can's reader; "
                  f"set / one file {figures['set, vectorised (now)'] / figures['one file, vectorised']:.2f} "
                  f"({load()})")


if __name__ == "__main__":
    main()

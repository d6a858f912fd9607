"""Benchmark of `rins-host inspect` on a log, as a whole process (start-up included).

Today's command folds the blocks of arrays the vectorised readers yield
(``TrafficStats.add_block``). The peer, measured in the same run on the same logs, feeds
the same readers' frames as inspect did before: every frame turned back into a
``can.Message`` (``FrameBlock.messages``) and fed to ``TrafficStats`` one by one (the live
path). ``TrafficStats`` folds those with numpy too now, so the peer is faster than the
command before this change was (session 2's inspect decoded every frame with cantools:
measured against that code as a whole process, 3.4-4.6x, in the README). Both print the
same report, which is checked here line for line.

    .venv/bin/python bench/bench_inspect.py              # 10-minute 200 Hz logs, best of 3
    .venv/bin/python bench/bench_inspect.py --quick      # 2-minute logs, one run

The logs are bench_decode's synthetic classic IMU streams at 200 Hz (4 frames a sample,
ImuSync every 20 samples), written by python-can's own writers. Prints figures only;
nothing here asserts a speed. The machine is shared: the load average is printed beside
the figures.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from bench_decode import best_process, load, write_log  # noqa: E402

_PER_MESSAGE = """
import sys
from host_tools.canbus.blocks import open_log
from host_tools.contract.dbc import load_user_database, DEFAULT_DBC_PATH
from host_tools.traffic.inspect import TrafficStats, format_report
stats = TrafficStats(load_user_database(DEFAULT_DBC_PATH))
for block in open_log(sys.argv[1]):
    for msg in block.messages():
        stats(msg)
print("\\n".join(format_report(stats.report(), sys.argv[1])))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="2-minute logs, one run each")
    args = parser.parse_args()
    minutes, repeats = (2, 1) if args.quick else (10, 3)
    with tempfile.TemporaryDirectory(prefix="bench_inspect.") as tmp:
        print(f"== rins-host inspect of a {minutes:g}-minute classic IMU log (200 Hz), whole processes "
              f"(best of {repeats}; start-up included)")
        print(f"{'log':<6}{'frames':>9}{'per-message path s':>20}{'rins-host inspect s':>21}{'ratio':>7}"
              f"{'same report':>13}  load average at the end")
        for suffix in (".blf", ".log"):
            log = Path(tmp) / f"inspect{suffix}"
            frames = write_log(log, minutes)
            peer_s, peer_out = best_process([sys.executable, "-c", _PER_MESSAGE, str(log)], repeats)
            ours_s, ours_out = best_process([sys.executable, "-m", "host_tools.cli", "inspect", str(log)], repeats)
            print(f"{suffix:<6}{frames:>9}{peer_s:>20.2f}{ours_s:>21.2f}{peer_s / ours_s:>6.1f}x"
                  f"{str(peer_out == ours_out):>13}  {load().removeprefix('load average ')}", flush=True)


if __name__ == "__main__":
    main()

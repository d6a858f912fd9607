"""Benchmark of decoding logs: the batch decoder against cantools; python-can's readers
against the vectorised ones on the same logs; `rins-host decode` end to end, as a
process, against a hand-written loop of python-can's LogReader and cantools'
Message.decode; start-up and import time; peak memory and speed on a 24-hour log.

    .venv/bin/python bench/bench_decode.py                 # everything: 10-min logs, 10 min to 24 h memory
    .venv/bin/python bench/bench_decode.py --quick         # 2-min logs, a 1-h log, for iterating
    .venv/bin/python bench/bench_decode.py --memory-only   # the memory series: 10 min, 1 h, 4 h, 24 h

Logs are synthetic classic IMU streams at 200 Hz (4 frames a sample, ImuSync every 20
samples), written by python-can's own writers (the 10-minute ones through the host's
LogRecorder); the readers table has an FD .blf too (one ImuFd frame a sample). The
24-hour BLF (70 million frames) is written by ``write_blf_fast``, numpy building the very
bytes python-can's BLFWriter writes (checked byte for byte on a short log below), because
python-can's writer needs a ``can.Message`` for each of them.
Prints figures only; nothing here asserts a speed. The machine is shared: the load
average is printed beside the figures.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
from can.io.blf import (
    FILE_HEADER_SIZE,
    FILE_HEADER_STRUCT,
    LOG_CONTAINER_STRUCT,
    OBJ_HEADER_BASE_STRUCT,
    BLFWriter,
    timestamp_to_systemtime,
)

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from host_tools.canbus.blocks import open_log  # noqa: E402
from host_tools.canbus.logs import LogRecorder  # noqa: E402
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database  # noqa: E402
from host_tools.contract.layouts import MessageLayout  # noqa: E402
from host_tools.traffic.decode.decoder import decode_log  # noqa: E402
from tests.helpers.synth_frames import encoded_frame, imu_payloads, imu_stream  # noqa: E402

RATE_HZ = 200
EPOCH_S = 1_797_000_000.0   # 2026-12-13: a recording's timestamps (16 digits in a candump line)
SAMPLES_PER_BLOCK = 96_000  # a multiple of 16 ImuSync periods (20 samples): its 4-bit Counter restarts at 0
SYNC_EVERY = 20


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


FRESH_MEMORY_MB = 100        # fresh_memory_s: what is filled, and the pause before the second fill
FRESH_MEMORY_PAUSE_S = 3.0


def fresh_memory_s(megabytes: int = FRESH_MEMORY_MB, pause_s: float = FRESH_MEMORY_PAUSE_S) -> tuple[float, float]:
    """Seconds numpy takes to fill ``megabytes`` of new memory (an mmap of its own, given back
    when freed): just after the same amount was freed, and after a pause of ``pause_s``. On
    these VMs the second is the host's price of taking a page back, which moves by the hour
    (docs/decoding.md, "Memory, and what this machine makes it cost") and moves the decode's
    figures (tens of MB of arrays and page cache) far more than python-can's reader's."""
    size = megabytes * 10**6 // 8
    np.ones(size)   # filled and freed at once
    start = time.perf_counter()
    just_freed = np.ones(size)
    soon_s = time.perf_counter() - start
    del just_freed
    time.sleep(pause_s)
    start = time.perf_counter()
    after_pause = np.ones(size)
    late_s = time.perf_counter() - start
    del after_pause
    return soon_s, late_s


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


def write_log(path: Path, minutes: float, fmt: str = "classic", t0: float = 0.0) -> int:
    """A synthetic IMU log of ``minutes`` at 200 Hz (plus ImuSync), written block by block;
    timestamps from ``t0`` s (a recording from a bus has them since 1970: ``EPOCH_S``)."""
    total = int(minutes * 60 * RATE_HZ)
    written = 0
    with LogRecorder(path) as recorder:
        for first in range(0, total, SAMPLES_PER_BLOCK):
            for msg in imu_stream(min(SAMPLES_PER_BLOCK, total - first), fmt, first=first, seed=first, t0=t0):
                recorder.on_message_received(msg)
        written = recorder.frames_written
    return written


def write_blf_fast(path: Path, minutes: float) -> int:
    """The log ``write_log`` writes, as plain python-can ``BLFWriter`` would write it
    (128 KiB containers, zlib level 6), built with numpy; returns the frames written."""
    db = load_database()
    ids = [db.get_message_by_name(n).frame_id for n in ("ImuClassicX", "ImuClassicY", "ImuClassicZ",
                                                          "ImuClassicGimbal")]
    total = int(minutes * 60 * RATE_HZ)
    start_s = int((1 / RATE_HZ) * 1000) / 1000      # python-can: the first timestamp to the millisecond
    buffer, count, uncompressed = b"", 0, FILE_HEADER_SIZE
    last_t = 0.0
    with open(path, "wb") as f:
        f.write(b"\0" * FILE_HEADER_SIZE)
        for first in range(0, total, SAMPLES_PER_BLOCK):
            n = min(SAMPLES_PER_BLOCK, total - first)
            k = np.arange(first, first + n)
            payloads = imu_payloads(k, "classic", seed=first)
            syncs = np.flatnonzero((np.arange(n) + 1) % SYNC_EVERY == 0)
            per_sample = np.full(n, 4) + ((np.arange(n) + 1) % SYNC_EVERY == 0)
            rows = int(per_sample.sum())
            obj = np.zeros((rows, 48), np.uint8)
            obj[:, :16] = np.frombuffer(OBJ_HEADER_BASE_STRUCT.pack(b"LOBJ", 32, 1, 48, 1), np.uint8)
            obj[:, 16] = 2                                   # TIME_ONE_NANS
            sample_first_row = np.concatenate([[0], np.cumsum(per_sample)[:-1]])
            t = (k + 1) / RATE_HZ
            ts = np.repeat(((t - start_s) * 1e9).astype(np.int64), per_sample)
            obj[:, 24:32] = np.maximum(ts, 0).astype("<u8").view(np.uint8).reshape(-1, 8)
            obj[:, 32] = 1                                   # channel 1, received
            obj[:, 35] = 8
            for j, (frame_id, name) in enumerate(zip(ids, payloads)):
                r = sample_first_row + j
                obj[r, 36:40] = np.frombuffer(np.uint32(frame_id).tobytes(), np.uint8)
                obj[r, 40:48] = payloads[name]
            for i, slot in enumerate(syncs.tolist()):
                sync = encoded_frame("ImuSync", {"SampleCounter": int(k[slot]), "ImuRate": RATE_HZ,
                                                 "ImuFormat": 0}, (first // SYNC_EVERY + i) % 16)
                r = sample_first_row[slot] + 4
                obj[r, 36:40] = np.frombuffer(np.uint32(sync.arbitration_id).tobytes(), np.uint8)
                obj[r, 40:48] = np.frombuffer(bytes(sync.data), np.uint8)
            buffer += obj.tobytes()
            count += rows
            last_t = float(t[-1])
            while len(buffer) >= BLFWriter.max_container_size:
                uncompressed += _write_container(f, buffer[: BLFWriter.max_container_size])
                buffer = buffer[BLFWriter.max_container_size:]
        if buffer:
            uncompressed += _write_container(f, buffer)
        size = f.tell()
        f.seek(0)
        header = [b"LOGG", FILE_HEADER_SIZE, BLFWriter.application_id, 0, 0, 0, 2, 6, 8, 1, size, uncompressed,
                  count, 0, *timestamp_to_systemtime(start_s), *timestamp_to_systemtime(last_t)]
        f.write(FILE_HEADER_STRUCT.pack(*header))
    return count


def _write_container(f, data: bytes) -> int:
    packed = zlib.compress(data, -1)
    size = OBJ_HEADER_BASE_STRUCT.size + LOG_CONTAINER_STRUCT.size + len(packed)
    f.write(OBJ_HEADER_BASE_STRUCT.pack(b"LOBJ", OBJ_HEADER_BASE_STRUCT.size, 1, size, 10))
    f.write(LOG_CONTAINER_STRUCT.pack(2, len(data)))
    f.write(packed)
    f.write(b"\0" * (size % 4))
    return OBJ_HEADER_BASE_STRUCT.size + LOG_CONTAINER_STRUCT.size + len(data)


def check_fast_writer(directory: Path, minutes: float) -> None:
    """write_blf_fast against python-can's BLFWriter, byte for byte, on a short log."""
    ref, fast = directory / "ref.blf", directory / "fast.blf"
    total = int(minutes * 60 * RATE_HZ)
    with BLFWriter(ref) as writer:
        for first in range(0, total, SAMPLES_PER_BLOCK):
            for msg in imu_stream(min(SAMPLES_PER_BLOCK, total - first), "classic", first=first, seed=first):
                writer.on_message_received(msg)
    write_blf_fast(fast, minutes)
    same = ref.read_bytes() == fast.read_bytes()
    print(f"== write_blf_fast vs python-can BLFWriter on a {minutes:g}-minute log: byte for byte identical: {same}")
    ref.unlink()
    fast.unlink()


def best_s(run, repeats: int, fresh: Path | None = None):
    """(best wall-clock seconds of ``repeats`` calls of ``run``, what the last call returned).
    ``fresh``: the output the call writes, removed before each call (not timed), so that each
    one writes a new file as the first decode of a log does (see ``readers``)."""
    timing = interleaved({"run": (run, fresh)}, repeats)["run"]
    return timing.best_s, timing.result


def best_process(argv: list[str], repeats: int, fresh: Path | None = None) -> tuple[float, str]:
    """(best wall-clock seconds of ``repeats`` runs of the process ``argv``, its last stdout);
    ``fresh`` as in ``best_s``."""
    return best_s(lambda: _process(argv), repeats, fresh)


def _process(argv: list[str]) -> str:
    """Run ``argv`` from the repository; its stdout."""
    return subprocess.run(argv, cwd=REPO, check=True, capture_output=True, text=True, timeout=3600).stdout


@dataclass
class Timing:
    """Wall-clock seconds of the calls of one contender, and what its last call returned."""
    seconds: list[float] = field(default_factory=list)
    result: object = None

    @property
    def best_s(self) -> float:
        return min(self.seconds)

    @property
    def median_s(self) -> float:
        return statistics.median(self.seconds)


def interleaved(contenders: dict[str, tuple[Callable[[], object], Path | None]], repeats: int) -> dict[str, Timing]:
    """Each of ``contenders`` (label: (call, the output it writes or None: ``fresh`` of
    ``best_s``)) called ``repeats`` times, in rounds of one call of each: a 0.1-s decode and
    the 1-s reader it is compared with then sample the same moments of a shared machine, not
    two stretches of it (back to back, the decode's best of 3 spans 0.3 s; a neighbour busy
    that long takes the second core from its inflate thread, and up to 30 % of its speed)."""
    timings = {label: Timing() for label in contenders}
    for _ in range(repeats):
        for label, (run, fresh) in contenders.items():
            if fresh is not None:
                fresh.unlink(missing_ok=True)
            start = time.perf_counter()
            timings[label].result = run()
            timings[label].seconds.append(time.perf_counter() - start)
    return timings


def readers(minutes: float, directory: Path, repeats: int) -> dict[str, Path]:
    """python-can's reader alone, the vectorised reader alone, today's path and the vectorised
    path end to end (file -> .npz), in one run on the same logs, each the best of ``repeats``,
    called in turns (``interleaved``). The last columns are issue 15's ratio: the vectorised
    path file -> .npz against python-can's reader alone (which builds the frames and decodes
    nothing), of the best times and of the median ones.

    Each decode writes a new .npz, as the first decode of a log does; replacing an existing
    output is printed below the table. (Before session 5 a replace cost about 18 ms more on
    this machine's ext4: ``auto_da_alloc`` wrote the new file back at the rename. The .npz's
    size is now reserved up front, ``OutputSet.open``, so the rename finds no delayed blocks.)"""
    db = load_database()
    print(f"== readers and decode on the same {minutes:g}-minute IMU logs (200 Hz, classic; FD.blf: CAN FD), in-process, best of "
          f"{repeats}, called in turns ({load()})")
    soon_s, late_s = fresh_memory_s()
    print(f"  the host's price of fresh memory in this run: {FRESH_MEMORY_MB} MB filled in {soon_s:.3f} s just "
          f"after a free, {late_s:.3f} s after a {FRESH_MEMORY_PAUSE_S:g}-s pause (docs/decoding.md)")
    print(f"{'log':<6}{'frames':>9}{'python-can reader/s':>21}{'vectorised/s':>14}{'ratio':>7}"
          f"{'decode today/s':>16}{'decode vector/s':>17}{'ratio':>7}{'vector .npz / python-can reader':>33}"
          f"{'(medians)':>10}")
    logs = {}
    replacing = []
    for label, suffix, t0, fmt in ((".blf", ".blf", 0.0, "classic"), (".log", ".log", 0.0, "classic"),
                                   (".log*", ".log", EPOCH_S, "classic"),
                                   (".mf4", ".mf4", 0.0, "classic"),   # python-can's MF4Reader against asammdf's columns
                                   ("FD.blf", ".blf", 0.0, "fd")):     # ImuFd (48 bytes) and ImuSync, not in issue 15
        log = directory / f"e2e{'_epoch' if t0 else ''}{'_fd' if fmt == 'fd' else ''}{suffix}"
        frames = write_log(log, minutes, fmt=fmt, t0=t0)
        if not t0 and fmt == "classic":
            logs[suffix] = log
        today_npz, vector_npz = directory / "today.npz", directory / "vector.npz"
        t = interleaved({"python-can": (lambda: sum(1 for _ in can.LogReader(log)), None),
                         "vector": (lambda: sum(len(b) for b in open_log(log)), None),
                         "today": (lambda: decode_log(log, today_npz, db, python_can=True), today_npz),
                         "decode": (lambda: decode_log(log, vector_npz, db), vector_npz),
                         "replace": (lambda: decode_log(log, vector_npz, db), None)}, repeats)
        assert t["python-can"].result == t["vector"].result == frames
        today, vector = t["today"].result, t["decode"].result
        assert today.samples == vector.samples == int(minutes * 60 * RATE_HZ) and not vector.gaps
        python_can_s, decode_s, replace_s = t["python-can"].best_s, t["decode"].best_s, t["replace"].best_s
        replacing.append(f"{label} {replace_s:.3f} s ({python_can_s / replace_s:.1f}x)")
        print(f"{label:<6}{frames:>9}{frames / python_can_s:>21,.0f}{frames / t['vector'].best_s:>14,.0f}"
              f"{python_can_s / t['vector'].best_s:>6.1f}x{frames / t['today'].best_s:>16,.0f}"
              f"{frames / decode_s:>17,.0f}{t['today'].best_s / decode_s:>6.1f}x{python_can_s / decode_s:>32.1f}x"
              f"{t['python-can'].median_s / t['decode'].median_s:>9.1f}x")
    print(f"  .log*: the same frames with timestamps from {EPOCH_S:.0f} s (since 1970), as a recording from a bus has;"
          " FD.blf: the IMU in CAN FD frames (ImuFd, one 48-byte frame a sample)")
    print(f"  each decode wrote a new .npz; replacing an existing one instead, the vectorised path (and its ratio "
          f"to python-can's reader): {', '.join(replacing)}")
    print("  from its first call on, decode_log keeps the memory it frees (host_tools.memory); every contender here"
          " runs in the process it set that in")
    return logs


_PEER = """
import sys
import can
import cantools
db = cantools.database.load_file(sys.argv[2])
decode = {m.frame_id: m.decode for m in db.messages}
decoded = 0
for msg in can.LogReader(sys.argv[1]):
    message = decode.get(msg.arbitration_id)
    if message is not None:
        message(msg.data)
        decoded += 1
print(decoded)
"""


def processes(logs: dict[str, Path], directory: Path, repeats: int) -> None:
    """Whole processes, start-up included: `rins-host decode` against the hand-written peer,
    called in turns (``interleaved``)."""
    host = [sys.executable, "-m", "host_tools.cli"]
    print(f"== whole processes (best of {repeats}, called in turns; start-up included; each decode writes a new "
          f".npz), {load()}")
    print(f"{'log':<6}{'LogReader + Message.decode s':>30}{'rins-host decode s':>20}{'ratio':>8}{'(medians)':>10}")
    for suffix, log in logs.items():
        peer = [sys.executable, "-c", _PEER, str(log), str(DEFAULT_DBC_PATH)]
        ours = [*host, "decode", str(log), "-o", str(directory / "p.npz")]
        t = interleaved({"peer": (lambda: _process(peer), None), "ours": (lambda: _process(ours), directory / "p.npz")},
                        repeats)
        print(f"{suffix:<6}{t['peer'].best_s:>30.2f}{t['ours'].best_s:>20.2f}"
              f"{t['peer'].best_s / t['ours'].best_s:>7.1f}x{t['peer'].median_s / t['ours'].median_s:>9.1f}x")
    small = directory / "small.blf"
    write_log(small, 0.5)
    print(f"== start-up and import (best of {repeats})")
    rows = [("python -c pass", [sys.executable, "-c", "pass"]),
            ("python -c 'import can' (mf4 extra installed)", [sys.executable, "-c", "import can"]),
            ("rins-host decode --help", [*host, "decode", "--help"]),
            ("rins-host decode (30-s .blf, 24k frames)", [*host, "decode", str(small), "-o",
                                                          str(directory / "s.npz")])]
    for label, argv in rows:
        print(f"  {label:<48}{best_process(argv, repeats)[0]:>7.2f} s")
    probe = ("import sys, runpy; sys.argv = ['rins-host', 'decode', sys.argv[1], '-o', sys.argv[2]]\n"
             "from host_tools.cli import main\nmain(sys.argv[1:])\n"
             "print(' '.join(m for m in ('can', 'cantools', 'numpy', 'numba', 'asammdf', 'pandas') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", probe, str(small), str(directory / "s.npz")], cwd=REPO,
                            capture_output=True, text=True, check=True).stdout.splitlines()[-1]
    print(f"  modules a small decode imports (of can, cantools, numpy, numba, asammdf, pandas): {loaded}")
    helped = subprocess.run([sys.executable, "-c", probe.replace("'decode', sys.argv[1], '-o', sys.argv[2]",
                                                                  "'decode', '--help'").replace(
        "main(sys.argv[1:])", "try:\n    main(['decode', '--help'])\nexcept SystemExit:\n    pass"), "x", "y"],
        cwd=REPO, capture_output=True, text=True, check=True).stdout.splitlines()[-1]
    print(f"  modules decode --help imports: {helped or '(none of them)'}")


# VmHWM (this process's own peak RSS): ru_maxrss would include the parent's RSS at fork,
# which Linux carries over exec into the child's maximum.
_MEASURE = """
import re, sys, time
from host_tools.contract.dbc import load_database
from host_tools.traffic.decode.decoder import decode_log
def status_kib(key):
    with open("/proc/self/status") as status:
        return re.search(key + r":\\s+(\\d+) kB", status.read()).group(1)
db = load_database()
before_kib = status_kib("VmRSS")
start = time.perf_counter()
summary = decode_log(sys.argv[1], sys.argv[2], db)
seconds = time.perf_counter() - start
print(summary.frames_read, summary.samples, seconds, before_kib, status_kib("VmHWM"))
"""


def peak_memory(hours_list: list[float], directory: Path, mmap_threshold: int | None = None) -> None:
    """Peak RSS of decode_log by log length. ``mmap_threshold``: glibc's M_MMAP_THRESHOLD for the
    child (``MALLOC_MMAP_THRESHOLD_``), which turns off its dynamic threshold: every large array
    is then mmapped and returned on free, so heap fragmentation does not add to the peak."""
    env = dict(os.environ)
    if mmap_threshold is not None:
        env["MALLOC_MMAP_THRESHOLD_"] = str(mmap_threshold)
    print("== decode_log in a process of its own on long classic IMU logs (.blf, 200 Hz), output .npz: "
          "RSS once imported and the DBC loaded, and the process's peak RSS (VmHWM)"
          + ("" if mmap_threshold is None else f"; glibc's mmap threshold fixed at {mmap_threshold} bytes "
             "(MALLOC_MMAP_THRESHOLD_)"))
    print(f"{'log hours':>10}{'frames':>12}{'samples':>11}{'decode s':>10}{'frames/s':>12}{'start MiB':>11}"
          f"{'peak RSS MiB':>14}{'npz MiB':>10}  load average at the end")
    for hours in hours_list:
        log = directory / f"mem{hours:g}.blf"
        out = directory / f"mem{hours:g}.npz"
        write_blf_fast(log, hours * 60)
        result = subprocess.run([sys.executable, "-c", _MEASURE, str(log), str(out)], cwd=REPO, env=env,
                                capture_output=True, text=True, timeout=4 * 3600, check=True)
        frames, samples, seconds, start_kib, peak_kib = result.stdout.split()
        print(f"{hours:>10g}{int(frames):>12}{int(samples):>11}{float(seconds):>10.1f}"
              f"{int(frames) / float(seconds):>12,.0f}{int(start_kib) / 1024:>11.0f}{int(peak_kib) / 1024:>14.0f}"
              f"{out.stat().st_size / 2**20:>10.0f}  {load().removeprefix('load average ')}", flush=True)
        log.unlink()
        out.unlink()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="smaller sizes, for iterating")
    parser.add_argument("--memory-only", action="store_true", help="only the long-log table")
    parser.add_argument("--no-long", action="store_true", help="everything but the long-log table")
    parser.add_argument("--hours", type=float, nargs="+", metavar="H",
                        help="log lengths of the long-log table (default 0.1667 1 4 24; --quick 1)")
    parser.add_argument("--mmap-threshold", type=int, metavar="BYTES",
                        help="the long-log table with glibc's mmap threshold fixed (e.g. 131072)")
    args = parser.parse_args()
    n_frames, minutes, hours, repeats = (200_000, 2, [1], 1) if args.quick else (1_000_000, 10, [10 / 60, 1, 4, 24], 5)
    hours = args.hours or hours
    with tempfile.TemporaryDirectory(prefix="bench_decode.") as tmp:
        if not args.memory_only:
            batch_vs_cantools(n_frames)
            logs = readers(minutes, Path(tmp), repeats)
            processes(logs, Path(tmp), repeats)
            check_fast_writer(Path(tmp), 1)
        if not args.no_long:
            peak_memory(hours, Path(tmp), args.mmap_threshold)


if __name__ == "__main__":
    main()

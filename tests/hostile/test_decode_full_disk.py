"""A full disk while ``decode`` writes, as the process sees it: RLIMIT_FSIZE (EFBIG on write,
SIGXFSZ being ignored by Python), while the spool spills its columns and while the .npz or the
CSV tables are written. One line, exit 1, nothing half-written left, the earlier output kept."""

from __future__ import annotations

import resource
import subprocess
import sys

import pytest

from tests.helpers.synth_frames import imu_stream, recorded
from tests.hostile.harness import REPO, Outcome, assert_promise, assert_unchanged, snapshot

# rins-host decode in a process of its own, the spool's memory budget set first ("-": the default)
_DECODE = """
import sys
from host_tools.cli import main
from host_tools.traffic.decode import output
if sys.argv[1] != "-":
    output.SPOOL_MEMORY_BYTES = int(sys.argv[1])
sys.exit(main(["decode", *sys.argv[2:]]))
"""


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """3000 classic samples, 15 s: 95 kB of .blf, about 1 MB decoded."""
    return recorded(tmp_path_factory.mktemp("log") / "run.blf", imu_stream(3000, "classic"))


def _decode_limited(argv: list, limit_bytes: int, budget: int | None = None) -> Outcome:
    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    argv = ["-c", _DECODE, "-" if budget is None else str(budget), *map(str, argv)]
    proc = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=120, cwd=REPO,
                          preexec_fn=limited)
    return Outcome(argv, proc.returncode, proc.stdout, proc.stderr)


@pytest.mark.parametrize("what, out_name, limit_bytes, budget, told", [
    ("the .npz", "d.npz", 200_000, None, "cannot write the output in {folder}: File too large"),
    ("a CSV table", "d.csv", 200_000, None, "cannot write the output in {folder}: File too large"),
    ("a spill file", "d.npz", 10_000, 5_000, "cannot write the decode's spill files in {folder}/.d.npz."),
])
def test_a_full_disk_while_decode_writes_is_one_line_and_keeps_the_earlier_output(
        log, tmp_path, what, out_name, limit_bytes, budget, told):
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / out_name
    assert _decode_limited([log, "-o", out], 1 << 30).status == 0          # an earlier result
    earlier = snapshot(folder)
    assert len(earlier) >= 1
    result = _decode_limited([log, "-o", out], limit_bytes, budget)
    assert_promise(result, (1,))
    lines = result.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rins-host decode: error: "), result.describe()
    assert told.format(folder=folder) in lines[0] and "nothing written" in lines[0], result.describe()
    assert_unchanged(earlier, result)
    assert sorted(folder.iterdir()) == sorted(earlier), result.describe()   # no temporary left


# the same decode (spilling past 5 kB), Ctrl-C arriving at the Nth call of a method of the spool
_INTERRUPTED = """
import sys
from host_tools.cli import main
from host_tools.traffic.decode import output
name, after = sys.argv[1].split(":")
real = getattr(output.Spool, name)
calls = [0]
def interrupting(*args, **kwargs):
    calls[0] += 1
    if calls[0] == int(after):
        raise KeyboardInterrupt
    return real(*args, **kwargs)
setattr(output.Spool, name, interrupting)
output.SPOOL_MEMORY_BYTES = 5_000
sys.exit(main(["decode", *sys.argv[2:]]))
"""


@pytest.mark.parametrize("where", ["_spill:3", "pieces:20"])
def test_ctrl_c_while_spilling_or_writing_leaves_nothing_and_keeps_the_earlier_output(log, tmp_path, where):
    """Interrupted at the third spill, or while the .npz is being written from the spool (the
    gap table reads the spool once, then the .npz once per column)."""
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / "d.npz"
    assert _decode_limited([log, "-o", out], 1 << 30).status == 0
    earlier = snapshot(folder)
    proc = subprocess.run([sys.executable, "-c", _INTERRUPTED, where, str(log), "-o", str(out)],
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    result = Outcome([where], proc.returncode, proc.stdout, proc.stderr)
    assert result.status == 130 and result.err == "rins-host decode: interrupted\n", result.describe()
    assert_unchanged(earlier, result)
    assert sorted(folder.iterdir()) == sorted(earlier), result.describe()

"""``decode`` interrupted: Ctrl-C (SIGINT) or SIGTERM while a decode (not ``--follow``) runs,
its spool spilling to disk. It stops (both signals were taken by a handler that only
``--follow`` looked at, so a long decode ran on to its end), says so in one line, exits 130,
writes nothing, keeps the earlier output and leaves no temporary behind."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.helpers.synth_frames import imu_stream, recorded
from tests.hostile.harness import REPO, assert_unchanged, leftovers, snapshot

# rins-host decode in a process of its own, the spool's budget 64 KiB (it spills from the first
# chunk on), the signal sent to itself as the decoder starts on its second chunk
_DECODE = """
import os, signal, sys
from host_tools.cli import main
from host_tools.traffic.decode import decoder, output
output.SPOOL_MEMORY_BYTES = 64 << 10
signum, chunks = getattr(signal, sys.argv[1]), []
process = decoder.LogDecoder._process
def process_then_signal(self, *args):
    chunks.append(1)
    if len(chunks) == 2:
        os.kill(os.getpid(), signum)
    return process(self, *args)
decoder.LogDecoder._process = process_then_signal
status = main(["decode", *sys.argv[2:]])
print("chunks", len(chunks))
sys.exit(status)
"""


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """20,000 classic samples (81,000 frames): three chunks of the decoder."""
    return recorded(tmp_path_factory.mktemp("log") / "run.blf", imu_stream(20_000, "classic"))


@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_decode_keeping_the_earlier_output(tmp_path, log, how):
    out = tmp_path / "out.npz"
    out.write_bytes(b"the earlier output")
    before = snapshot(tmp_path)
    proc = subprocess.run([sys.executable, "-c", _DECODE, how, str(log), "-o", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr == "rins-host decode: interrupted\n"
    assert "chunks 2" in proc.stdout             # stopped at the chunk the signal came in, not at the end
    assert_unchanged(before)
    assert not leftovers(tmp_path) and sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]

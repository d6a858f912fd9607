"""Start-up: a process imports asammdf and pandas (python-can's mf4 support, about 0.3 s)
only when its command line names a .mf4 file; rins-fw never does."""

import subprocess
import sys

import can

# A rins-host or rins-fw process as its console script runs it (main() reads sys.argv),
# then which of the heavy modules were really imported.
_PROBE = """
import sys
program, *sys.argv[1:] = sys.argv[1:]
if program == "rins-host":
    from host_tools.cli import main
else:
    from firmware_sim.cli import main
try:
    status = main()
except SystemExit as exc:
    status = exc.code
print(status, ' '.join(m for m in ('can', 'asammdf', 'pandas') if sys.modules.get(m) is not None))
"""


def _probe(*argv: str) -> tuple[str, set[str]]:
    out = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, timeout=120,
                         check=True).stdout.splitlines()[-1].split()
    return out[0], set(out[1:])


def test_no_mf4_named_no_asammdf(tmp_path):
    assert _probe("rins-host", "send", "--help") == ("0", {"can"})
    assert _probe("rins-host", "inspect", "--help") == ("0", {"can"})
    assert _probe("rins-fw", "--version") == ("0", {"can"})


def test_a_named_mf4_is_read_with_asammdf(tmp_path):
    log = tmp_path / "x.mf4"
    with can.Logger(log) as writer:
        for i in range(5):
            writer.on_message_received(can.Message(timestamp=i, arbitration_id=0x700, data=b"\x01"))
    status, loaded = _probe("rins-host", "inspect", str(log))
    assert {"can", "asammdf"} <= loaded


def test_the_version_is_looked_up_only_for_version(tmp_path):
    """importlib.metadata (about 20 ms of start-up) only when --version asks for it."""
    probe = _PROBE.replace("('can', 'asammdf', 'pandas')", "('importlib.metadata',)")
    outputs = [subprocess.run([sys.executable, "-c", probe, "rins-host", *argv], capture_output=True, text=True,
                              timeout=120, check=True).stdout.splitlines() for argv in (["decode", "--help"],
                                                                                         ["--version"])]
    assert outputs[0][-1].split() == ["0"]
    assert outputs[1][0].startswith("rins-host 0.") and outputs[1][-1].split() == ["0", "importlib.metadata"]

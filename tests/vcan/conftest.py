"""Where the real-SocketCAN loopback job runs, and running it once per session.

The decision (issue 6, docs/vcan.md):

1. the host kernel has CAN (an ``AF_CAN`` socket opens) and ``vcan0`` and ``vcan1`` can
   be brought up (``scripts/vcan/vcan-up.sh``): run ``scripts/vcan/loopback.sh`` directly here;
2. else, QEMU is installed or ``CI`` is set: ``scripts/vcan/setup.sh`` installs what
   is missing and fetches the kernel, ``scripts/vcan/warm-numba-cache.sh`` compiles
   rins-fw's numba kernels here for the guest, and the job runs inside the VM
   (``scripts/vcan/run-vm.sh``); with ``CI`` set a setup failure fails the tests;
3. else skip, with a one-line reason.

The job only records; the tests assert on its results on the host side.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = REPO_ROOT / "scripts" / "vcan"
CHANNEL = "vcan0"
SILENT_CHANNEL = "vcan1"   # scripts/vcan/bench.sh: a second interface where no device listens
SETUP_TIMEOUT_S = 900      # a cold setup: apt-get install and a 70 MB kernel download
VM_TIMEOUT_S = 900         # the whole job in the VM, boot included (QEMU is killed after); a few minutes on an idle machine
HOST_JOB_TIMEOUT_S = 420   # the same job directly on a host with vcan
WARM_TIMEOUT_S = 600       # compiling rins-fw's numba kernels on the host for the VM


@dataclass(frozen=True)
class LoopbackRun:
    """The results folder of one loopback job and where it ran ("host" or "vm")."""

    out_dir: Path
    where: str
    exit_status: int

    def read(self, name: str) -> str:
        path = self.out_dir / name
        return path.read_text(errors="replace").strip() if path.exists() else f"<no {name}>"

    def diagnostics(self) -> str:
        """The tail of the job's log (and the VM console) for an assertion message."""
        parts = [f"results in {self.out_dir} (ran on the {self.where}; {self.read('durations.txt')})"]
        for name in ("job.log", "console.log"):
            if (self.out_dir / name).exists():
                parts.append(f"--- {name} (tail)\n" + "\n".join(self.read(name).splitlines()[-25:]))
        return "\n".join(parts)


def host_socketcan_problem() -> str | None:
    """None when this kernel carries vcan traffic and vcan0 and vcan1 are up, else why not."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as exc:
        return f"the host kernel has no CAN sockets ({exc})"
    for channel in (CHANNEL, SILENT_CHANNEL):
        up = subprocess.run([SCRIPTS / "vcan-up.sh", channel], capture_output=True, text=True, timeout=30)
        if up.returncode != 0:
            return f"cannot bring up {channel} here: {up.stderr.strip().splitlines()[-1:] or up.returncode}"
    return None


#: The scripts run rins-fw and rins-host with the interpreter that runs the tests (the VM's
#: root is this machine's, so the same path works inside it), never a path into .venv.
SCRIPT_ENV = {**os.environ, "RINS_PYTHON": sys.executable}


def _run_bounded(cmd: list, timeout_s: float, log_path: Path) -> int:
    """Run ``cmd`` in its own process group; kill the whole group on timeout or error."""
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=REPO_ROOT, env=SCRIPT_ENV,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return 124
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=30)


@pytest.fixture(scope="session")
def loopback_run(tmp_path_factory) -> LoopbackRun:
    """Run scripts/vcan/loopback.sh once, on the host or in the VM (see the module doc)."""
    out_dir = tmp_path_factory.mktemp("vcan-loopback")
    in_ci = bool(os.environ.get("CI"))
    host_problem = host_socketcan_problem()
    if host_problem is None:
        status = _run_bounded([SCRIPTS / "loopback.sh", out_dir, CHANNEL], HOST_JOB_TIMEOUT_S,
                              out_dir / "job.log")
        return LoopbackRun(out_dir, "host", status)
    if not (shutil.which("qemu-system-x86_64") or in_ci):
        pytest.skip(f"no real SocketCAN: {host_problem}, and no qemu-system-x86_64 for the VM")
    started = time.monotonic()
    setup = subprocess.run([SCRIPTS / "setup.sh"], capture_output=True, text=True,
                           timeout=SETUP_TIMEOUT_S, stdin=subprocess.DEVNULL)
    if setup.returncode != 0:
        reason = (setup.stderr.strip().splitlines() or ["no output"])[-1]
        if in_ci:
            pytest.fail(f"vcan VM setup failed: {reason}", pytrace=False)
        pytest.skip(f"vcan VM setup failed: {reason}")
    setup_done = time.monotonic()
    numba_cache = Path(setup.stdout.strip().splitlines()[-1]).parent / "numba-cache"
    warm = subprocess.run([SCRIPTS / "warm-numba-cache.sh", numba_cache], capture_output=True, text=True, env=SCRIPT_ENV,
                          timeout=WARM_TIMEOUT_S, stdin=subprocess.DEVNULL)
    if warm.returncode != 0:
        pytest.fail(f"warming rins-fw's numba cache failed: {warm.stderr.strip()}", pytrace=False)
    shutil.copytree(numba_cache, out_dir / "numba-cache")
    warm_done = time.monotonic()
    status = _run_bounded([SCRIPTS / "run-vm.sh", "--timeout", str(VM_TIMEOUT_S), out_dir, "--",
                           "env", f"RINS_PYTHON={sys.executable}", SCRIPTS / "loopback.sh"],
                          VM_TIMEOUT_S + 60, out_dir / "run-vm.log")
    (out_dir / "durations.txt").write_text(
        f"setup.sh {setup_done - started:.1f} s, warm-numba-cache.sh {warm_done - setup_done:.1f} s, "
        f"VM {time.monotonic() - warm_done:.1f} s\n")
    return LoopbackRun(out_dir, "vm", status)

"""Separate processes for the two-process tests: python-can-remote's server on 127.0.0.1,
``rins-fw`` and ``rins-host`` run by the interpreter that runs the tests (never a path
into a virtual environment). Every process started is stopped by the fixture's finalizer.

The fixtures ``processes`` and ``remote_url`` are registered in tests/conftest.py.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

RINS_FW = [sys.executable, "-m", "firmware_sim.cli"]
RINS_HOST = [sys.executable, "-m", "host_tools.cli"]
SERVER_START_S = 60.0       # a loaded CI machine starts python slowly


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
    """Terminate, then kill, a process of ours; close its pipes."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream:
            stream.close()


@pytest.fixture
def processes():
    """``start(argv, **popen)``: a subprocess, terminated (then killed) at teardown."""
    started = []

    def start(argv, **kw):
        proc = subprocess.Popen(argv, **kw)
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        stop(proc)


def start_server(processes) -> tuple[str, subprocess.Popen]:
    """A python-can-remote server on 127.0.0.1 with a virtual bus behind it: (its ws:// URL, process)."""
    port = free_port()
    proc = processes([sys.executable, "-m", "can_remote", "--interface=virtual", "--channel=0",
                      "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + SERVER_START_S
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return f"ws://127.0.0.1:{port}/", proc
        except OSError:
            time.sleep(0.1)
    pytest.fail(f"python-can-remote server did not listen on 127.0.0.1:{port} within {SERVER_START_S} s")


@pytest.fixture
def remote_url(processes):
    return start_server(processes)[0]


def wait_line(proc: subprocess.Popen, text: str, timeout_s: float = 60.0) -> list[str]:
    """Read proc's stdout until a line containing ``text`` (the pipe stays open); the lines read."""
    deadline = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            return seen
    pytest.fail(f"no line with {text!r} from {proc.args} within {timeout_s} s; got {seen!r}")


def start_device(processes, url: str, *extra: str, speed: float = 5.0) -> subprocess.Popen:
    """rins-fw on the remote bus; returns once it printed its banner (its emulator is built)."""
    proc = processes([*RINS_FW, "-i", "remote", "-c", url, "--speed", str(speed), *extra],
                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    seen = []
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        seen.append(line)
        if "SIGINT/SIGTERM stops" in line:
            return proc
    pytest.fail(f"rins-fw did not start: {''.join(seen)}")

"""Sped-up hardware-in-the-loop runs never false-fault, and a host that dies is faulted in time.

The emulator (``rins-fw --speed 10 --fd``, the default watchdog of 1 s) and ``rins-host run``
are separate processes joined by python-can-remote on 127.0.0.1, while two other processes keep
both cores busy. Before the watchdog timed the host's silence on the wall clock too (issue
12), 3 of 3 such runs ended in FaultWatchdog. Slow: about a minute and a half.

The IMU streams FD frames, about 2,700 frames/s at 10x against 8,700 for classic ones: the
relay (one Python process that copies every frame to every client) and the host each need
about 25 us of CPU per frame, so with classic frames on these two loaded cores they get
barely what the stream needs, and on a machine with any other work they fall behind without
bound (a CI run at load 5.2: 10 of 20 runs with acks 30 s late, 4 in FaultWatchdog, two of them
with heartbeats at most 0.13 s apart on the bus; a quiet run: a killed host's fault relayed 1.9 s late). That is the relay's
throughput, not the watchdog this test is about (docs/firmware.md, "Where the silence is
measured"); with FD frames both have three times the room.

A killed host: the device must raise FaultWatchdog once the host has been silent for the
timeout (1 s of wall time at 10x); the test measures, on its own bus client, the wall time
from the last HostHeartbeat to the first DeviceStatus with FaultWatchdog set: at least the
timeout less one heartbeat period and the relay's latency, at most the timeout plus
``DETECTION_SLACK_S`` (one control tick, one DeviceStatus, the relay through the server
on a loaded machine). Times are the frames' bus timestamps (the server's virtual bus
stamps a frame as it is put on the bus), so the test's own client, filtered in the server
to these two messages so that it does not double the relay's work, adds no latency of its own.
A run that faults is reported with the largest HostHeartbeat gap on the bus during it: a gap
under the timeout means the device faulted a host whose heartbeats were on the bus in time,
so the silence was in the server's forwarding to the emulator (the emulator's own stalls do
not count; docs/firmware.md, "Where the silence is measured").
"""

import os
import re
import signal
import subprocess
import sys
import threading
import time

import can
import pytest

from host_tools.contract.dbc import load_database
from tests.helpers.processes import RINS_HOST, start_device

pytestmark = pytest.mark.slow

RUNS = 10
KILLS = 3
SPEED = 10.0
RUN_DEVICE_S = "30s"           # device time per run: 3 s of wall time at 10x
TIMEOUT_S = 1.0                # the default [watchdog] heartbeat_timeout_s
HEARTBEAT_PERIOD_S = 0.1
DETECTION_SLACK_S = 0.5


class _Watcher(can.Listener):
    """Wall times of HostHeartbeat frames and of DeviceStatus frames with FaultWatchdog set."""

    def __init__(self):
        db = load_database()
        self.heartbeat_id = db.get_message_by_name("HostHeartbeat").frame_id
        self.status = db.get_message_by_name("DeviceStatus")
        self.lock = threading.Lock()
        self.heartbeats: list[float] = []      # bus timestamps (time.time() of the server), s
        self.faults: list[float] = []

    @property
    def can_filters(self) -> list[dict]:
        return [{"can_id": i, "can_mask": 0x7FF} for i in (self.heartbeat_id, self.status.frame_id)]

    def on_message_received(self, msg):
        if msg.arbitration_id == self.heartbeat_id:
            with self.lock:
                self.heartbeats.append(msg.timestamp)
        elif msg.arbitration_id == self.status.frame_id and self.status.decode(msg.data)["FaultWatchdog"]:
            with self.lock:
                self.faults.append(msg.timestamp)

    def largest_heartbeat_gap_s(self, start_s: float, end_s: float) -> float:
        """The longest time between two HostHeartbeats on the bus in [start_s, end_s] (time.time())."""
        with self.lock:
            beats = [t for t in self.heartbeats if start_s <= t <= end_s]
        return max((b - a for a, b in zip(beats, beats[1:])), default=float("nan"))

    def on_error(self, exc):
        pass


@pytest.fixture
def loaded_cores(processes):
    """Two processes that keep both cores busy for the whole test."""
    for _ in range(2):
        processes([sys.executable, "-c", "while True: pass"])


def test_sped_up_runs_never_false_fault_and_a_killed_host_is_faulted_in_time(processes, remote_url, loaded_cores,
                                                                                tmp_path):
    config = tmp_path / "fw.toml"
    config.write_text("[gimbal]\nrate_dps = 90.0\ndwell_s = 0.5\n")   # a motion: 2 s of device time
    start_device(processes, remote_url, "--fd", "--config", str(config), speed=SPEED)
    watcher = _Watcher()
    bus = can.Bus(interface="remote", channel=remote_url, can_filters=watcher.can_filters)
    notifier = can.Notifier(bus, [watcher], timeout=0.05)
    outcomes, gaps, detections, after_kill = [], [], [], []
    try:
        for i in range(RUNS):
            start_s = time.time()
            outcomes.append(_run(remote_url, tmp_path / f"run{i}.blf"))
            gaps.append(watcher.largest_heartbeat_gap_s(start_s, time.time()))
        false_faults = [(i, o, f"largest heartbeat gap on the bus {gaps[i]:.3f} s")
                        for i, o in enumerate(outcomes) if o != (0, "none")]
        print(f"{RUNS} runs at --speed {SPEED:g} on loaded cores (load average {os.getloadavg()[0]:.1f}): "
              f"{RUNS - len(false_faults)} clean, largest HostHeartbeat gap on the bus {max(gaps):.3f} s; "
              f"not clean: {false_faults}", flush=True)
        for k in range(KILLS):
            detections.append(_kill_a_host_mid_run(processes, remote_url, watcher, tmp_path / f"killed{k}.log"))
            after_kill.append(_run(remote_url, tmp_path / f"after{k}.blf"))   # clears the fault itself
    finally:
        notifier.stop(timeout=2.0)
        bus.shutdown()
        print(f"killed hosts faulted after {', '.join(f'{d:.3f}' for d in detections)} s of silence on the bus; "
              f"runs after a kill: {after_kill} (load average {os.getloadavg()[0]:.1f})")
    assert not false_faults, false_faults
    assert all(o == (0, "none") for o in after_kill), after_kill
    assert len(detections) == KILLS
    for silence_s in detections:
        assert TIMEOUT_S - HEARTBEAT_PERIOD_S - 0.05 <= silence_s <= TIMEOUT_S + DETECTION_SLACK_S, detections


def _host_run(url, log, *extra: str) -> list[str]:
    """``rins-host run`` of OPT8 on FD frames over the relay at ``url``, recorded to ``log``."""
    return [*RINS_HOST, "run", "-i", "remote", "-c", url, "--fd", "--sequence", "OPT8", *extra, "--timeout", "30s",
            "-o", str(log)]


def _run(url, log) -> tuple[int, str]:
    """One `rins-host run` of RUN_DEVICE_S: (exit status, its "faults seen" or its error)."""
    run = subprocess.run(_host_run(url, log, "--duration", RUN_DEVICE_S), capture_output=True, text=True, timeout=300)
    faults = re.search(r"^faults seen: (.*)$", run.stdout, re.M)
    return run.returncode, faults.group(1) if faults else run.stderr.strip()[-300:]


def _kill_a_host_mid_run(processes, url, watcher: _Watcher, log) -> float:
    """SIGKILL a running host; the wall time from its last heartbeat to the first FaultWatchdog."""
    host = processes(_host_run(url, log), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    while not any("running OPT8" in line for line in lines):
        line = host.stdout.readline()
        if not line:
            host.wait(timeout=30)
            pytest.fail(f"the host to be killed ended first (exit {host.returncode}): {''.join(lines)}"
                        f"{host.stderr.read()}")
        lines.append(line)
    time.sleep(1.0)
    with watcher.lock:
        watcher.faults.clear()
    host.send_signal(signal.SIGKILL)
    host.wait(timeout=30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        with watcher.lock:
            if watcher.faults:
                fault_s = watcher.faults[0]
                last_beat_s = max(t for t in watcher.heartbeats if t <= fault_s)
                return fault_s - last_beat_s
        time.sleep(0.05)
    pytest.fail("the device never raised FaultWatchdog after its host was killed")

"""Sped-up hardware-in-the-loop runs never false-fault, and a host that dies is faulted in time.

The emulator (``rins-fw --speed 10``, the default watchdog of 1 s) and ``rins-host run`` are
separate processes joined by python-can-remote on 127.0.0.1, while two other processes keep
both cores busy. Before the watchdog timed the host's silence on the wall clock too (issue
12), 3 of 3 such runs ended in FaultWatchdog. Slow: about two to four minutes.

A killed host: the device must raise FaultWatchdog once the host has been silent for the
timeout (1 s of wall time at 10x); the test measures, on its own bus client, the wall time
from the last HostHeartbeat to the first DeviceStatus with FaultWatchdog set: at least the
timeout less one heartbeat period and the relay's latency, at most the timeout plus
``DETECTION_SLACK_S`` (one control tick, one DeviceStatus, the relay through the server
on a loaded machine).
"""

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

RUNS = 20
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
        self.heartbeats: list[float] = []
        self.faults: list[float] = []

    def on_message_received(self, msg):
        now = time.monotonic()
        if msg.arbitration_id == self.heartbeat_id:
            with self.lock:
                self.heartbeats.append(now)
        elif msg.arbitration_id == self.status.frame_id and self.status.decode(msg.data)["FaultWatchdog"]:
            with self.lock:
                self.faults.append(now)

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
    start_device(processes, remote_url, "--config", str(config), speed=SPEED)
    bus = can.Bus(interface="remote", channel=remote_url)
    watcher = _Watcher()
    notifier = can.Notifier(bus, [watcher], timeout=0.05)
    outcomes, detections = [], []
    try:
        kill_at = {RUNS // (KILLS + 1) * (k + 1) for k in range(KILLS)}
        for i in range(RUNS):
            run = subprocess.run([*RINS_HOST, "run", "-i", "remote", "-c", remote_url, "--sequence", "OPT8",
                                  "--duration", RUN_DEVICE_S, "--timeout", "30s", "-o", str(tmp_path / f"run{i}.blf")],
                                 capture_output=True, text=True, timeout=300)
            faults = re.search(r"^faults seen: (.*)$", run.stdout, re.M)
            outcomes.append((run.returncode, faults.group(1) if faults else run.stderr.strip()[-200:]))
            if i in kill_at:
                detections.append(_kill_a_host_mid_run(processes, remote_url, watcher, tmp_path / f"killed{i}.log"))
    finally:
        notifier.stop(timeout=2.0)
        bus.shutdown()
    false_faults = [(i, o) for i, o in enumerate(outcomes) if o != (0, "none")]
    print(f"{RUNS} runs at --speed {SPEED:g} on loaded cores: {RUNS - len(false_faults)} clean; "
          f"killed hosts faulted after {', '.join(f'{d:.3f}' for d in detections)} s of wall silence")
    assert not false_faults, false_faults
    assert len(detections) == KILLS
    for silence_s in detections:
        assert TIMEOUT_S - HEARTBEAT_PERIOD_S - 0.05 <= silence_s <= TIMEOUT_S + DETECTION_SLACK_S, detections


def _kill_a_host_mid_run(processes, url, watcher: _Watcher, log) -> float:
    """SIGKILL a running host; the wall time from its last heartbeat to the first FaultWatchdog."""
    host = processes([*RINS_HOST, "run", "-i", "remote", "-c", url, "--sequence", "OPT8", "--timeout", "30s",
                      "-o", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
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
    killed_at = time.monotonic()
    deadline = killed_at + 30
    while time.monotonic() < deadline:
        with watcher.lock:
            if watcher.faults:
                fault_s = watcher.faults[0]
                last_beat_s = max(t for t in watcher.heartbeats if t <= fault_s)
                return fault_s - last_beat_s
        time.sleep(0.05)
    pytest.fail("the device never raised FaultWatchdog after its host was killed")

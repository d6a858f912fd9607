"""send, monitor and python-can's bus flags between separate processes over python-can-remote
(127.0.0.1), and the monitor in a real terminal (tmux). Slow: each test starts processes;
every one is stopped by the ``processes`` fixture."""

import os
import shutil
import signal
import subprocess
import textwrap
import time
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT
from tests.helpers.processes import RINS_HOST, start_device, wait_line
from tests.helpers.screenshot import render_png

pytestmark = pytest.mark.slow

SCREENSHOT = REPO_ROOT / "docs" / "img" / "monitor.png"
FAST_GIMBAL = textwrap.dedent("""
    [gimbal]
    rate_dps = 90.0
    dwell_s = 0.5
""")


@pytest.fixture
def device(processes, remote_url, tmp_path):
    config = tmp_path / "fw.toml"
    config.write_text(FAST_GIMBAL)
    return remote_url, start_device(processes, remote_url, "--config", str(config), speed=5.0)


def _host(*args, env=None, timeout=120):
    return subprocess.run([*RINS_HOST, *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def test_send_each_command_and_its_exit_status(device):
    url, _ = device
    bus = ["-i", "remote", "-c", url]
    ident = _host("send", "REQUEST_IDENTITY", *bus)
    assert ident.returncode == 0, ident.stderr
    assert "REQUEST_IDENTITY: ACCEPTED; CommandAck for 0x080" in ident.stdout and "DBC 1.0" in ident.stdout
    refused = _host("send", "CLEAR_FAULT", *bus)              # nothing to clear: the device says why
    assert refused.returncode == 1 and "CLEAR_FAULT: REJECTED (WRONG_STATE)" in refused.stdout
    assert _host("send", "SET_RATE", "120", *bus).returncode == 1             # over MAX_RATE_DPS: the device refuses
    assert _host("send", "SET_RATE", "90", *bus).returncode == 0
    assert _host("send", "SET_DWELL", "200ms", *bus).returncode == 0
    started = _host("send", "START_SEQUENCE", "FLIP_Z", *bus, "--keep-alive", "1s")
    assert started.returncode == 0 and "device state: RUNNING" in started.stdout, started.stdout
    # no host now: the watchdog faults the device after its timeout, and CLEAR_FAULT is accepted
    # once the motion in progress has ended
    deadline = time.monotonic() + 30
    while (cleared := _host("send", "CLEAR_FAULT", *bus)).returncode != 0 and time.monotonic() < deadline:
        assert "REJECTED" in cleared.stdout
        time.sleep(0.5)
    assert cleared.returncode == 0, cleared.stdout
    assert _host("send", "HOME", *bus, "--keep-alive", "3s").returncode == 0
    assert _host("send", "STOP", *bus).returncode == 0
    bad = _host("send", "START_SEQUENCE", "OPT99", *bus)
    assert bad.returncode == 2 and bad.stderr.startswith("rins-host send: error: START_SEQUENCE 'OPT99'")


def test_send_without_an_answer_exits_2(remote_url):
    silent = _host("send", "STOP", "-i", "remote", "-c", remote_url, "--timeout", "1s")
    assert silent.returncode == 2
    assert silent.stderr.startswith("rins-host send: error: no Identity frame from the device within 1.0 s")


def test_python_can_bus_flags_config_sections_and_the_environment(device, tmp_path):
    url, _ = device
    ini = tmp_path / "bench.ini"
    ini.write_text(f"[default]\ninterface = virtual\nchannel = nowhere\n[gimbal]\ninterface = remote\nchannel = {url}\n")
    by_section = _host("inspect", "--bus-config", f"{ini}:gimbal", "--duration", "1s")
    assert by_section.returncode == 0 and "DeviceStatus" in by_section.stdout, by_section.stderr
    filtered = _host("inspect", "-i", "remote", "-c", url, "--filter", "100:7FF", "--duration", "1s")
    assert filtered.returncode == 0 and "Adding filter" not in filtered.stdout
    rows = [line.split()[0] for line in filtered.stdout.splitlines() if line.startswith(("Imu", "Device", "Gimbal"))]
    assert rows == ["DeviceStatus"], filtered.stdout
    env = {"CAN_INTERFACE": "remote", "CAN_CHANNEL": url}
    assert _host("record", "-o", str(tmp_path / "x.log"), "--duration", "1s", env=env).returncode == 2   # not opted in
    opted = _host("record", "--bus-env", "-o", str(tmp_path / "env.log"), "--duration", "1s", env=env)
    assert opted.returncode == 0 and "recorded" in opted.stdout, opted.stderr
    also = _host("inspect", "--duration", "1s", env={**env, "RINS_BUS_ENV": "1"})
    assert also.returncode == 0 and "DeviceStatus" in also.stdout


def test_monitor_without_a_terminal_prints_lines_and_the_report_on_ctrl_c(device, processes):
    url, _ = device
    mon = processes([*RINS_HOST, "monitor", "-i", "remote", "-c", url, "--interval", "0.5s"],
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = wait_line(mon, "state=IDLE", timeout_s=60)
    assert all(line.startswith("t=") for line in lines[-1:])
    mon.send_signal(signal.SIGINT)
    out, err = mon.communicate(timeout=60)
    assert mon.returncode == 130, err
    assert f"live on remote {url}: " in out and "state timeline:" in out and out.rstrip().endswith("faults seen: none")


def test_monitor_in_a_terminal_shows_a_running_device_then_the_report(device, processes, tmp_path):
    if shutil.which("tmux") is None:
        pytest.skip("tmux is not installed")
    url, _ = device
    runner = processes([*RINS_HOST, "run", "-i", "remote", "-c", url, "--sequence", "OPT8", "-o",
                        str(tmp_path / "run.log")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_line(runner, "running OPT8", timeout_s=60)
    session = f"rins-monitor-{os.getpid()}"
    command = " ".join([*RINS_HOST, "monitor", "-i", "remote", "-c", url, "--window", "2s"])
    env = f"PYTHONPATH={os.environ.get('PYTHONPATH', '')} "
    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "150", "-y", "45", env + command], check=True)
    subprocess.run(["tmux", "set-option", "-t", session, "remain-on-exit", "on"], check=True)
    try:
        screen = ""
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            time.sleep(1.0)
            screen = _capture(session)
            if "RUNNING" in screen and "ImuClassicGimbal" in screen and "gyro deg/h" in screen:
                break
        assert "rins-host monitor" in screen and "RUNNING" in screen, screen
        for field in ("attitude", "motion", "step", "angle deg", "rate deg/s", "turns", "bus load",
                      "dev_hz", "dbc_hz", "crc", "lost", "gaps", "gyro deg/h", "accel ug"):
            assert field in screen, (field, screen)
        png = render_png(_capture(session, colours=True), tmp_path / "monitor.png")
        if os.environ.get("RINS_UPDATE_SCREENSHOTS"):
            shutil.copy(png, SCREENSHOT)
        subprocess.run(["tmux", "send-keys", "-t", session, "C-c"], check=True)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and "faults seen:" not in (screen := _capture(session, history=True)):
            time.sleep(0.5)
        assert "state timeline:" in screen and "faults seen:" in screen, screen
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], check=False, capture_output=True)
        runner.send_signal(signal.SIGINT)
        runner.communicate(timeout=60)


def _capture(session: str, colours: bool = False, history: bool = False) -> str:
    argv = ["tmux", "capture-pane", "-p", "-t", session] + (["-e"] if colours else []) + (["-S", "-200"] if history else [])
    return subprocess.run(argv, capture_output=True, text=True, check=True).stdout


def test_monitor_replays_a_log_at_a_speed(tmp_path, emulator, capsys):
    from host_tools.cli import main
    channel, _ = emulator(speed=10.0)
    log = tmp_path / "rec.blf"
    assert main(["record", "-i", "virtual", "-c", channel, "-o", str(log), "--duration", "1s"]) == 0
    capsys.readouterr()
    assert main(["monitor", "--replay", str(log), "--speed", "2", "--interval", "0.2s", "--plain"]) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("t=")]
    assert len(lines) >= 2 and "state=IDLE" in lines[-1]
    assert f"{log}: " in out and "faults seen: none" in out
    assert Path(log).exists()

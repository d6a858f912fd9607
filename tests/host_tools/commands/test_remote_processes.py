"""The device and the host as separate processes: rins-fw and rins-host joined by
python-can-remote's server on 127.0.0.1 (a virtual bus behind it). Slow: each test
starts three processes; every process is stopped by a fixture finalizer."""

import signal
import subprocess
import textwrap
import time

import can
import pytest

from host_tools.canbus.logs import read_log
from host_tools.contract.dbc import load_database
from tests.helpers.processes import RINS_HOST, start_device, start_server, wait_line

pytestmark = pytest.mark.slow

SPEED = 5.0


@pytest.fixture
def device(processes, remote_url, tmp_path):
    """rins-fw on the remote bus at SPEED x real time, with the default watchdog (1 s): it times
    the host's silence on the wall clock too, so the 10 Hz heartbeat holds at any speed."""
    config = tmp_path / "fw.toml"
    config.write_text(textwrap.dedent("""
        [gimbal]
        rate_dps = 90.0
        dwell_s = 0.5
    """))
    proc = start_device(processes, remote_url, "--config", str(config), speed=SPEED)
    return remote_url, proc


def _host(processes, url, *args):
    return processes([*RINS_HOST, *args[:1], "--interface", "remote", "--channel", url, *args[1:]],
                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_line(proc, text, timeout_s=30.0):
    return wait_line(proc, text, timeout_s)


def _last_state(log) -> str:
    status = load_database().get_message_by_name("DeviceStatus")
    frames = [m for m in read_log(log) if m.arbitration_id == status.frame_id]
    return str(status.decode(frames[-1].data)["State"])


def _live_state(url) -> str:
    """The State of the next DeviceStatus seen by a fresh client of the remote server."""
    status = load_database().get_message_by_name("DeviceStatus")
    bus = can.Bus(interface="remote", channel=url)
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            msg = bus.recv(timeout=0.5)
            if msg is not None and msg.arbitration_id == status.frame_id:
                return str(status.decode(msg.data)["State"])
    finally:
        bus.shutdown()
    pytest.fail("no DeviceStatus through the remote server within 5 s")


def test_run_across_processes_through_the_remote_server(device, processes, tmp_path):
    url, _ = device
    log = tmp_path / "run.blf"
    host = _host(processes, url, "run", "--sequence", "FLIP_Z", "--duration", "6", "-o", str(log))
    out, err = host.communicate(timeout=120)
    assert host.returncode == 0, err
    assert "motions performed:" in out and "Az+" in out and "Dz-" in out
    assert "device state at the end: IDLE" in out
    assert _last_state(log) == "IDLE"
    assert _live_state(url) == "IDLE"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_run_stops_the_gimbal_and_keeps_a_readable_log(sig, device, processes, tmp_path):
    url, _ = device
    log = tmp_path / "stopped.log"
    host = _host(processes, url, "run", "--sequence", "OPT8", "-o", str(log))   # no --duration: until stopped
    _wait_line(host, "running OPT8")
    time.sleep(1.0)
    host.send_signal(sig)
    out, err = host.communicate(timeout=60)
    assert host.returncode == 130, err
    assert "interrupted: stopping the gimbal" in out and "device state at the end: IDLE" in out
    frames = list(read_log(log))          # readable to its end (read_log raises otherwise)
    assert len(frames) > 100
    assert _last_state(log) == "IDLE"
    assert _live_state(url) == "IDLE"


def test_record_across_processes_stops_on_sigterm_with_a_readable_log(device, processes, tmp_path):
    url, _ = device
    log = tmp_path / "rec.asc"
    rec = _host(processes, url, "record", "-o", str(log))
    _wait_line(rec, "recording to")
    time.sleep(1.0)
    rec.send_signal(signal.SIGTERM)
    out, err = rec.communicate(timeout=30)
    assert rec.returncode == 130, err
    frames = list(read_log(log))
    assert f"recorded {len(frames)} frames" in out and len(frames) > 100


def test_inspect_live_across_processes(device, processes):
    url, _ = device
    host = _host(processes, url, "inspect", "--duration", "1.5")
    out, err = host.communicate(timeout=60)
    assert host.returncode == 0, err
    assert "DeviceStatus" in out and "ImuClassicX" in out and "state timeline:" in out


def test_record_when_the_bus_goes_away_is_one_error_line_and_keeps_the_log(processes, tmp_path):
    url, server = start_server(processes)
    log = tmp_path / "gone.csv"
    rec = _host(processes, url, "record", "-o", str(log))
    _wait_line(rec, "recording to")
    server.terminate()
    out, err = rec.communicate(timeout=30)
    assert rec.returncode == 1
    assert err.startswith("rins-host record: error: the bus failed while recording") and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert list(read_log(log)) == []          # nothing was on the bus, but the log is a readable log

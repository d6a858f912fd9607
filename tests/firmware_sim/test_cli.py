"""rins-fw: one-line errors with exit 2, a clean SIGTERM/SIGINT stop with exit 0.

The error cases call ``main`` in-process; the stop cases run the real command as a
subprocess (on ``virtual``, and across processes on a python-can-remote server bound
to 127.0.0.1).
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from firmware_sim.cli import main
from firmware_sim.protocol import crc8_frame, encode_host_frame, load_database

REPO = Path(__file__).resolve().parents[2]
RINS_FW = [sys.executable, "-m", "firmware_sim.cli"]
DB = load_database()


@pytest.mark.parametrize("argv,fragment", [
    (["--speed", "0"], "--speed: must be a number > 0 or 'max'"),
    (["--speed", "fast"], "--speed: must be a number > 0 or 'max'"),
    (["--seed", "-1"], "--seed: must be a non-negative integer"),
    (["--bitrate", "x"], "--bitrate: invalid int value"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--interface", "no_such_interface", "--channel", "0"], "invalid choice: 'no_such_interface'"),
    (["--bus-kwargs", "no-equals-sign"], "Unable to parse bus keyword argument"),
])
def test_bad_arguments_one_line_exit_2(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1 and err.startswith("rins-fw: error:")


def test_bad_files_one_line_exit_2(tmp_path, capsys):
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[gimbal]\nrat_dps = 3\n")
    cases = [
        (["--config", str(tmp_path / "missing.toml")], "cannot read"),
        (["--config", str(bad_toml)], "unknown key [gimbal] rat_dps"),
        (["--bus-config", str(tmp_path / "missing.ini")], "no such file"),
        (["--dbc", str(bad_toml)], "--dbc"),
    ]
    for argv, fragment in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1, (argv, err)


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "rins-fw --interface socketcan --channel vcan0 --fd" in capsys.readouterr().out


def _wait_banner(proc: subprocess.Popen) -> str:
    """The start banner, skipping any line before it (e.g. a library warning); fails with
    everything the process said if it ends first, or kills it after 60 s without one."""
    seen = []
    killer = threading.Timer(60.0, proc.kill)
    killer.start()
    try:
        for line in proc.stderr:
            if line.startswith("rins-fw "):
                return line
            seen.append(line)
    finally:
        killer.cancel()
    raise AssertionError("no banner: " + "".join(seen))


def _stop(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGTERM, pytest.param(signal.SIGINT, marks=pytest.mark.slow)])
def test_runs_on_virtual_until_a_signal_then_exits_0(sig, tmp_path):
    proc = subprocess.Popen(RINS_FW + ["--interface", "virtual", "--channel", "cli-test", "--speed", "max"],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        banner = _wait_banner(proc)
        assert "virtual channel cli-test, IMU classic 200 Hz, speed max, seed 0, DBC 1.0" in banner
        time.sleep(0.5)
        rc, err = _stop(proc, sig)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert rc == 0, err
    assert "stopped at sim time" in err and "Traceback" not in err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def remote_server():
    """A python-can-remote server on 127.0.0.1 backed by a virtual bus; yields its URL."""
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "can_remote", "--interface=virtual", "--channel=0",
                               "-H", "127.0.0.1", "-p", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                break
        except OSError:
            if time.monotonic() > deadline or server.poll() is not None:
                server.kill()
                raise RuntimeError("can_remote server did not start")
            time.sleep(0.2)
    yield f"ws://127.0.0.1:{port}/"
    server.terminate()
    try:
        server.wait(10)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait(10)


@pytest.mark.slow
def test_other_process_talks_to_it_over_python_can_remote(remote_server):
    proc = subprocess.Popen(RINS_FW + ["--interface", "remote", "--channel", remote_server, "--fd",
                                       "--speed", "5"], cwd=REPO, stderr=subprocess.PIPE, text=True)
    bus = None
    try:
        _wait_banner(proc)
        bus = can.Bus(interface="remote", channel=remote_server)
        seen, ack = set(), None
        cmd = encode_host_frame(DB, "HostCommand", 0, {"CommandCode": 7})   # REQUEST_IDENTITY
        deadline = time.monotonic() + 30
        sent = False
        while time.monotonic() < deadline and (ack is None or "Identity" not in seen or "ImuFd" not in seen):
            msg = bus.recv(timeout=0.5)
            if msg is None:
                continue
            name = DB.get_message_by_frame_id(msg.arbitration_id).name
            seen.add(name)
            if name == "DeviceStatus" and not sent:
                bus.send(can.Message(arbitration_id=0x80, data=cmd, is_extended_id=False))
                sent = True
            if name == "CommandAck":
                assert bytes(msg.data)[0] == crc8_frame(msg.arbitration_id, msg.data)
                ack = DB.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
            if name == "ImuFd":
                assert msg.is_fd
        assert ack is not None and ack["Result"] == 0 and ack["CommandCode"] == 7
        assert {"ImuFd", "Identity", "DeviceStatus", "GimbalStatus", "ImuSync"} <= seen
        rc, err = _stop(proc, signal.SIGTERM)
        assert rc == 0, err
    finally:
        if bus is not None:
            bus.shutdown()
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def test_bus_config_file_with_command_line_overrides(tmp_path, capsys):
    from firmware_sim.cli import build_parser, bus_kwargs
    ini = tmp_path / "bench.ini"
    ini.write_text("[default]\ninterface = virtual\nchannel = from-file\nbitrate = 500000\nreceive_own_messages = False\n")
    kwargs = bus_kwargs(build_parser().parse_args(["--bus-config", str(ini), "--channel", "from-cli"]), fd=True)
    assert kwargs["interface"] == "virtual" and kwargs["channel"] == "from-cli" and kwargs["fd"] is True
    assert int(kwargs["bitrate"]) == 500000
    bus = can.Bus(**kwargs)                                 # python-can takes it as it is
    bus.shutdown()
    assert bus_kwargs(build_parser().parse_args([]), fd=False) == {"interface": "virtual"}
    empty = tmp_path / "empty.ini"
    empty.write_text("[default]\nchannel = 0\n")
    try:
        elsewhere = can.util.load_config(path=str(empty)).get("interface")   # env or ~/.canrc
    except can.CanError:
        elsewhere = None
    if elsewhere is None:
        assert main(["--bus-config", str(empty)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"rins-fw: error: --bus-config {empty}:") and err.count("\n") == 1

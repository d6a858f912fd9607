"""The first list of issue 12, each as a new user met it (every test failed before the fix)."""

import signal
import socket
import subprocess
import sys
import threading
import time

from host_tools.cli import main
from tests.helpers.processes import RINS_HOST

FAST = ["--rate", "90", "--dwell", "0.2"]


def test_a_run_that_clears_a_fault_itself_is_not_failed_for_it(emulator, tmp_path, capsys):
    """It printed "sent CLEAR_FAULT", completed, then exited 1 for the fault it had cleared."""
    channel, node = emulator(speed=10.0)
    bus = ["-i", "virtual", "-c", channel]
    assert main(["send", "START_SEQUENCE", "FLIP_Z", *bus]) == 0      # and no host: the watchdog faults it
    deadline = time.monotonic() + 30
    while node.state != "FAULT" and time.monotonic() < deadline:
        time.sleep(0.05)
    while node.stats.attitude not in ("A", "D") or node.controller.phase.name == "ROTATING":
        time.sleep(0.05)                                          # CLEAR_FAULT waits for the motion's end
    capsys.readouterr()
    assert main(["run", *bus, "--sequence", "FLIP_Z", *FAST, "--duration", "3s", "-o", str(tmp_path / "r.log")]) == 0
    out = capsys.readouterr().out
    assert "the device was in FAULT at the start: sent CLEAR_FAULT" in out
    assert "faults seen: none" in out
    assert "faults before this run (cleared at its start, not counted): FaultWatchdog" in out
    assert node.state == "IDLE"


def test_durations_take_units_everywhere(emulator, tmp_path, capsys):
    """`record --duration 3s` was "invalid float value"."""
    channel, _ = emulator(speed=10.0)
    bus = ["-i", "virtual", "-c", channel]
    assert main(["record", *bus, "-o", str(tmp_path / "a.log"), "--duration", "500ms"]) == 0
    assert main(["inspect", *bus, "--duration", "0.5s"]) == 0
    assert main(["run", *bus, "--sequence", "FLIP_Z", *FAST, "--duration", "0.05m", "-o", str(tmp_path / "b.log")]) == 0
    assert "running FLIP_Z for 3 s of device time" in capsys.readouterr().out
    assert main(["record", *bus, "-o", str(tmp_path / "c.log"), "--duration", "3 parsecs"]) == 2
    assert "not a duration" in capsys.readouterr().err


def test_inspect_assumes_the_bit_rate_busload_and_the_readme_use(tmp_path, capsys):
    """inspect assumed 500 kbit/s while busload and the README use 1 Mbit/s."""
    import can

    from tests.helpers.synth_frames import imu_stream
    log = tmp_path / "x.log"
    writer = can.Logger(log)
    for msg in imu_stream(100):
        writer.on_message_received(msg)
    writer.stop()
    assert main(["inspect", str(log)]) == 0
    assert "bus load at 1000 kbit/s" in capsys.readouterr().out
    assert main(["busload"]) in (0, 1)
    assert "1 Mbit/s" in capsys.readouterr().out


def test_version_of_both_programs():
    for module, name in (("host_tools.cli", "rins-host"), ("firmware_sim.cli", "rins-fw")):
        out = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and out.stdout.startswith(f"{name} 0."), out


def test_demo_and_compare_refuse_a_duration_shorter_than_one_period_before_emulating(tmp_path, capsys):
    """`demo --duration 60` emulated both runs and only then failed with a closure error."""
    started = time.monotonic()
    assert main(["demo", "--duration", "60", "--out", str(tmp_path / "d")]) == 2
    assert main(["compare", "--errors", "config/navgrade.toml", "--duration", "5m", "--sequence", "OPT16",
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("shorter than one period of OPT16 (448 s of device time") == 2 and "nothing was emulated" in err
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())
    assert time.monotonic() - started < 60      # a refusal, not an emulated run (which takes minutes)


def test_ctrl_c_while_inspect_is_still_opening_the_bus_prints_the_report(tmp_path):
    """Ctrl-C during inspect's start-up (here: a server that accepts and never answers) gave no report."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        accepted = []
        threading.Thread(target=lambda: accepted.append(listener.accept()), daemon=True).start()
        proc = subprocess.Popen([*RINS_HOST, "inspect", "-i", "remote", "-c", f"ws://127.0.0.1:{port}/"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while not accepted and time.monotonic() < deadline:
            time.sleep(0.1)
        assert accepted, "inspect never connected"
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        for conn, _ in accepted:
            conn.close()
    assert proc.returncode == 130, err
    assert f"live on remote ws://127.0.0.1:{port}/: 0 frames" in out and "faults seen: none" in out

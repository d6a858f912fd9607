"""rins-host run against the real emulator in-process (virtual bus), and its refusals."""

import re

import pytest

from host_tools.canbus.logs import read_log
from host_tools.cli import main
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database
from host_tools.contract.e2e import crc_ok
from tests.helpers.channels import unique_channel
from tests.helpers.emulator import drain

FAST = ["--rate", "90", "--dwell", "0.2"]


def _run(channel, *extra, log):
    return main(["run", "--interface", "virtual", "--channel", channel, "-o", str(log), *extra])


def _frames(log, name):
    frame_id = load_database().get_message_by_name(name).frame_id
    return [m for m in read_log(log) if m.arbitration_id == frame_id]


def test_run_builtin_sequence_records_summarises_and_leaves_the_device_idle(emulator, tmp_path, capsys):
    channel, node = emulator(speed=10.0)
    log = tmp_path / "run.blf"
    assert _run(channel, "--sequence", "FLIP_Z", *FAST, "--duration", "5", log=log) == 0
    out = capsys.readouterr().out
    assert "device: firmware" in out and "DBC 1.0" in out
    motions = re.findall(r"^\s+(\d+) (Az\+|Dz-)\s", out, re.M)
    assert [m for _, m in motions][:2] == ["Az+", "Dz-"]
    assert "faults seen: none" in out and "device state at the end: IDLE" in out
    assert node.state == "IDLE"
    # every frame the host sent is in the log, sealed, with its counter +1 per frame
    commands = _frames(log, "HostCommand")
    assert len(commands) == 5          # counter sync (REQUEST_IDENTITY), SET_RATE, SET_DWELL, START, STOP
    assert all(crc_ok(m.arbitration_id, m.data) for m in commands)
    assert [m.data[1] & 0x0F for m in commands] == [0, 1, 2, 3, 4]
    acks = _frames(log, "CommandAck")
    assert len(acks) == len(commands)  # a fresh device takes the sync frame too, and acks it
    heartbeats = _frames(log, "HostHeartbeat")
    assert len(heartbeats) >= 3
    counters = [m.data[1] & 0x0F for m in heartbeats]
    assert all((b - a) % 16 == 1 for a, b in zip(counters, counters[1:]))
    # the device's own frames are there too, and the last status says IDLE
    status = _frames(log, "DeviceStatus")
    state = load_database().get_message_by_name("DeviceStatus").decode(status[-1].data)["State"]
    assert str(state) == "IDLE"
    assert len(_frames(log, "ImuClassicX")) >= 5 * 200 * 0.9


def test_run_uploads_steps_and_the_device_performs_them(emulator, tmp_path, capsys):
    channel, node = emulator(speed=10.0)
    log = tmp_path / "up.log"
    assert _run(channel, "--sequence", "Az+, Dx+ Cz+ Bx+", *FAST, "--duration", "9", log=log) == 0
    out = capsys.readouterr().out
    assert "uploaded 4 steps: Az+ Dx+ Cz+ Bx+" in out
    assert re.search(r"STOP accepted: waiting up to \d+ s for the motion in progress to end", out)   # issue 16
    assert re.findall(r"^\s+\d+ (\S+)\s+[\d.]+", out, re.M)[:4] == ["Az+", "Dx+", "Cz+", "Bx+"]
    steps = _frames(log, "SeqUploadStep")           # the counter-sync frame (index 255), then the 4 steps
    assert [(m.data[2], m.data[3]) for m in steps] == [(255, 255), (0, 0), (1, 14), (2, 8), (3, 6)]
    assert len(_frames(log, "SeqUploadCommit")) == 2
    assert node.state == "IDLE"


@pytest.mark.parametrize("sequence, why", [
    ("Az+ Qx+", "unknown motion 'Qx+' at position 2"),
    ("Az+ Ax+", "step 2 'Ax+' starts at A"),
    ("Az+ Dx+", "not closed"),
    ("OPT9", "'OPT9': neither a built-in sequence (OPT8, OPT16, FLIP_Z)"),
    (" ".join(["Az+", "Dz-"] * 33), "66 steps; the device takes at most 64"),
])
def test_a_bad_sequence_exits_2_before_any_frame_or_file(sequence, why, tmp_path, capsys, bus_listener):
    channel = unique_channel("h3")
    reader = bus_listener(channel)
    log = tmp_path / "never.asc"
    assert _run(channel, "--sequence", sequence, log=log) == 2
    err = capsys.readouterr().err
    assert why in err and len(err.strip().splitlines()) == 1
    assert drain(reader) == [] and not log.exists()


def test_identity_mismatch_is_refused_before_anything_is_sent(emulator, tmp_path, capsys, bus_listener):
    channel, node = emulator(speed=10.0)
    reader = bus_listener(channel)
    other = tmp_path / "v2.dbc"
    other.write_text(DEFAULT_DBC_PATH.read_text().replace('VERSION "1.0"', 'VERSION "2.3"', 1))
    assert _run(channel, "--sequence", "OPT8", "--dbc", str(other), log=tmp_path / "m.asc") == 1
    err = capsys.readouterr().err
    assert "DBC version mismatch: the device speaks DBC 1.0, this host's DBC is 2.3" in err
    host_ids = {m.frame_id for m in load_database().messages if "Host" in m.senders}
    assert not [m for m in drain(reader) if m.arbitration_id in host_ids]
    assert node.state == "IDLE"


def test_no_device_is_a_one_line_error_naming_the_identity_frame(tmp_path, capsys):
    log = tmp_path / "none.csv"
    assert _run(unique_channel("h3"), "--sequence", "OPT8", "--timeout", "0.5", log=log) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("rins-host run: error: no Identity frame from the device within 0.5 s")
    assert len(err.splitlines()) == 1
    assert not log.exists()          # nothing recorded: no log written (an earlier one would be kept, issue 16)


def test_a_rejected_start_names_the_reason(emulator, tmp_path, capsys):
    channel, node = emulator(speed=10.0, inner_travel_limit_deg=360.0)   # OPT8 winds the inner gimbal +720/period
    assert _run(channel, "--sequence", "OPT8", *FAST, "--duration", "1", log=tmp_path / "r.asc") == 1
    err = capsys.readouterr().err
    assert "the device rejected START_SEQUENCE OPT8: TRAVEL_LIMIT" in err
    assert node.state == "IDLE"


def test_duration_is_counted_in_device_time_with_an_fd_device_faster_than_real_time(emulator, tmp_path, capsys):
    channel, node = emulator(speed=10.0, fd=True)
    assert _run(channel, "--fd", "--sequence", "OPT16", *FAST, "--duration", "4", log=tmp_path / "fd.log") == 0
    out = capsys.readouterr().out
    device_s, wall_s = map(float, re.search(r"ran ([\d.]+) s of device time in ([\d.]+) s of wall", out).groups())
    assert 4.0 <= device_s < 4.5    # counted in wall time, 4 s at 10x would be 40 s of device time
    assert wall_s > 0
    assert re.search(r"ImuFd\s+0x18\s+\d+", out)
    assert node.state == "IDLE"


def test_a_device_fault_during_the_run_is_reported_and_exits_1(emulator, tmp_path, capsys):
    # a watchdog of 0.05 s of device time at 10x real time: the 10 Hz heartbeat cannot keep it
    channel, node = emulator(speed=10.0, heartbeat_timeout_s=0.05)
    log = tmp_path / "fault.asc"
    assert _run(channel, "--sequence", "OPT8", *FAST, "--duration", "20", log=log) == 1
    captured = capsys.readouterr()
    assert "faults seen: FaultWatchdog" in captured.out
    assert "the device reported FaultWatchdog during the run" in captured.err
    assert node.state == "FAULT"
    assert len(list(read_log(log))) > 0


def test_two_runs_in_a_row_against_one_device(emulator, tmp_path, capsys):
    """The second run starts its counters again and finds the gimbal where the first left it."""
    channel, node = emulator(speed=10.0)
    for i in range(2):
        assert _run(channel, "--sequence", "Az+ Dx+ Cz+ Bx+", *FAST, "--duration", "2.5",
                    log=tmp_path / f"run{i}.asc") == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert out.count("device state at the end: IDLE") == 2
    assert "sent HOME and started again" in out      # run 1 stopped at D after Az+ Dx+? then HOME

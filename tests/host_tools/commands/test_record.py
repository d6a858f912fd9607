"""rins-host record on the virtual bus with the emulator in-process."""

import re

from host_tools.canbus.logs import read_log
from host_tools.cli import main
from host_tools.contract.dbc import load_database
from host_tools.contract.e2e import crc_ok


def test_record_writes_every_device_frame_to_a_readable_log(emulator, tmp_path, capsys):
    channel, _ = emulator(speed=5.0, fd=True)
    log = tmp_path / "rec.log"
    assert main(["record", "--interface", "virtual", "--channel", channel, "--fd", "-o", str(log),
                 "--duration", "0.8"]) == 0
    out = capsys.readouterr().out
    frames = list(read_log(log))
    assert f"recorded {len(frames)} frames" in out
    names = {load_database().get_message_by_frame_id(m.arbitration_id).name for m in frames}
    assert {"ImuFd", "ImuSync", "DeviceStatus", "GimbalStatus", "Identity"} <= names
    fd = [m for m in frames if m.arbitration_id == 0x18]
    assert len(fd) > 0.8 * 200 * 5 * 0.7 and all(m.is_fd and len(m.data) == 48 for m in fd)
    assert all(crc_ok(m.arbitration_id, m.data) for m in frames)


def test_record_refuses_an_unsupported_format_and_a_bad_interface(tmp_path, capsys):
    assert main(["record", "--interface", "virtual", "--channel", "x", "-o", str(tmp_path / "a.trc")]) == 2
    assert "unsupported log format '.trc'" in capsys.readouterr().err
    # python-can's --interface takes only its own interfaces: argparse's one-line error
    assert main(["record", "--interface", "nosuchbus", "--channel", "x", "-o", str(tmp_path / "a.asc")]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nosuchbus'" in err and len(err.strip().splitlines()) == 1
    assert main(["record", "--interface", "remote", "--channel", "ws://127.0.0.1:9/", "-o",
                 str(tmp_path / "b.asc")]) == 1
    assert "cannot open the remote bus on channel 'ws://127.0.0.1:9/'" in capsys.readouterr().err
    assert not (tmp_path / "a.asc").exists() and not (tmp_path / "b.asc").exists()


def test_bus_config_file_fills_the_interface_and_channel(emulator, tmp_path, capsys):
    channel, _ = emulator(speed=5.0)
    config = tmp_path / "bench.ini"
    config.write_text(f"[default]\ninterface = virtual\nchannel = {channel}\n")
    log = tmp_path / "cfg.asc"
    assert main(["record", "--bus-config", str(config), "-o", str(log), "--duration", "0.3"]) == 0
    assert len(list(read_log(log))) > 0
    assert main(["record", "--bus-config", str(tmp_path / "missing.ini"), "-o", str(log)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rins-host record: error: --bus-config") and "no such file" in err


def _rotated_recording(channel, log, rotate="40kB", duration="1.2s"):
    return main(["record", "-i", "virtual", "-c", channel, "-o", str(log), "--duration", duration,
                 "--rotate", rotate])


def test_record_rotate_replaces_an_earlier_set_only_from_its_first_frame(emulator, tmp_path, capsys):
    """An earlier set under the same base name: a recording that gets no frame leaves it byte
    for byte (exit 1); one that does replaces it whole (no part of the earlier set is read
    with the new one), under python-can's rotation names, no temporary left."""
    from host_tools.canbus.rotated import log_set

    channel, _ = emulator(speed=10.0)
    log = tmp_path / "day.blf"
    assert _rotated_recording(channel, log) == 0
    earlier = {p: p.read_bytes() for p in log_set(log)}
    assert len(earlier) >= 3
    capsys.readouterr()
    # no traffic on this channel: nothing replaces the earlier set
    assert _rotated_recording("silent-" + channel, log, duration="0.5s") == 1
    assert "the result is empty; the earlier files (" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in log_set(log)} == earlier
    # a new recording with frames: the earlier parts are gone, the new set is whole
    assert _rotated_recording(channel, log, rotate="60kB") == 0
    out = capsys.readouterr().out
    now = log_set(log)
    assert not set(now[:-1]) & set(earlier) and len(now) >= 2
    assert all(re.fullmatch(r"day_\d{4}-\d\d-\d\dT\d{6}_#\d{3}\.blf", p.name) for p in now[:-1])
    assert [int(p.name[-7:-4]) for p in now[:-1]] == list(range(len(now) - 1))
    frames = list(read_log(log))
    assert f"recorded {len(frames)} frames" in out
    assert not [p.name for p in tmp_path.iterdir() if ".partial" in p.name]


def test_record_over_a_set_without_rotate_removes_the_earlier_parts(emulator, tmp_path, capsys):
    """A plain recording to the base name of a set: the new log is not read as the end of the
    earlier set (its parts go when the new log replaces the base)."""
    from host_tools.canbus.rotated import log_set

    channel, _ = emulator(speed=10.0)
    log = tmp_path / "day.log"
    assert _rotated_recording(channel, log) == 0
    assert len(log_set(log)) >= 3
    assert main(["record", "-i", "virtual", "-c", channel, "-o", str(log), "--duration", "0.3s"]) == 0
    assert log_set(log) == [log]
    assert f"recorded {len(list(read_log(log)))} frames" in capsys.readouterr().out


def test_record_rotate_keeps_a_dotted_base_name_whole(emulator, tmp_path):
    """python-can names the parts of run.1.log and run.2.log alike (run_..._#000.1.log); ours keep
    the whole stem, so two sets in one folder never share parts."""
    from host_tools.canbus.rotated import log_set

    channel, _ = emulator(speed=10.0)
    for name in ("run.1.log", "run.2.log"):
        assert _rotated_recording(channel, tmp_path / name, duration="0.6s") == 0
    one, two = log_set(tmp_path / "run.1.log"), log_set(tmp_path / "run.2.log")
    assert len(one) >= 2 and len(two) >= 2 and not set(one) & set(two)
    assert all(p.name.startswith("run.1_") for p in one[:-1])

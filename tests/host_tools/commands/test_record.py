"""rins-host record on the virtual bus with the emulator in-process."""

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

"""host_tools.traffic.busload and `rins-host busload`: worst-case frame lengths and the DBC's budget."""

import pytest

from host_tools.cli import main
from host_tools.contract.dbc import load_database
from host_tools.traffic.busload import bus_budget, classic_frame_bits, fd_frame_bits, frame_time_s, total_load

DB = load_database()


def test_classic_formula_against_hand_computed_frames():
    # 8-byte standard frame: 34 + 64 + 13 + floor(97 / 4) = 135 bits (Davis et al. 2007)
    assert classic_frame_bits(8) == 135
    # 0-byte standard: 34 + 13 + floor(33 / 4) = 55; 8-byte extended: 54 + 64 + 13 + floor(117 / 4) = 160
    assert classic_frame_bits(0) == 55
    assert classic_frame_bits(8, extended_id=True) == 160
    with pytest.raises(ValueError):
        classic_frame_bits(9)


def test_fd_formula_against_a_hand_computed_48_byte_frame():
    # arbitration SOF+ID11+RRS+IDE+FDF+res+BRS = 17 bits, stuff floor(16/4) = 4, end 12 -> 33 nominal
    # data: ESI+DLC+384 = 389, dynamic stuff floor((17+389-1)/4) - 4 = 97, stuff count 4,
    # CRC-21 with ceil(25/4) = 7 fixed stuff bits, CRC delimiter 1 -> 519
    bits = fd_frame_bits(48)
    assert (bits.nominal, bits.data) == (33, 519)
    assert frame_time_s(48, True, 1e6, 2e6) == pytest.approx(33e-6 + 519 / 2e6)
    assert fd_frame_bits(10) == fd_frame_bits(12)  # 10 bytes go out with DLC 9 (12 bytes)
    # 16 bytes: 133 + (37 - 4) + 4 + CRC-17 + 6 fixed + 1 = 194; 20 bytes: 165 + 41 + 4 + CRC-21 + 7 + 1 = 239
    assert fd_frame_bits(16).data == 194 and fd_frame_bits(20).data == 239
    with pytest.raises(ValueError):
        fd_frame_bits(65)


def test_classic_budget_at_defaults_is_within_half_of_1_mbit():
    rows = bus_budget(DB, 1e6, 2e6)
    names = [r.name for r in rows]
    assert "ImuFd" not in names and "HostCommand" not in names and "ImuClassicX" in names
    expected = sum(classic_frame_bits(m.length) / 1e6 / (m.cycle_time / 1000)
                   for m in DB.messages if m.cycle_time and m.name != "ImuFd")
    assert total_load(rows) == pytest.approx(expected)
    assert total_load(rows) <= 0.5


def test_imu_rate_scales_only_the_imu_messages():
    base = {r.name: r for r in bus_budget(DB, 1e6, 2e6)}
    fast = {r.name: r for r in bus_budget(DB, 1e6, 2e6, imu_rate_hz=1000)}
    assert fast["ImuClassicX"].load == pytest.approx(5 * base["ImuClassicX"].load)
    assert fast["ImuSync"].load == base["ImuSync"].load
    fd = {r.name: r for r in bus_budget(DB, 1e6, 2e6, imu_format="fd")}
    assert "ImuClassicX" not in fd and fd["ImuFd"].is_fd


def test_cli_exit_status_follows_the_budget(capsys):
    assert main(["busload"]) == 0
    out = capsys.readouterr().out
    assert "ImuClassicGimbal" in out and "within the 50% budget" in out
    assert main(["busload", "--imu-rate", "1000"]) == 1
    assert "OVER the 50% budget" in capsys.readouterr().out
    assert main(["busload", "--fd", "--imu-rate", "1000"]) == 0
    assert main(["busload", "--bitrate", "125000"]) == 1


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is not a dbc")
    for argv in (["busload", "--imu-rate", "5"], ["busload", "--bitrate", "0"],
                 ["busload", str(tmp_path / "missing.dbc")], ["busload", str(bad)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err, err

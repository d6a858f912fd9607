"""host_tools.traffic.decode.decoder and `rins-host decode`: IMU reassembly, gaps, integrity, bad input."""

import numpy as np

from host_tools.cli import main
from host_tools.contract.dbc import load_database
from host_tools.contract.e2e import crc_ok
from host_tools.traffic.decode import decoder as decode_module
from host_tools.traffic.decode.counters import NO_SYNC, full_counters, raise_to_bound
from host_tools.traffic.decode.decoder import decode_log
from tests.helpers.synth_frames import IMU_CLASSIC, encoded_frame, imu_payloads, imu_stream, recorded

DB = load_database()
RATE = 200


def _sample_of(msg):
    """The sample a synthetic IMU frame belongs to (imu_stream stamps it (k + 1) / RATE)."""
    return int(round(msg.timestamp * RATE)) - 1


def _decode(tmp_path, frames, name="run", suffix=".log", **kwargs):
    log = recorded(tmp_path / f"{name}{suffix}", frames)
    out = tmp_path / f"{name}.npz"
    summary = decode_log(log, out, DB, **kwargs)
    return summary, dict(np.load(out))


def test_synthetic_payloads_are_what_cantools_encodes():
    payloads = imu_payloads(np.arange(5000, 5050), "classic")
    payloads.update(imu_payloads(np.arange(5000, 5050), "fd"))
    for name, rows in payloads.items():
        msg = DB.get_message_by_name(name)
        for k, row in zip(range(5000, 5050), rows):
            assert crc_ok(msg.frame_id, bytes(row))
            raw = msg.decode(bytes(row), decode_choices=False, scaling=False)
            assert raw["Counter"] == (k & 0xFFF if name in IMU_CLASSIC else k)
            assert msg.encode(raw, scaling=False, strict=False) == bytes(row)


def test_classic_stream_reassembles_with_counter_unwrapped_past_4096(tmp_path):
    frames = list(imu_stream(9000, "classic", first=3000))
    summary, out = _decode(tmp_path, frames)
    k = np.arange(3000, 12000)
    assert out["imu_format"] == "classic" and out["imu_rate_hz"] == RATE
    np.testing.assert_array_equal(out["imu_sample_counter"], k)
    np.testing.assert_array_equal(out["imu_time_s"], (k + 1) / RATE)
    assert out["gap_length"].size == 0 and summary.samples == 9000
    # every value is cantools' own decoding of the frame of that sample
    by_sample = {}
    for msg in frames:
        name = DB.get_message_by_frame_id(msg.arbitration_id).name
        if name in IMU_CLASSIC:
            by_sample.setdefault(name, []).append(DB.decode_message(msg.arbitration_id, msg.data,
                                                                    decode_choices=False))
    for axis, name in enumerate(IMU_CLASSIC[:3]):
        np.testing.assert_array_equal(out["imu_dtheta_rad"][:, axis], [d["dTheta"] for d in by_sample[name]])
        np.testing.assert_array_equal(out["imu_dvel_mps"][:, axis], [d["dVel"] for d in by_sample[name]])
    outer = np.array([d["OuterAngle"] for d in by_sample["ImuClassicGimbal"]])
    assert np.all((out["gimbal_outer_deg"] - outer) % 360 < 1e-9)
    assert np.all(np.abs(np.diff(out["gimbal_outer_deg"])) < 180)  # unwrapped: continuous
    np.testing.assert_array_equal(out["msg.ImuClassicX.dTheta"], out["imu_dtheta_rad"][:, 0])
    np.testing.assert_array_equal(out["imu_rx_time_s"], [m.timestamp for m in frames
                                                         if m.arbitration_id == 0x13])


def test_fd_stream(tmp_path):
    summary, out = _decode(tmp_path, list(imu_stream(3000, "fd", first=7)))
    assert out["imu_format"] == "fd"
    np.testing.assert_array_equal(out["imu_sample_counter"], np.arange(7, 3007))
    assert out["imu_dtheta_rad"].shape == (3000, 3) and out["imu_gyro_sat"].dtype == bool
    assert summary.integrity["ImuFd"].kept == 3000


def _corrupt(msg):
    data = bytearray(msg.data)
    data[4] ^= 0x01
    msg.data = data
    return msg


def test_gaps_lost_crc_counter_and_repeat_are_told_apart(tmp_path):
    frames = list(imu_stream(2000, "classic", first=100))
    kept = []
    for msg in frames:
        if msg.arbitration_id == 0x14:
            kept.append(msg)
            continue
        k = _sample_of(msg)
        if 500 <= k < 510:          # lost: every frame of 10 samples
            continue
        if k == 700 and msg.arbitration_id == 0x11:
            _corrupt(msg)          # crc
        if k == 900 and msg.arbitration_id == 0x13:
            continue               # counter: one frame of the sample missing
        kept.append(msg)
        if k == 1200 and msg.arbitration_id == 0x10:
            kept.append(msg)       # a repeated frame: dropped, no gap
    summary, out = _decode(tmp_path, kept)
    rows = list(zip(out["gap_start_counter"].tolist(), out["gap_length"].tolist(), out["gap_reason"].tolist()))
    assert rows == [(500, 10, "lost"), (700, 1, "crc"), (900, 1, "counter")]
    assert summary.integrity["ImuClassicY"].crc_errors == 1 == out["integrity.ImuClassicY.crc_errors"]
    assert summary.integrity["ImuClassicX"].repeated == 1
    assert out["integrity.ImuClassicX.counter_errors"] == 2  # the jump over 500..509 and the repeat
    assert summary.samples == 2000 - 12
    assert not np.isin([500, 700, 900], out["imu_sample_counter"]).any()
    assert summary.missing_by_reason == {"lost": 10, "crc": 1, "counter": 1}


def test_a_loss_longer_than_the_12_bit_counter_is_unwrapped_by_imu_sync(tmp_path):
    frames = [m for m in imu_stream(14000, "classic") if not 2000 <= _sample_of(m) < 7000]
    summary, out = _decode(tmp_path, frames)
    expected = np.concatenate([np.arange(0, 2000), np.arange(7000, 14000)])
    np.testing.assert_array_equal(out["imu_sample_counter"], expected)
    assert out["gap_start_counter"].tolist() == [2000] and out["gap_length"].tolist() == [5000]


def test_chunk_boundaries_do_not_change_the_result(tmp_path, monkeypatch):
    frames = [m for m in imu_stream(3000, "classic") if _sample_of(m) != 1500]
    _, whole = _decode(tmp_path, frames, name="whole")
    monkeypatch.setattr(decode_module, "CHUNK_FRAMES", 997)
    _, chunked = _decode(tmp_path, frames, name="chunked")
    assert set(whole) == set(chunked)
    for key in whole:
        if key != "source_log":
            np.testing.assert_array_equal(whole[key], chunked[key], err_msg=key)


def test_growing_reader_blocks_and_chunks_do_not_change_the_result(tmp_path, monkeypatch):
    """The BLF reader's first groups and the decoder's first chunks grow from small (so that
    decoding starts early): here a block per BLF container, and a chunk at each block's end."""
    from host_tools.canbus import blf_blocks

    frames = [m for m in imu_stream(3000, "classic") if _sample_of(m) not in (700, 1500)]
    _, whole = _decode(tmp_path, frames, name="whole", suffix=".blf")
    monkeypatch.setattr(blf_blocks, "FIRST_GROUP_BYTES", 2048)
    monkeypatch.setattr(decode_module, "FIRST_CHUNK_FRAMES", 50)
    blocks = [len(b) for b in blf_blocks.BlfBlocks(tmp_path / "whole.blf")]
    assert len(blocks) >= 5 and max(blocks) < 3000
    _, ramped = _decode(tmp_path, frames, name="ramped", suffix=".blf")
    assert set(whole) == set(ramped)
    for key in whole:
        if key != "source_log":
            np.testing.assert_array_equal(whole[key], ramped[key], err_msg=key)


def test_unknown_ids_wrong_lengths_and_status_messages(tmp_path):
    import can
    frames = list(imu_stream(100, "classic"))
    frames += [can.Message(arbitration_id=0x555, data=b"\x01\x02", is_extended_id=False),
               can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False),
               can.Message(arbitration_id=0x1ABCDE, data=b"\x01", is_extended_id=True),
               can.Message(arbitration_id=0x100, data=b"\x00" * 4, is_extended_id=False)]
    frames += [encoded_frame("DeviceStatus", {"State": 2, "CycleCount": i}, i % 16, 1.0 + i) for i in range(20)]
    summary, out = _decode(tmp_path, frames)
    assert summary.unknown == {0x555: 2, 0x1ABCDE: 1}
    assert out["unknown_ids"].tolist() == [0x555, 0x1ABCDE] and out["unknown_counts"].tolist() == [2, 1]
    assert out["integrity.DeviceStatus.length_errors"] == 1
    assert out["msg.DeviceStatus.CycleCount"].tolist() == list(range(20))
    assert out["msg.DeviceStatus.State"].dtype == np.int64
    assert "unknown IDs: 0x555 (2), 0x1ABCDE (1)" in "\n".join(summary.lines())


def test_no_imu_frames_is_said(tmp_path, capsys):
    frames = [encoded_frame("DeviceStatus", {}, i % 16, float(i)) for i in range(5)]
    log = recorded(tmp_path / "status.log", frames)
    assert main(["decode", str(log), "-o", str(tmp_path / "status.npz")]) == 0
    captured = capsys.readouterr()
    assert "no IMU frames" in captured.out and "holds no IMU frames" in captured.err
    out = np.load(tmp_path / "status.npz")
    assert out["imu_format"] == "" and out["imu_sample_counter"].shape == (0,)
    assert out["imu_dtheta_rad"].shape == (0, 3)


def test_truncated_log_decodes_what_is_readable_and_exits_1(tmp_path, capsys):
    log = recorded(tmp_path / "cut.log", list(imu_stream(1000, "classic")))
    data = log.read_bytes()
    log.write_bytes(data[: len(data) // 2 - 5])
    out = tmp_path / "cut.npz"
    status = main(["decode", str(log), "-o", str(out)])
    err = capsys.readouterr().err
    assert status == 1
    assert "stopped at frame" in err and "cut short" in err and "Traceback" not in err
    decoded = np.load(out)
    assert 400 < decoded["imu_sample_counter"].size <= 500
    assert str(decoded["decode_stopped_at"]).startswith("stopped at frame")


def test_csv_output_holds_the_same_tables(tmp_path):
    frames = [m for m in imu_stream(500, "classic") if _sample_of(m) != 250]
    log = recorded(tmp_path / "run.blf", frames)
    assert main(["decode", str(log), "-o", str(tmp_path / "run.csv")]) == 0
    npz = tmp_path / "run.npz"
    decode_log(log, npz, DB)
    ref = np.load(npz)
    imu = np.genfromtxt(tmp_path / "run.imu.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(imu["sample_counter"], ref["imu_sample_counter"])
    np.testing.assert_array_equal(imu["dtheta_y_rad"], ref["imu_dtheta_rad"][:, 1])
    np.testing.assert_array_equal(imu["time_s"], ref["imu_time_s"])
    gaps = (tmp_path / "run.gaps.csv").read_text().splitlines()
    assert gaps == ["start_counter,length,reason,run", "250,1,lost,0"]
    assert (tmp_path / "run.ImuSync.csv").exists() and (tmp_path / "run.summary.csv").exists()
    assert "integrity.ImuClassicX.frames,499" in (tmp_path / "run.summary.csv").read_text()


def test_bad_arguments_are_one_line_usage_errors(tmp_path, capsys):
    log = recorded(tmp_path / "ok.log", list(imu_stream(10, "classic")))
    for argv in (["decode", str(log), "-o", str(tmp_path / "x.txt")],
                 ["decode", str(tmp_path / "missing.log"), "-o", str(tmp_path / "x.npz")],
                 ["decode", str(tmp_path / "x.trc"), "-o", str(tmp_path / "x.npz")],
                 ["decode", str(log), "-o", str(tmp_path / "nodir" / "x.npz")],
                 ["decode", str(log), "-o", str(tmp_path / "x.npz"), "--dbc", str(log)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err, err


def test_existing_output_survives_a_failed_decode(tmp_path):
    out = tmp_path / "keep.npz"
    out.write_bytes(b"previous result")
    assert main(["decode", str(tmp_path / "missing.log"), "-o", str(out)]) == 2
    assert out.read_bytes() == b"previous result"


def test_full_counter_helpers():
    none = np.full(5, NO_SYNC)
    low = np.array([4094, 4095, 0, 3, 3])
    # continuity only (no sync): a repeated value is a whole turn
    np.testing.assert_array_equal(full_counters(low, 4096, None, none, none), [4094, 4095, 4096, 4099, 8195])
    np.testing.assert_array_equal(full_counters(np.array([1, 2]), 4096, 4095, none[:2], none[:2]), [4097, 4098])
    # between two syncs the frame is placed by the next one, whatever continuity says
    prev, nxt = np.full(2, 10_000), np.full(2, 10_020)
    np.testing.assert_array_equal(full_counters(np.array([10_005 & 0xFFF, 10_010 & 0xFFF]), 4096, 3, prev, nxt),
                                  [10_005, 10_010])
    full = np.array([10, 11, 12])
    np.testing.assert_array_equal(raise_to_bound(full, np.array([0, 4000, 0]), 4096), [10, 4107, 4108])


def test_decode_to_arrays_and_no_raw_imu(tmp_path):
    from host_tools.traffic.decode.decoder import decode_to_arrays
    log = recorded(tmp_path / "run.log", list(imu_stream(300, "fd")))
    arrays = decode_to_arrays(log)
    assert arrays["imu_sample_counter"].size == 300 and "msg.ImuFd.dThetaX" in arrays
    assert main(["decode", str(log), "-o", str(tmp_path / "lean.npz"), "--no-raw-imu"]) == 0
    lean = np.load(tmp_path / "lean.npz")
    assert "msg.ImuFd.dThetaX" not in lean.files and "msg.ImuSync.SampleCounter" in lean.files
    np.testing.assert_array_equal(lean["imu_dtheta_rad"], arrays["imu_dtheta_rad"])


def test_nav_and_plot_decode_a_log_without_the_imu_messages_arrays(tmp_path):
    """``read_decoded`` (nav and plot on a log) decodes as ``--no-raw-imu`` does: every array of
    the full decode but the per-message ones of the IMU messages, which neither reads."""
    from host_tools.commands.nav import read_decoded
    from host_tools.traffic.decode.decoder import decode_to_arrays
    log = recorded(tmp_path / "run.blf", list(imu_stream(300, "classic")))
    full, lean = decode_to_arrays(log), read_decoded(str(log), load_database())
    imu_messages = {k for k in full if k.startswith(("msg.ImuClassic", "msg.ImuFd"))}
    assert imu_messages and set(lean) == set(full) - imu_messages
    for key in lean:
        if key != "source_log":
            np.testing.assert_array_equal(lean[key], full[key], err_msg=key)


def test_fd_frames_from_a_csv_log_decode_though_csv_drops_the_fd_flag(tmp_path):
    summary, out = _decode(tmp_path, list(imu_stream(200, "fd")), suffix=".csv")
    assert summary.integrity["ImuFd"].length_errors == 0
    np.testing.assert_array_equal(out["imu_sample_counter"], np.arange(200))


def test_both_imu_formats_in_one_log_warn_and_keep_the_larger(tmp_path):
    frames = list(imu_stream(300, "classic")) + list(imu_stream(50, "fd", first=1000, t0=10.0))
    summary, out = _decode(tmp_path, frames)
    assert out["imu_format"] == "classic" and out["imu_sample_counter"].size == 300
    assert any("both IMU formats" in w for w in summary.warnings)
    assert out["msg.ImuFd.Counter"].size == 50

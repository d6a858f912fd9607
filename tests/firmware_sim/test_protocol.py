"""The device's protocol layer against the DBC and crccheck."""

import math

import can
import numpy as np
import pytest
from crccheck.crc import Crc8Autosar, Crc16CcittFalse
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.protocol import (
    MOTION_NONE,
    ClassicImuEncoder,
    Command,
    DeviceFrameEncoder,
    FdImuEncoder,
    HostFrameReceiver,
    ImuRaw,
    Phase,
    RejectReason,
    RxVerdict,
    State,
    crc8_frame,
    crc8_rows,
    crc16_fd_frame,
    crc16_rows,
    dbc_version,
    encode_host_frame,
    load_database,
    upload_checksum,
)

DB = load_database()


def choices(message, signal):
    return {int(k): str(v) for k, v in DB.get_message_by_name(message).get_signal_by_name(signal).choices.items()}


def test_enums_match_the_dbc_value_tables():
    assert choices("DeviceStatus", "State") == {s.value: s.name for s in State}
    assert choices("DeviceStatus", "Phase") == {p.value: p.name for p in Phase}
    assert choices("HostCommand", "CommandCode") == {c.value: c.name for c in Command}
    assert choices("CommandAck", "RejectReason") == {r.value: r.name for r in RejectReason}
    assert choices("DeviceStatus", "Motion")[MOTION_NONE] == "NONE"
    assert dbc_version(DB) == (1, 0)


def test_crc_of_the_check_string_is_the_catalogued_value():
    # reveng catalogue check values: CRC-8/AUTOSAR 0xDF, CRC-16/IBM-3740 (CCITT-FALSE) 0x29B1
    assert Crc8Autosar.calc(b"123456789") == 0xDF
    assert upload_checksum(b"123456789") == 0x29B1


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 0x7FF), st.integers(1, 40), st.integers(0, 2**32 - 1))
def test_vectorised_crcs_equal_crccheck(frame_id, n, seed):
    rng = np.random.default_rng(seed)
    rows8 = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    assert list(crc8_rows(frame_id, rows8)) == [crc8_frame(frame_id, bytes(r)) for r in rows8]
    rows48 = rng.integers(0, 256, (n, 48), dtype=np.uint8)
    assert list(crc16_rows(frame_id, rows48)) == \
        [Crc16CcittFalse.calc(frame_id.to_bytes(2, "little") + bytes(r[2:])) for r in rows48]


def _random_block(rng, n, first, dtheta_bits, dvel_bits):
    return ImuRaw(sample_counter=np.arange(first, first + n, dtype=np.int64),
                  dtheta=rng.integers(-2 ** (dtheta_bits - 1), 2 ** (dtheta_bits - 1), (n, 3)),
                  dvel=rng.integers(-2 ** (dvel_bits - 1), 2 ** (dvel_bits - 1), (n, 3)),
                  gyro_sat=rng.random((n, 3)) < 0.3, accel_sat=rng.random((n, 3)) < 0.3,
                  outer_deg=rng.uniform(-2000, 2000, n), inner_deg=rng.uniform(-2000, 2000, n))


@pytest.mark.parametrize("first", [0, 4090, 2**32 - 5])
def test_classic_block_encoder_equals_cantools(first):
    rng = np.random.default_rng(first % 1000)
    enc = ClassicImuEncoder(DB)
    block = _random_block(rng, 20, first, 21, 21)
    for i, payloads in enumerate(enc.encode(block)):
        for axis, (name, data) in enumerate(zip(("ImuClassicX", "ImuClassicY", "ImuClassicZ"), payloads)):
            msg = DB.get_message_by_name(name)
            expected = msg.encode({"Crc": 0, "Counter": (first + i) & 0xFFF,
                                   "GyroSat": int(block.gyro_sat[i, axis]), "AccelSat": int(block.accel_sat[i, axis]),
                                   "dTheta": int(block.dtheta[i, axis]), "dVel": int(block.dvel[i, axis])},
                                  scaling=False)
            assert data[1:] == expected[1:] and data[0] == crc8_frame(msg.frame_id, data)
        gimbal = DB.get_message_by_name("ImuClassicGimbal").decode(payloads[3])
        for key, angle in (("OuterAngle", block.outer_deg[i]), ("InnerAngle", block.inner_deg[i])):
            assert 0 <= gimbal[key] < 360
            assert math.remainder(gimbal[key] - angle, 360) == pytest.approx(0, abs=1e-4)


def test_fd_block_encoder_equals_cantools():
    rng = np.random.default_rng(5)
    enc = FdImuEncoder(DB)
    block = _random_block(rng, 20, 2**32 - 3, 32, 32)
    msg = DB.get_message_by_name("ImuFd")
    for i, data in enumerate(enc.encode(block)):
        d = msg.decode(data, decode_choices=False, scaling=False)
        assert d["Crc"] == crc16_fd_frame(msg.frame_id, data)
        assert d["Counter"] == (2**32 - 3 + i) & 0xFFFFFFFF
        for j, axis in enumerate("XYZ"):
            assert d[f"dTheta{axis}"] == block.dtheta[i, j] and d[f"dVel{axis}"] == block.dvel[i, j]
            assert d[f"GyroSat{axis}"] == block.gyro_sat[i, j] and d[f"AccelSat{axis}"] == block.accel_sat[i, j]
        physical = msg.decode(data)
        assert math.remainder(physical["OuterAngle"] - block.outer_deg[i], 360) == pytest.approx(0, abs=1e-6)


def test_encoder_angle_of_exactly_360_wraps_to_0():
    enc = FdImuEncoder(DB)
    block = ImuRaw(np.array([0]), np.zeros((1, 3), int), np.zeros((1, 3), int), np.zeros((1, 3), bool),
                   np.zeros((1, 3), bool), np.array([360.0]), np.array([-180.0]))
    d = DB.get_message_by_name("ImuFd").decode(enc.encode(block)[0])
    assert d["OuterAngle"] == 0.0 and d["InnerAngle"] == pytest.approx(180.0)


def test_device_frames_count_per_message_and_wrap_at_the_counter_width():
    enc = DeviceFrameEncoder(DB)
    counters = [DB.decode_message(0x90, enc.encode("CommandAck", {
        "Result": 0, "AckedId": 128, "AckedCounter": 0, "RejectReason": 0, "RejectStep": 255,
        "CommandCode": 1}).data)["Counter"] for _ in range(18)]
    assert counters == list(range(16)) + [0, 1]
    sync = enc.encode("ImuSync", {"ImuFormat": 0, "ImuRate": 200, "SampleCounter": 5})
    assert DB.decode_message(sync.arbitration_id, sync.data)["Counter"] == 0      # its own counter
    assert sync.data[0] == crc8_frame(sync.arbitration_id, sync.data)


def _msg(name, data, **kw):
    return can.Message(arbitration_id=DB.get_message_by_name(name).frame_id, data=data, is_extended_id=False, **kw)


def test_receiver_rules():
    rx = HostFrameReceiver(DB)
    good = encode_host_frame(DB, "HostCommand", 3, {"CommandCode": 2})
    assert rx.check(_msg("HostCommand", good[:7]))[0] is RxVerdict.INVALID
    assert rx.check(_msg("HostCommand", good, is_fd=True))[0] is RxVerdict.INVALID
    assert rx.check(can.Message(arbitration_id=0x80, data=good, is_extended_id=True))[0] is RxVerdict.INVALID
    assert rx.check(can.Message(arbitration_id=0x90, data=good, is_extended_id=False))[0] is RxVerdict.INVALID
    assert rx.check(_msg("HostCommand", bytes([good[0] ^ 1]) + good[1:]))[0] is RxVerdict.CRC_ERROR
    verdict, frame = rx.check(_msg("HostCommand", good))
    assert verdict is RxVerdict.OK and frame.counter == 3 and frame.signals["CommandCode"] == 2
    assert rx.check(_msg("HostCommand", good))[0] is RxVerdict.COUNTER_ERROR          # duplicate
    nxt = encode_host_frame(DB, "HostCommand", 4, {"CommandCode": 2})
    assert rx.check(_msg("HostCommand", nxt))[0] is RxVerdict.OK
    # counters are per message: the heartbeat's first frame is accepted whatever its counter
    assert rx.check(_msg("HostHeartbeat", encode_host_frame(DB, "HostHeartbeat", 9, {})))[0] is RxVerdict.OK
    # a jump is dropped, and the next frame in step with the jump is accepted (resync)
    jump = encode_host_frame(DB, "HostCommand", 9, {"CommandCode": 2})
    assert rx.check(_msg("HostCommand", jump))[0] is RxVerdict.COUNTER_ERROR
    assert rx.check(_msg("HostCommand", encode_host_frame(DB, "HostCommand", 10, {})))[0] is RxVerdict.OK
    # 15 -> 0 wraps
    rx.check(_msg("HostHeartbeat", encode_host_frame(DB, "HostHeartbeat", 15, {})))
    rx.reset()
    rx.check(_msg("HostHeartbeat", encode_host_frame(DB, "HostHeartbeat", 15, {})))
    assert rx.check(_msg("HostHeartbeat", encode_host_frame(DB, "HostHeartbeat", 0, {})))[0] is RxVerdict.OK


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="gcc not installed")
def test_cantools_generates_c_that_compiles_cleanly(tmp_path, dbc_path):
    """The same DBC as C for real firmware: cantools generate_c_source, gcc -std=c99 -Wall -Wextra."""
    import subprocess
    import sys
    subprocess.run([sys.executable, "-m", "cantools", "generate_c_source", str(dbc_path)],
                   cwd=tmp_path, check=True, capture_output=True)
    result = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-c", "rins_gimbal.c"],
                            cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    header = (tmp_path / "rins_gimbal.h").read_text()
    assert "rins_gimbal_imu_fd_pack" in header and "rins_gimbal_host_command_unpack" in header

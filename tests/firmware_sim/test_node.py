"""The node on real python-can ``virtual`` buses: frames, acks, E2E checks, pacing, drops.

The emulator runs unpaced (speed=None) with a short motion (90 deg/s) and dwell, so a
second of wall time is tens of seconds of simulation. ``BenchHost`` (also used by
test_fuzz.py, lives in ``tests.helpers.bench_host``) is a minimal host written from the DBC alone.
"""

from __future__ import annotations

import collections
import os
import time

import can
import pytest

from firmware_sim import FIRMWARE_VERSION
from firmware_sim.config import load_config
from firmware_sim.node import FirmwareNode
from firmware_sim.protocol import Command, RejectReason, crc8_frame, crc16_fd_frame, encode_host_frame, upload_checksum
from tests.helpers.bench_host import DB, ID, BenchHost, fast_config
from tests.helpers.channels import unique_channel


@pytest.fixture
def rig(request):
    """rig(config, **node_kwargs) -> (node, host): a started node and a host on one channel."""
    made = []

    def make(config=None, keep_imu=False, **kwargs):
        channel = unique_channel()
        host = BenchHost(channel, keep_imu=keep_imu)
        node_bus = can.Bus(interface="virtual", channel=channel)
        kwargs.setdefault("speed", None)
        node = FirmwareNode(node_bus, config or fast_config(), **kwargs)
        made.append((node, node_bus, host))
        node.start()
        return node, host

    yield make
    for node, node_bus, host in made:
        node.stop()
        node_bus.shutdown()
        host.close()


def idle_status(s):
    return s["State"] == 1


# --- tests ---------------------------------------------------------------------------

def test_boot_then_idle_and_identity_at_1hz_and_on_request(rig):
    node, host = rig()
    _, _, first = host.wait_for(lambda n, s: n == "DeviceStatus")
    assert first["State"] == 0 and first["Attitude"] == 0            # BOOT at A (0.1 s < 0.5 s boot)
    host.status(idle_status)
    _, _, ident = host.wait_for(lambda n, s: n == "Identity")
    assert (ident["DbcVersionMajor"], ident["DbcVersionMinor"]) == (1, 0)
    assert (ident["FwVersionMajor"], ident["FwVersionMinor"], ident["FwVersionPatch"]) == FIRMWARE_VERSION
    assert ident["BuiltinSequences"] == 3 and ident["ImuFormat"] == 0
    start = len(host.frames)
    ack = host.command(Command.REQUEST_IDENTITY)
    assert ack["Result"] == 0 and ack["CommandCode"] == Command.REQUEST_IDENTITY
    i, _, _ = host.wait_for(lambda n, s: n == "CommandAck", start=start)
    assert host.frames[i + 1][0] == "Identity"                          # sent right after the ack


def test_start_sequence_runs_and_status_reports_it(rig):
    node, host = rig()
    host.status(idle_status)
    ack = host.command(Command.START_SEQUENCE, 2)
    assert (ack["Result"], ack["RejectReason"], ack["RejectStep"]) == (0, 0, 255)
    s = host.status(lambda s: s["State"] == 2 and s["Phase"] == 1 and s["StepIndex"] == 3)
    assert (s["SequenceId"], s["SequenceLength"], s["Attitude"], s["Motion"]) == (2, 16, 2, 31)  # after Bz-: C
    s = host.status(lambda s: s["CycleCount"] >= 1)
    assert s["State"] == 2
    assert host.command(Command.STOP)["Result"] == 0
    host.status(idle_status)


def test_acks_name_the_frame_and_rejections_carry_reason_and_step(rig):
    node, host = rig()
    host.status(idle_status)
    ack = host.command(Command.START_SEQUENCE, 0)
    assert (ack["Result"], ack["RejectReason"], ack["AckedId"]) == (1, RejectReason.NO_SEQUENCE, ID["HostCommand"])
    assert host.request("SeqUploadBegin", SequenceLength=3, StartAttitude=0)["Result"] == 0
    assert host.request("SeqUploadStep", StepIndex=0, MotionCode=0)["Result"] == 0
    ack = host.request("SeqUploadStep", StepIndex=1, MotionCode=4)         # Bz+ does not start at D
    assert ack["Result"] == 0                                               # chain is checked at commit
    host.request("SeqUploadStep", StepIndex=2, MotionCode=13)
    ack = host.request("SeqUploadCommit", SequenceLength=3, Checksum=upload_checksum([0, 4, 13]))
    assert (ack["Result"], ack["RejectReason"], ack["RejectStep"], ack["CommandCode"]) == \
        (1, RejectReason.NOT_CHAINED, 1, 0)
    assert host.request("SeqUploadBegin", SequenceLength=2, StartAttitude=0)["Result"] == 0
    host.request("SeqUploadStep", StepIndex=0, MotionCode=2)               # Ax+
    host.request("SeqUploadStep", StepIndex=1, MotionCode=6)               # Bx+
    assert host.request("SeqUploadCommit", SequenceLength=2, Checksum=upload_checksum([2, 6]))["Result"] == 0
    assert host.status()["SequenceLength"] == 2
    assert host.command(Command.START_SEQUENCE, 0)["Result"] == 0
    host.status(lambda s: s["State"] == 2 and s["Motion"] == 6)            # Bx+ in progress


def test_bad_crc_bad_counter_and_invalid_frames_are_counted_never_acked(rig):
    node, host = rig()
    host.status(idle_status)
    good = encode_host_frame(DB, "HostCommand", 0, dict(CommandCode=1, SequenceId=3, Argument=0))
    bad_crc = bytes([good[0] ^ 0x5A]) + good[1:]
    bus = host.bus
    bus.send(can.Message(arbitration_id=ID["HostCommand"], data=bad_crc, is_extended_id=False))
    bus.send(can.Message(arbitration_id=ID["HostCommand"], data=good[:7], is_extended_id=False))   # DLC 7
    bus.send(can.Message(arbitration_id=0x555, data=good, is_extended_id=False))                  # unknown ID
    bus.send(can.Message(arbitration_id=ID["HostCommand"], data=good, is_extended_id=True))       # extended
    host.send("HostCommand", counter=5, CommandCode=7)          # first valid: accepted whatever the counter
    host.send("HostCommand", counter=5, CommandCode=1, SequenceId=3)   # repeated counter: dropped
    host.send("HostCommand", counter=7, CommandCode=1, SequenceId=3)   # jump: dropped (reference now 7)
    host.send("HostCommand", counter=8, CommandCode=7)          # in step again: accepted
    _, _, diag = host.wait_for(lambda n, s: n == "DeviceDiag" and s["RxInvalidFrames"] == 3
                               and s["RxCounterErrors"] == 2, timeout_s=10)
    assert diag["RxCrcErrors"] == 1
    acks = [s for n, s in host.frames if n == "CommandAck"]
    assert [(a["AckedCounter"], a["CommandCode"]) for a in acks] == [(5, 7), (8, 7)]
    assert host.status()["State"] == 1                          # nothing started
    st = node.stats
    assert (st.rx_crc_errors, st.rx_counter_errors, st.rx_invalid_frames, st.acks_sent) == (1, 2, 3, 2)


def test_heartbeat_loss_trips_the_watchdog_over_the_bus(rig):
    # paced at 2x: 0.3 s of silence on both clocks ends within the first motion (2 s of device time)
    node, host = rig(fast_config(timeout_s=0.3), speed=2.0)
    host.status(idle_status)
    assert host.command(Command.START_SEQUENCE, 3)["Result"] == 0
    s = host.status(lambda s: s["State"] == 5, timeout_s=10)
    assert s["FaultWatchdog"] == 1
    s = host.status(lambda s: s["Phase"] == 0)
    assert s["Motion"] == 31 and s["Attitude"] == 3             # finished Az+: holding at D
    assert host.command(Command.START_SEQUENCE, 3)["RejectReason"] == RejectReason.FAULT_ACTIVE
    assert host.command(Command.CLEAR_FAULT)["Result"] == 0
    s = host.status()
    assert (s["State"], s["FaultWatchdog"]) == (1, 0)


def test_heartbeats_keep_a_run_going(rig):
    node, host = rig(fast_config(timeout_s=5.0), speed=2.0)     # paced: the host keeps up
    host.status(idle_status)
    assert host.command(Command.START_SEQUENCE, 3)["Result"] == 0
    for _ in range(15):                                         # 1.5 s wall = 3 s sim, 10 Hz
        host.send("HostHeartbeat")
        time.sleep(0.1)
    s = host.status()
    assert s["State"] == 2 and s["FaultWatchdog"] == 0


def test_classic_imu_frames_share_the_sample_counter_and_carry_valid_crcs(rig):
    node, host = rig(fast_config(rate_hz=200), keep_imu=True)
    frames = host.wait_imu(2000)
    by_sample = collections.defaultdict(list)
    for msg in frames:
        data = bytes(msg.data)
        assert data[0] == crc8_frame(msg.arbitration_id, data)
        counter = int.from_bytes(data[1:3], "little") & 0xFFF
        by_sample[counter].append(msg.arbitration_id)
    counters = sorted(by_sample)
    assert counters == list(range(len(counters)))               # consecutive from 0, none lost
    assert all(ids == [16, 17, 18, 19] for ids in by_sample.values())


def test_fd_imu_frames_are_fd_with_brs_and_valid_crc16(rig):
    node, host = rig(fast_config(fd=True), keep_imu=True)
    for k, msg in enumerate(host.wait_imu(500)):
        data = bytes(msg.data)
        assert msg.is_fd and msg.bitrate_switch and len(data) == 48
        assert int.from_bytes(data[:2], "little") == crc16_fd_frame(msg.arbitration_id, data)
        assert int.from_bytes(data[2:6], "little") == k


@pytest.mark.parametrize("rate_hz", [200, pytest.param(300, marks=pytest.mark.slow), pytest.param(1000, marks=pytest.mark.slow)])
def test_periodic_frames_follow_their_dbc_cycle_on_sim_time(rig, rate_hz):
    node, host = rig(fast_config(rate_hz=rate_hz))
    host.status(lambda s: s["State"] == 1)
    time.sleep(0.5)
    node.stop()
    st = node.stats
    sim_s = st.sim_time_s
    assert sim_s > 2
    for name in ("DeviceStatus", "GimbalStatus", "ImuSync", "DeviceDiag", "Identity"):
        cycle_s = DB.get_message_by_name(name).cycle_time / 1000
        assert st.sent[name] == int(sim_s / cycle_s + 1e-9), name
    assert st.sent["ImuClassicX"] == round(sim_s * rate_hz) == st.samples_sent
    syncs = [s for n, s in host.frames if n == "ImuSync"]
    per_sync = rate_hz // 10                                    # latest sample sent at 0.1 s steps
    assert [s["SampleCounter"] for s in syncs[:3]] == [per_sync - 1, 2 * per_sync - 1, 3 * per_sync - 1]
    assert all(s["ImuRate"] == rate_hz and s["ImuFormat"] == 0 for s in syncs)


def test_same_seed_same_frames_bit_for_bit_other_seed_differs(rig):
    config = load_config(os.path.join(os.path.dirname(__file__), "..", "..", "config", "navgrade.toml"))

    def first_frames(seed):
        node, host = rig(config, keep_imu=True, seed=seed, fd=True)
        return [bytes(m.data) for m in host.wait_imu(600)]

    a, b, c = first_frames(7), first_frames(7), first_frames(8)
    assert a == b
    assert a != c


def test_refused_sends_are_counted_not_raised_and_the_node_keeps_going():
    channel = unique_channel()
    stuck = can.Bus(interface="virtual", channel=channel, rx_queue_size=4)   # never read
    node_bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(node_bus, fast_config(), speed=20.0).start()   # paced: 50 attempts per frame
    try:
        time.sleep(1.5)
        st = node.stats
        assert node._thread.is_alive()
        assert st.tx_failures > 0
        assert sum(st.sent.values()) == 4                        # the queue's worth got through
    finally:
        node.stop()
        node_bus.shutdown()
        stuck.shutdown()


def test_a_slow_receiver_paces_the_node_without_loss():
    """rx_queue_size bounds the queue: the node waits for room instead of growing memory."""
    channel = unique_channel()
    slow = can.Bus(interface="virtual", channel=channel, rx_queue_size=64)
    node_bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(node_bus, fast_config(), speed=None).start()
    received = 0
    try:
        assert slow.recv(timeout=30) is not None
        received = 1
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            if slow.recv(timeout=0.1) is not None:
                received += 1
            time.sleep(0.0002)                                   # a slow consumer
        st = node.stats                                          # before the reader stops reading
    finally:
        node.stop()
        node_bus.shutdown()
        slow.shutdown()
    assert st.tx_failures == 0
    assert received > 100
    assert sum(st.sent.values()) - received <= 64 + 1           # at most a queue in flight


def test_real_time_speed_never_runs_ahead_of_the_wall_clock():
    """Paced: a tick's frames go out at its wall deadline, never before (no speed claim)."""
    channel = unique_channel()
    host = BenchHost(channel)
    node_bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(node_bus, fast_config(rate_hz=200), speed=1.0)
    t0 = time.perf_counter()
    node.start()
    try:
        for _ in range(10):
            time.sleep(0.1)
            elapsed = time.perf_counter() - t0
            assert node.stats.sim_time_s <= elapsed + 0.005 + 1e-9
    finally:
        node.stop()
        node_bus.shutdown()
        host.close()
    assert node.stats.sim_time_s > 0


def test_gimbal_status_rates_and_winding_turns(rig):
    node, host = rig(fast_config(dwell_s=0.0))
    host.status(idle_status)
    assert host.command(Command.START_SEQUENCE, 1)["Result"] == 0        # OPT8: inner +720 per period
    host.status(lambda s: s["CycleCount"] >= 2)
    # memory stays bounded: the trajectory keeps only the motion in progress and after
    now_s = node.controller.now_s                  # read first: both only grow
    assert node.controller.trajectory.start_time_s > now_s - 4.5      # two 2 s motions and a tick or two
    # two periods: +1440 deg. The DeviceStatus that counts the second cycle may come before the first
    # GimbalStatus of the new turn (two messages, two rates): wait for that one (TimeoutError if never)
    host.wait_for(lambda n, s: n == "GimbalStatus" and s["InnerTurns"] >= 4)
    gimbal = [s for n, s in host.frames if n == "GimbalStatus"]
    assert min(s["OuterTurns"] for s in gimbal) >= -1 and max(s["OuterTurns"] for s in gimbal) <= 1
    rates = {(round(s["OuterRate"], 3), round(s["InnerRate"], 3)) for s in gimbal}
    assert rates <= {(0.0, 0.0), (90.0, 0.0), (-90.0, 0.0), (0.0, 90.0), (0.0, -90.0)}
    assert (0.0, 90.0) in rates and (-90.0, 0.0) in rates


def test_saturation_is_flagged_in_the_frames_and_the_status(rig):
    import dataclasses
    base = fast_config()
    huge = dataclasses.replace(base.errors.gyro, bias_dph=(1e8, 0.0, 0.0))   # 27,800 deg/s on x
    config = dataclasses.replace(base, errors=dataclasses.replace(base.errors, gyro=huge))
    node, host = rig(config, keep_imu=True)
    s = host.status(lambda s: s["FaultImuSaturation"] == 1)
    assert s["State"] in (0, 1)
    x = [DB.decode_message(m.arbitration_id, m.data) for m in host.wait_imu(400) if m.arbitration_id == ID["ImuClassicX"]]
    y = [DB.decode_message(m.arbitration_id, m.data) for m in host.imu[:400] if m.arbitration_id == ID["ImuClassicY"]]
    assert all(f["GyroSat"] == 1 for f in x) and all(f["GyroSat"] == 0 for f in y)
    assert all(f["dTheta"] == pytest.approx(0.0209715, abs=1e-7) for f in x)              # clipped at the top


def test_stop_is_prompt_even_when_every_send_is_refused_at_full_speed():
    channel = unique_channel()
    stuck = can.Bus(interface="virtual", channel=channel, rx_queue_size=1)   # never read
    node_bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(node_bus, fast_config(), speed=None).start()
    try:
        time.sleep(0.5)                         # the node waits for room (up to 2.5 s a frame)
        node.stop(timeout_s=1.5)                # raises if the thread has not ended by then
    finally:
        node.stop()
        node_bus.shutdown()
        stuck.shutdown()

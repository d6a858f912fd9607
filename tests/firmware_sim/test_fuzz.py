"""100,000 random and malformed frames at a running node (10,000 in the fast run).

The node runs OPT16 (FD IMU, so every sample carries the encoder angles). The fuzz
frames are all ones the device must drop or reject: random IDs and payloads, host IDs
with a wrong length, frame type or CRC, valid CRCs with a repeated counter (carrying
STOP, RESET, HOME, uploads), and valid frames whose command makes no sense while
running (acked as rejected). Checked afterwards:

* the node thread is alive and every counter matches what the generator predicted
  (an oracle written here from the DBC's rules, not from the node's code);
* every DeviceStatus said RUNNING OPT16, with the motion in progress matching the step;
* the encoder angles of every sample equal those of a reference controller that got
  the one real START at the same simulation time, bit for bit: no bad frame moved the gimbal.
"""

from __future__ import annotations

import collections

import can
import numpy as np
import pytest

from firmware_sim.node import FirmwareNode
from firmware_sim.protocol import Command, RejectReason, crc8_frame, encode_host_frame, wrap_angle_raw
from firmware_sim.sequences import BUILTIN_SEQUENCES
from firmware_sim.states import GimbalController
from tests.helpers.bench_host import DB, ID, BenchHost, fast_config
from tests.helpers.channels import unique_channel

N_FRAMES = 100_000
HOST_IDS = {ID[n]: n for n in ("HostCommand", "SeqUploadBegin", "SeqUploadStep", "SeqUploadCommit", "HostHeartbeat")}
DANGEROUS = [  # payloads that would change the state if they were accepted
    ("HostCommand", dict(CommandCode=Command.STOP)), ("HostCommand", dict(CommandCode=Command.RESET)),
    ("HostCommand", dict(CommandCode=Command.HOME)), ("HostCommand", dict(CommandCode=Command.SET_RATE, Argument=5000)),
    ("SeqUploadBegin", dict(SequenceLength=2, StartAttitude=0)), ("SeqUploadStep", dict(StepIndex=0, MotionCode=0)),
    ("SeqUploadCommit", dict(SequenceLength=2, Checksum=0)), ("HostHeartbeat", {}),
]
REJECTED_WHILE_RUNNING = [  # valid frames the device must answer with a rejection
    ("HostCommand", dict(CommandCode=0), RejectReason.UNKNOWN_COMMAND),
    ("HostCommand", dict(CommandCode=200), RejectReason.UNKNOWN_COMMAND),
    ("HostCommand", dict(CommandCode=Command.START_SEQUENCE, SequenceId=99), RejectReason.WRONG_STATE),
    ("HostCommand", dict(CommandCode=Command.SET_DWELL, Argument=4_000_000_000), RejectReason.WRONG_STATE),
    ("HostCommand", dict(CommandCode=Command.HOME), RejectReason.WRONG_STATE),
    ("HostCommand", dict(CommandCode=Command.CLEAR_FAULT), RejectReason.WRONG_STATE),
    ("SeqUploadBegin", dict(SequenceLength=200, StartAttitude=9), RejectReason.WRONG_STATE),
    ("SeqUploadStep", dict(StepIndex=7, MotionCode=99), RejectReason.WRONG_STATE),
    ("SeqUploadCommit", dict(SequenceLength=0, Checksum=1), RejectReason.WRONG_STATE),
]


class FuzzGenerator:
    """Frames and the verdict the DBC's rules give each (the test's oracle)."""

    def __init__(self, seed: int, last_counter: dict[int, int]) -> None:
        self.rng = np.random.default_rng(seed)
        self.last = dict(last_counter)        # per host ID: the device's counter reference
        self.expected = collections.Counter()

    def _valid(self, name: str, signals: dict, counter: int) -> can.Message:
        return can.Message(arbitration_id=ID[name], data=encode_host_frame(DB, name, counter, signals),
                           is_extended_id=False)

    def frame(self) -> can.Message:
        rng = self.rng
        kind = rng.integers(0, 8)
        if kind == 0:                                            # random everything
            fid = int(rng.integers(0, 0x800))
            data = bytearray(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes())
            if fid in HOST_IDS and len(data) == 8 and data[0] == crc8_frame(fid, data):
                data[0] ^= 0xFF                                  # never a valid frame by chance
            msg = can.Message(arbitration_id=fid, data=data, is_extended_id=False)
        elif kind == 1:                                          # host ID, wrong length
            fid = int(rng.choice(list(HOST_IDS)))
            msg = can.Message(arbitration_id=fid, data=rng.integers(0, 256, int(rng.integers(0, 8)),
                                                                    dtype=np.uint8).tobytes(), is_extended_id=False)
        elif kind == 2:                                          # host ID, wrong frame type
            name, signals = DANGEROUS[rng.integers(len(DANGEROUS))]
            data = encode_host_frame(DB, name, (self.last[ID[name]] + 1) % 16, signals)
            variant = rng.integers(0, 3)
            if variant == 2:
                msg = can.Message(arbitration_id=ID[name], is_remote_frame=True, dlc=8, is_extended_id=False)
            else:
                msg = can.Message(arbitration_id=ID[name], data=data, is_extended_id=bool(variant == 0),
                                  is_fd=bool(variant == 1))
        elif kind in (3, 4):                                     # dangerous payload, bad CRC
            name, signals = DANGEROUS[rng.integers(len(DANGEROUS))]
            data = bytearray(encode_host_frame(DB, name, (self.last[ID[name]] + 1) % 16, signals))
            data[0] ^= int(rng.integers(1, 256))
            msg = can.Message(arbitration_id=ID[name], data=data, is_extended_id=False)
        elif kind in (5, 6):                                     # dangerous payload, repeated counter
            name, signals = DANGEROUS[rng.integers(len(DANGEROUS))]
            msg = self._valid(name, signals, self.last[ID[name]])
        else:                                                    # valid, rejected while running
            name, signals, _ = REJECTED_WHILE_RUNNING[rng.integers(len(REJECTED_WHILE_RUNNING))]
            counter = (self.last[ID[name]] + 1) % 16
            self.last[ID[name]] = counter
            msg = self._valid(name, signals, counter)
        self.expected[self.verdict(msg, kind)] += 1
        return msg

    @staticmethod
    def verdict(msg: can.Message, kind: int) -> str:
        if (msg.arbitration_id not in HOST_IDS or msg.is_extended_id or msg.is_fd or msg.is_remote_frame
                or len(msg.data) != 8):
            return "invalid"
        if msg.data[0] != crc8_frame(msg.arbitration_id, msg.data):
            return "crc"
        return "counter" if kind in (5, 6) else "rejected"


@pytest.mark.parametrize("n_frames", [10_000, pytest.param(N_FRAMES, marks=pytest.mark.slow)])
def test_fuzz_frames_at_a_running_node(n_frames):
    config = fast_config(fd=True, rate_hz=100, dwell_s=0.5)
    channel = unique_channel()
    host = BenchHost(channel, keep_imu=True, rx_queue_size=0)
    node_bus = can.Bus(interface="virtual", channel=channel, fd=True)
    node = FirmwareNode(node_bus, config, speed=None, seed=1).start()
    try:
        host.status(lambda s: s["State"] == 1)
        for name in HOST_IDS.values():                           # one harmless valid frame per ID first
            if name == "HostCommand":
                assert host.request(name, CommandCode=Command.REQUEST_IDENTITY)["Result"] == 0
            elif name == "HostHeartbeat":
                host.send(name)
            else:                                                # uploads are fine while IDLE
                host.request(name, **{"SeqUploadBegin": dict(SequenceLength=2, StartAttitude=0),
                                      "SeqUploadStep": dict(StepIndex=0, MotionCode=0),
                                      "SeqUploadCommit": dict(SequenceLength=1, Checksum=0)}[name])
        assert host.command(Command.START_SEQUENCE, 2)["Result"] == 0
        status_from = host.wait_for(lambda n, s: n == "DeviceStatus" and s["State"] == 2)[0]
        last_counter = {ID[n]: (host.counters[n] - 1) % 16 for n in HOST_IDS.values()}
        before = node.stats
        gen = FuzzGenerator(seed=2024, last_counter=last_counter)
        for _ in range(n_frames):
            host.bus.send(gen.frame())
        host.send("HostCommand", CommandCode=Command.REQUEST_IDENTITY,
                  counter=(gen.last[ID["HostCommand"]] + 1) % 16)   # a marker: all fuzz is handled
        host.wait_for(lambda n, s: n == "CommandAck" and s["CommandCode"] == Command.REQUEST_IDENTITY
                      and s["AckedCounter"] == (gen.last[ID["HostCommand"]] + 1) % 16, timeout_s=120)
        host.status(lambda s: s["CycleCount"] >= 1, timeout_s=120)  # a whole period under test
        assert node._thread.is_alive()
        after = node.stats
    finally:
        node.stop()
        node_bus.shutdown()
        host.close()

    got = {"invalid": after.rx_invalid_frames - before.rx_invalid_frames,
           "crc": after.rx_crc_errors - before.rx_crc_errors,
           "counter": after.rx_counter_errors - before.rx_counter_errors,
           "rejected": after.acks_sent - before.acks_sent - 1}
    assert got == dict(gen.expected)
    assert sum(got.values()) == n_frames
    assert min(got.values()) > n_frames // 20

    acks = [s for n, s in host.frames[status_from:] if n == "CommandAck"]
    rejected = [a for a in acks if a["CommandCode"] != Command.REQUEST_IDENTITY]
    assert all(a["Result"] == 1 for a in rejected)
    assert {a["RejectReason"] for a in rejected} == {int(r) for _, _, r in REJECTED_WHILE_RUNNING}

    opt16 = BUILTIN_SEQUENCES[2].motions
    statuses = [s for n, s in host.frames[status_from:] if n == "DeviceStatus"]
    assert len(statuses) > 100
    for s in statuses:
        assert (s["State"], s["SequenceId"], s["SequenceLength"], s["FaultWatchdog"]) == (2, 2, 16, 0)
        if s["Phase"] == 2:
            assert s["Motion"] == opt16[s["StepIndex"]].code

    _assert_gimbal_followed_only_the_start(host.imu, config)


def _assert_gimbal_followed_only_the_start(imu_frames, config):
    message = DB.get_message_by_name("ImuFd")
    angle = message.get_signal_by_name("OuterAngle")
    raw = np.frombuffer(b"".join(bytes(m.data) for m in imu_frames), dtype=np.uint8).reshape(-1, 48)
    counters = raw[:, 2:6].copy().view("<u4").ravel()
    assert np.array_equal(counters, np.arange(len(counters)))
    outer = raw[:, 32:36].copy().view("<u4").ravel().astype(np.int64)
    inner = raw[:, 36:40].copy().view("<u4").ravel().astype(np.int64)
    moving = np.nonzero((outer != 0) | (inner != 0))[0]
    assert moving.size, "the gimbal never moved"
    rate = config.imu.rate_hz
    start_s = moving[0] / rate                                  # START applied at this tick boundary
    reference = GimbalController(config.gimbal, config.watchdog, boot_time_s=0.5)
    reference.advance(start_s)
    assert reference.command(Command.START_SEQUENCE, 2).accepted
    ends_s = (np.arange(len(counters)) + 1) / rate
    reference.advance(ends_s[-1])
    alpha, beta, *_ = reference.trajectory.kinematics(ends_s)
    expected_outer = wrap_angle_raw(np.degrees(alpha), float(angle.scale), angle.length)
    expected_inner = wrap_angle_raw(np.degrees(beta), float(angle.scale), angle.length)
    assert np.array_equal(outer, expected_outer)
    assert np.array_equal(inner, expected_inner)
    assert ends_s[-1] - start_s > 16 * 2.5                       # at least one OPT16 period was checked

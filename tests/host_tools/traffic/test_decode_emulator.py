"""End to end: the emulator (firmware_sim.node.FirmwareNode) on a python-can virtual bus,
recorded by the host's LogRecorder, decoded by `rins-host decode`."""

import itertools
import os
import time

import can
import numpy as np
import pytest

from firmware_sim.config import FirmwareConfig, GimbalConfig, ImuConfig, WatchdogConfig
from firmware_sim.node import FirmwareNode
from host_tools.canbus.logs import LogRecorder
from host_tools.cli import main
from host_tools.contract.dbc import load_database
from host_tools.traffic.decode.decoder import decode_log
from tests.helpers.synth_frames import encoded_frame

RATE_HZ = 100
START_SEQUENCE, OPT8 = 1, 1   # HostCommand.CommandCode, HostCommand.SequenceId (DBC value tables)
_channels = itertools.count()


@pytest.fixture
def recorded_run(tmp_path):
    """record(fmt, samples) -> log path: the node runs OPT8 unpaced while a LogRecorder records."""
    started = []

    def record(fmt: str, samples: int):
        channel = f"h4-e2e-{os.getpid()}-{next(_channels)}"
        host_bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=200_000)
        node_bus = can.Bus(interface="virtual", channel=channel)
        log = tmp_path / f"emulator-{fmt}.blf"
        recorder = LogRecorder(log)
        notifier = can.Notifier(host_bus, [recorder], timeout=0.05)
        config = FirmwareConfig(imu=ImuConfig(rate_hz=RATE_HZ, format=fmt),
                                gimbal=GimbalConfig(rate_dps=90.0, dwell_s=0.5),
                                watchdog=WatchdogConfig(heartbeat_timeout_s=1e6))
        node = FirmwareNode(node_bus, config, speed=None, seed=3)
        started.append((node, notifier, recorder, host_bus, node_bus))
        node.start()
        deadline = time.monotonic() + 30
        while node.state != "IDLE" and time.monotonic() < deadline:
            time.sleep(0.005)
        assert node.state == "IDLE"
        command = encoded_frame("HostCommand", {"CommandCode": START_SEQUENCE, "SequenceId": OPT8}, 0)
        host_bus.send(command)
        recorder.on_message_received(command)  # the host's own frame belongs in the log too
        # ``samples`` from the start of the sequence: unpaced, the node may send thousands before it takes
        # START (when depends on the threads), and the sequence must have turned both gimbals by the end
        while node.state == "IDLE" and time.monotonic() < deadline:
            time.sleep(0.001)
        begun = node.stats.samples_sent
        while node.stats.samples_sent < begun + samples and time.monotonic() < deadline:
            time.sleep(0.01)
        assert node.stats.samples_sent >= begun + samples
        node.stop()
        sent = sum(node.stats.sent.values())
        while recorder.frames_written < sent + 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        notifier.stop()
        recorder.stop()  # closes the log: everything written is on disk
        return log, node.stats

    yield record
    for node, notifier, recorder, host_bus, node_bus in started:
        node.stop()
        notifier.stop()
        recorder.stop()
        host_bus.shutdown()
        node_bus.shutdown()


@pytest.mark.parametrize("fmt", ["classic", "fd"])
def test_emulator_recording_decodes_without_gaps_and_with_gravity(recorded_run, tmp_path, capsys, fmt):
    log, stats = recorded_run(fmt, samples=1500)
    out = tmp_path / f"{fmt}.npz"
    assert main(["decode", str(log), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "unknown IDs" not in printed
    d = np.load(out)
    assert d["imu_format"] == fmt and d["imu_rate_hz"] == RATE_HZ
    counter = d["imu_sample_counter"]
    assert counter.size >= 1500 and d["gap_length"].size == 0
    np.testing.assert_array_equal(counter, np.arange(counter[0], counter[0] + counter.size))
    np.testing.assert_allclose(d["imu_time_s"], (counter + 1) / RATE_HZ)
    for name in ("ImuSync", "DeviceStatus", "CommandAck", "HostCommand"):
        assert d[f"integrity.{name}.crc_errors"] == 0 and d[f"integrity.{name}.counter_errors"] == 0, name
    assert d["msg.CommandAck.Result"].tolist() == [0]  # START_SEQUENCE OPT8 accepted
    # the platform at rest senses gravity: |dv| * rate ~ 9.80 m/s^2 over the dwells
    moving = np.abs(np.diff(d["gimbal_outer_deg"], prepend=d["gimbal_outer_deg"][0])) + \
        np.abs(np.diff(d["gimbal_inner_deg"], prepend=d["gimbal_inner_deg"][0])) > 1e-6
    specific_force = np.linalg.norm(d["imu_dvel_mps"][~moving], axis=1) * RATE_HZ
    assert 9.78 < np.median(specific_force) < 9.82
    # OPT8 turned both gimbals by whole half turns; the unwrapped angles are continuous
    assert np.ptp(d["gimbal_outer_deg"]) >= 179.9 and np.ptp(d["gimbal_inner_deg"]) >= 179.9
    assert np.max(np.abs(np.diff(d["gimbal_outer_deg"]))) < 90.0 / RATE_HZ + 1e-3  # + encoder LSBs
    # the vectorised BLF reader and python-can's give the same decode of the recording
    decode_log(log, tmp_path / "python-can.npz", load_database(), python_can=True)
    ref = np.load(tmp_path / "python-can.npz")
    assert set(ref.files) == set(d.files)
    for key in ref.files:
        np.testing.assert_array_equal(d[key], ref[key], err_msg=key)

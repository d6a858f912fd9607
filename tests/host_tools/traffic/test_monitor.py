"""The monitor's IMU window: on the error-free emulator the residuals vanish (issue 12)."""

import threading
import time

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from host_tools.cli import main
from host_tools.contract.dbc import load_database
from host_tools.traffic.monitor import LiveMonitor


def test_imu_residuals_of_an_error_free_device_vanish_in_dwells_and_motions(emulator, tmp_path):
    """gyro minus earth rate minus gimbal rate, accelerometer minus gravity: what is left is the
    quantisation (dwell: thousandths of a deg/h; motion: the encoder LSB over the window)."""
    # dwells of 6 s of device time, so that some 1-s windows lie wholly inside one (with 2-s dwells a
    # window seen in DWELL mostly still held the end of the motion before it: a flaky minimum)
    channel, _ = emulator(speed=5.0, rate_dps=30.0, dwell_s=6.0)
    bus = can.Bus(interface="virtual", channel=channel)
    monitor = LiveMonitor(load_database(), bitrate=1e6, data_bitrate=2e6, window_s=1.0)
    notifier = can.Notifier(bus, [monitor], timeout=0.05)
    run = threading.Thread(target=main, args=(["run", "-i", "virtual", "-c", channel, "--sequence", "OPT8",
                                                "--duration", "30s", "-o", str(tmp_path / "r.log")],), daemon=True)
    run.start()
    seen = {}
    try:
        deadline = time.monotonic() + 60
        while run.is_alive() and time.monotonic() < deadline:
            time.sleep(0.3)
            snap = monitor.snapshot()
            if snap.imu is None or snap.status is None:
                continue
            phase = str(snap.status["Phase"])
            seen.setdefault(phase, []).append(snap.imu)
    finally:
        run.join(60)
        notifier.stop()
        bus.shutdown()
    assert seen.get("ROTATING") and seen.get("DWELL"), seen.keys()
    for window in seen["ROTATING"]:
        assert abs(window.gyro_residual_deg_h).max() < 0.5 and abs(window.accel_residual_ug).max() < 5.0
    assert min(abs(w.gyro_residual_deg_h).max() for w in seen["DWELL"]) < 0.01
    assert all(abs(w.accel_residual_ug).max() < 5.0 for w in seen["DWELL"])


def test_device_rates_hold_while_the_device_speed_wanders():
    """An emulator on a busy machine runs at 0.2x, then 0.3x, ... of real time: every cyclic
    message keeps its DBC rate per second of DEVICE time, and the monitor must say so. Its
    speed estimate and each message's frame rate are taken over the same window (over
    different ones, a 2-s speed against a 40-s rate flagged 1-Hz messages at 0.8-1.25 Hz)."""
    from tests.helpers.synth_frames import encoded_frame

    monitor = LiveMonitor(load_database(), bitrate=1e6, data_bitrate=2e6)
    cycles = {"ImuFd": 200, "ImuSync": 10, "DeviceStatus": 10, "GimbalStatus": 50, "DeviceDiag": 1, "Identity": 1}
    counters = dict.fromkeys(cycles, 0)
    stream_s, next_snapshot, flagged, checked = 0.0, 1.0, [], 0
    tick_s = 0.005                                     # one IMU sample (200 Hz), the fastest message
    for sample in range(int(60 / tick_s)):             # 60 s of device time
        device_s = sample * tick_s
        speed = 0.2 if int(device_s) % 2 == 0 else 0.3  # real time per device second wanders
        stream_s += tick_s / speed
        for name, hz in cycles.items():
            if sample % round(1 / (hz * tick_s)):
                continue
            signals = {"SampleCounter": sample, "ImuRate": 200} if name == "ImuSync" else {}
            counter = sample if name == "ImuFd" else counters[name] % 16   # ImuFd: the full sample counter
            monitor(encoded_frame(name, signals, counter, timestamp=stream_s))
            counters[name] += 1
        if stream_s >= next_snapshot:
            next_snapshot += 1.0
            snap = monitor.snapshot()
            checked += sum(row.checked_hz is not None for row in snap.rows)
            flagged += [f"{row.name} at {row.checked_hz:.2f} Hz, t={stream_s:.0f} s" for row in snap.rows
                        if row.off_rate]
    assert checked > 1000 and not flagged, flagged[:10]


def test_ctrl_c_in_the_middle_of_a_snapshot_keeps_the_report_whole(emulator, monkeypatch, capsys):
    """SIGINT raised KeyboardInterrupt wherever the main thread was: inside a snapshot it cut the
    folding of a chunk of frames in half, and the report showed lost frames and counter errors
    that never happened (seen in the vcan VM: ImuSync lost 3, while candump had every frame), or
    fewer frames of some messages when none came after."""
    import os
    import signal

    from host_tools.traffic.inspect import TrafficStats

    channel, _ = emulator(speed=10.0)
    fold = TrafficStats._fold_message
    calls = {"main": 0}

    def fold_then_interrupt(self, *args):
        if threading.current_thread() is threading.main_thread():
            calls["main"] += 1
            if calls["main"] == 40:        # a few snapshots in, in the middle of one
                os.kill(os.getpid(), signal.SIGINT)
        return fold(self, *args)

    monkeypatch.setattr(TrafficStats, "_fold_message", fold_then_interrupt)
    status = main(["monitor", "-i", "virtual", "-c", channel, "--interval", "0.2s", "--plain", "--duration", "60s"])
    out = capsys.readouterr().out
    assert status == 130 and calls["main"] >= 40, out
    table = out[out.index("message "):out.index("unknown IDs")].splitlines()
    columns = table[0].split()
    rows = [dict(zip(columns, line.split())) for line in table[1:]]
    assert rows and all(row[c] == "0" for row in rows for c in ("corrupt", "cnt_err", "lost", "gaps")), table
    # one frame of each of the four IMU messages per sample: a chunk half folded showed 600 fewer
    # ImuClassicGimbal frames than ImuClassicX
    imu = [int(row["frames"]) for row in rows if row["message"].startswith("ImuClassic")]
    assert len(imu) == 4 and max(imu) - min(imu) <= 2, table


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_blocks_show_exactly_what_the_frames_fed_one_by_one_show(data):
    """add_block (a replayed log's arrays) against the can.Message path on a random stream: IMU
    frames (more than the window keeps, a window of all it keeps) lost, corrupt, cut short, long; status, GimbalStatus,
    Identity; the same IDs as extended, error and remote frames; snapshots where the blocks are
    cut: every summary line and the report identical."""
    from host_tools.canbus.frames import FrameBlock
    from host_tools.commands.monitor import summary_line
    from host_tools.traffic.inspect import format_report
    from tests.helpers.synth_frames import encoded_frame, imu_stream

    db = load_database()
    fmt = data.draw(st.sampled_from(["classic", "fd"]))
    n = data.draw(st.integers(20, 4500))
    frames = list(imu_stream(n, fmt, sync_every=20, first=data.draw(st.sampled_from([0, 4000]))))
    for k in range(n // 40):
        t = 0.2 * k + 0.003
        frames.append(encoded_frame("DeviceStatus", {"State": "IDLE", "Phase": "HOLD", "Motion": "NONE"}, k % 16, t))
        frames.append(encoded_frame("GimbalStatus", {"OuterRate": k % 7}, k % 16, t + 0.001))
        frames.append(encoded_frame("Identity", {"FwVersionMinor": k % 5}, k % 16, t + 0.002))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    stream = []
    for msg in sorted(frames, key=lambda m: m.timestamp):
        r = rng.random()
        if r < 0.03:
            continue
        if r < 0.05:
            msg.data[rng.integers(len(msg.data))] ^= 1 << int(rng.integers(8))
        elif r < 0.06:
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, is_fd=msg.is_fd,
                              is_extended_id=False,
                              data=bytes(msg.data[:-1]) if rng.random() < 0.5 else bytes(msg.data) + b"\0")
        elif r < 0.07:
            stream.append(can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                      data=bytes(msg.data), is_extended_id=True, is_fd=msg.is_fd))
        elif r < 0.08:
            stream.append(can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                      is_extended_id=False, is_error_frame=True, data=bytes(msg.data[:8])))
        elif r < 0.09:
            stream.append(can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                      is_extended_id=False, is_remote_frame=True, dlc=8))
        stream.append(msg)
    last = stream[-1]   # the newest frame of an ID as an extended, error or remote frame, shown by none
    kind = data.draw(st.sampled_from(["none", "is_extended_id", "is_error_frame", "is_remote_frame"]))
    if kind != "none":
        frame_id = db.get_message_by_name(data.draw(st.sampled_from(["GimbalStatus", "Identity"]))).frame_id
        stream.append(can.Message(timestamp=last.timestamp, arbitration_id=frame_id, data=bytes(8),
                                  **({"is_extended_id": False} | {kind: True})))
    one_by_one = LiveMonitor(db, bitrate=1e6, data_bitrate=2e6, window_s=data.draw(st.sampled_from([0.5, 5.0, 20.0])))
    blocks = LiveMonitor(db, bitrate=1e6, data_bitrate=2e6, window_s=one_by_one.window_s)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=5)))
    for start, stop in zip([0, *cuts], [*cuts, len(stream)]):
        for msg in stream[start:stop]:
            one_by_one(msg)
        blocks.add_block(FrameBlock.from_messages(stream[start:stop]))
        assert summary_line(one_by_one.snapshot(), 0.0) == summary_line(blocks.snapshot(), 0.0)
    assert format_report(one_by_one.report(), "log") == format_report(blocks.report(), "log")

"""The monitor's IMU window: on the error-free emulator the residuals vanish (issue 12)."""

import threading
import time

import can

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

"""A moving vehicle: strapdown against a ``--truth`` file, on pyins' simulated increments.

pyins.sim (an independent generator) makes 10 minutes of a vehicle driving at about
11 m/s with a sinusoidal velocity change (heading and pitch following the velocity),
error-free, at 100 Hz. The encoders stay at zero (platform = body). Written as a truth
npz (``strapdown.TRUTH_KEYS``) and read back, it exercises the transport rate, Coriolis,
the attitude conventions with motion, and the truth interpolation.
"""

from __future__ import annotations

import numpy as np
from pyins import sim, transform
from scipy.spatial.transform import Rotation

from host_tools.nav.inputs import ImuChunk
from host_tools.nav.navigate import run_strapdown
from host_tools.nav.strapdown import load_truth
from tests.helpers.pyins_reference import T_ENU_NED

RATE_HZ = 100.0


def test_strapdown_follows_a_moving_truth(tmp_path):
    trajectory, imu = sim.generate_sine_velocity_motion(
        1.0 / RATE_HZ, 600.0, [37.0, 127.0, 0.0], [10.0, 5.0, 0.0], [3.0, 3.0, 0.0], 120.0,
        sensor_type="increment")
    # pyins: NED, body forward-right-down; ours: ENU, right-forward-up; T maps both ways
    dtheta = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] @ T_ENU_NED   # row 0 is a duplicate
    dvel = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] @ T_ENU_NED
    C_b_n = T_ENU_NED @ transform.mat_from_rph(trajectory[["roll", "pitch", "heading"]].to_numpy()) @ T_ENU_NED
    zxy = np.degrees(Rotation.from_matrix(C_b_n).as_euler("ZXY"))            # Rz(-h) Rx(p) Ry(r)
    truth_path = tmp_path / "truth.npz"
    np.savez(truth_path, time_s=trajectory.index.to_numpy(), latitude_deg=trajectory.lat.to_numpy(),
             longitude_deg=trajectory.lon.to_numpy(), height_m=trajectory.alt.to_numpy(),
             velocity_enu_mps=np.stack([trajectory.VE, trajectory.VN, -trajectory.VD], -1),
             heading_deg=-zxy[:, 0], pitch_deg=zxy[:, 1], roll_deg=zxy[:, 2])
    n = len(dtheta)
    # pyins row k covers ((k-1) dt, k dt]: our sample counter k - 1, time k dt
    chunk = ImuChunk(np.arange(n), dtheta, dvel, np.zeros(n), np.zeros(n))
    result = run_strapdown([chunk], RATE_HZ, load_truth(truth_path), output_interval_s=10.0)

    assert len(result.time_s) == 59   # 10 s .. 590 s (the time grid ends at 599.99 s)
    assert np.hypot(trajectory.VN, trajectory.VE).min() > 5.0
    assert result.horizontal_m.max() < 0.02
    assert np.abs(result.dvel_mps).max() < 1e-4
    assert np.abs(result.phi_rad).max() < 1e-7

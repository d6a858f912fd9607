"""rins-host plot: the raw IMU of a log over time (gyro and accelerometer residuals), gimbal angles, device state."""

from __future__ import annotations

import numpy as np

from host_tools.commands.nav import read_decoded
from host_tools.contract.dbc import dbc_version_text, load_database
from host_tools.earth import G0_MPS2, dcm_body_to_nav_deg, dcm_platform_to_body, normal_gravity, omega_ie_n
from host_tools.error_config import load_error_config
from host_tools.exceptions import UsageError
from host_tools.nav.error_forcing import gimbal_rotation_p
from host_tools.nav.inputs import stream_from_arrays

NAME = "plot"
HELP = "plot the raw IMU (deg/h, ug, after removing earth rate, gimbal rate and gravity), gimbal angles, device state"

#: Samples averaged per plotted point are chosen so that about this many points remain.
PLOT_POINTS = 4000


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="LOG_OR_NPZ", help="output of `rins-host decode` (.npz) or a CAN log")
    parser.add_argument("-o", "--output", required=True, metavar="PNG", help="the figure, a .png file")
    parser.add_argument("--errors", metavar="FILE",
                        help="the emulator's TOML: the site (latitude, attitude) whose earth rate and "
                             "gravity are removed (default: docs/config.md's site)")
    parser.epilog = """\
Gyro: angle increments per second minus the gimbal's own rotation (from the encoder
angles) and the earth rate resolved into the platform at the site's attitude, deg/h.
Accelerometer: velocity increments per second minus the specific force of gravity at
the site's attitude, ug. What remains is the sensor errors, and any vehicle motion.
Points are means over equal blocks of samples. Device state: DeviceStatus.State, on
the device clock (log time mapped through the IMU samples' receive times).

examples:
  rins-host plot run.npz -o raw.png --errors config/navgrade.toml
  rins-host plot run.blf -o raw.png
"""


def residual_rates(stream, site):
    """(time_s, gyro residual deg/h (n, 3), accelerometer residual ug (n, 3)) per sample."""
    outer = np.radians(np.asarray(stream.outer_deg, float))
    inner = np.radians(np.asarray(stream.inner_deg, float))
    counter = np.asarray(stream.sample_counter)
    dt = 1.0 / stream.rate_hz
    d_outer = np.diff(outer, prepend=outer[0])
    d_inner = np.diff(inner, prepend=inner[0])
    gimbal = gimbal_rotation_p(d_outer, d_inner, inner - 0.5 * d_inner)
    C_b_n = dcm_body_to_nav_deg(site.heading_deg, site.pitch_deg, site.roll_deg)
    C_p_n = C_b_n @ dcm_platform_to_body(outer - 0.5 * d_outer, inner - 0.5 * d_inner)
    w_p = np.einsum("kji,j->ki", C_p_n, omega_ie_n(site.latitude_rad))
    f_p = np.einsum("kji,j->ki", C_p_n, [0.0, 0.0, float(normal_gravity(site.latitude_rad, site.height_m))])
    gyro = (np.asarray(stream.dtheta_rad, float) - gimbal) / dt - w_p
    accel = np.asarray(stream.dvel_mps, float) / dt - f_p
    return (counter + 1.0) / stream.rate_hz, np.degrees(gyro) * 3600.0, accel / (G0_MPS2 * 1e-6)


def _block_means(x: np.ndarray, size: int) -> np.ndarray:
    n = len(x) // size * size
    return x[:n].reshape((n // size, size) + x.shape[1:]).mean(axis=1)


def run(args) -> int:
    if not args.output.endswith(".png"):
        raise UsageError(f"--output {args.output}: must be a .png file")
    site = load_error_config(args.errors).site
    db = load_database()
    data = read_decoded(args.input, db)
    stream = stream_from_arrays(data, args.input, host_dbc_version=dbc_version_text(db))
    time_s, gyro, accel = residual_rates(stream, site)
    size = max(1, len(time_s) // PLOT_POINTS)
    state = None
    if "msg.DeviceStatus.State" in data and "imu_rx_time_s" in data:
        rx = np.asarray(data["imu_rx_time_s"], float)
        log_t = np.asarray(data["msg.DeviceStatus.time_s"], float)
        state = (np.interp(log_t, rx, time_s), np.asarray(data["msg.DeviceStatus.State"]))
    from host_tools.plots import raw_imu_figure, save_figure
    save_figure(raw_imu_figure(_block_means(time_s, size), _block_means(gyro, size), _block_means(accel, size),
                               np.asarray(stream.outer_deg)[::size], np.asarray(stream.inner_deg)[::size],
                               time_s[::size], state, f"rins-host plot {args.input}"), args.output)
    print(f"{args.input}: {len(time_s)} IMU samples over {time_s[-1] - time_s[0] + 1 / stream.rate_hz:.1f} s "
          f"({size} per point); gyro residual mean {np.round(gyro.mean(0), 4).tolist()} deg/h, "
          f"accelerometer residual mean {np.round(accel.mean(0), 2).tolist()} ug")
    print(f"wrote {args.output}")
    return 0

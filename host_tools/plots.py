"""matplotlib figures of the host (Agg backend: files only, no display needed).

``navigation_errors_figure``: horizontal position, horizontal velocity, tilt and heading
errors over time for one or more navigation results (``host_tools.nav.NavErrors``).
``percentile_bands_figure``: a Monte Carlo study's percentile bands of the horizontal
position error over time, one colour per sequence.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from host_tools.earth import NMI_M  # noqa: E402
from host_tools.exceptions import CommandError  # noqa: E402


def navigation_errors_figure(results, title: str = "Navigation errors"):
    """The errors of each result over the time since its navigation started (h).

    Panels: horizontal position error (m, nmi on the right); east and north position
    error; east and north velocity error; tilt (phi E, N); heading error (arcsec).
    """
    fig, axes = plt.subplots(6, 1, figsize=(9, 14), sharex=True)
    for r in results:
        t_h = r.elapsed_s / 3600.0
        line = axes[0].plot(t_h, r.horizontal_m, label=r.model)[0]
        colour = line.get_color()
        axes[1].plot(t_h, r.dpos_m[:, 0], color=colour, label=f"{r.model} E")
        axes[1].plot(t_h, r.dpos_m[:, 1], "--", color=colour, label=f"{r.model} N")
        axes[2].plot(t_h, r.dvel_mps[:, 0], color=colour, label=f"{r.model} E")
        axes[2].plot(t_h, r.dvel_mps[:, 1], "--", color=colour, label=f"{r.model} N")
        axes[3].plot(t_h, np.degrees(r.phi_rad[:, 0]) * 3600, color=colour, label=f"{r.model} E")
        axes[3].plot(t_h, np.degrees(r.phi_rad[:, 1]) * 3600, "--", color=colour, label=f"{r.model} N")
        axes[4].plot(t_h, r.heading_error_deg * 3600, color=colour, label=r.model)
        axes[5].plot(t_h, np.hypot(r.dvel_mps[:, 0], r.dvel_mps[:, 1]), color=colour, label=r.model)
    axes[0].set_ylabel("horizontal position\nerror, m")
    secondary = axes[0].secondary_yaxis("right", functions=(lambda m: m / NMI_M, lambda n: n * NMI_M))
    secondary.set_ylabel("nmi")
    axes[1].set_ylabel("position error\nE (solid), N (dashed), m")
    axes[2].set_ylabel("velocity error\nE (solid), N (dashed), m/s")
    axes[3].set_ylabel("tilt error\nE (solid), N (dashed), arcsec")
    axes[4].set_ylabel("heading error, arcsec")
    axes[5].set_ylabel("horizontal velocity\nerror, m/s")
    axes[5].set_xlabel("time since navigation start, h")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="x-small", ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def percentile_bands_figure(time_h, bands, labels, title: str):
    """Per row: the 5-95 % band shaded, the median solid, the 99th percentile dashed (log scale).

    ``bands``: one (4, B) array per row, the 5th, 50th, 95th and 99th percentiles at ``time_h``.
    """
    fig, ax = plt.subplots(figsize=(9, 5.5))
    for (p5, p50, p95, p99), label in zip(bands, labels):
        line, = ax.plot(time_h, p50, label=f"{label[:40]} (median)")
        ax.fill_between(time_h, p5, p95, color=line.get_color(), alpha=0.2, label="5-95 %")
        ax.plot(time_h, p99, "--", color=line.get_color(), linewidth=0.8, label="99 %")
    ax.set_yscale("log")
    ax.set_xlabel("time, h")
    ax.set_ylabel("horizontal position error, m")
    secondary = ax.secondary_yaxis("right", functions=(lambda m: m / NMI_M, lambda n: n * NMI_M))
    secondary.set_ylabel("nmi")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize="x-small", ncol=2)
    ax.set_title(title, fontsize="small")
    fig.tight_layout()
    return fig


def save_figure(fig, path: str | os.PathLike, dpi: int = 110) -> None:
    """Save ``fig`` as PNG at ``path`` (a command's temporary, ``host_tools.outputs``) and close it."""
    try:
        fig.savefig(path, dpi=dpi, format="png")
    except OSError as exc:
        raise CommandError(f"{path}: cannot write the plot: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)


def gimbal_angles_figure(time_s: np.ndarray, outer_deg: np.ndarray, inner_deg: np.ndarray,
                         title: str = "Gimbal angles (encoders)"):
    """Outer and inner encoder angles (unwrapped, deg) over time (s)."""
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(time_s, outer_deg, label="outer alpha (about body z)")
    ax.plot(time_s, inner_deg, label="inner beta (about outer x)")
    ax.set_xlabel("device time, s")
    ax.set_ylabel("angle, deg")
    ax.set_yticks(np.arange(np.floor(min(outer_deg.min(), inner_deg.min()) / 180) * 180,
                            max(outer_deg.max(), inner_deg.max()) + 180, 180))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def attitude_errors_figure(results, title: str = "Attitude error"):
    """phi E, N (tilt) and U (heading) in arcsec over time (h), one panel per component."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for r in results:
        for k, ax in enumerate(axes):
            ax.plot(r.elapsed_s / 3600.0, np.degrees(r.phi_rad[:, k]) * 3600.0, label=r.model)
    for ax, name in zip(axes, ("phi_E (tilt)", "phi_N (tilt)", "phi_U (heading)")):
        ax.set_ylabel(f"{name},\narcsec")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time since navigation start, h")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def horizontal_error_figure(results, title: str = "Horizontal position error"):
    """Horizontal position error (m, and nmi on the right) over time (h)."""
    fig, ax = plt.subplots(figsize=(9, 4))
    for r in results:
        ax.plot(r.elapsed_s / 3600.0, r.horizontal_m, label=r.model)
    ax.set_xlabel("time since navigation start, h")
    ax.set_ylabel("horizontal position error, m")
    secondary = ax.secondary_yaxis("right", functions=(lambda m: m / NMI_M, lambda n: n * NMI_M))
    secondary.set_ylabel("nmi")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax.set_title(title)
    fig.tight_layout()
    return fig


#: DeviceStatus.State values (the DBC's VAL_ table), for the state panel.
DEVICE_STATES = ("BOOT", "IDLE", "RUNNING", "STOPPING", "HOMING", "FAULT")


def raw_imu_figure(time_s, gyro_dph, accel_ug, outer_deg, inner_deg, angle_time_s, state, title: str = "Raw IMU"):
    """Gyro residual (deg/h), accelerometer residual (ug), encoder angles (deg) and the device
    state over device time (s). ``state``: (time_s, codes) or None."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for i, axis in enumerate("xyz"):
        axes[0].plot(time_s, gyro_dph[:, i], label=f"gyro {axis}")
        axes[1].plot(time_s, accel_ug[:, i], label=f"accel {axis}")
    axes[0].set_ylabel("gyro - gimbal rate\n- earth rate, deg/h")
    axes[1].set_ylabel("accel - gravity, ug")
    axes[2].plot(angle_time_s, outer_deg, label="outer alpha")
    axes[2].plot(angle_time_s, inner_deg, label="inner beta")
    axes[2].set_ylabel("encoder angle, deg")
    if state is not None:
        axes[3].step(state[0], state[1], where="post", label="DeviceStatus.State")
        axes[3].set_yticks(range(len(DEVICE_STATES)), DEVICE_STATES)
    else:
        axes[3].text(0.5, 0.5, "no DeviceStatus in the input", ha="center", transform=axes[3].transAxes)
    axes[3].set_ylabel("device state")
    axes[3].set_xlabel("device time, s")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    fig.suptitle(title)
    fig.tight_layout()
    return fig

"""Realistic IMU streams for the navigation tests and benchmarks, without CAN.

The physics engineer's ``firmware_sim.imu.ImuSimulator`` (true increments, sensor
errors) and ``firmware_sim.quantize.IncrementQuantizer`` (the classic CAN LSBs, with
carry) generate the samples chunk by chunk along a rotation sequence (``None``: a fixed
IMU at attitude A), so a 24-hour run never holds more than one chunk. Encoder angles
are rounded to the classic ImuClassicGimbal LSB, as the host receives them.
Host code never imports this (it imports ``firmware_sim``); tests and bench/ do.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterator

import numpy as np

from firmware_sim.config import FirmwareConfig
from firmware_sim.gimbal import parse_motions
from firmware_sim.imu import ImuSimulator
from firmware_sim.quantize import IncrementQuantizer
from firmware_sim.trajectory import GimbalTrajectory
from host_tools.contract.dbc import load_database
from host_tools.error_config import error_config_from_dict
from host_tools.nav.inputs import ImuChunk

OPT16 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+ Az- Dz- Ax- Bz+ Cx- Dx- Cz+ Bx-"


def _lsb(message: str, signal: str) -> float:
    return float(load_database().get_message_by_name(message).get_signal_by_name(signal).scale)


DTHETA_LSB_RAD = _lsb("ImuClassicX", "dTheta")
DVEL_LSB_MPS = _lsb("ImuClassicX", "dVel")
ENCODER_LSB_DEG = _lsb("ImuClassicGimbal", "OuterAngle")


def host_errors(config: FirmwareConfig):
    """The same errors as the host reads them (``error_config``), from the firmware config."""
    def table(obj):
        return {f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v)
                for f in dataclasses.fields(obj) if f.name != "TABLE"}
    return error_config_from_dict({"site": table(config.site), "gimbal": table(config.gimbal),
                                   "errors": {"gyro": table(config.errors.gyro),
                                              "accel": table(config.errors.accel)}})


class SequenceRunner:
    """Extends a GimbalTrajectory along a repeating sequence from its start attitude (a fixed IMU
    at A without one): first a dwell, then motion, dwell, motion, ..."""

    def __init__(self, config: FirmwareConfig, sequence: str | None):
        self.motions = parse_motions(sequence) if sequence else []
        self.rate = math.radians(config.gimbal.rate_dps)
        self.accel = math.radians(config.gimbal.accel_dps2)
        self.dwell_s = config.gimbal.dwell_s
        start = self.motions[0].start if self.motions else None
        self.trajectory = GimbalTrajectory(math.pi * start.outer_half_turns if start else 0.0,
                                           math.pi * start.inner_half_turns if start else 0.0, 0.0)
        self.trajectory.hold_until(self.dwell_s)
        self.step = 0
        self.motion_times: list[tuple[str, float, float]] = []   # (name, start, end)

    def cover(self, t_s: float) -> None:
        traj = self.trajectory
        while traj.end_time_s < t_s:
            if not self.motions:
                traj.hold_until(t_s)
                return
            motion = self.motions[self.step % len(self.motions)]
            start = traj.end_time_s
            end = traj.rotate(motion.axis, motion.delta_rad, self.rate, self.accel)
            self.motion_times.append((motion.name, start, end))
            traj.hold_until(end + self.dwell_s)
            self.step += 1


def simulated_chunks(config: FirmwareConfig, sequence: str | None, duration_s: float, *,
                     seed: int = 0, chunk_samples: int = 1 << 17, quantize: bool = True,
                     runner: SequenceRunner | None = None) -> Iterator[ImuChunk]:
    """ImuChunks of samples 0 .. duration*rate - 1 along ``sequence`` (repeated)."""
    sim = ImuSimulator(config, seed)
    runner = runner or SequenceRunner(config, sequence)
    q_theta = IncrementQuantizer(DTHETA_LSB_RAD, 21)
    q_vel = IncrementQuantizer(DVEL_LSB_MPS, 21)
    n_total = int(round(duration_s * sim.rate_hz))
    for first in range(0, n_total, chunk_samples):
        n = min(chunk_samples, n_total - first)
        runner.cover((first + n + 1) / sim.rate_hz + 1.0)
        block = sim.generate(runner.trajectory, first, n)
        runner.trajectory.discard_before(first / sim.rate_hz - 1.0)
        dtheta, dvel = block.dtheta_rad, block.dvel_mps
        outer, inner = block.outer_deg, block.inner_deg
        if quantize:
            dtheta = q_theta.quantize(dtheta)[0] * DTHETA_LSB_RAD
            dvel = q_vel.quantize(dvel)[0] * DVEL_LSB_MPS
            outer = np.rint(outer / ENCODER_LSB_DEG) * ENCODER_LSB_DEG
            inner = np.rint(inner / ENCODER_LSB_DEG) * ENCODER_LSB_DEG
        yield ImuChunk(block.sample_counter, dtheta, dvel, outer, inner)


def decoded_arrays(chunks, rate_hz: float, dbc_version: str = "1.0") -> dict[str, np.ndarray]:
    """The keys of docs/decoded-format.md that nav reads, from ImuChunks (as `decode` writes them)."""
    chunks = list(chunks)
    cat = lambda name: np.concatenate([getattr(c, name) for c in chunks])  # noqa: E731
    counter = cat("sample_counter")
    return {"imu_rate_hz": np.float64(rate_hz), "imu_format": np.array("classic"),
            "imu_sample_counter": counter, "imu_time_s": (counter + 1.0) / rate_hz,
            "imu_dtheta_rad": cat("dtheta_rad"), "imu_dvel_mps": cat("dvel_mps"),
            "gimbal_outer_deg": cat("outer_deg"), "gimbal_inner_deg": cat("inner_deg"),
            "gap_start_counter": np.zeros(0, np.int64), "gap_length": np.zeros(0, np.int64),
            "gap_reason": np.zeros(0, dtype="<U7"), "dbc_version": np.array(dbc_version)}


def drop_samples(arrays: dict[str, np.ndarray], start: int, length: int, reason: str = "lost"):
    """A copy of decoded arrays with samples start .. start+length-1 missing (and in the gap table)."""
    keep = (arrays["imu_sample_counter"] < start) | (arrays["imu_sample_counter"] >= start + length)
    out = {k: (v[keep] if k.startswith(("imu_", "gimbal_")) and np.ndim(v) else v) for k, v in arrays.items()}
    out["gap_start_counter"] = np.array([start], np.int64)
    out["gap_length"] = np.array([length], np.int64)
    out["gap_reason"] = np.array([reason])
    return out

"""The one seam between the host and the emulator (the only host module importing ``firmware_sim``).

Two ways in, both used by orchestration only (``demo``, ``compare``, ``montecarlo``);
every other part of the host talks to the device through the DBC alone, so it works
unchanged against a real gimbal controller (see architecture.md):

* the bus path: :func:`running_emulator` runs ``rins-fw``'s node as a thread on its own
  python-can ``virtual`` bus object; the host opens another one on the same channel;
* the direct path (no bus): :func:`simulated_chunks` generates the IMU stream with the
  emulator's own physics (``firmware_sim.imu.ImuSimulator``, quantised to the classic CAN
  LSBs with ``firmware_sim.quantize``'s carry, encoder angles rounded to their LSB), chunk
  by chunk along a repeating sequence, as decode would deliver it; and statistical error
  files (:func:`load_error_distributions`, :func:`realise`) for Monte Carlo.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import can
import numpy as np

from firmware_sim.config import ConfigError, FirmwareConfig, StatisticalConfig, load_config, load_statistical_config
from firmware_sim.gimbal import MOTIONS, parse_motions
from firmware_sim.imu import ImuSimulator
from firmware_sim.node import FirmwareNode
from firmware_sim.quantize import IncrementQuantizer
from firmware_sim.sequences import BUILTIN_SEQUENCES
from firmware_sim.trajectory import GimbalTrajectory
from firmware_sim.vehicle import load_vehicle_config
from host_tools.contract.dbc import load_database
from host_tools.durations import format_duration
from host_tools.error_config import ErrorConfig, error_config_from_dict
from host_tools.exceptions import UsageError
from host_tools.nav.inputs import ImuChunk
from host_tools.sequences.motions import check_chain, format_sequence, parse_sequence

#: IMU rates of the direct path (the bus path's [imu] rate_hz is 100 to 1000 Hz).
DIRECT_RATE_HZ = (10, 1000)

_channel_numbers = itertools.count()


def unique_virtual_channel(prefix: str = "rins") -> str:
    """A virtual-bus channel name no other run in this process uses."""
    return f"{prefix}-{os.getpid()}-{next(_channel_numbers)}"


def load_emulator_config(path: str | Path | None, **imu_overrides) -> FirmwareConfig:
    """The emulator's TOML (docs/config.md), with optional ``[imu]`` overrides (e.g. rate_hz)."""
    try:
        config = load_config(path)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    if imu_overrides:
        try:
            config = dataclasses.replace(config, imu=dataclasses.replace(config.imu, **imu_overrides))
        except ConfigError as exc:
            raise UsageError(str(exc)) from None
    return config


def with_vehicle(config: FirmwareConfig, path: str | Path | None) -> FirmwareConfig:
    """``config`` with the ``[vehicle]`` table of the TOML at ``path`` (its other tables ignored);
    None keeps the config's own."""
    if path is None:
        return config
    try:
        return dataclasses.replace(config, vehicle=load_vehicle_config(path))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


@contextmanager
def running_emulator(
    channel: str, config: FirmwareConfig, *, fd: bool, seed: int, speed: float | None = None,
    truth_interval_s: float | None = None,
) -> Iterator[FirmwareNode]:
    """Run the emulator on the virtual bus ``channel`` for the duration of the ``with``.

    ``speed`` None runs as fast as the bus accepts (paced by the receivers' queues);
    ``truth_interval_s`` records the true trajectory (``node.truth``) at that spacing.
    """
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    node = FirmwareNode(bus, config, fd=fd, speed=speed, seed=seed, truth_interval_s=truth_interval_s)
    try:
        with node:
            yield node
    finally:
        bus.shutdown()


def sequence_period_s(config: FirmwareConfig, sequence_id: int, motion_codes=None) -> float:
    """Device time of one period of a sequence on the emulator ``config``: each motion as the
    emulator moves it (``GimbalTrajectory.rotate``: rate, finite acceleration), then its dwell.

    ``motion_codes`` for an uploaded sequence (SequenceId 0), else the built-in ``sequence_id``.
    """
    codes = motion_codes if motion_codes is not None else [m.code for m in BUILTIN_SEQUENCES[sequence_id].motions]
    trajectory = GimbalTrajectory()
    g = config.gimbal
    for code in codes:
        motion = MOTIONS[code]
        trajectory.rotate(motion.axis, motion.delta_rad, math.radians(g.rate_dps), math.radians(g.accel_dps2))
    return trajectory.end_time_s + len(codes) * g.dwell_s


def require_one_period(config: FirmwareConfig, label: str, sequence_id: int, motions, duration_s: float) -> None:
    """UsageError when ``duration_s`` (device time) is shorter than one period of the sequence:
    a run that never closes its sequence cannot be navigated and compared (checked before emulating)."""
    period_s = sequence_period_s(config, sequence_id, None if motions is None else [m.code for m in motions])
    if duration_s < period_s:
        g = config.gimbal
        raise UsageError(
            f"--duration {format_duration(duration_s)} is shorter than one period of {label} "
            f"({period_s:g} s of device time at {g.rate_dps:g} deg/s with {g.dwell_s:g} s dwells); "
            f"nothing was emulated")


# --- the direct path: the emulator's physics without a bus ----------------------------------

@functools.cache
def classic_lsbs() -> tuple[float, float, float]:
    """(dtheta rad, dvel m/s, encoder deg): one LSB of the classic CAN signals (the DBC)."""
    db = load_database()
    imu, gimbal = db.get_message_by_name("ImuClassicX"), db.get_message_by_name("ImuClassicGimbal")
    return (float(imu.get_signal_by_name("dTheta").scale), float(imu.get_signal_by_name("dVel").scale),
            float(gimbal.get_signal_by_name("OuterAngle").scale))


def host_error_config(config: FirmwareConfig) -> ErrorConfig:
    """The errors, site and gimbal of ``config`` as the host reads them (``error_config``)."""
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


def _blocks(runner: SequenceRunner, rate_hz: float, duration_s: float, chunk_samples: int):
    """(first sample, n) of consecutive blocks, with the trajectory covering each."""
    n_total = int(round(duration_s * rate_hz))
    for first in range(0, n_total, chunk_samples):
        n = min(chunk_samples, n_total - first)
        runner.cover((first + n + 1) / rate_hz + 1.0)
        yield first, n
        runner.trajectory.discard_before(first / rate_hz - 1.0)


def simulated_chunks(config: FirmwareConfig, sequence: str | None, duration_s: float, *,
                     seed: int = 0, chunk_samples: int = 1 << 17, quantize: bool = True,
                     runner: SequenceRunner | None = None, rate_hz: int | None = None) -> Iterator[ImuChunk]:
    """ImuChunks of samples 0 .. duration*rate - 1 along ``sequence`` (repeated; None: fixed at A).

    ``rate_hz`` overrides ``[imu] rate_hz`` (``DIRECT_RATE_HZ``); ``quantize`` False keeps
    the increments and angles unrounded.
    """
    sim = ImuSimulator(config, seed, rate_hz=rate_hz)
    runner = runner or SequenceRunner(config, sequence)
    dtheta_lsb, dvel_lsb, encoder_lsb = classic_lsbs()
    q_theta = IncrementQuantizer(dtheta_lsb, 21)
    q_vel = IncrementQuantizer(dvel_lsb, 21)
    for first, n in _blocks(runner, sim.rate_hz, duration_s, chunk_samples):
        block = sim.generate(runner.trajectory, first, n)
        dtheta, dvel = block.dtheta_rad, block.dvel_mps
        outer, inner = block.outer_deg, block.inner_deg
        if quantize:
            dtheta = q_theta.quantize(dtheta)[0] * dtheta_lsb
            dvel = q_vel.quantize(dvel)[0] * dvel_lsb
            outer = np.rint(outer / encoder_lsb) * encoder_lsb
            inner = np.rint(inner / encoder_lsb) * encoder_lsb
        yield ImuChunk(block.sample_counter, dtheta, dvel, outer, inner)


def encoder_angle_chunks(config: FirmwareConfig, sequence: str | None, duration_s: float, *,
                         chunk_samples: int = 1 << 17, rate_hz: int | None = None):
    """(sample_counter, outer_deg, inner_deg) blocks of the encoder angles alone, as
    :func:`simulated_chunks` reports them (latched at each sample's end, rounded to the LSB)."""
    rate = config.imu.rate_hz if rate_hz is None else rate_hz
    runner = SequenceRunner(config, sequence)
    encoder_lsb = classic_lsbs()[2]
    for first, n in _blocks(runner, rate, duration_s, chunk_samples):
        counter = np.arange(first, first + n, dtype=np.int64)
        outer, inner, *_ = runner.trajectory.kinematics((counter + 1.0) / rate, left_limit=True)
        yield (counter, np.rint(np.degrees(outer) / encoder_lsb) * encoder_lsb,
               np.rint(np.degrees(inner) / encoder_lsb) * encoder_lsb)


# --- statistical error files (Monte Carlo) ----------------------------------------------------

def load_error_distributions(path: str | os.PathLike) -> StatisticalConfig:
    """A TOML whose errors may be distributions (docs/config.md); UsageError (one line) if bad."""
    try:
        return load_statistical_config(path)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def imu_rate_hz(errors: StatisticalConfig, override: int | None) -> int:
    """The direct path's IMU rate: ``override``, else the file's ``[imu] rate_hz``."""
    rate = errors.nominal.imu.rate_hz if override is None else override
    if not DIRECT_RATE_HZ[0] <= rate <= DIRECT_RATE_HZ[1]:
        raise UsageError(f"--imu-rate {rate}: must be {DIRECT_RATE_HZ[0]} to {DIRECT_RATE_HZ[1]} Hz")
    return int(rate)


def realise(errors: StatisticalConfig, seed: int, rate_hz: int | None = None) -> tuple[FirmwareConfig, ErrorConfig]:
    """One realisation from ``seed`` (as ``rins-fw --config FILE --seed SEED`` draws it),
    for the emulator and as the host reads it."""
    config = errors.draw(seed)
    return config, host_error_config(config)


def nominal_gimbal_and_site(errors: StatisticalConfig) -> tuple[float, float, float]:
    """(gimbal rate deg/s, dwell s, latitude deg) of the file."""
    c = errors.nominal
    return c.gimbal.rate_dps, c.gimbal.dwell_s, c.site.latitude_deg


def is_builtin(text: str) -> bool:
    """A built-in sequence name of the emulator (OPT8, OPT16, FLIP_Z)."""
    return text.strip().upper() in {s.name for s in BUILTIN_SEQUENCES.values()}


def sequence_steps(text: str) -> str:
    """The steps of a built-in name, or of steps text checked feasible and closed (UsageError)."""
    for builtin in BUILTIN_SEQUENCES.values():
        if builtin.name == text.strip().upper():
            return " ".join(m.name for m in builtin.motions)
    motions = parse_sequence(text)
    check_chain(motions, closed=True)
    return format_sequence(motions)

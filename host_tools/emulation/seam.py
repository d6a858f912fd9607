"""The one seam between the host and the emulator: start ``rins-fw``'s node in-process.

Only orchestration commands (``demo``, ``compare``) use this module; every other part
of the host talks to the device through the DBC alone, so it works unchanged against a
real gimbal controller (see architecture.md). The emulator runs as a thread on its own
python-can ``virtual`` bus object; the host opens another one on the same channel.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import can

from firmware_sim.config import ConfigError, FirmwareConfig, load_config
from firmware_sim.gimbal import MOTIONS
from firmware_sim.node import FirmwareNode
from firmware_sim.sequences import BUILTIN_SEQUENCES
from firmware_sim.trajectory import GimbalTrajectory
from host_tools.durations import format_duration
from host_tools.exceptions import UsageError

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


@contextmanager
def running_emulator(
    channel: str, config: FirmwareConfig, *, fd: bool, seed: int, speed: float | None = None
) -> Iterator[FirmwareNode]:
    """Run the emulator on the virtual bus ``channel`` for the duration of the ``with``.

    ``speed`` None runs as fast as the bus accepts (paced by the receivers' queues).
    """
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    node = FirmwareNode(bus, config, fd=fd, speed=speed, seed=seed)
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

"""The one seam between the host and the emulator: start ``rins-fw``'s node in-process.

Only orchestration commands (``demo``, ``compare``) use this module; every other part
of the host talks to the device through the DBC alone, so it works unchanged against a
real gimbal controller (see architecture.md). The emulator runs as a thread on its own
python-can ``virtual`` bus object; the host opens another one on the same channel.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import can

from firmware_sim.config import ConfigError, FirmwareConfig, load_config
from firmware_sim.node import FirmwareNode
from firmware_sim.vehicle import load_vehicle_config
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

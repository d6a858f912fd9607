"""The real emulator as a thread, for the host's device tests (the fixtures ``emulator`` and
``bus_listener`` in ``tests/conftest.py`` use these).

``emulator(speed=..., **overrides)`` starts a ``firmware_sim.node.FirmwareNode`` on its
own python-can ``virtual`` bus object on a fresh channel and returns (channel, node);
the host under test opens another bus object on the same channel. Every node and bus
is stopped by the fixture's finalizer.

The device's watchdog times the host's silence on the wall clock as well as on its
simulation clock (docs/firmware.md, "Watchdog"), so the config's own timeout (1 s) holds
at any speed: it is only changed when a test gives ``heartbeat_timeout_s``.
"""

import dataclasses

import can

from firmware_sim.config import FirmwareConfig
from firmware_sim.node import FirmwareNode
from tests.helpers.channels import unique_channel


def start_emulator(speed: float | None = 10.0, *, fd: bool = False, heartbeat_timeout_s=None,
                   **gimbal) -> tuple[str, FirmwareNode, can.BusABC]:
    """A started ``FirmwareNode`` on its own virtual bus on a fresh channel: (channel, node, bus)."""
    channel = unique_channel("h3")
    bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(bus, emulator_config(heartbeat_timeout_s=heartbeat_timeout_s, **gimbal),
                        fd=fd, speed=speed, boot_time_s=0.1)
    node.start()
    return channel, node, bus


def emulator_config(*, heartbeat_timeout_s=None, **gimbal) -> FirmwareConfig:
    cfg = FirmwareConfig()
    timeout = heartbeat_timeout_s or cfg.watchdog.heartbeat_timeout_s
    return dataclasses.replace(
        cfg, watchdog=dataclasses.replace(cfg.watchdog, heartbeat_timeout_s=timeout),
        gimbal=dataclasses.replace(cfg.gimbal, **gimbal),
    )


def drain(reader: can.BufferedReader) -> list[can.Message]:
    frames = []
    while (msg := reader.get_message(timeout=0.0)) is not None:
        frames.append(msg)
    return frames

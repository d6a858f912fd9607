"""Shared pytest fixtures."""

from pathlib import Path

import can
import pytest

from tests.helpers.emulator import start_emulator
from tests.helpers.processes import processes, remote_url  # noqa: F401 - fixtures for the two-process tests

REPO_ROOT = Path(__file__).resolve().parent.parent
DBC_PATH = REPO_ROOT / "dbc" / "rins_gimbal.dbc"


def pytest_collection_modifyitems(items):
    """Under pytest-xdist (``-n 2 --dist loadgroup``, what ``make test`` runs) the tests of one file
    go to one worker, so that a module's fixture is built once, and the real-SocketCAN tests of both
    vcan files to one worker, so that the loopback job (the VM) runs once. Those go first, then the
    end-to-end ones: the longest groups start first instead of running alone at the end. A test
    that loads both cores on purpose (``loaded_cores``) goes last, so that it does not starve the
    VM's guest (the VM job's time depends on what runs beside it)."""
    for item in items:
        group = "vcan" if item.get_closest_marker("vcan") else item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=lambda item: ("loaded_cores" in getattr(item, "fixturenames", ()),
                                 not item.get_closest_marker("vcan"), not item.nodeid.startswith("tests/e2e/")))


@pytest.fixture(scope="session")
def dbc_path() -> Path:
    return DBC_PATH


@pytest.fixture
def emulator():
    """``start(speed=..., fd=..., **gimbal) -> (channel, node)``: the real emulator as a thread on
    its own virtual channel; every node and bus is stopped by the finalizer."""
    started = []

    def start(speed: float | None = 10.0, *, fd: bool = False, heartbeat_timeout_s=None, **gimbal):
        channel, node, bus = start_emulator(speed, fd=fd, heartbeat_timeout_s=heartbeat_timeout_s, **gimbal)
        started.append((node, bus))
        return channel, node

    yield start
    for node, bus in started:
        node.stop()
        bus.shutdown()


@pytest.fixture
def bus_listener():
    """``listen(channel)``: a can.BufferedReader on another virtual bus object of ``channel``."""
    opened = []

    def listen(channel):
        bus = can.Bus(interface="virtual", channel=channel)
        reader = can.BufferedReader()
        notifier = can.Notifier(bus, [reader], timeout=0.05)
        opened.append((notifier, bus))
        return reader

    yield listen
    for notifier, bus in opened:
        notifier.stop()
        bus.shutdown()

"""The device session (host_tools/device/session.py) against the real emulator on a virtual bus:
prepare from FAULT and from RUNNING, HOME on a wrong start attitude, watch to a duration, a
fault and a stall, STOP then IDLE; and one observer per link shared with TrafficStats."""

import threading

import can
import pytest

from host_tools.contract.dbc import load_database
from host_tools.device.link import DeviceLink
from host_tools.device.session import DeviceSession
from host_tools.exceptions import CommandError
from host_tools.traffic.inspect import TrafficStats

FAST = {"rate_dps": 90.0, "dwell_s": 0.2}


@pytest.fixture
def connect():
    """``connect(channel, attach=True, **session_kwargs) -> DeviceSession`` on a link (attached
    unless asked not to); all closed after."""
    opened = []

    def make(channel, attach=True, **kwargs):
        bus = can.Bus(interface="virtual", channel=channel)
        link = DeviceLink(bus, load_database(), ack_timeout_s=2.0)
        if attach:
            link.attach()
        opened.append((link, bus))
        return DeviceSession(link, timeout_s=5.0, **kwargs)

    yield make
    for link, bus in opened:
        link.close()
        bus.shutdown()


def _next_host_clears_the_fault(first, node, connect, channel):
    """The faulted host goes away; the next one finds the device in FAULT and clears it."""
    first.link.close()
    node.controller.heartbeat_timeout_s = 1e6          # the second session's heartbeat keeps it now
    second = connect(channel)
    second.prepare()
    assert second.notes == ["the device was in FAULT at the start: sent CLEAR_FAULT"]
    assert node.state == "IDLE"
    return second


def test_a_run_prepares_starts_watches_the_duration_and_stops_idle(emulator, connect):
    channel, node = emulator(speed=10.0, **FAST)
    said = []
    session = connect(channel, say=said.append)
    session.prepare()
    session.start(3)                                   # FLIP_Z
    assert session.started and session.start_device_s is not None
    assert session.watch(duration_s=3.0) is False
    session.end()
    assert session.end_device_s - session.start_device_s >= 3.0
    session.stop()
    assert session.link.timeline.state == "IDLE" and node.state == "IDLE"
    assert (session.faults, session.notes) == ([], [])
    assert said[0].startswith("device: firmware ")
    assert [m.motion for m in session.link.timeline.motions()][:2] == ["Az+", "Dz-"]


def test_prepare_clears_a_fault_and_start_homes_from_a_wrong_attitude(emulator, connect):
    channel, node = emulator(speed=10.0, heartbeat_timeout_s=0.05, **FAST)
    first = connect(channel)
    first.prepare()
    first.start(3)
    assert first.watch(duration_s=20.0) is True        # 10 Hz heartbeats cannot feed a 0.05 s watchdog
    assert first.faults == ["FaultWatchdog"] and node.state == "FAULT"
    first.link.wait_for(lambda: str(first.link.timeline.last_status["Phase"]) == "HOLD", 5.0,
                        "the motion in progress to end")   # CLEAR_FAULT is refused while rotating
    second = _next_host_clears_the_fault(first, node, connect, channel)
    if str(second.link.timeline.last_status["Attitude"]) == "A":
        second.link.host_command("START_SEQUENCE", 3)   # one motion to D, then STOP there
        second.link.wait_state(("RUNNING",), 5.0)
        second.stop()
    assert str(second.link.timeline.last_status["Attitude"]) != "A"
    second.start(3)                                    # FLIP_Z starts at A: refused, HOME, START
    assert second.notes[-1] == "START_SEQUENCE refused at this attitude: sent HOME and started again"
    assert second.started
    second.end()
    second.stop()
    assert node.state == "IDLE"


def test_prepare_waits_for_the_motion_a_fault_finishes_before_it_clears_the_fault(emulator, connect):
    """A host that comes to a device whose last host just died finds it in FAULT and still
    rotating (a fault finishes the motion in progress); CLEAR_FAULT is taken only holding, so
    prepare waits for the motion to end (before: the device rejected CLEAR_FAULT: WRONG_STATE)."""
    channel, node = emulator(speed=10.0, heartbeat_timeout_s=0.05, rate_dps=5.0, dwell_s=0.2)  # 3.6 s a motion
    first = connect(channel)
    first.prepare()
    first.start(3)
    assert first.watch(duration_s=20.0) is True
    assert str(first.link.timeline.last_status["Phase"]) == "ROTATING"
    _next_host_clears_the_fault(first, node, connect, channel)


def test_prepare_stops_a_running_device(emulator, connect):
    channel, node = emulator(speed=10.0, **FAST)
    first = connect(channel)
    first.prepare()
    first.start(1)
    first.link.stop_heartbeat()
    first.link.close()                                 # leaves it RUNNING (no watchdog in time)
    node.controller.heartbeat_timeout_s = 1e6
    second = connect(channel)
    second.prepare()
    assert second.notes == ["the device was RUNNING at the start: sent STOP"]
    assert node.state == "IDLE"


def test_watch_ends_on_the_event_and_reports_progress(emulator, connect):
    channel, _ = emulator(speed=10.0, **FAST)
    session = connect(channel)
    session.prepare()
    done, seen = threading.Event(), []

    def progress(device_s):
        seen.append(device_s)
        if device_s > 1.0:
            done.set()

    assert session.watch(until=done, progress=progress) is False
    assert seen == sorted(seen) and seen[-1] > 1.0


def test_watch_fails_on_a_stalled_device(emulator, connect):
    channel, node = emulator(speed=10.0, **FAST)
    session = connect(channel)
    session.prepare()
    session.timeout_s = 0.5
    node.stop()
    with pytest.raises(CommandError, match="no new IMU sample from the device for 0.5 s"):
        session.watch(duration_s=60.0)


def test_traffic_stats_uses_the_links_observer(emulator, connect):
    """One observer per link: the report's clock and timeline are the link's, each
    DeviceStatus frame went into the timeline once."""
    channel, _ = emulator(speed=10.0, **FAST)
    session = connect(channel, attach=False)
    link = session.link
    stats = TrafficStats(link.db, observer=link.observer)
    link.taps.append(stats)
    link.attach()                                      # both see every frame from the first
    session.prepare()
    session.watch(duration_s=1.0)
    link.close()
    report = stats.report()
    assert report.observer is link.observer
    assert link.timeline.status_frames == report.by_name("DeviceStatus").frames > 5

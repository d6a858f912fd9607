"""host_tools.device.link: acks matched by id and counter, CRC-checked; rejections; timeouts;
retries when the bus refuses a send; heartbeat pacing; upload against the emulator."""

import threading
import time

import can
import pytest

from host_tools.contract.dbc import load_database
from host_tools.contract.e2e import crc_ok, seal
from host_tools.device.link import CommandRejected, DeviceLink
from host_tools.exceptions import CommandError
from tests.helpers.channels import unique_channel


@pytest.fixture
def peer():
    """``peer(channel, answer)``: a thread on the virtual channel that calls ``answer(msg)``
    for every frame it receives and sends back what it returns (a list of frames)."""
    started = []

    def start(channel, answer):
        bus = can.Bus(interface="virtual", channel=channel)
        stop = threading.Event()

        def loop():
            while not stop.is_set():
                msg = bus.recv(timeout=0.02)
                if msg is not None:
                    for reply in answer(msg):
                        bus.send(reply)

        thread = threading.Thread(target=loop, daemon=True)
        thread.start()
        started.append((stop, thread, bus))

    yield start
    for stop, thread, bus in started:
        stop.set()
        thread.join(timeout=2.0)
        bus.shutdown()


@pytest.fixture
def link_on():
    """``link_on(channel, **kw)``: an attached DeviceLink on a new virtual bus object."""
    opened = []

    def make(channel, **kw):
        bus = can.Bus(interface="virtual", channel=channel)
        link = DeviceLink(bus, load_database(), **kw).attach()
        opened.append((link, bus))
        return link

    yield make
    for link, bus in opened:
        link.close()
        bus.shutdown()


def _ack(db, msg, *, result=0, reason=0, step=255, counter_offset=0, corrupt=False, command_code=None):
    ack = db.get_message_by_name("CommandAck")
    code = (msg.data[2] if msg.arbitration_id == 0x80 else 0) if command_code is None else command_code
    data = bytearray(ack.encode({"Crc": 0, "Counter": 0, "Result": result, "AckedId": msg.arbitration_id,
                                 "AckedCounter": ((msg.data[1] & 0x0F) + counter_offset) % 16,
                                 "RejectReason": reason, "RejectStep": step, "CommandCode": code}))
    data = bytearray(seal(ack.frame_id, data))
    if corrupt:
        data[4] ^= 0x01
    return can.Message(arbitration_id=ack.frame_id, data=data, is_extended_id=False)


def test_command_waits_for_the_ack_with_its_own_id_and_counter(peer, link_on):
    db = load_database()
    channel = unique_channel("h3")
    home = 3   # CommandCode HOME (byte 2): first a corrupt ack and one for another counter, then the right one
    peer(channel, lambda m: [_ack(db, m, corrupt=True), _ack(db, m, counter_offset=1), _ack(db, m)]
         if m.arbitration_id == 0x80 and m.data[2] == home else [_ack(db, m)])
    link = link_on(channel, ack_timeout_s=1.0)
    ack = link.host_command("HOME")     # counter 0 went to the counter-sync frame (REQUEST_IDENTITY)
    assert ack.accepted and ack.acked_counter == 1 and ack.command_code == "HOME"
    assert link.host_command("HOME").acked_counter == 2


def test_an_ack_with_the_same_id_and_counter_for_another_command_is_not_its_ack(peer, link_on):
    """A new host session starts its counters again, so a late answer to a previous session's
    frame can carry the id and counter of this one: in the loaded stress test a previous
    host's START_SEQUENCE rejected FAULT_ACTIVE came back as "the device rejected
    CLEAR_FAULT: FAULT_ACTIVE" (which the firmware never answers to CLEAR_FAULT)."""
    db = load_database()
    channel = unique_channel("h3")
    clear_fault, start, fault_active = 4, 1, 14
    peer(channel, lambda m: [_ack(db, m, result=1, reason=fault_active, command_code=start), _ack(db, m)]
         if m.arbitration_id == 0x80 and m.data[2] == clear_fault else [_ack(db, m)])
    link = link_on(channel, ack_timeout_s=1.0)
    ack = link.host_command("CLEAR_FAULT")
    assert ack.accepted and ack.command_code == "CLEAR_FAULT"


def test_no_matching_ack_is_an_error_naming_the_command_and_counter(peer, link_on):
    db = load_database()
    channel = unique_channel("h3")
    peer(channel, lambda m: [_ack(db, m, counter_offset=3), _ack(db, m, corrupt=True)])
    link = link_on(channel, ack_timeout_s=0.3)
    with pytest.raises(CommandError, match=r"no CommandAck for STOP \(counter 1\) within 0.3 s"):
        link.host_command("STOP")


def test_a_rejection_names_the_reason_and_step(peer, link_on):
    db = load_database()
    channel = unique_channel("h3")
    peer(channel, lambda m: [_ack(db, m, result=1, reason=4, step=2)] if m.arbitration_id == 0x83 else [_ack(db, m)])
    link = link_on(channel)
    with pytest.raises(CommandRejected, match="rejected SeqUploadCommit: NOT_CHAINED at step 2"):
        link.upload([0, 12], "A")


def test_a_send_the_bus_refuses_is_retried_then_succeeds(link_on):
    """A virtual receiver whose queue is full makes send() raise CanOperationError (python-can,
    after its 0.1-s wait for room); the queue is drained as the bus refuses, so one of the
    bounded retries gets through. (Drained on a 0.12-s timer instead, a send that started 20 ms
    late found the room within its own wait, and no retry was counted: seen once in a
    clean-clone CI run, beside the SocketCAN test's VM.)"""
    channel = unique_channel("h3")
    link = link_on(channel)
    stuck = can.Bus(interface="virtual", channel=channel, rx_queue_size=1)
    bus_send = link.bus.send

    def send_drained_once_refused(msg, timeout=None):
        try:
            return bus_send(msg, timeout)
        except can.CanOperationError:
            drain_bus(stuck)
            raise

    try:
        link.send("HostHeartbeat", {})                    # fills the stuck receiver's queue
        link.bus.send = send_drained_once_refused
        link.send("HostHeartbeat", {})
        assert link.send_retries >= 1
        got = stuck.recv(timeout=1.0)
        assert got is not None and crc_ok(got.arbitration_id, got.data) and got.data[1] & 0x0F == 1
    finally:
        stuck.shutdown()


def drain_bus(bus):
    while bus.recv(timeout=0.0) is not None:
        pass


def test_a_send_refused_every_time_is_a_clear_error_after_the_bounded_attempts(link_on):
    channel = unique_channel("h3")
    link = link_on(channel, send_attempts=3)
    stuck = can.Bus(interface="virtual", channel=channel, rx_queue_size=1)
    try:
        link.send("HostHeartbeat", {})
        with pytest.raises(CommandError, match="the bus refused HostHeartbeat 3 times"):
            link.send("HostHeartbeat", {})
        assert link.send_retries == 2
        # the refused frame did not use up a counter value: the next frame that gets out is counter 1
        drain_bus(stuck)
        link.send("HostHeartbeat", {})
        assert stuck.recv(timeout=1.0).data[1] & 0x0F == 1
    finally:
        stuck.shutdown()


def test_heartbeat_is_sent_at_10_hz_with_counter_and_crc(link_on):
    channel = unique_channel("h3")
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        link = link_on(channel)
        link.start_heartbeat()
        time.sleep(1.05)
        link.stop_heartbeat()
        frames = []
        while (m := listener.recv(timeout=0.0)) is not None:
            frames.append(m)
    finally:
        listener.shutdown()
    assert 6 <= len(frames) <= 13                       # 10 Hz, with room for a loaded machine
    assert all(m.arbitration_id == 0x84 and crc_ok(0x84, m.data) for m in frames)
    assert [m.data[1] & 0x0F for m in frames] == [i % 16 for i in range(len(frames))]
    periods = [b.timestamp - a.timestamp for a, b in zip(frames, frames[1:])]
    assert 0.08 < sum(periods) / len(periods) < 0.15


def test_a_receiving_thread_stuck_in_a_tap_never_holds_up_the_heartbeat(link_on):
    """Issue 12: on a loaded machine the heartbeat thread waited more than a second for the tap
    lock that the receiving thread (a backlog of frames for the log) kept taking back, and the
    device faulted a host that was alive. Here a tap holds the receiving thread for 1.5 s: the
    heartbeat goes on at 10 Hz all the same (before the fix: not one heartbeat in that time)."""
    channel = unique_channel("h4")
    device = can.Bus(interface="virtual", channel=channel)
    stalled, release = threading.Event(), threading.Event()

    def stalling_tap(msg):
        if msg.arbitration_id == 0x100 and not release.is_set():
            stalled.set()
            release.wait(5.0)

    try:
        link = link_on(channel, taps=[stalling_tap])
        link.start_heartbeat()
        device.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
        assert stalled.wait(2.0)
        stall_start = time.time()
        time.sleep(1.5)
        stall_end = time.time()
        release.set()
        link.stop_heartbeat()
        beats = [m.timestamp for m in iter(lambda: device.recv(timeout=0.0), None) if m.arbitration_id == 0x84]
    finally:
        release.set()
        device.shutdown()
    during = [stall_start] + [t for t in beats if stall_start < t < stall_end] + [stall_end]
    gaps = [b - a for a, b in zip(during, during[1:])]
    assert max(gaps) < 0.5, gaps           # the device's watchdog (1 s) never sees this host silent


def test_sent_frames_reach_the_taps_in_order_before_the_next_frame_received_and_at_close(link_on):
    channel = unique_channel("h4")
    device = can.Bus(interface="virtual", channel=channel)
    tapped = []
    try:
        link = link_on(channel, taps=[tapped.append])
        for _ in range(3):
            link.send("HostHeartbeat", {})
        device.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
        link.wait_for(lambda: len(tapped) >= 4, 2.0, "the received frame in the taps")
        link.send("HostHeartbeat", {})
        link.close()                      # the frame sent since the last one received
    finally:
        device.shutdown()
    assert [(m.arbitration_id, m.data[1] & 0x0F if m.arbitration_id == 0x84 else None) for m in tapped] == [
        (0x84, 0), (0x84, 1), (0x84, 2), (0x100, None), (0x84, 3)]


def test_against_the_emulator_identity_state_upload_and_a_device_side_rejection(emulator, link_on):
    channel, node = emulator(speed=10.0)
    link = link_on(channel)
    identity = link.wait_identity(3.0)
    link.check_identity(identity)
    assert identity.dbc_version == (1, 0)
    assert str(link.wait_state(("IDLE",), 3.0)["State"]) == "IDLE"
    link.upload([0, 14, 8, 6], "A")                       # Az+ Dx+ Cz+ Bx+
    with pytest.raises(CommandRejected, match="NOT_CHAINED|NOT_CLOSED"):
        link.upload([0, 2], "A")                          # Az+ Ax+: Ax+ does not start at D
    assert node.state == "IDLE"


def test_a_second_host_session_gets_in_step_with_the_device_counters(emulator, link_on):
    """The device drops the first frame whose counter is out of step (a new session starts at
    0 again); the link's counter-sync frames absorb that, so no command of session 2 is lost."""
    channel, node = emulator(speed=10.0)
    for session in range(2):
        link = link_on(channel, ack_timeout_s=1.0)
        link.wait_state(("IDLE",), 3.0)
        assert link.set_rate(45.0).accepted
        link.upload([0, 14, 8, 6], "A")
        link.close()
    assert node.stats.rx_counter_errors >= 4      # session 2's sync frames, one per message

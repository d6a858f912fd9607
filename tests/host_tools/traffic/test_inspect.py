"""host_tools.traffic.inspect (TrafficStats) and the inspect command on logs and live."""

import re

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host_tools.canbus.frames import FrameBlock
from host_tools.canbus.logs import LogRecorder, read_log
from host_tools.cli import main
from host_tools.contract.dbc import load_database
from host_tools.traffic.decode.decoder import decode_log
from host_tools.traffic.inspect import TrafficStats, format_report
from tests.helpers.e2e_witness import e2e_figures
from tests.helpers.synth_frames import encoded_frame, imu_stream


def _status_frames(n, period_s=0.1, t0=0.0):
    return [encoded_frame("DeviceStatus", {"State": "IDLE", "Phase": "HOLD", "Motion": "NONE"}, k % 16,
                          timestamp=t0 + k * period_s) for k in range(n)]


def _corrupt(msg):
    msg.data[5] ^= 0x10
    return msg


def test_counts_lost_corrupt_wrong_length_and_unknown_ids():
    frames = _status_frames(40)
    del frames[30]                        # one lost
    del frames[10:13]                     # three lost in a row: one gap
    _corrupt(frames[20])
    short = can.Message(arbitration_id=0x100, data=bytes(5), is_extended_id=False, timestamp=frames[25].timestamp)
    frames[25] = short                    # wrong length: corrupt, missing from the intact stream
    frames.insert(5, can.Message(arbitration_id=0x7FF, data=b"\x01", is_extended_id=False, timestamp=0.51))
    frames.insert(6, can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=True, timestamp=0.52))
    stats = TrafficStats(load_database(), chunk_frames=7)
    for msg in frames:
        stats(msg)
    report = stats.report()
    status = report.by_name("DeviceStatus")
    # the counter rule (contract.e2e.CounterCheck): a corrupt frame keeps no slot, so the two
    # corrupt frames are lost from the intact stream too: 1 + 3 + 2 lost in 4 gaps
    assert (status.frames, status.corrupt, status.lost, status.gaps, status.counter_errors) == (36, 2, 6, 4, 4)
    assert report.unknown == {0x7FF: 1, 0x100: 1}
    assert "0x7FF (1 frames)" in report.format_unknown()
    assert status.rate_hz == pytest.approx(35 / 3.9)


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_lost_and_corrupt_counts_are_exact_and_do_not_depend_on_the_chunk_size(data):
    n = 300
    fate = data.draw(st.lists(st.sampled_from("kkkkkkkkdc"), min_size=n, max_size=n))
    fate[0] = "k"
    frames = [m for m in imu_stream(n, "classic", sync_every=1000) if m.arbitration_id == 0x10]
    kept = []
    for msg, f in zip(frames, fate):
        if f == "c":
            kept.append(_corrupt(msg))
        elif f == "k":
            kept.append(msg)
    chunk = data.draw(st.integers(1, 64))
    figures = []
    for size in (chunk, 10_000):
        stats = TrafficStats(load_database(), chunk_frames=size)
        for msg in kept:
            stats(msg)
        x = stats.report().by_name("ImuClassicX")
        figures.append((x.frames, x.corrupt, x.lost, x.gaps, x.counter_errors, x.jitter_std_s, x.jitter_p99_s))
    assert figures[0][:5] == figures[1][:5]
    assert figures[0][5:] == pytest.approx(figures[1][5:], rel=1e-9, abs=1e-12)
    frames_, corrupt, lost, gaps, _, _, _ = figures[0]
    seen = "".join(fate)[: "".join(fate).rindex("k") + 1]   # drops after the last intact frame cannot be seen
    assert corrupt == fate.count("c")
    assert lost == seen.count("d") + seen.count("c")   # a corrupt frame keeps no slot (CounterCheck)
    runs = len([r for r in seen.split("k") if r])
    assert gaps <= runs


def test_jitter_std_and_p99_match_numpy_on_the_periods():
    rng = np.random.default_rng(1)
    t = np.cumsum(0.005 + rng.normal(0, 2e-4, 2000))
    frames = [encoded_frame("GimbalStatus", {}, k % 16, timestamp=float(ts)) for k, ts in enumerate(t)]
    stats = TrafficStats(load_database(), chunk_frames=333)
    for msg in frames:
        stats(msg)
    g = stats.report().by_name("GimbalStatus")
    periods = np.diff(t)
    assert g.jitter_std_s == pytest.approx(np.std(periods), rel=1e-6)
    p99 = np.percentile(np.abs(periods - periods.mean()), 99)
    assert abs(g.jitter_p99_s - p99) < 0.0025 * periods.max()   # the histogram bins are 0.23 % wide


def test_report_says_when_the_device_clock_runs_faster_than_wall_time():
    db = load_database()
    fast, real = TrafficStats(db), TrafficStats(db)
    for msg in imu_stream(400, "fd", rate_hz=200, sync_every=20):
        real(msg)
    for msg in imu_stream(400, "fd", rate_hz=200, sync_every=20):
        msg.timestamp /= 8.0                       # eight times faster than real time
        fast(msg)
    assert real.report().speed_note() is None
    note = fast.report().speed_note()
    assert note is not None and "8.00x" in note and "wall-clock" in note


def test_inspect_command_on_a_log_prints_every_message_and_the_timeline(tmp_path, capsys):
    path = tmp_path / "bench.log"
    with LogRecorder(path) as rec:
        for msg in imu_stream(100, "classic", sync_every=20, t0=1.0):
            rec.on_message_received(msg)
        for msg in _status_frames(5, t0=1.0):
            rec.on_message_received(msg)
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    for name in ("ImuClassicX", "ImuClassicGimbal", "ImuSync", "DeviceStatus"):
        assert name in out
    assert "IDLE" in out and "unknown IDs: none" in out


def test_inspect_command_on_a_cut_log_reports_what_it_read_and_exits_1(tmp_path, capsys):
    path = tmp_path / "cut.log"
    with LogRecorder(path) as rec:
        for msg in _status_frames(20):
            rec.on_message_received(msg)
    text = path.read_bytes()
    path.write_bytes(text[: len(text) - 7])      # the last line cut short, as by a killed recorder
    assert main(["inspect", str(path)]) == 1
    captured = capsys.readouterr()
    assert "DeviceStatus" in captured.out
    assert "stopped at frame 19" in captured.err and len(captured.err.strip().splitlines()) == 1


def test_inspect_refuses_both_a_log_and_a_bus(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "x.asc"), "--interface", "virtual", "--channel", "x"]) == 2
    assert "not both" in capsys.readouterr().err


def test_inspect_live_on_the_virtual_bus_with_the_emulator(request, capsys):
    from firmware_sim.node import FirmwareNode
    from tests.helpers.channels import unique_channel
    from tests.helpers.emulator import emulator_config

    channel = unique_channel("h3")
    bus = can.Bus(interface="virtual", channel=channel)
    node = FirmwareNode(bus, emulator_config(), speed=4.0, boot_time_s=0.1)
    request.addfinalizer(bus.shutdown)
    with node:
        assert main(["inspect", "--interface", "virtual", "--channel", channel, "--duration", "1.0"]) == 0
    out = capsys.readouterr().out
    assert "live on virtual" in out
    assert "ImuClassicX" in out and "DeviceStatus" in out and "IDLE" in out
    ratio = float(re.search(r"wall time \(([\d.]+)x\)", out).group(1))   # the 4x speed is stated
    assert 2.5 < ratio < 4.5


def test_bus_load_counts_worst_case_frames_over_the_span():
    """800 classic 8-byte IMU frames/s + 10 ImuSync/s; a worst-case stuffed 8-byte frame with
    an 11-bit ID is 135 bits (Davis et al. 2007): 809 x 135 bit/s of 500 kbit/s."""
    stats = TrafficStats(load_database(), bitrate=500_000)
    for msg in imu_stream(2001, "classic", rate_hz=200, sync_every=20):
        stats(msg)
    report = stats.report()
    frames = report.frames
    assert report.measured_load() == pytest.approx(frames * 135 / 500_000 / report.span_s)
    assert report.measured_load() == pytest.approx(809 * 135 / 500_000, rel=0.01)
    text = "\n".join(report.format_load())
    assert "DBC budget" in text and "per second of device time" not in text


@settings(max_examples=200, deadline=None)
@given(data=st.data(), name=st.sampled_from(["DeviceStatus", "ImuClassicX", "ImuFd"]))
def test_lost_and_gaps_give_back_the_frames_that_came_late(data, name):
    """Frames dropped, corrupt, repeated, delivered a few frames late and re-sent from far back:
    corrupt, cnt_err, lost and gaps are those of the rule written frame by frame
    (tests/helpers/e2e_witness.py), at any chunking; a delivery only reordered loses nothing."""
    db = load_database()
    message = db.get_message_by_name(name)
    sent = [m for m in imu_stream(160, "fd" if name == "ImuFd" else "classic", sync_every=1000)
            if m.arbitration_id == message.frame_id] if name != "DeviceStatus" else _status_frames(160)
    received = []
    fates = data.draw(st.sampled_from(["kkkkkkkdcrlb", "k" * 30 + "dlb"]), label="fates")   # (long runs in turn)
    for i, msg in enumerate(sent):
        fate = data.draw(st.sampled_from(fates), label=f"fate {i}")
        if fate == "c":
            received.append(_corrupt(msg))
        elif fate == "r":
            received += [msg, msg]
        elif fate == "l":      # after the next 1-5 frames
            received.insert(len(received) + data.draw(st.integers(1, 5)), msg)
        elif fate == "b":      # and an old one again, from 1 to 100 frames back
            received += [msg, sent[max(0, i - data.draw(st.integers(1, 100)))]]
        elif fate == "k":
            received.append(msg)
    expected = e2e_figures(message, received)
    for chunk in (data.draw(st.integers(1, 40)), 10_000):
        stats = TrafficStats(db, chunk_frames=chunk)
        for msg in received:
            stats(msg)
        row = stats.report().by_name(name)
        assert {"corrupt": row.corrupt, "cnt_err": row.counter_errors, "lost": row.lost, "gaps": row.gaps} == expected


def test_a_hole_left_behind_stays_lost_after_a_run_round_the_counter():
    """DeviceStatus's 4-bit Counter: frame 3 lost, then more than 16 frames in sequence, so the
    newest comes round to just past 3 again; frame 3 re-sent then is stale, not the lost one
    come late (the run skipped at once must forget the hole as each frame in turn would)."""
    frames = _status_frames(40)
    frames = frames[:3] + frames[4:37] + [frames[3]] + frames[37:]
    expected = e2e_figures(load_database().get_message_by_name("DeviceStatus"), frames)
    for chunk in (1, 7, 10_000):
        stats = TrafficStats(load_database(), chunk_frames=chunk)
        for msg in frames:
            stats(msg)
        row = stats.report().by_name("DeviceStatus")
        assert (row.lost, row.gaps, row.late) == (expected["lost"], expected["gaps"], 0) == (1, 1, 0)


def test_a_reordered_delivery_loses_nothing_but_breaks_the_counter():
    """ImuFd 4-8 delivered after 9-11, as a starved 2-vCPU guest did (docs/vcan.md)."""
    frames = list(imu_stream(20, "fd", sync_every=1000))
    frames = frames[:4] + frames[9:12] + frames[4:9] + frames[12:]
    stats = TrafficStats(load_database(), chunk_frames=5)
    for msg in frames:
        stats(msg)
    report = stats.report()
    row = report.by_name("ImuFd")
    assert (row.counter_errors, row.lost, row.gaps, row.late) == (3, 0, 0, 5)   # 9 after 3, 4 after 11, 12 after 8
    assert ("note: 5 frames arrived after later frames of their message (ImuFd 5): delivered out of order, "
            "not lost (counter errors by the E2E rule all the same)") in report.notes()


def test_decode_and_inspect_count_the_same_counter_errors_on_the_same_log(tmp_path):
    """One counter rule (contract.e2e.CounterCheck) for both reports: corrupt, lost and
    repeated frames give the same counter errors per message in decode and inspect."""
    rng = np.random.default_rng(5)
    frames = []
    for msg in imu_stream(600, "classic", sync_every=20):
        r = rng.random()
        if r < 0.03:
            continue                                   # lost
        if r < 0.06:
            _corrupt(msg)
        frames.append(msg)
        if r > 0.98:
            frames.append(can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                      data=bytes(msg.data), is_extended_id=False))   # repeated
    log = tmp_path / "damaged.asc"
    with can.Logger(str(log)) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    db = load_database()
    summary = decode_log(log, tmp_path / "damaged.npz", db)
    stats = TrafficStats(db, chunk_frames=97)
    for msg in read_log(log):
        stats(msg)
    report = stats.report()
    compared = 0
    for name, counts in summary.integrity.items():
        if counts.frames:
            m = report.by_name(name)
            assert (m.counter_errors, m.corrupt) == (counts.counter_errors, counts.crc_errors + counts.length_errors), name
            compared += counts.counter_errors
    assert compared > 20


def _figures(report):
    """Everything a report holds, the printed text included."""
    rows = [(m.name, m.frames, m.bus_time_s, m.corrupt, m.wrong_length, m.out_of_table, m.backward_steps,
             m.counter_errors, m.lost, m.gaps, m.first_s, m.last_s, m.rate_hz, m.jitter_std_s, m.jitter_p99_s)
            for m in report.messages]
    clock = report.observer.clock
    return (rows, list(report.unknown.items()), report.error_frames, report.remote_frames, report.frames,
            report.first_s, report.last_s, report.bus_time_s, report.span_s, clock.reboots, clock.speed_ratio(),
            format_report(report, "log"))


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_blocks_give_exactly_the_report_of_the_frames_fed_one_by_one(data):
    """add_block (a log's arrays) against the can.Message path, on a random stream: IMU
    frames lost, corrupt, cut short, repeated; status; unknown, extended, error and remote
    frames; the clock stepping back; a reboot. Same chunk size: every figure identical."""
    fmt = data.draw(st.sampled_from(["classic", "fd"]))
    n = data.draw(st.integers(20, 300))
    frames = list(imu_stream(n, fmt, sync_every=20, first=data.draw(st.sampled_from([0, 4000, 70_000]))))
    frames += _status_frames(n // 20, t0=0.01)
    if data.draw(st.booleans()):   # a reboot: the device counts from 0 again
        frames += [msg for msg in imu_stream(40, fmt, sync_every=20, t0=frames[-1].timestamp + 1.0)]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    stream = []
    for msg in sorted(frames, key=lambda m: m.timestamp):
        r = rng.random()
        if r < 0.04:
            continue
        if r < 0.07:
            msg.data[rng.integers(len(msg.data))] ^= 1 << int(rng.integers(8))
        elif r < 0.08:
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, data=bytes(msg.data[:-1]),
                              is_extended_id=False, is_fd=msg.is_fd)
        elif r < 0.09:
            stream.append(msg)
        elif r < 0.10:
            stream.append(can.Message(timestamp=msg.timestamp, arbitration_id=int(rng.choice([0x10, 0x7FF, 0x123])),
                                      data=bytes(rng.integers(0, 256, int(rng.integers(0, 9))).tolist()),
                                      is_extended_id=bool(rng.random() < 0.5)))
        elif r < 0.11:
            stream.append(can.Message(timestamp=msg.timestamp, is_error_frame=True))
        elif r < 0.12:
            stream.append(can.Message(timestamp=msg.timestamp, arbitration_id=0x100, is_remote_frame=True, dlc=8))
        elif r < 0.125:
            msg.timestamp -= 2.0   # the wall clock steps back
        stream.append(msg)
    chunk = data.draw(st.integers(1, 400))
    db = load_database()
    one_by_one, blocks = TrafficStats(db, chunk_frames=chunk), TrafficStats(db, chunk_frames=chunk)
    for msg in stream:
        one_by_one(msg)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    for start, stop in zip([0, *cuts], [*cuts, len(stream)]):
        blocks.add_block(FrameBlock.from_messages(stream[start:stop]))
    assert _figures(one_by_one.report()) == _figures(blocks.report())

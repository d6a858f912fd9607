"""host_tools.canbus.logs: python-can writers and readers, crash safety, bad logs, and the
cantools / can.logconvert round trips the issue asks for."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import can
import pytest

from host_tools.canbus.formats import CRASH_SAFE_SUFFIXES, SUPPORTED_SUFFIXES
from host_tools.canbus.logs import LogReadError, LogRecorder, read_log
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database
from host_tools.contract.e2e import crc_ok
from host_tools.exceptions import UsageError
from tests.helpers.synth_frames import encoded_frame, imu_stream, recorded

REPO = Path(__file__).resolve().parents[3]


def _sample_frames():
    """Sealed frames of every message in the DBC, classic and FD, with increasing time."""
    db = load_database()
    frames = list(imu_stream(10, "classic", t0=100.0, sync_every=5)) + list(imu_stream(5, "fd", t0=100.1))
    for i, msg in enumerate(m for m in db.messages if not m.name.startswith("Imu")):
        frames.append(encoded_frame(msg.name, {}, counter=i % 16, timestamp=100.2 + i * 0.001))
    return frames


def _same(a: can.Message, b: can.Message) -> bool:
    return (a.arbitration_id, bytes(a.data), a.is_extended_id) == (b.arbitration_id, bytes(b.data), b.is_extended_id)


@pytest.mark.parametrize("suffix", SUPPORTED_SUFFIXES)
def test_recorder_round_trip_keeps_every_frame(tmp_path, suffix):
    frames = _sample_frames()
    path = tmp_path / f"rec{suffix}"
    with LogRecorder(path) as rec:
        for msg in frames:
            rec.on_message_received(msg)
    assert rec.frames_written == len(frames)
    back = list(read_log(path))
    assert len(back) == len(frames)
    assert all(_same(a, b) for a, b in zip(frames, back))
    # relative time is kept to the microsecond (blf: nanoseconds from a millisecond start)
    dt = [b.timestamp - back[0].timestamp - (a.timestamp - frames[0].timestamp) for a, b in zip(frames, back)]
    assert max(abs(x) for x in dt) < 2e-6
    if suffix != ".csv":  # csv drops the FD flags (documented)
        assert [m.is_fd for m in back] == [m.is_fd for m in frames]


def test_unsupported_suffix_is_a_one_line_usage_error(tmp_path):
    for name in ("x.trc", "x.db", "x.txt", "x"):
        with pytest.raises(UsageError, match="unsupported log format"):
            LogRecorder(tmp_path / name)
        with pytest.raises(UsageError):
            next(read_log(tmp_path / name))
    with pytest.raises(UsageError, match="no such log file"):
        next(read_log(tmp_path / "missing.log"))


def test_recorder_flushes_without_new_frames(tmp_path):
    path = tmp_path / "idle.blf"
    rec = LogRecorder(path, flush_interval_s=0.2)
    try:
        for msg in _sample_frames()[:20]:
            rec.on_message_received(msg)
        assert list(read_log(path)) == []  # header on disk, no frame yet flushed
        time.sleep(0.5)
        assert len(list(read_log(path))) == 20  # flushed by the timer while the recorder still runs
    finally:
        rec.stop()


def test_recorder_in_a_notifier_survives_and_records(tmp_path):
    path = tmp_path / "bus.log"
    with can.Bus(interface="virtual", channel="logs-test", receive_own_messages=False) as rx, \
            can.Bus(interface="virtual", channel="logs-test") as tx:
        rec = LogRecorder(path)
        notifier = can.Notifier(rx, [rec], timeout=0.05)
        try:
            for msg in _sample_frames():
                tx.send(msg)
            deadline = time.monotonic() + 5
            while rec.frames_written < len(_sample_frames()) and time.monotonic() < deadline:
                time.sleep(0.02)
        finally:
            notifier.stop()
            rec.stop()
    rec.on_error(RuntimeError("bus hiccup"))
    assert rec.frames_written == len(_sample_frames())
    assert len(list(read_log(path))) == rec.frames_written


_CHILD = textwrap.dedent("""
    import sys, time, can
    from host_tools.canbus.logs import LogRecorder
    rec = LogRecorder(sys.argv[1])
    i = 0
    while True:
        for _ in range(10):
            rec.on_message_received(can.Message(timestamp=time.time(), arbitration_id=0x10,
                                                data=i.to_bytes(8, "little"), is_extended_id=False))
            i += 1
        print(time.monotonic(), i, flush=True)
        time.sleep(0.01)
""")


def test_killed_recorder_leaves_a_readable_log_up_to_the_last_flush(tmp_path):
    """kill -9 one recorder per crash-safe format after about 2.5 s; each log must read
    back as an unbroken prefix that covers everything written up to ~1 s before the kill."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    children = {}
    for suffix in CRASH_SAFE_SUFFIXES:
        path = tmp_path / f"killed{suffix}"
        children[suffix] = (path, subprocess.Popen(
            [sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True, env=env))
    guard = threading.Timer(60.0, lambda: [proc.kill() for _, proc in children.values()])  # bounds readline
    guard.start()
    try:
        first_lines = {suffix: proc.stdout.readline() for suffix, (_, proc) in children.items()}  # recording
        time.sleep(2.5)
        for _, proc in children.values():
            proc.send_signal(signal.SIGKILL)
        progress = {}
        for suffix, (_, proc) in children.items():
            out, _ = proc.communicate(timeout=10)
            lines = (first_lines[suffix] + out).split("\n")[:-1]   # the kill may cut the last line
            progress[suffix] = [tuple(map(float, line.split())) for line in lines]
            assert proc.returncode == -signal.SIGKILL
    finally:
        guard.cancel()
        for _, proc in children.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
    for suffix, (path, _) in children.items():
        frames = []
        try:
            frames.extend(read_log(path))
        except LogReadError as exc:  # a cut last line or container is reported, not yielded
            assert exc.frame_index == len(frames)
        values = [int.from_bytes(m.data, "little") for m in frames]
        assert values == list(range(len(values))), suffix  # unbroken prefix, no garbage
        killed_at = progress[suffix][-1][0]
        written_1s_before = max((n for t, n in progress[suffix] if t <= killed_at - 1.2), default=0)
        assert written_1s_before > 0, suffix
        assert written_1s_before <= len(values) <= progress[suffix][-1][1] + 10, suffix


def test_truncated_text_log_yields_whole_lines_then_reports(tmp_path):
    frames = _sample_frames()
    path = tmp_path / "cut.log"
    recorded(path, frames)
    text = path.read_bytes()
    path.write_bytes(text[: len(text) - 7])  # cut inside the last line
    got = []
    with pytest.raises(LogReadError) as info:
        got.extend(read_log(path))
    assert len(got) == len(frames) - 1 and all(_same(a, b) for a, b in zip(frames, got))
    assert info.value.frame_index == len(frames) - 1
    assert info.value.time_s == pytest.approx(frames[-2].timestamp)
    assert "cut short" in info.value.reason and "stopped at frame" in str(info.value)


def test_corrupt_line_in_the_middle_stops_there(tmp_path):
    frames = _sample_frames()
    path = tmp_path / "corrupt.log"
    recorded(path, frames)
    lines = path.read_text().splitlines(keepends=True)
    lines[7] = "this is not a candump line at all\n"
    path.write_text("".join(lines))
    got = []
    with pytest.raises(LogReadError) as info:
        got.extend(read_log(path))
    assert len(got) == 7 and info.value.frame_index == 7


def test_truncated_blf_yields_complete_containers_then_reports(tmp_path):
    path = tmp_path / "cut.blf"
    rec = LogRecorder(path)
    frames = _sample_frames()
    for msg in frames[:40]:
        rec.on_message_received(msg)
    rec.flush()  # one container with the first 40 frames
    for msg in frames[40:]:
        rec.on_message_received(msg)
    rec.stop()
    data = path.read_bytes()
    path.write_bytes(data[:-30])  # cut the second container
    got = []
    with pytest.raises(LogReadError) as info:
        got.extend(read_log(path))
    assert len(got) >= 40 and all(_same(a, b) for a, b in zip(frames, got))
    assert "BLF container" in info.value.reason and info.value.frame_index == len(got)


def test_garbage_blf_is_reported_at_frame_0(tmp_path):
    path = tmp_path / "garbage.blf"
    path.write_bytes(b"not a blf file at all, just text" * 10)
    with pytest.raises(LogReadError) as info:
        list(read_log(path))
    assert info.value.frame_index == 0 and info.value.time_s is None


def _candump_log(tmp_path):
    frames = _sample_frames()
    path = tmp_path / "host.log"
    recorded(path, frames)
    return path, frames


def test_cantools_cli_decodes_the_recorded_candump_log(tmp_path):
    path, frames = _candump_log(tmp_path)
    with path.open() as stdin:
        out = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", str(DEFAULT_DBC_PATH)],
            stdin=stdin, capture_output=True, text=True, timeout=60, check=True,
        ).stdout
    assert "Unknown frame id" not in out
    names = {m.name for m in load_database().messages}
    for name in names:
        assert f"{name}(" in out, name
    assert out.count("ImuClassicX(") == 10 and out.count("ImuFd(") == 5


@pytest.mark.parametrize("via", [".asc", ".blf"])
def test_logconvert_round_trip_keeps_the_frames(tmp_path, via):
    path, frames = _candump_log(tmp_path)
    there = tmp_path / f"converted{via}"
    back = tmp_path / "back.log"
    for src, dst in ((path, there), (there, back)):
        subprocess.run([sys.executable, "-m", "can.logconvert", str(src), str(dst)],
                       capture_output=True, text=True, timeout=60, check=True)
    got = list(read_log(back))
    assert len(got) == len(frames)
    assert all(_same(a, b) and a.is_fd == b.is_fd for a, b in zip(frames, got))
    assert all(crc_ok(m.arbitration_id, bytes(m.data)) for m in got)

"""The vectorised log readers and `decode --follow` attacked: damaged size fields, lines
longer than a read block, garbage between containers, nonsense follow options. Each run
keeps the promise (exit 0/1/2, one line, no traceback)."""

import io
import os
import signal
import struct
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from tests.helpers.synth_frames import imu_stream
from tests.hostile.harness import assert_promise, run_host, run_host_while


def _blf(path, n=400):
    with can.BLFWriter(path) as writer:
        for i, msg in enumerate(imu_stream(n, "classic")):
            writer.on_message_received(msg)
            if i % 300 == 299:
                writer._flush()  # noqa: SLF001 - several containers, as the recorder writes
    return path


def _containers(data: bytes) -> list[int]:
    starts, pos = [], 144
    while pos + 16 <= len(data):
        starts.append(pos)
        size = struct.unpack_from("<L", data, pos + 8)[0]
        pos += size + size % 4
    return starts


def test_a_container_claiming_4_gib_is_read_as_cut_not_allocated(tmp_path):
    path = _blf(tmp_path / "huge.blf")
    data = bytearray(path.read_bytes())
    last = _containers(bytes(data))[-1]
    data[last + 8: last + 12] = struct.pack("<L", 0xFFFFFFF0)
    path.write_bytes(bytes(data))
    result = run_host(["decode", path, "-o", tmp_path / "d.npz"])
    assert_promise(result, (1,))
    assert "cut short" in result.err and np.load(tmp_path / "d.npz")["imu_sample_counter"].size > 0


def test_garbage_between_containers_is_skipped_to_the_next_one(tmp_path):
    path = _blf(tmp_path / "g.blf", 1200)
    data = path.read_bytes()
    second = _containers(data)[1]
    path.write_bytes(data[:second] + b"\x00LOBJ garbage LOBJ\xff" * 50 + data[second:])
    result = run_host(["decode", path, "-o", tmp_path / "d.npz"])
    assert_promise(result, (1,))
    assert "skipped 1 damaged" in result.err
    assert np.load(tmp_path / "d.npz")["imu_sample_counter"].size == 1200


@pytest.mark.parametrize("newline", [True, False])
def test_a_line_longer_than_a_read_block(tmp_path, newline):
    """A 2-million-byte frame on one line (python-can reads it: a frame of the wrong length)."""
    path = tmp_path / "long.log"
    with can.CanutilsLogWriter(path) as writer:
        for msg in imu_stream(300, "classic"):
            writer.on_message_received(msg)
    with path.open("ab") as f:
        f.write(b"(1.0) vcan0 010#" + b"AB" * (2 << 20) + (b" R\n" if newline else b""))
    result = run_host(["decode", path, "-o", tmp_path / "d.npz"])
    assert_promise(result, (0,) if newline else (1,))
    decoded = np.load(tmp_path / "d.npz")
    assert decoded["imu_sample_counter"].size == 300
    assert decoded["integrity.ImuClassicX.length_errors"] == (1 if newline else 0)


@pytest.mark.parametrize("argv", [["--follow"], ["--follow", "--idle", "-1"], ["--idle", "nan"]])
def test_follow_options_that_cannot_work(tmp_path, argv):
    log = tmp_path / "x.asc"
    with can.Logger(log) as writer:
        for msg in imu_stream(10, "classic"):
            writer.on_message_received(msg)
    result = run_host(["decode", log, "-o", tmp_path / "d.npz", *argv])
    assert_promise(result, (2,))
    assert not (tmp_path / "d.npz").exists()


def test_a_log_of_a_thousand_line_layouts_reads_as_python_can_reads_it(tmp_path):
    """Every line its own layout (the channel differs, equal lengths, CR LF here and there,
    a timestamp past 2**53, a few damaged lines): more layouts than the candump reader
    tries per block, so python-can's parser reads the rest; the frames are python-can's."""
    from host_tools.canbus.candump_blocks import MAX_LAYOUTS, CandumpBlocks
    from host_tools.canbus.frames import FrameBlock, concatenate

    lines = []
    for i, msg in enumerate(imu_stream(300, "classic")):
        msg.channel = f"c{i:04d}"
        lines.append(f"({msg.timestamp + 1.7e9:f}) c{i:04d} {msg.arbitration_id:03X}#{msg.data.hex().upper()} R")
    lines[7] = "(9007199254.740993) c0007 010#00"               # 2**53 + 1 as an integer of digits
    lines[11] = lines[11].replace("#", "#Z")                      # damaged: python-can rejects it
    text = "".join(line + ("\r\n" if i % 3 == 0 else "\n") for i, line in enumerate(lines))
    path = tmp_path / "layouts.log"
    path.write_bytes(text.encode())
    assert len(lines) > 2 * MAX_LAYOUTS
    reader = CandumpBlocks(path)
    got = concatenate(list(reader))
    ref = []
    for line in text.splitlines():
        try:
            ref.extend(can.CanutilsLogReader(io.StringIO(line + "\n")))
        except ValueError:
            pass
    ref = FrameBlock.from_messages(ref)
    assert len(got) == len(ref) == len(lines) - 1 and len(reader.damaged) == 1
    for name in ("timestamp_s", "arbitration_id", "flags", "dlc", "length"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(got.payload, ref.payload)
    result = run_host(["decode", path, "-o", tmp_path / "d.npz"])
    assert_promise(result, (1,))                                  # the damaged line: decode_damaged
    assert np.load(tmp_path / "d.npz")["decode_damaged"] == 1


@pytest.mark.parametrize("suffix", [".log", ".blf"])
@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM"])
def test_a_signal_ends_following_while_the_reader_thread_waits(tmp_path, suffix, how):
    """decode --follow of a log that stopped growing, --idle 3600: the readers wait for data on a
    thread of their own, a signal's Python handler runs on the main thread (blocked on the
    reader's queue); Ctrl-C / SIGTERM still ends the wait and the output is written. (Twice by
    hand the wait went on for the whole --idle; not reproduced since: the consumer now wakes
    every POLL_S, whichever thread the kernel handed the signal to.)"""
    log, out = tmp_path / f"f{suffix}", tmp_path / "f.npz"
    with can.Logger(log) as writer:
        for msg in imu_stream(400, "classic"):
            writer.on_message_received(msg)
    proc = subprocess.Popen([sys.executable, "-m", "host_tools.cli", "decode", str(log), "-o", str(out),
                             "--follow", "--idle", "3600"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".f.npz.*")) and time.monotonic() < deadline:   # decode_log's spool: running
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send_signal(getattr(signal, how))
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0 and "Traceback" not in err, err
    assert np.load(out)["imu_sample_counter"].size == 400


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_a_log_with_no_frame_says_so_and_writes_nothing(tmp_path, suffix):
    """Text in which no line is a candump frame, and a BLF of its header alone (python-can's
    writer closed before any message): both read as no frame, refused in one line, nothing written."""
    path = tmp_path / f"none{suffix}"
    if suffix == ".log":
        path.write_text("not a candump line\n# nor this\n\n")
    else:
        can.BLFWriter(path).stop()
    result = run_host(["decode", path, "-o", tmp_path / "d.npz"])
    assert_promise(result, (1,))
    assert "no frame could be read (it holds no CAN frame); nothing written" in result.err, result.describe()
    assert not (tmp_path / "d.npz").exists()


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_follow_of_a_log_recorded_again_in_place_stops_with_what_it_read(tmp_path, suffix):
    """The followed log truncated and written again from its start (a second recording to the
    same name, a shorter one so far): not read on as if it went on; what was read is decoded and
    the shrinking named (exit 1)."""
    log = tmp_path / f"live{suffix}"
    with can.Logger(log) as writer:
        for msg in imu_stream(600, "classic"):
            writer.on_message_received(msg)
    again = log.read_bytes()[: log.stat().st_size // 4]

    def record_again():
        with log.open("r+b") as f:     # in place, as a recorder opening the name for writing does
            f.truncate(0)
            f.write(again)

    result = run_host_while(["decode", log, "-o", tmp_path / "d.npz", "--follow", "--idle", "3"], record_again)
    assert_promise(result, (1,))
    assert "shrank to" in result.err and "while it was followed" in result.err, result.describe()
    assert np.load(tmp_path / "d.npz")["imu_sample_counter"].size == 600


@pytest.mark.parametrize("command", [["decode", "-o", "out.npz"], ["inspect"], ["nav", "-o", "out.npz"]])
@pytest.mark.parametrize("kind", ["folder", "pipe"])
def test_a_log_name_that_is_no_regular_file_is_refused_for_what_it_is(tmp_path, command, kind):
    """A folder or a named pipe given as the log (nav: its INPUT, a log or an npz): one line saying
    what it is, exit 2 (both were "no such log file" or "no such file"; reading a pipe would block)."""
    log = tmp_path / "run.log"
    if kind == "folder":
        log.mkdir()
    else:
        os.mkfifo(log)
    result = run_host([command[0], log, *command[1:]], cwd=tmp_path)
    assert_promise(result, (2,))
    assert ("a folder, not a" if kind == "folder" else "not a regular file (a pipe") in result.err, result.describe()
    assert not (tmp_path / "out.npz").exists()

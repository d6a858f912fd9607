"""Every log format python-can reads, and rotated logs read as one stream (issue 12)."""

import os
import re
import subprocess
import sys
import time

import can
import pytest

from host_tools.canbus.formats import FORMAT_LOSSES, READ_SUFFIXES, read_suffix
from host_tools.canbus.logs import LogRecorder, parse_rotation, read_log
from host_tools.canbus.rotated import log_set
from host_tools.cli import main
from host_tools.exceptions import UsageError
from tests.helpers.synth_frames import imu_stream

HOST = [sys.executable, "-m", "host_tools.cli"]


def _write(path, frames):
    frames = list(frames)
    writer = can.Logger(path)
    for msg in frames:
        writer.on_message_received(msg)
    if isinstance(writer, can.SqliteWriter):
        # python-can 4.6.1's SqliteWriter writes one more batch (501 frames) after stop() and drops
        # the rest of its queue: let it write everything first
        deadline = time.monotonic() + 30
        while writer.num_frames < len(frames) and time.monotonic() < deadline:
            time.sleep(0.05)
    writer.stop()


@pytest.mark.parametrize("suffix", [".trc", ".db", ".log.gz", ".asc.gz", ".csv.gz", ".trc.gz"])
def test_decode_and_inspect_take_the_formats_python_can_reads(suffix, tmp_path, capsys):
    """.trc (what can.logconvert writes) and .db were refused before ("unsupported log format")."""
    frames = list(imu_stream(400, "classic", t0=1000.0))
    log = tmp_path / f"run{suffix}"
    _write(log, frames)
    assert [m.arbitration_id for m in read_log(log)] == [m.arbitration_id for m in frames]
    assert main(["inspect", str(log)]) == 0
    out = capsys.readouterr().out
    assert f"{log}: {len(frames)} frames" in out and "ImuClassicX" in out
    assert main(["decode", str(log), "-o", str(tmp_path / "run.npz")]) == 0, capsys.readouterr().err


def test_every_read_format_says_what_it_loses():
    for suffix in READ_SUFFIXES:
        assert read_suffix(f"x{suffix}") == suffix
        assert suffix.removesuffix(".gz") in FORMAT_LOSSES
    with pytest.raises(UsageError, match="python-can reads"):
        read_suffix("x.pcap")


def test_parse_rotation():
    assert parse_rotation("10MB") == ("size", 10e6)
    assert parse_rotation("2MiB") == ("size", 2 * 1024**2)
    assert parse_rotation("30s") == ("time", 30.0)
    assert parse_rotation("10m") == ("time", 600.0)
    for bad in ("10", "ten", "0B", "-1MB"):
        with pytest.raises(UsageError):
            parse_rotation(bad)


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".csv"])
@pytest.mark.parametrize("rotate", [("size", 20_000), ("time", 0.5)])
def test_a_rotated_recording_reads_back_as_one_stream(suffix, rotate, tmp_path):
    frames = list(imu_stream(1000, "classic", t0=time.time()))    # 5 s of 200 Hz samples, 4 frames each
    log = tmp_path / f"long{suffix}"
    recorder = LogRecorder(log, rotate=rotate)
    for msg in frames:
        recorder.on_message_received(msg)
    recorder.stop()
    parts = log_set(log)
    assert recorder.rotations >= 3 and len(parts) == recorder.rotations + 1 and parts[-1] == log
    back = list(read_log(log))
    assert len(back) == len(frames)
    assert [bytes(m.data) for m in back] == [bytes(m.data) for m in frames]


def test_record_rotate_then_decode_the_set_as_one_stream(emulator, tmp_path, capsys):
    channel, _ = emulator(speed=10.0)
    log = tmp_path / "bench.log"
    assert main(["record", "-i", "virtual", "-c", channel, "-o", str(log), "--duration", "1.5s",
                 "--rotate", "100kB"]) == 0
    out = capsys.readouterr().out
    parts = log_set(log)
    assert len(parts) >= 3 and f"rotated {len(parts) - 1} times" in out
    frames = list(read_log(log))
    assert f"recorded {len(frames)} frames" in out
    assert main(["decode", str(log), "-o", str(tmp_path / "bench.npz")]) == 0
    decoded = capsys.readouterr().out
    # every sample across the seams of the set, in one counter range with no hole inside it
    samples, first, last = map(int, re.search(r"(\d+) samples \(counter (\d+)\.\.(\d+)\)", decoded).groups())
    gimbal = sum(1 for m in frames if m.arbitration_id == 0x13)
    assert samples == gimbal == last - first + 1, decoded


def test_record_rotate_refuses_a_bare_number_and_a_format_python_can_does_not_rotate(tmp_path, capsys):
    assert main(["record", "-i", "virtual", "-c", "x", "-o", str(tmp_path / "a.log"), "--rotate", "10"]) == 2
    assert "give a unit" in capsys.readouterr().err
    if ".mf4" in READ_SUFFIXES:
        assert main(["record", "-i", "virtual", "-c", "x", "-o", str(tmp_path / "a.mf4"), "--rotate", "1MB"]) == 2
        assert "python-can rotates" in capsys.readouterr().err


def test_a_closed_pipe_ends_quietly(tmp_path):
    """`rins-host inspect LOG | head` ended in a BrokenPipeError traceback."""
    log = tmp_path / "run.log"
    _write(log, imu_stream(200, "classic", t0=1000.0))
    proc = subprocess.Popen([*HOST, "inspect", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    proc.stdout.close()                      # the reader is gone before the first line
    err = proc.stderr.read().decode()
    proc.wait(timeout=60)
    proc.stderr.close()
    assert err == "" and proc.returncode == 141


def test_a_set_is_told_by_python_cans_names_and_its_stamps_may_go_back_an_hour(tmp_path):
    """Parts by number; a name that only looks like a part (no date in it) is not one; a stamp an
    hour earlier than the part before it is the local clock set back for daylight saving, not
    renamed parts (more than that is)."""
    from host_tools.canbus.rotated import log_set, set_files

    base = tmp_path / "day.log"
    for name in ("day.log", "day_2026-10-25T025959_#000.log", "day_2026-10-25T020001_#001.log",
                 "day_2026-99-99T999999_#002.log", "day_x_2026-10-25T030000_#002.log"):
        (tmp_path / name).write_text("(1.0) vcan0 010#00\n")
    assert [p.name for p in log_set(base)] == ["day_2026-10-25T025959_#000.log", "day_2026-10-25T020001_#001.log",
                                                "day.log"]
    assert set_files(base)[1] is None
    (tmp_path / "day_2026-10-25T004500_#002.log").write_text("(1.0) vcan0 010#00\n")
    assert "day_2026-10-25T004500_#002.log is stamped before day_2026-10-25T020001_#001.log" in set_files(base)[1]


def test_a_log_looked_at_while_its_recorder_rotates_is_never_missing(tmp_path):
    """check_log while a recorder rotates the base (rename it to its part name, then start the
    next file) at full speed: the base is either there or renamed with its part on disk, never
    "no such log file" (it once looked twice, and a base made between the looks was refused)."""
    import threading

    from host_tools.canbus.rotated import check_log

    base = tmp_path / "live.log"
    base.write_text("(1.0) vcan0 010#00\n")
    stop = threading.Event()
    rotations = []

    def rotate():
        while not stop.is_set():
            os.rename(base, tmp_path / f"live_2026-12-16T040000_#{len(rotations):03}.log")
            base.write_text("(1.0) vcan0 010#00\n")
            rotations.append(1)

    rotator = threading.Thread(target=rotate)
    rotator.start()
    refused = []
    try:
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and not refused:
            try:
                check_log(base)
            except UsageError as exc:
                refused.append(str(exc))
    finally:
        stop.set()
        rotator.join()
    assert rotations, "the recorder never rotated: the looks raced nothing"
    assert not refused, refused

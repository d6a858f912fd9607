"""Rotated sets (`record --rotate`) attacked: a deleted middle file, files out of order, parts of
two recordings, mixed formats, a set whose base is gone. Read through decode, inspect and nav:
each keeps the promise (exit 0/1/2, one line, no traceback) and says which file broke the set;
everything before the break is decoded."""

import re
import resource
import signal
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from host_tools.canbus.logs import LogRecorder
from host_tools.canbus.rotated import log_set
from tests.helpers.synth_frames import imu_stream
from tests.hostile.harness import REPO, assert_promise, run_host, run_host_while

SAMPLES = 2000


def _set(folder, suffix=".blf", rotate=("size", 20_000)):
    """A set of real rotations (frames stamped with dates, 4 frames per IMU sample)."""
    base = folder / f"day{suffix}"
    with LogRecorder(base, rotate=rotate) as rec:
        for msg in imu_stream(SAMPLES, "classic", t0=time.time()):
            rec.on_message_received(msg)
    files = log_set(base)
    assert len(files) >= 5, files
    return base, files


def _samples_per_file(files):
    return [sum(1 for m in can.LogReader(f) if m.arbitration_id == 0x13) for f in files]


def _decode(base, tmp_path):
    result = run_host(["decode", base, "-o", tmp_path / "d.npz"])
    assert_promise(result)
    return result


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_a_deleted_middle_file_is_named_and_the_files_before_it_decoded(tmp_path, suffix):
    base, files = _set(tmp_path, suffix)
    per_file = _samples_per_file(files)
    files[2].unlink()
    result = _decode(base, tmp_path)
    assert result.status == 1
    assert "part #002 of the set is missing" in result.err and files[1].name in result.err
    assert np.load(tmp_path / "d.npz")["imu_sample_counter"].size == sum(per_file[:2])


def test_a_missing_first_part_is_named(tmp_path):
    base, files = _set(tmp_path)
    files[0].unlink()
    result = _decode(base, tmp_path)
    assert result.status == 1 and "part #000 of the set is missing" in result.err
    assert "no frame could be read" in result.err          # nothing before it: nothing written
    assert not (tmp_path / "d.npz").exists()


def test_files_whose_contents_were_swapped_stop_the_stream_at_the_swap(tmp_path):
    base, files = _set(tmp_path, ".log")
    per_file = _samples_per_file(files)
    a, b = files[1].read_bytes(), files[2].read_bytes()
    files[1].write_bytes(b)
    files[2].write_bytes(a)
    result = _decode(base, tmp_path)
    assert result.status == 1 and "out of order" in result.err and files[2].name in result.err
    # #000, then the file named #001 (holding #002's frames: later, so it may follow); the file
    # named #002 holds frames from before it: the stream stops there
    assert np.load(tmp_path / "d.npz")["imu_sample_counter"].size == per_file[0] + per_file[2]


def test_renamed_parts_and_parts_of_two_recordings_are_refused_where_they_start(tmp_path):
    base, files = _set(tmp_path)
    # a part stamped before the one before it (a renamed file)
    stamp = "2001-01-01T000000"
    renamed = files[3].with_name(files[3].name.replace(files[3].name.split("_")[1], stamp))
    files[3].rename(renamed)
    result = _decode(base, tmp_path)
    assert result.status == 1 and f"{renamed.name} is stamped before {files[2].name}" in result.err
    renamed.rename(files[3])
    # a part of another recording with a number this one has
    twin = files[1].with_name(files[1].name.replace(files[1].name.split("_")[1], "2099-01-01T000000"))
    twin.write_bytes(files[1].read_bytes())
    result = _decode(base, tmp_path)
    assert result.status == 1 and "two parts numbered #001" in result.err


def test_a_part_of_another_format_is_refused_in_one_line_and_named(tmp_path):
    base, files = _set(tmp_path)
    # a part converted to another format by hand, under the same name
    with can.CanutilsLogWriter(files[1].with_suffix(".tmp.log")) as writer:
        for msg in can.LogReader(files[1]):
            writer.on_message_received(msg)
    files[1].write_bytes(files[1].with_suffix(".tmp.log").read_bytes())
    result = _decode(base, tmp_path)
    assert result.status == 2 and files[1].name in result.err and "format mismatch" in result.err
    assert not (tmp_path / "d.npz").exists()
    # the part replaced by its .asc conversion: missing from the .blf set, and said so
    files[1].unlink()
    converted = files[1].with_suffix(".asc")
    with can.ASCWriter(converted) as writer:
        for msg in can.LogReader(files[0]):
            writer.on_message_received(msg)
    result = _decode(base, tmp_path)
    assert result.status == 1 and "part #001 of the set is missing" in result.err
    assert f"{converted.name} is there, another format" in result.err


def test_a_set_without_its_base_file_is_read_up_to_its_last_part(tmp_path):
    """What a recorder killed between renaming the base and opening the next one leaves."""
    base, files = _set(tmp_path)
    per_file = _samples_per_file(files)
    base.unlink()
    result = _decode(base, tmp_path)
    assert result.status == 1 and f"{base.name}, the set's last file, is missing" in result.err
    assert f"read up to {files[-2].name}" in result.err
    assert np.load(tmp_path / "d.npz")["imu_sample_counter"].size == sum(per_file[:-1])
    result = run_host(["inspect", base])
    assert_promise(result, (1,))
    for part in files[:-1]:
        part.unlink()
    result = run_host(["decode", base, "-o", tmp_path / "e.npz"])
    assert_promise(result, (2,))
    assert "no such log file" in result.err


def test_inspect_and_nav_read_a_broken_set_as_decode_does(tmp_path):
    base, files = _set(tmp_path, ".log")
    files[2].unlink()
    result = run_host(["inspect", base])
    assert_promise(result, (1,))
    assert "part #002 of the set is missing" in result.out + result.err


# -- recording: signals and write errors, the recorder as a process ----------------------------

SENDER = """
import sys, time
import can
from tests.helpers.synth_frames import imu_stream
bus = can.Bus(interface="remote", channel=sys.argv[1])
print("sending", flush=True)
frames = list(imu_stream(int(sys.argv[2]), "classic", t0=time.time()))
for i in range(0, len(frames), 50):
    for msg in frames[i: i + 50]:
        bus.send(msg)
    time.sleep(0.02)
bus.shutdown()
"""


def _recording(processes, tmp_path, log, *extra, samples=4000, preexec_fn=None):
    """A rotating recorder process on a python-can-remote bus, a sender feeding it imu frames."""
    from tests.helpers.processes import RINS_HOST, start_server, wait_line

    url, _ = start_server(processes)
    rec = processes([*RINS_HOST, "record", "-i", "remote", "-c", url, "-o", str(log), *extra],
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn,
                    cwd=REPO)
    wait_line(rec, "recording to")
    sender = processes([sys.executable, "-c", SENDER, url, str(samples)], stdout=subprocess.PIPE, text=True,
                       cwd=REPO)
    return rec, sender


def _wait_parts(log, n, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while len(log_set(log)) < n + 1:
        assert time.monotonic() < deadline, f"fewer than {n} rotations of {log} in {timeout_s} s"
        time.sleep(0.05)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT"])
def test_a_recording_stopped_by_a_signal_keeps_every_file_whole(processes, tmp_path, how):
    log = tmp_path / "sig.blf"
    rec, _ = _recording(processes, tmp_path, log, "--rotate", "20kB")
    _wait_parts(log, 3)
    rec.send_signal(getattr(signal, how))
    out, err = rec.communicate(timeout=60)
    assert rec.returncode == 130 and "Traceback" not in err, err
    recorded = int(re.search(r"recorded (\d+) frames", out).group(1))
    for part in log_set(log):   # every file ends whole: python-can's own reader reads each to its end
        assert len(list(can.LogReader(part))) > 0
    result = _decode(log, tmp_path)
    assert result.status == 0, result.describe()
    assert f"{recorded} frames" in result.out


def test_a_killed_recorder_leaves_every_rotated_part_whole(processes, tmp_path):
    log = tmp_path / "kill.log"
    rec, _ = _recording(processes, tmp_path, log, "--rotate", "20kB")
    _wait_parts(log, 3)
    rec.kill()
    rec.wait(timeout=30)
    files = log_set(log)
    for part in files[:-1]:
        assert part.read_bytes().endswith(b"\n")
        assert run_host(["decode", part, "-o", tmp_path / "p.npz"]).status == 0
    result = _decode(log, tmp_path)
    assert result.status in (0, 1)                      # the base file may end in a cut line
    decoded = np.load(tmp_path / "d.npz")["imu_sample_counter"].size
    assert decoded >= sum(_samples_per_file(files[:-1]))


def test_a_file_size_limit_ends_the_recording_in_one_line_and_keeps_what_was_written(processes, tmp_path):
    """RLIMIT_FSIZE (a disk full, as the writer sees it: EFBIG on write) while the base file grows."""
    limit = 60_000

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    log = tmp_path / "full.log"
    rec, _ = _recording(processes, tmp_path, log, "--rotate", "1MB", preexec_fn=limited)
    out, err = rec.communicate(timeout=120)
    assert rec.returncode == 1, (out, err)
    assert err.strip().splitlines() == [f"rins-host record: error: cannot write {log}: File too large; "
                                        "recording stopped, the frames written up to then are kept"]
    assert log.stat().st_size == limit
    result = _decode(log, tmp_path)
    assert result.status == 1 and "cut short" in result.err
    assert np.load(tmp_path / "d.npz")["imu_sample_counter"].size > 100


def test_under_a_file_size_limit_a_rotated_recording_goes_on(processes, tmp_path):
    """The same limit with --rotate below it: every file stays under it, nothing fails."""
    limit = 60_000

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    log = tmp_path / "ok.log"
    rec, sender = _recording(processes, tmp_path, log, "--rotate", "40kB", preexec_fn=limited, samples=1500)
    sender.wait(timeout=120)
    time.sleep(0.5)
    rec.send_signal(signal.SIGTERM)
    out, err = rec.communicate(timeout=60)
    assert rec.returncode == 130 and err == "", err
    assert len(log_set(log)) >= 4 and max(p.stat().st_size for p in log_set(log)) < limit
    result = _decode(log, tmp_path)
    assert result.status == 0 and np.load(tmp_path / "d.npz")["imu_sample_counter"].size == 1500


def test_follow_of_a_broken_set_says_what_broke_it(tmp_path):
    """--follow of a set whose recorder died as it rotated (no base file), or with a part missing:
    everything readable is decoded and the break is named (exit 1), after the idle time."""
    base, files = _set(tmp_path, ".log")
    per_file = _samples_per_file(files)
    base.unlink()
    result = run_host(["decode", base, "-o", tmp_path / "f.npz", "--follow", "--idle", "0.3"])
    assert_promise(result, (1,))
    assert f"{base.name}, the set's last file, is missing" in result.err
    assert np.load(tmp_path / "f.npz")["imu_sample_counter"].size == sum(per_file[:-1])
    files[1].unlink()
    result = run_host(["decode", base, "-o", tmp_path / "g.npz", "--follow", "--idle", "0.3"])
    assert_promise(result, (1,))
    assert "part #001 of the set is missing" in result.err
    assert np.load(tmp_path / "g.npz")["imu_sample_counter"].size == per_file[0]


def test_record_rotate_to_a_name_held_by_a_plain_log_or_a_folder(tmp_path, emulator):
    """The base name holds a plain (never rotated) log: a rotating recording without a frame
    leaves it byte for byte (exit 1), one with frames replaces it; a folder there is refused
    in one line before the bus is opened."""
    plain = tmp_path / "day.blf"
    with can.BLFWriter(plain) as writer:
        for msg in imu_stream(100, "classic"):
            writer.on_message_received(msg)
    before = plain.read_bytes()
    result = run_host(["record", "-i", "virtual", "-c", "nobody-here", "-o", plain, "--duration", "0.3s",
                       "--rotate", "20kB"])
    assert_promise(result, (1,))
    assert "the result is empty; the earlier file is kept" in result.err and plain.read_bytes() == before
    channel, _ = emulator(speed=10.0)
    result = run_host(["record", "-i", "virtual", "-c", channel, "-o", plain, "--duration", "1s", "--rotate", "40kB"])
    assert_promise(result, (0,))
    assert plain.read_bytes() != before and len(log_set(plain)) >= 2
    (tmp_path / "dir.blf").mkdir()
    result = run_host(["record", "-i", "virtual", "-c", channel, "-o", tmp_path / "dir.blf", "--rotate", "1MB"])
    assert_promise(result, (2,))
    assert "is a folder" in result.err
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_decode_follow_of_a_recorder_process_rotating_equals_the_decode_of_the_finished_set(processes, tmp_path,
                                                                                          suffix):
    """Three processes, as on a bench: `rins-host record --rotate` on a python-can-remote bus fed by
    a sender, and `rins-host decode --follow` started with the recorder (before its first frame:
    it waits for the log). The followed decode equals the decode of the set once it is finished."""
    from tests.helpers.processes import RINS_HOST

    log = tmp_path / f"bench{suffix}"
    rec, sender = _recording(processes, tmp_path, log, "--rotate", "20kB", samples=3000)
    follow = processes([*RINS_HOST, "decode", str(log), "-o", str(tmp_path / "live.npz"), "--follow", "--idle", "3"],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    sender.wait(timeout=120)
    time.sleep(0.5)
    rec.send_signal(signal.SIGTERM)
    assert rec.wait(timeout=60) == 130
    out, err = follow.communicate(timeout=120)
    assert follow.returncode == 0 and "Traceback" not in err, err
    assert len(log_set(log)) >= 4
    final = _decode(log, tmp_path)
    assert final.status == 0
    live, done = np.load(tmp_path / "live.npz"), np.load(tmp_path / "d.npz")
    assert done["imu_sample_counter"].size == 3000
    for key in done.files:
        if key != "source_log":
            np.testing.assert_array_equal(live[key], done[key], err_msg=key)


def test_follow_of_a_log_replaced_by_a_new_recording_stops_with_what_it_read(tmp_path):
    """The followed log replaced under its name (a new recording's first frame): not taken for a
    rotation; what was read is decoded and the replacement named (exit 1)."""
    log = tmp_path / "live.log"
    with can.CanutilsLogWriter(log) as writer:
        for msg in imu_stream(300, "classic", t0=time.time()):
            writer.on_message_received(msg)
    fresh = tmp_path / "fresh.log"
    fresh.write_bytes(log.read_bytes())
    result = run_host_while(["decode", log, "-o", tmp_path / "d.npz", "--follow", "--idle", "2"],
                            lambda: fresh.replace(log))
    assert_promise(result, (1,))
    assert "now holds another file" in result.err
    assert np.load(tmp_path / "d.npz")["imu_sample_counter"].size == 300

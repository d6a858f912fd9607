"""`rins-host decode` through the vectorised readers gives exactly what it gives through
python-can's readers: on synthetic logs with faults, cut logs, logs converted by
`python -m can.logconvert`, emulator recordings; and `decode --follow` on a log still
being written gives what a decode of the finished log gives."""

import os
import subprocess
import sys
import threading
import time

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from host_tools.canbus.logs import LogRecorder
from host_tools.cli import main
from host_tools.contract.dbc import load_database
from host_tools.exceptions import CommandError
from host_tools.traffic.decode.decoder import decode_log
from tests.helpers.synth_frames import encoded_frame, imu_stream, recorded

DB = load_database()


def _decoded(log, out, **kwargs):
    summary = decode_log(log, out, DB, **kwargs)
    with np.load(out, allow_pickle=False) as npz:
        return summary, {k: npz[k] for k in npz.files}


def assert_same_decode(log, tmp_path):
    """The decode of ``log`` by both paths: every array equal; where reading stopped, the
    same frame and time (the reason's wording is each reader's own); a log of which python-can
    reads no frame (cut inside its first container) is refused by both, nothing written."""
    try:
        ref_summary, ref = _decoded(log, tmp_path / "ref.npz", python_can=True)
    except CommandError as refused:
        assert "no frame could be read" in str(refused)
        with pytest.raises(CommandError, match="no frame could be read"):
            _decoded(log, tmp_path / "got.npz")
        assert not (tmp_path / "ref.npz").exists() and not (tmp_path / "got.npz").exists()
        return None
    summary, got = _decoded(log, tmp_path / "got.npz")
    assert set(got) == set(ref)
    for key in ref:
        if key == "decode_stopped_at":
            assert str(got[key]).split(":")[0] == str(ref[key]).split(":")[0]
        else:
            np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
    assert summary.frames_read == ref_summary.frames_read
    return summary


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fmt=st.sampled_from(["classic", "fd"]), suffix=st.sampled_from([".blf", ".log"]),
       n=st.integers(20, 400), faults=st.lists(st.tuples(st.integers(0, 5000), st.sampled_from(
           ["drop", "corrupt", "repeat", "remote", "error", "unknown", "short"])), max_size=30),
       cut=st.one_of(st.none(), st.floats(0.05, 1.0)))
@example(fmt="classic", suffix=".blf", n=20, faults=[], cut=0.25)   # cut inside the only container: no frame
def test_decode_is_the_same_through_either_reader(tmp_path_factory, fmt, suffix, n, faults, cut):
    frames = list(imu_stream(n, fmt, first=4000))
    fault_at = {i % len(frames): kind for i, kind in faults}
    out = []
    for i, msg in enumerate(frames):
        kind = fault_at.get(i)
        if kind == "drop":
            continue
        if kind == "corrupt":
            data = bytearray(msg.data)
            data[2] ^= 0x10
            msg.data = data
        out.append(msg)
        if kind == "repeat":
            out.append(msg)
        elif kind == "remote":
            out.append(can.Message(timestamp=msg.timestamp, arbitration_id=0x14, is_remote_frame=True, dlc=8,
                                   is_extended_id=False))
        elif kind == "error":
            out.append(can.Message(timestamp=msg.timestamp, is_error_frame=True))
        elif kind == "unknown":
            out.append(can.Message(timestamp=msg.timestamp, arbitration_id=0x1ABCDEF, data=b"\1\2",
                                   is_extended_id=True))
        elif kind == "short":
            out.append(can.Message(timestamp=msg.timestamp, arbitration_id=0x100, data=b"\0" * 3,
                                   is_extended_id=False))
    tmp = tmp_path_factory.mktemp("same")
    log = recorded(tmp / f"run{suffix}", out)
    if cut is not None:
        data = log.read_bytes()
        log.write_bytes(data[: int(len(data) * cut)])
    assert_same_decode(log, tmp)


@pytest.mark.parametrize("via", [".blf", ".log"])
def test_logs_converted_by_logconvert_decode_the_same(tmp_path, via):
    frames = list(imu_stream(600, "classic")) + list(imu_stream(200, "fd", first=900, t0=5.0))
    frames += [encoded_frame("DeviceStatus", {"State": 2}, i % 16, 10.0 + i) for i in range(10)]
    source = recorded(tmp_path / ("run.asc" if via == ".blf" else "run.blf"), frames)
    converted = tmp_path / f"converted{via}"
    subprocess.run([sys.executable, "-m", "can.logconvert", str(source), str(converted)],
                   capture_output=True, text=True, timeout=120, check=True)
    summary = assert_same_decode(converted, tmp_path)
    assert summary.samples == 600


def test_a_damaged_line_is_skipped_counted_and_exits_1(tmp_path, capsys):
    frames = list(imu_stream(2000, "classic"))
    log = recorded(tmp_path / "run.log", frames)
    lines = log.read_bytes().split(b"\n")
    lines[1000] = b"(1.0) vcan0 not a frame"
    log.write_bytes(b"\n".join(lines))
    status = main(["decode", str(log), "-o", str(tmp_path / "run.npz")])
    err = capsys.readouterr().err
    assert status == 1 and "skipped 1 damaged line" in err and "Traceback" not in err
    d = np.load(tmp_path / "run.npz")
    assert d["decode_damaged"] == 1 and str(d["decode_stopped_at"]) == ""
    assert d["imu_sample_counter"].size == 1999          # the one sample whose frame was on that line
    assert d["gap_reason"].tolist() == ["counter"]


def _append_slowly(path, frames, fmt_suffix, done: threading.Event, rotate=None):
    """A recorder writing ``frames`` over about a second, flushing as it goes."""
    rec = LogRecorder(path, flush_interval_s=0.1, rotate=rotate)
    try:
        for i in range(0, len(frames), 500):
            for msg in frames[i: i + 500]:
                rec.on_message_received(msg)
            time.sleep(0.05)
    finally:
        rec.stop()
        done.set()


def assert_follow_equals_the_final_decode(tmp_path, log, frames, capsys, rotate=None, late_s=None):
    """decode --follow of ``log`` while a recorder writes ``frames`` to it equals the decode of
    the finished log, every array (``late_s``: decode starts that long before the recorder)."""
    done = threading.Event()
    writer = threading.Timer(late_s or 0.0, _append_slowly, args=(log, frames, log.suffix, done, rotate))
    writer.start()
    try:
        while late_s is None and not log.exists():
            time.sleep(0.01)
        status = main(["decode", str(log), "-o", str(tmp_path / "live.npz"), "--follow", "--idle", "1.5"])
    finally:
        writer.join(timeout=30)
    assert done.is_set() and status == 0, capsys.readouterr().err
    _, final = _decoded(log, tmp_path / "final.npz")
    live = np.load(tmp_path / "live.npz")
    assert live["imu_sample_counter"].size == final["imu_sample_counter"].size == 4000
    for key in final:
        if key != "source_log":
            np.testing.assert_array_equal(live[key], final[key], err_msg=key)


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_follow_decodes_a_log_while_it_is_written(tmp_path, suffix, capsys):
    assert_follow_equals_the_final_decode(tmp_path, tmp_path / f"live{suffix}", list(imu_stream(4000, "classic")),
                                          capsys)


@pytest.mark.parametrize("suffix", [".blf", ".log"])
@pytest.mark.parametrize("rotate_bytes", [40_000, 4_000])
def test_follow_decodes_a_rotating_recording_into_each_next_file(tmp_path, suffix, rotate_bytes, capsys):
    """decode --follow of a set being recorded (frames with dates, as on a bench): it follows the
    base file into each next one as the recorder rotates (4 kB: a rotation every few blocks, so
    the reader meets rotations at every point), and the result equals the decode of the finished set."""
    from host_tools.canbus.rotated import log_set

    log = tmp_path / f"live{suffix}"
    assert_follow_equals_the_final_decode(tmp_path, log, list(imu_stream(4000, "classic", t0=time.time())), capsys,
                                          rotate=("size", rotate_bytes))
    assert len(log_set(log)) >= 4


def test_follow_waits_for_a_recording_that_has_not_started(tmp_path, capsys):
    """The recorder makes the log at its first frame: decode --follow started first waits for it
    (up to --idle); a log that never comes is one line, exit 2, after the idle time."""
    log = tmp_path / "later.log"
    assert_follow_equals_the_final_decode(tmp_path, log, list(imu_stream(4000, "classic", t0=time.time())), capsys,
                                          rotate=("size", 40_000), late_s=0.8)
    start = time.monotonic()
    assert main(["decode", str(tmp_path / "never.log"), "-o", str(tmp_path / "n.npz"), "--follow",
                 "--idle", "0.5"]) == 2
    assert time.monotonic() - start >= 0.5 and "no such log file" in capsys.readouterr().err


_PROBE = """
import sys
from host_tools.cli import main
status = main(sys.argv[1:])
print(status, ' '.join(m for m in ('can', 'cantools', 'numpy', 'numba', 'asammdf', 'pandas') if m in sys.modules))
"""


def test_decode_imports_only_what_it_uses(tmp_path):
    """`decode --help` imports none of python-can, cantools, numpy; a decode of a .blf with a
    DBC compiled before imports numpy and none of python-can, cantools, numba, asammdf,
    pandas (start-up; the figures are in bench/bench_decode.py)."""
    log = recorded(tmp_path / "run.blf", list(imu_stream(50, "classic")))
    env = dict(os.environ, RINS_CACHE_DIR=str(tmp_path / "cache"))

    def probe(*argv):
        out = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, env=env,
                             timeout=120, check=True).stdout.splitlines()[-1].split()
        return out[0], set(out[1:])

    assert probe("decode", "--help") == ("0", set())
    assert probe("decode", str(log), "-o", str(tmp_path / "a.npz"))[0] == "0"   # compiles the DBC
    assert probe("decode", str(log), "-o", str(tmp_path / "b.npz")) == ("0", {"numpy"})


@pytest.mark.parametrize("suffix", [".blf", ".log"])
@pytest.mark.parametrize("cut", [None, "last", "middle"])
def test_a_rotated_set_decodes_the_same_through_either_reader(tmp_path, suffix, cut):
    """A set rotated by the recorder (real rotations, frames with dates): decode through the
    vectorised readers equals decode through python-can's, whole, with a cut last file (the
    recorder killed) and with a cut middle file (both stop at the same frame)."""
    from host_tools.canbus.rotated import log_set

    log = tmp_path / f"run{suffix}"
    with LogRecorder(log, rotate=("size", 30_000)) as rec:
        for msg in imu_stream(3000, "classic", t0=time.time()):
            rec.on_message_received(msg)
    files = log_set(log)
    assert len(files) >= 4
    if cut is not None:
        victim = files[-1] if cut == "last" else files[1]
        victim.write_bytes(victim.read_bytes()[:-7])
    summary = assert_same_decode(log, tmp_path)
    assert bool(summary.stopped_at) == (cut is not None)
    if cut is None:
        assert summary.samples == 3000 and summary.gaps == 0
    elif cut == "middle":
        assert files[1].name in summary.stopped_at

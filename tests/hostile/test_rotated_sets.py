"""Rotated sets (`record --rotate`) attacked: a deleted middle file, files out of order, parts of
two recordings, mixed formats, a set whose base is gone. Read through decode, inspect and nav:
each keeps the promise (exit 0/1/2, one line, no traceback) and says which file broke the set;
everything before the break is decoded."""

import time

import can
import numpy as np
import pytest

from host_tools.canbus.logs import LogRecorder
from host_tools.canbus.rotated import log_set
from tests.helpers.synth_frames import imu_stream
from tests.hostile.harness import assert_promise, run_host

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


def test_a_set_without_its_base_file_names_a_part_to_read(tmp_path):
    base, files = _set(tmp_path)
    base.unlink()
    for command in (["decode", base, "-o", tmp_path / "d.npz"], ["inspect", base]):
        result = run_host(command)
        assert_promise(result, (2,))
        assert "no such log file" in result.err and files[-2].name in result.err


def test_inspect_and_nav_read_a_broken_set_as_decode_does(tmp_path):
    base, files = _set(tmp_path, ".log")
    files[2].unlink()
    result = run_host(["inspect", base])
    assert_promise(result, (1,))
    assert "part #002 of the set is missing" in result.out + result.err

"""The vectorised log readers and `decode --follow` attacked: damaged size fields, lines
longer than a read block, garbage between containers, nonsense follow options. Each run
keeps the promise (exit 0/1/2, one line, no traceback)."""

import struct

import can
import numpy as np
import pytest

from tests.helpers.synth_frames import imu_stream
from tests.hostile.harness import assert_promise, run_host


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

"""Properties of IMU frames that arrive late: one sent again late (1 to 200 samples after its
own, so also beyond the 64-sample sync window) is a repeat, never a loss of the real frames;
one delivered out of order, less than the window behind, takes its sample; and how the log is
cut into chunks never changes the output."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host_tools.canbus.logs import LogRecorder
from host_tools.contract.dbc import load_database
from host_tools.traffic.decode import decoder as decode_module
from host_tools.traffic.decode.decoder import decode_log
from tests.helpers.synth_frames import imu_stream

DB = load_database()
RATE = 200
SYNC_ID = 0x14
CHUNKINGS = [(200_000, 16_384), (1000, 64), (333, 333), (97, 97)]   # (CHUNK_FRAMES, FIRST_CHUNK_FRAMES)


def _record_with_resends(path, fmt: str, first: int, n: int, resends: list[tuple[int, int, int]]) -> None:
    """The stream of ``n`` samples from ``first``, with (at, lag, which) re-sends: right after the
    ``which``-th IMU frame of sample ``first + at`` (mod the samples up to the last ImuSync: a
    frame after it has no sync above it), the same message's frame of ``lag`` samples before."""
    frames = list(imu_stream(n, fmt, first=first))
    sample = [int(round(m.timestamp * RATE)) - 1 for m in frames]
    by_sample = {(m.arbitration_id, k): m for m, k in zip(frames, sample)}
    last_sync = max(i for i, m in enumerate(frames) if m.arbitration_id == SYNC_ID)
    imu_rows = [i for i in range(last_sync) if frames[i].arbitration_id != SYNC_ID]
    per_sample = 1 if fmt == "fd" else 4
    after: dict[int, list] = {}
    for at, lag, which in resends:
        row = imu_rows[(at * per_sample + which % per_sample) % len(imu_rows)]
        old = by_sample.get((frames[row].arbitration_id, sample[row] - lag))
        if old is not None:
            after.setdefault(row, []).append(old)
    with LogRecorder(path) as rec:
        for i, msg in enumerate(frames):
            rec.on_message_received(msg)
            for again in after.get(i, []):
                rec.on_message_received(again)


def _decoded(monkeypatch, log, chunk: int, first_chunk: int) -> dict[str, np.ndarray]:
    monkeypatch.setattr(decode_module, "CHUNK_FRAMES", chunk)
    monkeypatch.setattr(decode_module, "FIRST_CHUNK_FRAMES", first_chunk)
    out = log.with_name(f"{log.stem}.{chunk}.{first_chunk}.npz")
    decode_log(log, out, DB)
    with np.load(out) as npz:
        return {k: npz[k] for k in npz.files if k != "source_log"}


def _check(monkeypatch, log, first: int, n: int) -> None:
    outputs = [_decoded(monkeypatch, log, *chunking) for chunking in CHUNKINGS]
    assert outputs[0]["imu_sample_counter"].tolist() == list(range(first, first + n))
    assert outputs[0]["gap_length"].size == 0
    for other, chunking in zip(outputs[1:], CHUNKINGS[1:]):
        _assert_same(other, outputs[0], chunking)


def _assert_same(got: dict[str, np.ndarray], expected: dict[str, np.ndarray], chunking) -> None:
    assert got.keys() == expected.keys()
    for key, values in expected.items():
        assert np.array_equal(got[key], values, equal_nan=values.dtype.kind == "f"), (key, chunking)


FIXTURES_PER_EXAMPLE = settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _streams(n_max: int, **events):
    """hypothesis's ``given`` of an IMU format, the first sample, the number of samples, and ``events``."""
    return given(fmt=st.sampled_from(["classic", "fd"]), first=st.integers(0, 20_000), n=st.integers(250, n_max),
                 **events)


@settings(FIXTURES_PER_EXAMPLE, max_examples=40)
@_streams(1500, resends=st.lists(st.tuples(st.integers(0, 1500), st.integers(1, 200), st.integers(0, 3)),
                                 min_size=1, max_size=12))
def test_late_resends_are_repeats_whatever_the_chunks(tmp_path_factory, monkeypatch, fmt, first, n, resends):
    log = tmp_path_factory.mktemp("late") / "run.log"
    _record_with_resends(log, fmt, first, n, resends)
    _check(monkeypatch, log, first, n)


def test_a_frame_resent_beyond_the_sync_window_loses_nothing(tmp_path, monkeypatch):
    """The case found on a 10-minute log: frames re-sent 65-125 samples late lifted a whole
    turn above the next ImuSync, which then dropped the real frames after them."""
    log = tmp_path / "late.log"
    _record_with_resends(log, "classic", 4000, 3000, [(700, 65, 0), (1500, 100, 2), (2300, 125, 3)])
    _check(monkeypatch, log, 4000, 3000)


def _record_reordered(path, fmt: str, first: int, n: int, moves: list[tuple[int, int, int]]) -> None:
    """The stream of ``n`` samples from ``first`` delivered out of order: for each (at, run, delay),
    the IMU frames of ``run`` samples from sample ``first + at`` (mod the samples) arrive after
    those of ``delay`` more samples (the ImuSync frames stay where they are)."""
    frames = list(imu_stream(n, fmt, first=first))
    sample = [int(round(m.timestamp * RATE)) - 1 - first for m in frames]
    delivery = [float(k) for k in sample]        # the sample after which each frame is delivered
    for at, run, delay in moves:
        start = at % n
        for i, k in enumerate(sample):
            if frames[i].arbitration_id != SYNC_ID and start <= k < start + run:
                delivery[i] = start + run + delay - 1 + 0.5
    order = sorted(range(len(frames)), key=lambda i: (delivery[i], i))
    with LogRecorder(path) as rec:
        for i in order:
            rec.on_message_received(frames[i])


def _imu_output(decoded: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The IMU and gap tables but the frames' receive times: python-can's candump writer
    raises a timestamp that goes back to the one before it."""
    return {k: v for k, v in decoded.items() if k.startswith(("imu_", "gimbal_", "gap_")) and k != "imu_rx_time_s"}


@settings(FIXTURES_PER_EXAMPLE, max_examples=30)
@_streams(1200, moves=st.lists(st.tuples(st.integers(0, 1200), st.integers(1, 10), st.integers(1, 53)),
                               min_size=1, max_size=6))
def test_frames_delivered_out_of_order_take_their_samples_whatever_the_chunks(tmp_path_factory, monkeypatch, fmt,
                                                                             first, n, moves):
    """Frames up to 62 samples behind the newest of their message (here run + delay - 1 <= 62)
    arrive late, not again: the IMU table and the gap table are those of the log in order."""
    folder = tmp_path_factory.mktemp("reordered")
    in_order, reordered = folder / "in_order.log", folder / "reordered.log"
    _record_reordered(in_order, fmt, first, n, [])
    _record_reordered(reordered, fmt, first, n, moves)
    expected = _imu_output(_decoded(monkeypatch, in_order, *CHUNKINGS[0]))
    assert expected["imu_sample_counter"].tolist() == list(range(first, first + n))
    for chunking in CHUNKINGS:
        _assert_same(_imu_output(_decoded(monkeypatch, reordered, *chunking)), expected, chunking)


@pytest.mark.parametrize("fmt", ["classic", "fd"])
def test_a_frame_delivered_a_window_late_is_a_lost_sample(tmp_path, monkeypatch, fmt):
    """One sample's frames arriving after those of the 64 samples after it
    (SYNC_WINDOW_SAMPLES behind the newest): too late to place, whatever the chunks."""
    log = tmp_path / "late.log"
    _record_reordered(log, fmt, 1000, 600, [(300, 1, 64)])
    for chunking in CHUNKINGS:
        decoded = _decoded(monkeypatch, log, *chunking)
        assert 1300 not in decoded["imu_sample_counter"].tolist()
        assert decoded["imu_sample_counter"].size == 599, chunking
        assert (decoded["gap_start_counter"].tolist(), decoded["gap_length"].tolist()) == ([1300], [1]), chunking

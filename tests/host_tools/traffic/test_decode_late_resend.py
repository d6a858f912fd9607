"""Property: an IMU frame sent again late (1 to 200 samples after its own, so also beyond
the 64-sample sync window) is a repeat, never a loss of the real frames, and how the log
is cut into chunks never changes the output."""

import numpy as np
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
    for other in outputs[1:]:
        assert other.keys() == outputs[0].keys()
        for key, values in outputs[0].items():
            assert np.array_equal(other[key], values, equal_nan=values.dtype.kind == "f"), key


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    fmt=st.sampled_from(["classic", "fd"]),
    first=st.integers(0, 20_000),
    n=st.integers(250, 1500),
    resends=st.lists(st.tuples(st.integers(0, 1500), st.integers(1, 200), st.integers(0, 3)), min_size=1,
                     max_size=12),
)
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

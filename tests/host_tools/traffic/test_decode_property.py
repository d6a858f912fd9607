"""Property: whatever frames a stream loses, corrupts or repeats, the decoder keeps exactly
the samples whose frames all arrived intact (a lost one sent again less than the sync
window late counts as arrived), numbers them right, and the gap table covers exactly the
others."""

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from host_tools.canbus.logs import LogRecorder
from host_tools.contract.dbc import load_database
from host_tools.exceptions import CommandError
from host_tools.traffic.decode import decoder as decode_module
from host_tools.traffic.decode.counters import SYNC_WINDOW_SAMPLES
from host_tools.traffic.decode.decoder import decode_log
from tests.helpers.synth_frames import imu_stream

DB = load_database()
RATE = 200
IMU_IDS = {0x10, 0x11, 0x12, 0x13, 0x18}
SYNC_ID = DB.get_message_by_name("ImuSync").frame_id
COUNTER_TURN = {fmt: 1 << DB.get_message_by_name(name).get_signal_by_name("Counter").length   # the IMU frames' Counter
                for fmt, name in (("classic", "ImuClassicX"), ("fd", "ImuFd"))}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    fmt=st.sampled_from(["classic", "fd"]),
    first=st.integers(0, 20_000),
    n=st.integers(30, 700),
    faults=st.lists(st.tuples(st.integers(0, 10_000), st.sampled_from(["drop", "corrupt", "repeat", "stale"])),
                    max_size=40),
    burst=st.one_of(st.none(), st.tuples(st.integers(0, 700), st.integers(1, 300))),
    chunk=st.sampled_from([97, 1000, 200_000]),
)
@example(fmt="classic", first=4096, n=31, faults=[(455, "drop")], burst=None, chunk=97)   # its only ImuSync lost
def test_kept_samples_are_exactly_the_intact_ones(tmp_path_factory, monkeypatch, fmt, first, n, faults, burst,
                                                  chunk):
    monkeypatch.setattr(decode_module, "CHUNK_FRAMES", chunk)
    frames = list(imu_stream(n, fmt, first=first))
    fault_at = {i % len(frames): kind for i, kind in faults}
    damaged: set[tuple[int, int]] = set()  # (sample, frame ID) of the IMU frames lost or corrupted
    newest: dict[int, int] = {}            # frame ID -> the newest sample of its intact frames recorded
    recorded = 0
    first_intact_imu_sample, sync_arrived = None, False
    log = tmp_path_factory.mktemp("prop") / "run.log"
    with LogRecorder(log) as rec:
        for i, msg in enumerate(frames):
            sample = int(round(msg.timestamp * RATE)) - 1
            lost_in_burst = burst is not None and first + burst[0] <= sample < first + burst[0] + burst[1]
            kind = "drop" if lost_in_burst else fault_at.get(i)
            is_imu = msg.arbitration_id in IMU_IDS
            if kind == "drop":
                damaged |= {(sample, msg.arbitration_id)} if is_imu else set()
                continue
            if kind == "corrupt":
                data = bytearray(msg.data)
                data[3] ^= 0x04
                msg.data = data
                damaged |= {(sample, msg.arbitration_id)} if is_imu else set()
            rec.on_message_received(msg)
            recorded += 1
            if kind != "corrupt":
                sync_arrived |= msg.arbitration_id == SYNC_ID
                if is_imu and first_intact_imu_sample is None:
                    first_intact_imu_sample = sample
                newest[msg.arbitration_id] = max(newest.get(msg.arbitration_id, sample), sample)
            if kind == "repeat":
                rec.on_message_received(msg)
            if kind == "stale" and i >= 60:
                old = frames[i - 60]
                rec.on_message_received(old)  # an old frame sent again
                old_sample = int(round(old.timestamp * RATE)) - 1
                # one lost (not corrupt) and less than the window behind the newest of its message: it
                # comes late (decoder.late_frames)
                if fault_at.get(i - 60) != "corrupt" and (old_sample, old.arbitration_id) in damaged and \
                        0 < newest.get(old.arbitration_id, -1) - old_sample < SYNC_WINDOW_SAMPLES:
                    damaged.discard((old_sample, old.arbitration_id))
    damaged_samples = {k for k, _ in damaged}
    out = log.with_suffix(".npz")
    if not recorded:   # every frame lost (a burst over the whole stream): an empty log, nothing written
        with pytest.raises(CommandError, match="no frame could be read"):
            decode_log(log, out, DB)
        assert not out.exists()
        return
    summary = decode_log(log, out, DB)
    d = np.load(out)
    # no ImuSync arrived (a short stream that lost its only one): the sample counter is known from the
    # frames' Counter only, modulo its turn, and unwrapped by continuity from the first frame placed
    turn = 0
    if not sync_arrived and first_intact_imu_sample is not None:
        turn = first_intact_imu_sample - first_intact_imu_sample % COUNTER_TURN[fmt]
        assert any("no ImuSync" in w for w in summary.warnings)
    expected = [k - turn for k in range(first, first + n) if k not in damaged_samples]
    assert d["imu_sample_counter"].tolist() == expected
    missing = set()
    for start, length in zip(d["gap_start_counter"].tolist(), d["gap_length"].tolist()):
        missing |= set(range(start, start + length))
    heard_of = {k - turn for k in damaged_samples if first <= k < first + n}
    assert missing <= heard_of
    if expected:  # every damaged sample between the first and the last kept one is in the table
        assert {k for k in heard_of if expected[0] < k < expected[-1]} <= missing
    assert set(d["gap_reason"].tolist()) <= {"lost", "crc", "counter"}
    assert summary.samples == len(expected)

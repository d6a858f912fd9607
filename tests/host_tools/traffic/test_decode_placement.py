"""The decoder's placement of IMU frames (``LogDecoder._place``): its fast path for the usual
frames (``counters.consecutive_full_counters``, worked out on the syncs) gives what the general
way (``not_stale``, ``full_counters`` frame by frame, the newer-than-before rule) gives, frames
kept and full counters, whenever it is taken; drawn around every edge it tests (counters that
step by other than one, a stale first frame, syncs too far apart, frames past a sync's window
on either side, a first frame not newer than the last one placed)."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from host_tools.contract.compiled import compiled_dbc
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database
from host_tools.traffic.decode import decoder as decoder_module
from host_tools.traffic.decode.counters import SYNC_WINDOW_SAMPLES
from host_tools.traffic.decode.decoder import LogDecoder, _MessageState
from host_tools.traffic.decode.imu import ImuAssembler

DB = compiled_dbc(DEFAULT_DBC_PATH, load_database)
W = SYNC_WINDOW_SAMPLES


@st.composite
def placements(draw):
    """(format, Counter of each frame, sync counters, frames before/between/after them, Counter
    and full counter of the last frame placed before). Mostly the usual frames (a sync's
    worth of frames between each two syncs, about where the syncs say), each edge now and then."""
    fmt = draw(st.sampled_from(["classic", "fd"]))
    modulus = 4096 if fmt == "classic" else 1 << 32
    start = draw(st.sampled_from([0, 100, 4000, 5000, modulus - 30, 3 * modulus + 7]))
    gaps = draw(st.lists(st.one_of(st.integers(1, 40), st.sampled_from([modulus - 2 * W - 1, modulus - 2 * W])),
                         min_size=1, max_size=6))
    syncs = start + np.cumsum([0, *gaps]).astype(np.int64)
    edge = st.one_of(st.just(0), st.integers(0, 3))   # frames before the first sync / after the last
    jitter = st.one_of(st.just(0), st.integers(-3, 3), st.sampled_from([-W, W, 2 * W + 1]))
    between = np.array([draw(edge), *(max(0, min(g, 60) + draw(jitter)) for g in gaps), draw(edge)], np.int64)
    n = int(between.sum())
    assume(n > 0)   # (the decoder places no empty table)
    # the first frame's sample: about the first sync, or past its window on either side
    first = int(syncs[0]) - int(between[0]) + draw(st.one_of(
        st.just(1), st.integers(-3, 3), st.sampled_from([-W - 1, -W, W, W + 1, 200, -200])))
    full = first + np.arange(n)
    if draw(st.integers(0, 3)) == 0:   # a step other than one somewhere
        at = draw(st.integers(0, n - 1))
        full[at:] += draw(st.sampled_from([-1, 0, 2, -W, modulus]))
    low = np.mod(full, modulus).astype(np.int64)
    last_low = draw(st.one_of(st.just(int(low[0]) - 1), st.none(), st.integers(0, modulus - 1),
                              st.sampled_from([int(low[0]) + k for k in (0, 1, W - 1, W, W + 1)])))
    last_full = draw(st.one_of(st.just(first - 1), st.none(), st.sampled_from([first, first + 3, first - 100])))
    return fmt, low, syncs, between, last_low, last_full


def _placed(fmt, low, syncs, between, last_low, last_full, fast: bool):
    decoder = LogDecoder(DB, "test", spool=None)
    decoder.imu = ImuAssembler(fmt, decoder.by_name)
    name = decoder.imu.names[0]
    state = decoder.state[name] = _MessageState(last_full=last_full, last_low=last_low)
    table = {"Counter": low, "_index": np.arange(low.size, dtype=np.int64)}
    if fast:
        return decoder._place(table, state, (syncs, between))
    original = decoder_module.consecutive_full_counters
    decoder_module.consecutive_full_counters = lambda *args: None
    try:
        return decoder._place(table, state, (syncs, between))
    finally:
        decoder_module.consecutive_full_counters = original


def _assert_fast_is_general(case):
    fmt, low, syncs, between, last_low, last_full = case
    modulus = 4096 if fmt == "classic" else 1 << 32
    floor = -1 if last_full is None else last_full
    fast = decoder_module.consecutive_full_counters(low, modulus, floor, syncs, between)
    full, table, late_full, late_table = _placed(*case, fast=False)
    if fast is not None:
        assert table["Counter"].size == low.size and late_full.size == 0   # nothing dropped, nothing late
        assert fast.dtype == full.dtype and np.array_equal(fast, full)
    got_full, got_table, got_late_full, got_late_table = _placed(*case, fast=True)
    assert np.array_equal(got_full, full) and np.array_equal(got_table["_index"], table["_index"])
    assert np.array_equal(got_late_full, late_full)
    assert np.array_equal(got_late_table.get("_index", got_late_full), late_table.get("_index", late_full))
    return fast is not None


@settings(max_examples=600, deadline=None)
@given(case=placements())
def test_the_fast_placement_is_the_general_one(case):
    _assert_fast_is_general(case)


@pytest.mark.parametrize("offset, fast", [(-W - 1, False), (-W, True), (0, True), (W + 1, True), (W + 2, False)])
def test_frames_at_the_edges_of_the_syncs_window(offset, fast):
    # between the syncs 5000 and 5020: frames from 5000 + offset to 5019 + offset, the window is [5000 - W, 5020 + W]
    syncs = np.array([5000, 5020, 5040], np.int64)
    low = np.mod(5000 + offset + np.arange(40), 4096)
    case = ("classic", low, syncs, np.array([0, 20, 20, 0]), int(low[0]) - 1, 4900)
    assert _assert_fast_is_general(case) == fast

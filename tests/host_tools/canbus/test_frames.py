"""host_tools.canbus.frames: FrameBlock.take and payload_rows give what numpy's 2-D fancy
indexing gives (the definition), by np.take along the rows."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from host_tools.canbus.frames import FrameBlock
from tests.helpers.random_frames import frames


@settings(max_examples=100, deadline=None)
@given(frames(), st.data())
def test_take_gives_the_frames_fancy_indexing_gives(messages, data):
    """A bool mask, indices (repeated, out of order) or a slice: every field as indexing each
    array gives it, the payload as payload[index, :widest] (C-contiguous)."""
    block = FrameBlock.from_messages(messages)
    n = len(block)
    index = data.draw(st.one_of(
        st.lists(st.booleans(), min_size=n, max_size=n).map(np.array),
        st.lists(st.integers(0, n - 1), max_size=2 * n).map(lambda rows: np.array(rows, np.int64)),
        st.tuples(st.integers(0, n), st.integers(0, n)).map(lambda ends: slice(*sorted(ends)))))
    taken = block.take(index)
    length = block.length[index]
    width = int(length.max()) if length.size else 0
    for field in ("timestamp_s", "arbitration_id", "flags", "dlc", "length"):
        expected = getattr(block, field)[index]
        assert getattr(taken, field).dtype == expected.dtype and np.array_equal(getattr(taken, field), expected)
    expected = block.payload[index, :width]
    assert taken.payload.shape == expected.shape and np.array_equal(taken.payload, expected)
    assert isinstance(index, slice) or taken.payload.flags.c_contiguous


@settings(max_examples=100, deadline=None)
@given(frames(), st.data())
def test_payload_rows_are_fancy_indexing_made_contiguous(messages, data):
    block = FrameBlock.from_messages(messages)
    rows = np.array(data.draw(st.lists(st.integers(0, len(block) - 1), max_size=80)), np.int64)
    width = data.draw(st.integers(0, block.payload.shape[1] + 3))
    expected = block.payload[rows, :width]
    got = block.payload_rows(rows, width)
    assert got.shape == expected.shape and np.array_equal(got, expected) and got.flags.c_contiguous

"""Random python-can frames for the reader-equality property tests, and the field-by-field
comparison of two FrameBlocks (the vectorised readers' contract: python-can's frames)."""

import can
import numpy as np
from hypothesis import strategies as st

from host_tools.canbus.frames import MAX_DATA_BYTES, FrameBlock

FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]


@st.composite
def frames(draw, max_size=60):
    """Random python-can messages: classic, extended, CAN FD with and without BRS/ESI,
    remote, error frames, sent and received, timestamps stepping (sometimes back)."""
    specs = draw(st.lists(st.tuples(
        st.sampled_from(["classic", "extended", "fd", "remote", "error"]),
        st.integers(0, 0x1FFFFFFF), st.binary(max_size=64), st.booleans(), st.booleans(),
        st.floats(-0.001, 0.5, allow_nan=False), st.integers(0, 15)), min_size=1, max_size=max_size))
    t = draw(st.sampled_from([0.0, 12.5, 1.7e9, 1797268352.368925]))
    out = []
    for kind, can_id, data, flag_a, flag_b, dt, dlc in specs:
        t = max(t + dt, 0.0)
        if kind == "classic":
            out.append(can.Message(timestamp=t, arbitration_id=can_id & 0x7FF, is_extended_id=False,
                                   data=data[:8], is_rx=flag_a))
        elif kind == "extended":
            out.append(can.Message(timestamp=t, arbitration_id=can_id, is_extended_id=True, data=data[:8]))
        elif kind == "fd":
            size = max(n for n in FD_LENGTHS if n <= len(data))
            out.append(can.Message(timestamp=t, arbitration_id=can_id & 0x7FF, is_extended_id=False, is_fd=True,
                                   bitrate_switch=flag_a, error_state_indicator=flag_b, data=data[:size]))
        elif kind == "remote":
            out.append(can.Message(timestamp=t, arbitration_id=can_id & 0x7FF, is_extended_id=flag_a,
                                   is_remote_frame=True, dlc=min(dlc, 8)))
        else:
            out.append(can.Message(timestamp=t, is_error_frame=True, arbitration_id=can_id & 0x7FF,
                                   dlc=min(dlc, 8), data=data[:8].ljust(8, b"\0")))
    return out


def assert_same(got: FrameBlock, ref: FrameBlock):
    """The same frames, field for field, and ``got`` keeps FrameBlock's payload rule: as wide as
    the longest data (at most MAX_DATA_BYTES), zeros past each frame's data."""
    assert len(got) == len(ref)
    kept = np.minimum(got.length, MAX_DATA_BYTES)
    assert got.payload.shape[1] == (int(kept.max()) if len(got) else got.payload.shape[1])
    assert not got.payload[np.arange(got.payload.shape[1]) >= kept[:, None]].any()
    for name in ("timestamp_s", "arbitration_id", "flags", "dlc", "length"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    assert [got.data(i) for i in range(len(got))] == [ref.data(i) for i in range(len(ref))]

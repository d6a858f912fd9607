"""The IMU table's gimbal angles: unwrapped chunk by chunk exactly as the definition says
(each step taken the shorter way round: ``np.mod(step + 180, 360) - 180``, summed on from
the last unwrapped angle), whether or not a step needs the modulo."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from host_tools.contract.compiled import compiled_dbc
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database
from host_tools.traffic.decode.imu import ImuAssembler

LAYOUTS = {layout.name: layout for layout in compiled_dbc(DEFAULT_DBC_PATH, load_database).layouts.values()}
ANGLE = st.one_of(st.floats(0.0, 360.0, exclude_max=True, allow_nan=False), st.sampled_from([0.0, 180.0, 359.5]))


def _defined(pieces: list[np.ndarray]) -> list[np.ndarray]:
    """The definition, piece after piece (the first angle stays as it is)."""
    out, wrapped, unwrapped = [], pieces[0][0], pieces[0][0]
    for angle in pieces:
        steps = np.mod(np.diff(np.concatenate([[wrapped], angle])) + 180.0, 360.0) - 180.0
        out.append(unwrapped + np.cumsum(steps))
        wrapped, unwrapped = angle[-1], out[-1][-1]
    return out


@settings(max_examples=200, deadline=None)
@given(pieces=st.lists(st.lists(ANGLE, min_size=1, max_size=30), min_size=1, max_size=4),
       drift=st.sampled_from([0.0, 0.7, 90.0]))
def test_unwrapped_angles_are_the_definition_bit_for_bit(pieces, drift):
    # drift: slow ramps (no step leaves [-180, 180): the modulo is skipped) as well as random jumps
    arrays = [np.mod(np.asarray(p) + drift * np.arange(len(p)), 360.0) for p in pieces]
    imu = ImuAssembler("classic", LAYOUTS)
    got = [imu._unwrap_angles(a, a[::-1].copy())[0] for a in arrays]
    for g, want in zip(got, _defined(arrays)):
        assert g.tobytes() == want.tobytes()

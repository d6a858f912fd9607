"""The columnar .mf4 reader (canbus.mf4_blocks) against python-can's MF4Reader, field for
field, on random frames written by python-can's MF4Writer: data, remote and error frames
(three channel groups merged by time), read in one step or in many, cut files."""

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host_tools.canbus import mf4_blocks
from host_tools.canbus.blocks import open_log
from host_tools.canbus.follow import Follow
from host_tools.canbus.frames import FrameBlock, LogReadError, concatenate
from host_tools.canbus.logs import read_log
from host_tools.canbus.mf4_blocks import Mf4Blocks
from tests.helpers.random_frames import assert_same, frames

settings.register_profile("mf4", max_examples=25, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture])


def _write_mf4(path, messages):
    with can.Logger(path) as writer:
        for msg in messages:
            writer.on_message_received(msg)


def _read_until_stop(blocks) -> tuple[FrameBlock, int | None]:
    got = []
    try:
        for block in blocks:
            got.append(block if isinstance(block, FrameBlock) else FrameBlock.from_messages([block]))
    except LogReadError as exc:
        return concatenate(got), exc.frame_index
    return concatenate(got), None


@settings(settings.get_profile("mf4"))
@given(messages=frames(), step=st.sampled_from([1, 7, 200_000]), in_time_order=st.booleans())
def test_mf4_reader_equals_python_can(tmp_path_factory, messages, step, in_time_order, monkeypatch_module):
    """In time order (what a recorder writes) the columns alone must give python-can's frames;
    with timestamps stepping back, groups that must be merged go to python-can's reader."""
    if in_time_order:
        messages = sorted(messages, key=lambda m: m.timestamp)
    path = tmp_path_factory.mktemp("mf4") / "x.mf4"
    _write_mf4(path, messages)
    monkeypatch_module.setattr(mf4_blocks, "RECORDS_PER_READ", step)
    reader = Mf4Blocks(path)
    assert_same(concatenate(list(reader)), FrameBlock.from_messages(can.MF4Reader(path)))
    if in_time_order:
        assert reader.python_can_reason is None


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as patch:
        yield patch


def test_the_columns_alone_read_what_python_can_writes(tmp_path, monkeypatch):
    """Classic, FD and extended frames in one group, read in steps of 3 records: the columns
    alone give python-can's frames."""
    messages = [can.Message(timestamp=1.5 + i / 100, arbitration_id=0x100 + i, is_extended_id=i % 3 == 0,
                            is_fd=i % 2 == 0, bitrate_switch=i % 4 == 0, data=bytes(range(i % 9)), is_rx=i % 5 != 0)
                for i in range(20)]
    path = tmp_path / "x.mf4"
    _write_mf4(path, messages)
    monkeypatch.setattr(mf4_blocks, "RECORDS_PER_READ", 3)
    reader = Mf4Blocks(path)
    got = concatenate(list(reader))
    assert_same(got, FrameBlock.from_messages(can.MF4Reader(path)))
    assert len(got) == 20
    assert reader.python_can_reason is None


@settings(settings.get_profile("mf4"))
@given(messages=frames(max_size=80), cut=st.floats(0.05, 1.0))
def test_a_cut_mf4_reads_as_python_cans_path_reads_it(tmp_path_factory, messages, cut):
    path = tmp_path_factory.mktemp("cut") / "x.mf4"
    _write_mf4(path, messages)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    ref, ref_stop = _read_until_stop(read_log(path))
    got, got_stop = _read_until_stop(open_log(path))
    assert_same(got, ref)
    assert got_stop == ref_stop


def test_open_log_reads_mf4_with_the_columnar_reader_and_refuses_to_follow_it(tmp_path):
    path = tmp_path / "x.mf4"
    _write_mf4(path, [can.Message(timestamp=i, arbitration_id=i, data=b"\x01") for i in range(5)])
    assert isinstance(open_log(path), Mf4Blocks)
    assert_same(concatenate(list(open_log(path))), concatenate(list(open_log(path, python_can=True))))
    with pytest.raises(Exception, match="--follow reads .blf and .log"):
        open_log(path, follow=Follow(idle_s=0.1))

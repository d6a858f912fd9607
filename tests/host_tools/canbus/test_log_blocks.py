"""The vectorised readers (canbus.blf_blocks, canbus.candump_blocks) against python-can's
own readers, field for field, on random frames written by python-can's own writers:
every kind of frame, containers split anywhere, cut files, damaged lines and containers."""

import io
import struct
import zlib
from unittest import mock

import can
import numpy as np
import pytest
from can.io.blf import (
    CAN_FD_MSG_64_STRUCT,
    CAN_MSG_STRUCT,
    FILE_HEADER_SIZE,
    LOG_CONTAINER_STRUCT,
    OBJ_HEADER_BASE_STRUCT,
    OBJ_HEADER_V1_STRUCT,
    OBJ_HEADER_V2_STRUCT,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host_tools.canbus import blf_blocks, candump_blocks
from host_tools.canbus.blf_blocks import BlfBlocks
from host_tools.canbus.blocks import open_log
from host_tools.canbus.candump_blocks import CandumpBlocks
from host_tools.canbus.frames import FrameBlock, LogReadError, concatenate
from host_tools.canbus.logs import read_log
from tests.helpers.random_frames import assert_same, frames


def _write_blf(path, messages, container_bytes=128 * 1024, level=-1, flush_every=None):
    with can.BLFWriter(path, max_container_size=container_bytes, compression_level=level) as writer:
        for i, msg in enumerate(messages):
            writer.on_message_received(msg)
            if flush_every and (i + 1) % flush_every == 0:
                writer._flush()  # noqa: SLF001 - what the recorder does every second


def _write_log(path, messages):
    with can.CanutilsLogWriter(path) as writer:
        for msg in messages:
            writer.on_message_received(msg)


def _read(reader) -> FrameBlock:
    return concatenate(list(reader))


settings.register_profile("readers", max_examples=60, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture])


@settings(settings.get_profile("readers"))
@given(messages=frames(), container=st.sampled_from([64, 200, 1000, 128 * 1024]), level=st.sampled_from([0, 1, 6]),
       slice_rows=st.sampled_from([1, 3, 16384]))
def test_blf_reader_equals_python_can(tmp_path_factory, messages, container, level, slice_rows):
    """... whatever the containers' size (small: objects cut across containers) and the
    records parsed together (``SLICE_ROWS``: one, a few, all)."""
    path = tmp_path_factory.mktemp("blf") / "x.blf"
    _write_blf(path, messages, container, level)
    with mock.patch.object(blf_blocks, "SLICE_ROWS", slice_rows):
        got = _read(BlfBlocks(path, group_bytes=container * 3))
    assert_same(got, FrameBlock.from_messages(can.BLFReader(path)))


@settings(settings.get_profile("readers"))
@given(messages=frames())
def test_candump_reader_equals_python_can(tmp_path_factory, messages):
    path = tmp_path_factory.mktemp("log") / "x.log"
    _write_log(path, messages)
    reader = CandumpBlocks(path, block_bytes=97)   # blocks cut inside lines too
    assert_same(_read(reader), FrameBlock.from_messages(can.CanutilsLogReader(path)))
    assert reader.damaged == []
    # every line python-can's writer writes is of the usual shape: numpy parses it, none is
    # handed to python-can's per-line parser (epoch timestamps went there before, all of them)
    with mock.patch.object(CandumpBlocks, "_python_can", side_effect=AssertionError("per-line parser")):
        assert_same(_read(CandumpBlocks(path)), FrameBlock.from_messages(can.CanutilsLogReader(path)))
    crlf = path.with_suffix(".crlf.log")         # CR LF line ends: the same lines for python-can
    crlf.write_bytes(path.read_bytes().replace(b"\n", b"\r\n"))
    with mock.patch.object(CandumpBlocks, "_python_can", side_effect=AssertionError("per-line parser")):
        assert_same(_read(CandumpBlocks(crlf, block_bytes=97)), FrameBlock.from_messages(can.CanutilsLogReader(crlf)))


def _numbered(first: int, n: int) -> FrameBlock:
    """``n`` frames whose timestamps are their numbers from ``first``."""
    return FrameBlock(np.arange(first, first + n, dtype=np.float64), np.zeros(n, np.uint32), np.zeros(n, np.uint8),
                      np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros((n, 0), np.uint8))


def test_candump_blocks_are_joined_doubling_up_to_a_chunk_and_handed_over_when_the_data_pauses(monkeypatch):
    monkeypatch.setattr(candump_blocks, "JOINED_FRAMES", 200)
    parsed = [_numbered(25 * k, 25) for k in range(20)]
    joined = list(CandumpBlocks._joined(iter(parsed)))
    assert [len(b) for b in joined] == [25, 50, 100, 200, 125]     # the first alone, doubling, at most 200
    assert_same(concatenate(joined), concatenate(parsed))
    paused = parsed[:5] + [None] + parsed[5:7]                      # a followed log with no more data for now
    assert [len(b) for b in CandumpBlocks._joined(iter(paused))] == [25, 50, 50, 50]


def test_candump_blocks_joined_before_a_cut_line_are_handed_over_before_it_raises():
    def parsed():
        yield from (_numbered(25 * k, 25) for k in range(4))   # joined 25, 50, then the last one waiting
        raise LogReadError(100, 99.0, "last line cut short")

    got = []
    with pytest.raises(LogReadError):
        for block in CandumpBlocks._joined(parsed()):
            got.append(block)
    assert [len(b) for b in got] == [25, 50, 25]
    assert_same(concatenate(got), _numbered(0, 100))


class _RewrittenAtFirstWait:
    """A ``Follow`` whose first wait finds the file written again from its start (a new, shorter
    recording in place), then says to look again; the second wait gives up."""

    def __init__(self, path, new_bytes: bytes):
        self.path, self.new_bytes, self.waits = path, new_bytes, 0

    def grew(self):
        pass

    def wait(self):
        self.waits += 1
        if self.waits == 1:
            self.path.write_bytes(self.new_bytes)
            return True
        return False


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_a_followed_log_that_shrinks_stops_with_every_frame_read_before(tmp_path, suffix):
    """Followed, a file now shorter than what was read of it is not read on (its bytes there are
    another recording's): every frame read before, then a LogReadError saying it shrank."""
    messages = [can.Message(timestamp=0.01 * i, arbitration_id=0x100 + i % 4, data=bytes([i % 256] * 8))
                for i in range(3000)]
    path = tmp_path / f"live{suffix}"
    if suffix == ".blf":
        _write_blf(path, messages, flush_every=500)
    else:
        with can.CanutilsLogWriter(path) as writer:
            for msg in messages:
                writer.on_message_received(msg)
    whole = path.read_bytes()
    (tmp_path / f"copy{suffix}").write_bytes(whole)
    recorded = FrameBlock.from_messages(list(can.LogReader(tmp_path / f"copy{suffix}")))
    follow = _RewrittenAtFirstWait(path, whole[: len(whole) // 3])
    reader = (BlfBlocks if suffix == ".blf" else CandumpBlocks)(path, follow=follow)
    got = []
    with pytest.raises(LogReadError, match=r"shrank to \d+ bytes while it was followed, below the \d+ bytes read"):
        for block in reader:
            got.append(block)
    assert follow.waits == 1 and not reader.damaged
    assert_same(concatenate(got), recorded)


def test_timestamps_of_any_digit_count_read_as_python_can_reads_them(tmp_path):
    """Whole and fraction digits of 0 to 18 (float() of the text, correctly rounded; beyond
    2**53 or 18 digits python-can's parser reads the line), leading zeros, no dot."""
    rng = np.random.default_rng(15)
    lines = []
    for _ in range(4000):
        whole, fraction = (int(k) for k in rng.integers(0, 19, 2))
        digits = "".join(map(str, rng.integers(0, 10, whole + fraction)))
        if not digits:
            continue
        stamp = digits if rng.random() < 0.1 else f"{digits[:whole]}.{digits[whole:]}"
        lines.append(f"({stamp}) can0 123#11 R\n")
    # a recording across 100-s marks (the leading whole digits change: 17972683.. -> 17972684..)
    lines += [f"({1797268290 + k * 0.037:f}) can0 123#11 R\n" for k in range(6000)]
    path = tmp_path / "times.log"
    path.write_text("".join(lines))
    reader = CandumpBlocks(path, block_bytes=65536)
    got = _read(reader)
    assert_same(got, FrameBlock.from_messages(can.CanutilsLogReader(path)))
    assert got.timestamp_s.tolist() == [float(line[1: line.index(")")]) for line in lines]
    assert reader.damaged == []


def _python_can_prefix(path):
    """python-can's path (read_log): the frames, and the LogReadError's frame index (or None)."""
    got = []
    try:
        got.extend(read_log(path))
    except LogReadError as exc:
        return FrameBlock.from_messages(got), exc.frame_index
    return FrameBlock.from_messages(got), None


def _vector_prefix(reader):
    blocks = []
    try:
        blocks.extend(reader)
    except LogReadError as exc:
        return concatenate(blocks), exc.frame_index
    return concatenate(blocks), None


@settings(settings.get_profile("readers"))
@given(messages=frames(max_size=120), cut=st.floats(0.0, 1.0), suffix=st.sampled_from([".blf", ".log"]),
       block_bytes=st.sampled_from([61, 1 << 20]))
def test_a_cut_file_reads_as_python_can_reads_it(tmp_path_factory, messages, cut, suffix, block_bytes):
    """... the candump reader's blocks small (joined before the cut line raises) or whole."""
    path = tmp_path_factory.mktemp("cut") / f"x{suffix}"
    if suffix == ".blf":
        _write_blf(path, messages, 300, 6)
    else:
        _write_log(path, messages)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    ref, ref_stop = _python_can_prefix(path)
    got, got_stop = _vector_prefix(BlfBlocks(path) if suffix == ".blf" else CandumpBlocks(path, block_bytes=block_bytes))
    assert_same(got, ref)
    assert got_stop == ref_stop


def _python_can_per_line(text: bytes) -> tuple[FrameBlock, int]:
    """python-can's CanutilsLogReader on each line alone: (the frames, the lines it rejects)."""
    out, rejected = [], 0
    for line in text.split(b"\n")[:-1]:
        try:   # a line is kept or skipped whole (a stray CR splits it in two for python-can's text mode)
            out.extend(list(can.CanutilsLogReader(io.StringIO(line.decode("utf-8") + "\n", newline=None))))
        except Exception:  # noqa: BLE001 - a damaged line
            rejected += 1
    return FrameBlock.from_messages(out), rejected


@settings(settings.get_profile("readers"))
@given(messages=frames(), damage=st.lists(st.tuples(st.integers(0, 10**6), st.binary(min_size=1, max_size=4)),
                                          min_size=1, max_size=5))
def test_damaged_lines_are_skipped_and_the_rest_read_as_python_can_reads_each_line(tmp_path_factory, messages,
                                                                                   damage):
    path = tmp_path_factory.mktemp("bad") / "x.log"
    _write_log(path, messages)
    data = bytearray(path.read_bytes())
    for at, garbage in damage:   # overwrite bytes anywhere (newlines kept: the last line stays whole)
        at %= len(data) - 1
        k = min(len(garbage), len(data) - 1 - at)
        data[at: at + k] = bytes(b if b != 10 else 32 for b in garbage[:k])
    path.write_bytes(bytes(data))
    reader = CandumpBlocks(path)
    got = _read(reader)
    ref, rejected = _python_can_per_line(bytes(data))
    assert_same(got, ref)
    assert len(reader.damaged) == rejected


def test_a_line_with_a_stray_carriage_return_is_skipped_whole(tmp_path):
    """hypothesis found it: python-can's text mode reads ``000#`` and fails on ``R``; the line is damage."""
    path = tmp_path / "cr.log"
    path.write_bytes(b"(0.000000) vcan0 000#\rR\n(0.000001) vcan0 123#11\n")
    reader = CandumpBlocks(path)
    got = _read(reader)
    ref, rejected = _python_can_per_line(path.read_bytes())
    assert rejected == 1 and len(reader.damaged) == 1
    assert_same(got, ref)
    assert len(ref.arbitration_id) == 1 and int(ref.arbitration_id[0]) == 0x123


def test_odd_but_valid_candump_lines_read_as_python_can_reads_them(tmp_path):
    text = ("(1.5) can0 123#11 R\n"
            "  (2.000001)   vcan0   123#1122   T  \n"   # extra blanks
            "(3) 7 12345678#R\n"                       # integer time, numeric channel, remote, no direction
            "(4.25) c 10#0102\r\n"                      # CRLF, 2-digit ID
            "\n"
            "(5.0) can1 1AB##3A1B2\n"                  # FD, BRS+ESI, odd digit count
            "(1e2) can1 001#00\n"                      # exponent
            "(6.0) can1 20000080#\n"                   # error frame
            "(7.0) can1 001#r3 R\n"                    # remote, lowercase, DLC
            "(8.000000) can0 7FF#0011223344556677 R\n")
    path = tmp_path / "odd.log"
    path.write_text(text, newline="")
    reader = CandumpBlocks(path)
    assert_same(_read(reader), FrameBlock.from_messages(can.CanutilsLogReader(path)))
    assert reader.damaged == []


def _blf_file(objects: list[bytes], start=(2026, 12, 2, 15, 9, 0, 0, 0), container_bytes: int | None = None) -> bytes:
    """A BLF file of zlib containers holding ``objects`` (python-can's own structs): one, or
    one every ``container_bytes`` of the object stream (objects cut across containers)."""
    from can.io.blf import FILE_HEADER_STRUCT

    header = FILE_HEADER_STRUCT.pack(b"LOGG", FILE_HEADER_SIZE, 5, 0, 0, 0, 2, 6, 8, 1, 0, 0, len(objects), 0,
                                     *start, *start)
    header += b"\0" * (FILE_HEADER_SIZE - len(header))
    stream = b"".join(objects)
    step = container_bytes or max(1, len(stream))
    containers = []
    for raw in (stream[i: i + step] for i in range(0, len(stream), step)):
        packed = zlib.compress(raw)
        size = OBJ_HEADER_BASE_STRUCT.size + LOG_CONTAINER_STRUCT.size + len(packed)
        containers.append(OBJ_HEADER_BASE_STRUCT.pack(b"LOBJ", 16, 1, size, 10) + LOG_CONTAINER_STRUCT.pack(2, len(raw))
                          + packed + b"\0" * (size % 4))
    return header + b"".join(containers)


def _object(obj_type, record, timestamp, version=1, ten_us=False):
    head = (OBJ_HEADER_V1_STRUCT.pack(1 if ten_us else 2, 0, 0, timestamp) if version == 1
            else OBJ_HEADER_V2_STRUCT.pack(1 if ten_us else 2, 0, 0, timestamp))
    size = 16 + len(head) + len(record)
    return OBJ_HEADER_BASE_STRUCT.pack(b"LOBJ", 16 + len(head), version, size, obj_type) + head + record + \
        b"\0" * (size % 4)


@settings(max_examples=40, deadline=None)
@given(specs=st.lists(st.tuples(st.sampled_from([1, 86, 101, 96]), st.integers(1, 2), st.booleans(),
                          st.integers(0, 2**62), st.integers(0, 2**32 - 1), st.integers(0, 15),
                          st.integers(0, 64), st.integers(0, 0xFFFF), st.binary(min_size=64, max_size=64)),
                min_size=1, max_size=30), slice_rows=st.sampled_from([1, 4, 16384]))
def test_records_python_can_does_not_write_read_as_python_can_reads_them(tmp_path_factory, specs, slice_rows):
    """CAN_MESSAGE2, CAN_FD_MESSAGE_64 (valid bytes beyond the data too), version-2 headers,
    10-us timestamps, timestamps beyond 2**53 ns, and an object type python-can skips (the
    records parsed one, a few or all at a time)."""
    objects = []
    for obj_type, version, ten_us, ts, can_id, dlc, valid, fd_flags, data in specs:
        if obj_type in (1, 86):
            record = CAN_MSG_STRUCT.pack(1, fd_flags & 0x81, dlc, can_id, data[:8])
        elif obj_type == 101:
            record = CAN_FD_MSG_64_STRUCT.pack(1, dlc, valid, 0, can_id, 0, fd_flags << 4 & 0x7010 | 0x1000, 0, 0,
                                               0, 0, 0, fd_flags & 1, 0, 0) + data[: max(valid - 8, 0)]
        else:
            record = b"\0" * 40   # GLOBAL_MARKER-like: python-can yields nothing for it
        objects.append(_object(obj_type, record, ts, version, ten_us))
    path = tmp_path_factory.mktemp("rec") / "x.blf"
    path.write_bytes(_blf_file(objects))
    with mock.patch.object(blf_blocks, "SLICE_ROWS", slice_rows):
        got = _read(BlfBlocks(path))
    assert_same(got, FrameBlock.from_messages(can.BLFReader(path)))


@pytest.mark.parametrize("big_bytes", [100, 5000, 40000])
def test_an_object_longer_than_a_group_is_carried_whole_into_the_next(tmp_path, big_bytes):
    """An object (here one python-can skips, then CAN frames) cut across many small containers
    and groups is carried, whole, from group to group: longer than the room a group leaves in
    front for it (``HEADROOM``) as well as shorter."""
    assert 5000 > blf_blocks.HEADROOM
    frames = [_object(1, CAN_MSG_STRUCT.pack(1, 0, 8, 0x100 + i, bytes([i]) * 8), 10**6 * i) for i in range(50)]
    objects = frames[:20] + [_object(96, b"\xAB" * big_bytes, 10**6 * 20)] + frames[20:]
    path = tmp_path / "x.blf"
    path.write_bytes(_blf_file(objects, container_bytes=700))
    got = _read(BlfBlocks(path, group_bytes=1500))
    assert_same(got, FrameBlock.from_messages(can.BLFReader(path)))
    assert len(got) == 50


def test_a_damaged_blf_container_is_skipped_and_the_others_read(tmp_path):
    messages = [can.Message(timestamp=100 + i * 0.01, arbitration_id=0x10 + i % 5, data=bytes([i % 256]) * 8,
                            is_extended_id=False) for i in range(600)]
    path = tmp_path / "x.blf"
    _write_blf(path, messages, flush_every=100)   # six self-contained containers, as the recorder writes
    whole = FrameBlock.from_messages(can.BLFReader(path))
    data = bytearray(path.read_bytes())
    starts, pos = [], FILE_HEADER_SIZE
    while pos < len(data):
        starts.append(pos)
        size = struct.unpack_from("<L", data, pos + 8)[0]
        pos += size + size % 4
    assert len(starts) == 6
    data[starts[2] + 60] ^= 0x5A                  # a byte inside the third container's deflate stream
    path.write_bytes(bytes(data))
    reader = BlfBlocks(path)
    got = _read(reader)
    assert [d.what for d in reader.damaged] == ["container"]
    assert_same(got, whole.take(np.r_[0:200, 300:600]))
    # a broken object header between containers: skipped to the next container
    data = bytearray(path.read_bytes())
    data[starts[4]: starts[4] + 4] = b"XXXX"
    path.write_bytes(bytes(data))
    reader = BlfBlocks(path)
    got = _read(reader)
    assert [d.what for d in reader.damaged] == ["container", "bytes"]
    assert_same(got, whole.take(np.r_[0:200, 300:400, 500:600]))


def test_open_log_picks_the_reader_and_python_can_on_request(tmp_path):
    messages = [can.Message(timestamp=i, arbitration_id=i, data=b"\x01", is_extended_id=False) for i in range(5)]
    for suffix in (".blf", ".log", ".asc", ".csv"):
        path = tmp_path / f"x{suffix}"
        with can.Logger(path) as writer:
            for msg in messages:
                writer.on_message_received(msg)
        ref = _read(open_log(path, python_can=True))
        assert_same(_read(open_log(path)), ref)
        assert len(ref) == 5
    with pytest.raises(Exception, match="no such log file"):
        open_log(tmp_path / "missing.blf")


def _zlib_outcome(decompress, error, data):
    try:
        return "data", decompress(data)
    except error as exc:
        return "error", str(exc)


@settings(max_examples=300, deadline=None)
@given(raw=st.binary(max_size=3000), level=st.sampled_from([0, 1, 6, 9]),
       flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 7)), max_size=3),
       cut=st.one_of(st.none(), st.floats(0.0, 1.0)), garbage=st.binary(max_size=8),
       stated=st.one_of(st.none(), st.integers(0, 20000), st.just(2**32 - 1)))
def test_containers_inflate_as_python_cans_zlib_inflates_them(raw, level, flips, cut, garbage, stated):
    """blf_blocks.inflate (zlib-ng) gives what python-can's ``zlib.decompressobj().decompress``
    gives, on whole, bit-flipped, cut and garbage-followed streams: the same bytes, or an error
    with the same text (so a damaged container is skipped exactly where python-can fails),
    whatever uncompressed size the container states (the true one: None; a wrong or damaged one)."""
    from host_tools.canbus.blf_blocks import inflate, zlib_ng

    data = bytearray(zlib.compress(raw * 3, level))
    for at, bit in flips:
        data[at % len(data)] ^= 1 << bit
    data = bytes(data[: int(len(data) * cut)] if cut is not None else data) + garbage
    size = len(raw) * 3 if stated is None else stated
    assert _zlib_outcome(lambda d: inflate(d, size), zlib_ng.error, data) == \
        _zlib_outcome(lambda d: zlib.decompressobj().decompress(d), zlib.error, data)


def _write_set(folder, suffix, messages, max_bytes):
    """A set written by python-can's own rotating logger (parts renamed as it rotates)."""
    base = folder / f"x{suffix}"
    with can.SizedRotatingLogger(base, max_bytes=max_bytes) as logger:
        for msg in messages:
            logger.on_message_received(msg)
    return base


@settings(settings.get_profile("readers"))
@given(messages=frames(max_size=120), max_bytes=st.sampled_from([300, 1500, 6000]),
       suffix=st.sampled_from([".blf", ".log"]), cut=st.one_of(st.none(), st.tuples(st.booleans(), st.floats(0, 1))))
def test_a_rotated_set_reads_as_one_stream_as_python_can_reads_it(tmp_path_factory, messages, max_bytes, suffix,
                                                                  cut):
    """open_log of a set's base name: the vectorised readers file after file give what python-can's
    path gives (both through rotated.SetStream), and that is python-can's own readers on each file
    in turn, up to where both stop; a cut last or middle file stops both at the same frame."""
    from host_tools.canbus.rotated import log_set

    base = _write_set(tmp_path_factory.mktemp("set"), suffix, messages, max_bytes)
    files = log_set(base)
    if cut is not None and len(files) > 1:
        victim = files[-1] if cut[0] else files[len(files) // 2 - 1]
        data = victim.read_bytes()
        victim.write_bytes(data[: int(len(data) * cut[1])])
    ref, ref_stop = _vector_prefix(open_log(base, python_can=True))
    got, got_stop = _vector_prefix(open_log(base))
    assert_same(got, ref)
    assert got_stop == ref_stop
    each = []
    for file in files:
        try:
            each.extend(can.LogReader(file))
        except Exception:  # noqa: BLE001 - python-can's own reader on a file cut on purpose
            break
    independent = FrameBlock.from_messages(each)
    assert_same(ref, independent.take(slice(0, len(ref))))
    if cut is None and all(b.timestamp >= a.timestamp for a, b in zip(messages, messages[1:])):
        assert ref_stop is None and len(ref) == len(messages)

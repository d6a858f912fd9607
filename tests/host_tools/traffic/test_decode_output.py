"""host_tools.traffic.decode.output: the spool (held in memory up to a budget, spilled to disk
past it) and the .npz writer (laid out in advance, written in a few writes, zlib-ng's CRC-32).
Equality is the contract: the decoded content is the same wherever the spool kept its columns,
and the same as before the spool held them in memory (digests taken with the spool-on-disk
writer, main at 96f7f3e); the archive is byte for byte the one zipfile writes."""

import hashlib
import io
import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from zlib_ng import zlib_ng

from host_tools.contract.dbc import load_database
from host_tools.exceptions import CommandError
from host_tools.outputs import OutputSet
from host_tools.traffic.decode import output
from host_tools.traffic.decode.decoder import decode_log
from host_tools.traffic.decode.output import Spool
from tests.helpers.synth_frames import encoded_frame, imu_stream, recorded

DB = load_database()


def _logs():
    """Logs with every kind of column: classic with a loss, a corrupt frame, status and unknown
    IDs (.blf); FD (.log); a device reboot (the stream again from counter 0, .log)."""
    classic = [m for i, m in enumerate(imu_stream(3000, "classic")) if not 4000 <= i < 4420]
    bad = classic[777]
    classic[777] = can.Message(timestamp=bad.timestamp, arbitration_id=bad.arbitration_id,
                               data=bytes([bad.data[0] ^ 0xFF]) + bytes(bad.data[1:]), is_extended_id=False)
    classic += [encoded_frame("DeviceStatus", {"State": 2, "CycleCount": i}, i % 16, 1.0 + i) for i in range(20)]
    classic += [can.Message(timestamp=20.0, arbitration_id=0x555, data=b"\x01\x02", is_extended_id=False)]
    first = list(imu_stream(1500, "classic"))
    again = list(imu_stream(1500, "classic", t0=first[-1].timestamp + 3.0, seed=1))
    return {"classic.blf": classic, "fd.log": list(imu_stream(2000, "fd")), "reboot.log": first + again}


def _content(path):
    """{member: sha256 of its dtype, shape and data} of a decoded .npz (source_log, a path, left out)."""
    with zipfile.ZipFile(path) as archive:
        assert archive.testzip() is None
    digests = {}
    with np.load(path, allow_pickle=False) as npz:
        for key in npz.files:
            if key != "source_log":
                value = npz[key]
                digests[key] = hashlib.sha256(f"{value.dtype.str}{value.shape}".encode()
                                              + np.ascontiguousarray(value).tobytes()).hexdigest()
    return digests


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    return {name: recorded(folder / name, frames) for name, frames in _logs().items()}


# sha256 of the sorted {member: content digest} of each log's decode (with, without the raw IMU
# messages), taken with main at 96f7f3e (the spool on disk, zlib's CRC), before this writer.
PINNED = {
    ("classic.blf", True): "00fcd612020112508063fe56d1f566680e2924e181c781d3ead08ed02e216130",
    ("classic.blf", False): "5e25a4a8832ecadff208236c2ac5cbc0866bb83e3dfe248fcf563c173f2e376a",
    ("fd.log", True): "b1e779855818e330d5bdf849106eefa49a729e6c31454f71d72349e5efb587eb",
    ("fd.log", False): "132b30580fa5c719fb97a1a538e7f6aaaf322e8371b5f705bff7cd4af4572c59",
    ("reboot.log", True): "1a4f7170e55faabe65fa011685d14608e1aa58711db722c2d7b60fe4bd56a1bd",
    ("reboot.log", False): "b9a549786dd7e69132377194382219c6cf96ba65736a9511f59c211d0ff591d8",
}


def _pinned_digest(content):
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


@pytest.mark.parametrize("name, raw", sorted(PINNED))
def test_the_content_is_what_it_was_whether_held_or_spilled(logs, name, raw, tmp_path, monkeypatch):
    """Held in memory (the default budget), spilled at every append (budget 0) and spilled now
    and then (budgets that cut the columns at odd rows): the same content, that of before."""
    made, mkdtemp = [], tempfile.mkdtemp
    monkeypatch.setattr(tempfile, "mkdtemp", lambda **kw: made.append(mkdtemp(**kw)) or made[-1])
    monkeypatch.setattr(output, "_READ_BACK_BYTES", 1000)   # (the spilled rows: many reused blocks a column)
    contents = {}
    for budget in (None, 0, 10_000, 100_003):
        if budget is not None:
            monkeypatch.setattr(output, "SPOOL_MEMORY_BYTES", budget)
        summary = decode_log(logs[name], tmp_path / "d.npz", DB, keep_imu_messages=raw)
        contents[budget] = _content(tmp_path / "d.npz")
        assert bool(made) == (budget is not None), budget    # a spill folder only when the budget is passed
        assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]   # and removed after
        made.clear()
    assert _pinned_digest(contents[None]) == PINNED[name, raw]
    for budget, content in contents.items():
        assert content == contents[None], budget
    if name == "reboot.log":
        assert len(summary.reboots) == 1
    if name == "classic.blf":
        assert summary.gaps and summary.missing_by_reason["crc"] == 1


def test_the_csv_tables_are_the_same_held_or_spilled(logs, tmp_path, monkeypatch):
    held = tmp_path / "held"
    spilled = tmp_path / "spilled"
    for folder, budget in ((held, None), (spilled, 5_000)):
        folder.mkdir()
        if budget is not None:
            monkeypatch.setattr(output, "SPOOL_MEMORY_BYTES", budget)
        decode_log(logs["classic.blf"], folder / "run.csv", DB)
    names = sorted(p.name for p in held.iterdir())
    assert "run.imu.csv" in names and "run.DeviceStatus.csv" in names
    assert names == sorted(p.name for p in spilled.iterdir())
    for name in names:
        assert (held / name).read_bytes() == (spilled / name).read_bytes(), name


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=12), st.integers(0, 2_000), st.integers(1, 50),
       st.data())
def test_spool_rows_are_the_appended_rows_in_order(tmp_path_factory, chunks, budget, rows, data):
    """Two columns (one of rows of 3) appended in chunks, spilled whenever ``budget`` bytes are
    held: every range of rows reads back as appended, in pieces and in blocks of ``rows``."""
    folder = tmp_path_factory.mktemp("spool")
    with Spool(folder, memory_bytes=budget) as spool:
        spool.ensure("a", np.int64)
        expected_a, expected_b = [], []
        for first, n in zip(np.cumsum([0, *chunks]), chunks):
            a = np.arange(first, first + n, dtype=np.int64)
            b = (np.arange(3 * first, 3 * (first + n)) % 2 == 0).reshape(n, 3)
            spool.append("a", a)
            spool.append("b", b)
            expected_a.append(a.copy())
            expected_b.append(b.copy())
        expected_a, expected_b = np.concatenate(expected_a), np.concatenate(expected_b)
        assert spool.columns["a"][2] == len(expected_a) == spool.columns["b"][2]
        assert spool.crc32("a") == zlib.crc32(expected_a.tobytes())   # as the zip format has it
        assert spool.crc32("b") == zlib.crc32(expected_b.tobytes())
        start = data.draw(st.integers(0, len(expected_a)))
        stop = data.draw(st.integers(start, len(expected_a)))
        reuse = data.draw(st.sampled_from([1, 7, 48, 1000]))
        for key, expected in (("a", expected_a), ("b", expected_b)):
            pieces = list(spool.pieces(key, start, stop))
            assert all(len(p) for p in pieces)
            np.testing.assert_array_equal(np.concatenate([expected[:0], *pieces]), expected[start:stop])
            reused = [p.copy() for p in spool.pieces(key, start, stop, reuse_bytes=reuse)]   # (each valid until the next)
            np.testing.assert_array_equal(np.concatenate([expected[:0], *reused]), expected[start:stop])
            blocks = list(spool.blocks(key, rows, start, stop))
            assert [len(b) for b in blocks[:-1]] == [rows] * (len(blocks) - 1)
            np.testing.assert_array_equal(np.concatenate([expected[:0], *blocks]), expected[start:stop])
        spilled = list(folder.iterdir())
    assert list(folder.iterdir()) == []
    assert bool(spilled) == (budget < (expected_a.nbytes + expected_b.nbytes) and len(expected_a) > 0)


def test_the_spool_holds_arrays_read_only_and_copies_a_small_view_of_a_large_one(tmp_path):
    with Spool(tmp_path) as spool:
        mine = np.arange(10.0)
        spool.append("x", mine)
        with pytest.raises(ValueError):
            mine[0] = 1.0                        # held, not copied: a later change would change the output
        large = np.arange(1000.0)
        spool.append("x", large[:10])            # holding the view would hold 8 kB for 80 bytes
        held = list(spool.pieces("x"))
        assert np.shares_memory(held[0], mine) and not np.shares_memory(held[1], large)
        with pytest.raises(ValueError, match="float64"):
            spool.append("x", np.arange(3))


def test_spilled_rows_read_back_with_reuse_bytes_come_in_one_reused_buffer(tmp_path):
    """No fresh memory a block: every spilled piece is a view of the first one's buffer, of at
    most ``reuse_bytes`` (whole rows), the rows right as each is drawn; then the held rows."""
    with Spool(tmp_path, memory_bytes=0) as spool:
        for first in range(0, 1000, 100):
            spool.append("x", np.arange(3 * first, 3 * (first + 100), dtype=np.int64).reshape(100, 3))
        spool.memory_bytes = 1 << 20
        spool.append("x", np.full((5, 3), -1, np.int64))                    # held
        pieces, rows = [], []
        for piece in spool.pieces("x", 10, 1005, reuse_bytes=1000):     # 41 rows of 24 bytes a block
            pieces.append(piece)
            rows.append(piece.copy())
        assert [len(p) for p in pieces] == [41] * 24 + [6, 5]
        assert all(np.shares_memory(p, pieces[0]) for p in pieces[:25]) and not np.shares_memory(pieces[25], pieces[0])
        np.testing.assert_array_equal(np.concatenate(rows[:25]), np.arange(30, 3000).reshape(-1, 3))
        np.testing.assert_array_equal(rows[25], np.full((5, 3), -1))


def test_a_spill_that_cannot_be_written_is_one_line(tmp_path):
    """The output's folder removed during the decode: the first spill cannot make its folder."""
    with Spool(tmp_path / "removed", memory_bytes=100) as spool:
        spool.append("x", np.arange(10.0))
        with pytest.raises(CommandError, match=r"removed: cannot write there: No such file or directory$"):
            spool.append("x", np.arange(10.0))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=5000), st.binary(max_size=5000), st.integers(0, 2**32 - 1))
def test_zlib_ng_crc32_is_zlibs_and_combines_as_the_concatenation(data, more, start):
    """The .npz's CRC-32 comes from zlib-ng: the same function as zlib's (the zip format's), and
    a column's (taken as its rows were appended) combined after the .npy header's."""
    assert zlib_ng.crc32(data, start) == zlib.crc32(data, start)
    assert zlib_ng.crc32(memoryview(data)) == zlib.crc32(data)
    assert zlib_ng.crc32_combine(zlib.crc32(data), zlib.crc32(more), len(more)) == zlib.crc32(data + more)


def _as_zipfile_writes_it(path: Path, into: Path) -> bytes:
    """The archive zipfile writes of ``path``'s members (same names, dates, order and bytes),
    each through ``ZipFile.open(info, "w", force_zip64=True)``, as write_npz did before."""
    with zipfile.ZipFile(path) as archive, zipfile.ZipFile(into, "w", zipfile.ZIP_STORED) as rewritten:
        for info in archive.infolist():
            with rewritten.open(zipfile.ZipInfo(info.filename, info.date_time), "w", force_zip64=True) as f:
                f.write(archive.read(info))
    return into.read_bytes()


@pytest.mark.parametrize("budget", [None, 0, 10_000])
def test_the_npz_is_byte_for_byte_the_archive_zipfile_writes(logs, tmp_path, monkeypatch, budget):
    """Held or spilled: zipfile's archive, local headers (zip64), data and central directory
    (zipfile's own, given the members already written: write_npz's ``_central_directory``)."""
    if budget is not None:
        monkeypatch.setattr(output, "SPOOL_MEMORY_BYTES", budget)
    monkeypatch.setattr(output, "_READ_BACK_BYTES", 1000)
    decode_log(logs["reboot.log"], tmp_path / "d.npz", DB)
    with zipfile.ZipFile(tmp_path / "d.npz") as archive:
        assert archive.testzip() is None                  # every member's CRC, by zlib
        assert all(info.compress_type == zipfile.ZIP_STORED for info in archive.infolist())
        assert len(archive.infolist()) > 100
    assert (tmp_path / "d.npz").read_bytes() == _as_zipfile_writes_it(tmp_path / "d.npz", tmp_path / "z.npz")


@pytest.mark.parametrize("value", [np.asarray(3.5), np.asarray("ImuClassicX"), np.arange(7), np.zeros((0, 3)),
                                   np.array(["lost", "crc"]), np.ones((2, 3), bool), np.arange(12.0).reshape(3, 4).T,
                                   np.arange(12).reshape(3, 4)[:, ::2], np.asarray(2**40, np.int64)])
def test_a_scalar_member_is_np_saves_file(value):
    saved = io.BytesIO()
    np.save(saved, value, allow_pickle=False)
    assert output._npy_file(value) == saved.getvalue()


def test_an_object_array_is_refused_as_np_save_refuses_it():
    with pytest.raises(ValueError, match="object"):
        output._npy_file(np.array([None, 1], dtype=object))


def test_short_writes_are_carried_on_until_every_byte_is_written(tmp_path, monkeypatch):
    """``os.writev`` may write less than asked (a signal, a file system's limit per call)."""
    real, calls = os.writev, []

    def short(fd, buffers):
        calls.append(len(buffers))
        return real(fd, [memoryview(b"".join(bytes(b) for b in buffers))[:7]])
    monkeypatch.setattr(os, "writev", short)
    monkeypatch.setattr(output, "_IOV_MAX", 2)
    buffers = [b"header", output._bytes_of(np.arange(5.0)), b"", output._bytes_of(np.ones((2, 3), bool)), b"end"]
    expected = b"".join(bytes(b) for b in buffers)
    with open(tmp_path / "f", "wb") as f:
        output._write_all(f.fileno(), buffers)
    assert (tmp_path / "f").read_bytes() == expected
    assert len(calls) >= len(expected) / 7 and max(calls) == 2   # (IOV_MAX buffers a call at most)


def test_members_past_4_gib_are_found_by_zipfile(tmp_path):
    """A member larger than 4 GiB and one starting past 4 GiB (a day-long log's .npz): the
    central directory's zip64 records, zipfile's, read back (a sparse file: no data written)."""
    infos = [zipfile.ZipInfo(name, (2026, 12, 16, 1, 0, 0)) for name in ("big.npy", "after.npy")]
    offset = 0
    for info, size in zip(infos, (5 << 30, 10)):
        info.file_size = info.compress_size = size
        info.header_offset, info.CRC = offset, 0
        offset += len(info.FileHeader(True)) + size
    path = tmp_path / "sparse.npz"
    with open(path, "wb") as f:
        for info in infos:
            f.seek(info.header_offset)
            f.write(info.FileHeader(True))
        f.seek(offset)
        f.write(output._central_directory(infos, offset))
    with zipfile.ZipFile(path) as archive:
        assert [(i.filename, i.file_size, i.header_offset) for i in archive.infolist()] == \
            [(i.filename, i.file_size, i.header_offset) for i in infos]


@pytest.mark.parametrize("budget", [None, 0])
def test_the_npz_temporary_is_opened_untruncated_with_its_whole_size_reserved(logs, tmp_path, monkeypatch,
                                                                              budget):
    """Through ``OutputSet.open``: the temporary is not truncated (an ext4 file truncated, even
    empty, allocates all its blocks at close), and its final size is reserved up front (so
    neither its close nor the replace of an earlier output has blocks left to allocate)."""
    if budget is not None:
        monkeypatch.setattr(output, "SPOOL_MEMORY_BYTES", budget)
    opened, real = [], OutputSet.open

    def spying(self, path, mode="wb", size=None, **kwargs):
        temporary = self.temporary(path)
        os.utime(temporary, (0, 0))
        f = real(self, path, mode, **kwargs)           # (reserving the size sets the mtime: after)
        opened.append((Path(path).name, os.stat(temporary).st_mtime, size))
        os.posix_fallocate(f.fileno(), 0, size)
        return f
    monkeypatch.setattr(OutputSet, "open", spying)
    out = tmp_path / "d.npz"
    out.write_bytes(b"an earlier output")
    decode_log(logs["classic.blf"], out, DB)
    assert opened == [("d.npz", 0, out.stat().st_size)]
    np.load(out)["imu_dtheta_rad"]

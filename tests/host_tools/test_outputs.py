"""host_tools.outputs: the permissions of what a command writes; writing a temporary through
``OutputSet.open`` (not truncated, its size reserved)."""

import errno
import os
import stat

import pytest

from host_tools.outputs import OutputSet


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_new_output_gets_the_mode_the_umask_gives_not_mkstemps_0600(tmp_path):
    old = os.umask(0o022)
    try:
        target = tmp_path / "result.npz"
        with OutputSet() as out:
            out.add(target)
            out.temporary(target).write_bytes(b"data")
        assert target.read_bytes() == b"data"
        assert _mode(target) == 0o644
    finally:
        os.umask(old)


def test_a_replaced_output_keeps_the_mode_of_the_file_it_replaces(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old")
    os.chmod(target, 0o640)
    with OutputSet() as out:
        out.add(target)
        out.temporary(target).write_text("new")
    assert target.read_text() == "new"
    assert _mode(target) == 0o640


def _untouched_since_epoch(path) -> bool:
    """Whether ``path``'s mtime is still the epoch it was set to (truncating a file, even an
    empty one, sets it: ``open(path, "wb")`` does)."""
    return os.stat(path).st_mtime == 0


def test_open_does_not_truncate_the_temporary_where_open_w_does(tmp_path):
    """A truncated file costs ext4 a forced block allocation at close (auto_da_alloc): the
    temporary ``add`` made empty is opened as it is, keeping the mode ``add`` gave it."""
    target = tmp_path / "d.npz"
    with OutputSet() as out:
        out.add(target)
        temporary = out.temporary(target)
        mode = _mode(temporary)
        os.utime(temporary, (0, 0))
        open(temporary, "wb").close()
        assert not _untouched_since_epoch(temporary)          # the control: open "wb" truncates
        os.utime(temporary, (0, 0))
        with out.open(target) as f:
            assert _untouched_since_epoch(temporary) and f.tell() == 0
            f.write(b"data")
        assert _mode(temporary) == mode
    assert target.read_bytes() == b"data"


def test_open_reserves_the_size_asked_and_empties_a_temporary_written_before(tmp_path):
    target, table = tmp_path / "d.npz", tmp_path / "t.csv"
    with OutputSet() as out:
        out.add(target)
        out.add(table)
        out.temporary(target).write_bytes(b"x" * 100)       # a writer that wrote it before
        with out.open(target, size=5) as f:
            assert os.fstat(f.fileno()).st_size == 5 and f.tell() == 0
            f.write(b"abcde")
        out.temporary(table).unlink()                        # removed meanwhile: made again, as open "w" does
        with out.open(table, "w", newline="") as f:
            f.write("a,b\r\n")
        with pytest.raises(ValueError, match="'ab'"):
            out.open(table, "ab")
    assert target.read_bytes() == b"abcde"
    assert table.read_bytes() == b"a,b\r\n"


def test_open_on_a_file_system_that_cannot_reserve_writes_as_it_goes_and_a_full_one_fails(tmp_path, monkeypatch):
    target = tmp_path / "d.npz"

    def cannot(fd, offset, size):
        raise OSError(errno.EOPNOTSUPP, os.strerror(errno.EOPNOTSUPP))
    with OutputSet() as out:
        out.add(target)
        monkeypatch.setattr(os, "posix_fallocate", cannot)
        with out.open(target, size=4) as f:
            f.write(b"data")
    assert target.read_bytes() == b"data"

    def full(fd, offset, size):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(os, "posix_fallocate", full)
    with pytest.raises(OSError, match="No space left"), OutputSet() as out:
        out.add(target)
        out.open(target, size=4)
    assert target.read_bytes() == b"data"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]

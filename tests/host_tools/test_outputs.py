"""host_tools.outputs: the permissions of what a command writes."""

import os
import stat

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

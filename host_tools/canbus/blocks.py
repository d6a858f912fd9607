"""Any log as FrameBlocks: the vectorised readers for .blf and .log, python-can's for the rest.

``open_log(path)`` checks the path and returns an iterable of
:class:`~host_tools.canbus.frames.FrameBlock` with a ``damaged`` list (the stretches
a reader skipped, :class:`~host_tools.canbus.frames.Damage`); iterating it raises
:class:`~host_tools.canbus.frames.LogReadError` after the last readable frame when
the log stops early (a cut last line or container; any error of python-can's reader).

- ``.blf``: :class:`~host_tools.canbus.blf_blocks.BlfBlocks`;
- ``.log``: :class:`~host_tools.canbus.candump_blocks.CandumpBlocks`;
- ``.mf4``: :class:`~host_tools.canbus.mf4_blocks.Mf4Blocks` (asammdf's columns; python-can's
  reader where it cannot vouch for the same frames);
- ``.asc``, ``.csv``, ``.trc``, ``.db``, gzipped text, and a rotated set of
  any format (``formats.log_set``): python-can's ``LogReader`` through
  :func:`host_tools.canbus.logs.read_log` (:class:`~host_tools.canbus.message_blocks.MessageBlocks`;
  imported only then: ``import can`` pulls asammdf and pandas when the mf4 extra is
  installed). These stop at the first unreadable record, as python-can does.

The vectorised readers give, field for field, what python-can's readers give
(tests/host_tools/canbus/test_log_blocks.py, test_mf4_blocks.py).
"""

from __future__ import annotations

from pathlib import Path

from host_tools.canbus.blf_blocks import BlfBlocks
from host_tools.canbus.candump_blocks import CandumpBlocks
from host_tools.canbus.follow import Follow
from host_tools.canbus.formats import check_content, log_set, read_suffix
from host_tools.canbus.message_blocks import MessageBlocks
from host_tools.canbus.mf4_blocks import Mf4Blocks
from host_tools.exceptions import UsageError

VECTORISED = {".blf": BlfBlocks, ".log": CandumpBlocks, ".mf4": Mf4Blocks}
FOLLOWABLE = (".blf", ".log")


def open_log(path: str | Path, follow: Follow | None = None, python_can: bool = False):
    """The FrameBlocks of the log at ``path`` (see the module docstring).

    ``follow``: decode a log still being written (FOLLOWABLE formats only); ``python_can``:
    read with python-can's reader whatever the format (the reference path).
    UsageError for an unsupported suffix or a missing file.
    """
    path = Path(path)
    suffix = read_suffix(path)
    if not path.is_file():
        raise UsageError(f"{path}: no such log file")
    check_content(path, suffix)              # another format under this suffix: one line, not a parse
    rotated = _rotated(path)
    if follow is not None:
        if suffix not in FOLLOWABLE or rotated or python_can:
            raise UsageError(f"{path}: --follow reads .blf and .log logs only, not a rotated set")
        return VECTORISED[suffix](path, follow=follow)
    if python_can or suffix not in VECTORISED or rotated:
        return MessageBlocks(path)
    return VECTORISED[suffix](path)


def _rotated(path: Path) -> bool:
    """True when ``path`` is the base of a set rotated by ``record --rotate``: python-can's
    reader (``read_log``) reads the set as one stream; the vectorised readers read one file."""
    return len(log_set(path)) > 1


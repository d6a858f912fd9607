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
- ``.asc``, ``.csv``, ``.trc``, ``.db``, gzipped text: python-can's ``LogReader`` through
  :func:`host_tools.canbus.logs.read_log` (:class:`~host_tools.canbus.message_blocks.MessageBlocks`;
  imported only then: ``import can`` pulls asammdf and pandas when the mf4 extra is
  installed). These stop at the first unreadable record, as python-can does;
- a set rotated by ``record --rotate`` (given its base name): its files one after the
  other through the reader of their format, as one stream
  (:class:`~host_tools.canbus.rotated.SetStream`: order, missing parts, damage rules).

The vectorised readers give, field for field, what python-can's readers give
(tests/host_tools/canbus/test_log_blocks.py, test_mf4_blocks.py).
"""

from __future__ import annotations

from pathlib import Path

from host_tools.canbus.blf_blocks import BlfBlocks
from host_tools.canbus.candump_blocks import CandumpBlocks
from host_tools.canbus.follow import Follow
from host_tools.canbus.formats import read_suffix
from host_tools.canbus.frames import FrameBlock
from host_tools.canbus.message_blocks import MessageBlocks
from host_tools.canbus.mf4_blocks import Mf4Blocks
from host_tools.canbus.rotated import FollowedSet, SetStream, check_log, earlier_parts
from host_tools.exceptions import UsageError

VECTORISED = {".blf": BlfBlocks, ".log": CandumpBlocks, ".mf4": Mf4Blocks}
FOLLOWABLE = (".blf", ".log")
BLF_HEADER_BYTES = 144      # python-can's FILE_HEADER_SIZE: the header (padded) BLFWriter writes first


def open_log(path: str | Path, follow: Follow | None = None, python_can: bool = False):
    """The FrameBlocks of the log at ``path`` (see the module docstring).

    ``follow``: decode a log still being written (FOLLOWABLE formats only; one not there yet is
    waited for as the follow's idle time allows), a rotating set into each next file; ``python_can``:
    read with python-can's reader whatever the format (the reference path).
    UsageError for an unsupported suffix or a missing file.
    """
    path = Path(path)
    suffix = read_suffix(path)
    if follow is not None:       # a recording not started yet (the recorder's first frame makes the log)
        while not path.exists() and not earlier_parts(path) and path.parent.is_dir() and follow.wait():
            pass
    files, problem = check_log(path)
    reader = MessageBlocks if python_can or suffix not in VECTORISED else VECTORISED[suffix]
    if follow is not None:
        if suffix not in FOLLOWABLE or python_can:
            raise UsageError(f"{path}: --follow reads .blf and .log logs only")
        return FollowedSet(path, reader, follow, measure, header_bytes=BLF_HEADER_BYTES if suffix == ".blf" else 0)
    if len(files) == 1 and problem is None:
        return reader(path)
    return SetStream(path, files, problem, reader, measure)


def measure(block: FrameBlock) -> tuple[int, float | None, float | None]:
    """(frames, first timestamp, last timestamp) of a block (``SetStream``'s measure)."""
    if not len(block):
        return 0, None, None
    return len(block), float(block.timestamp_s[0]), float(block.timestamp_s[-1])

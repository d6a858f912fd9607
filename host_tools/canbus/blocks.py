"""Any log as FrameBlocks: the vectorised readers for .blf and .log, python-can's for the rest.

``open_log(path)`` checks the path and returns an iterable of
:class:`~host_tools.canbus.frames.FrameBlock` with a ``damaged`` list (the stretches
a reader skipped, :class:`~host_tools.canbus.frames.Damage`); iterating it raises
:class:`~host_tools.canbus.frames.LogReadError` after the last readable frame when
the log stops early (a cut last line or container; any error of python-can's reader).

- ``.blf``: :class:`~host_tools.canbus.blf_blocks.BlfBlocks`;
- ``.log``: :class:`~host_tools.canbus.candump_blocks.CandumpBlocks`;
- ``.asc``, ``.csv``, ``.mf4``, ``.trc``, ``.db``, gzipped text: python-can's ``LogReader``
  through :func:`host_tools.canbus.logs.read_log`, ``MESSAGE_BLOCK`` messages to a block
  (imported only then: ``import can`` pulls asammdf and pandas when the mf4 extra is
  installed). These stop at the first unreadable record, as python-can does;
- a set rotated by ``record --rotate`` (given its base name): its files one after the
  other through the reader of their format, as one stream
  (:class:`~host_tools.canbus.rotated.SetStream`: order, missing parts, damage rules).

Both vectorised readers give, field for field, what python-can's readers give
(tests/host_tools/canbus/test_log_blocks.py).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from host_tools.canbus.blf_blocks import BlfBlocks
from host_tools.canbus.candump_blocks import CandumpBlocks
from host_tools.canbus.follow import Follow
from host_tools.canbus.formats import read_suffix
from host_tools.canbus.frames import Damage, FrameBlock, LogReadError
from host_tools.canbus.rotated import SetStream, check_log
from host_tools.exceptions import UsageError

MESSAGE_BLOCK = 100_000
VECTORISED = {".blf": BlfBlocks, ".log": CandumpBlocks}


class MessageBlocks:
    """python-can's reader (``read_log``) for one file of any format, its messages gathered into blocks."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.damaged: list[Damage] = []

    def __iter__(self) -> Iterator[FrameBlock]:
        from host_tools.canbus.logs import read_log

        messages = []
        try:
            for msg in read_log(self.path, whole_set=False):
                messages.append(msg)
                if len(messages) >= MESSAGE_BLOCK:
                    yield FrameBlock.from_messages(messages)
                    messages = []
        except LogReadError:
            if messages:     # the frames read before it, then the error
                yield FrameBlock.from_messages(messages)
            raise
        if messages:
            yield FrameBlock.from_messages(messages)


def measure(block: FrameBlock) -> tuple[int, float | None, float | None]:
    """(frames, first timestamp, last timestamp) of a block."""
    if not len(block):
        return 0, None, None
    return len(block), float(block.timestamp_s[0]), float(block.timestamp_s[-1])


def open_log(path: str | Path, follow: Follow | None = None, python_can: bool = False):
    """The FrameBlocks of the log at ``path`` (see the module docstring).

    ``follow``: decode a log still being written (.blf and .log only); ``python_can``:
    read with python-can's reader whatever the format (the reference path).
    UsageError for an unsupported suffix or a missing file.
    """
    path = Path(path)
    suffix = read_suffix(path)
    files, problem = check_log(path)
    vectorised = not python_can and suffix in VECTORISED
    if follow is not None and not vectorised:
        raise UsageError(f"{path}: --follow reads .blf and .log logs only")
    if follow is not None:
        if len(files) > 1 or problem:
            raise UsageError(f"{path}: --follow reads one file, not a rotated set")
        return VECTORISED[suffix](path, follow=follow)
    if len(files) == 1 and problem is None:
        return VECTORISED[suffix](path) if vectorised else MessageBlocks(path)
    return SetStream(path, files, problem, VECTORISED[suffix] if vectorised else MessageBlocks, measure)

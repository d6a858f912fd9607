"""python-can's reader path as FrameBlocks: the reference every vectorised reader equals.

:class:`MessageBlocks` reads any log python-can reads through
:func:`host_tools.canbus.logs.read_log` (imported only when iterated: ``import can``
pulls asammdf and pandas when the mf4 extra is installed) and gathers its messages
``MESSAGE_BLOCK`` at a time into :class:`~host_tools.canbus.frames.FrameBlock`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from host_tools.canbus.frames import Damage, FrameBlock, LogReadError

MESSAGE_BLOCK = 100_000


class MessageBlocks:
    """python-can's reader (``read_log``) for one file of any format (one file of a rotated set
    too: ``rotated.SetStream`` reads the set), its messages gathered into blocks."""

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

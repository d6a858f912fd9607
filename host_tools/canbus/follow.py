"""Reading a log that is still being written (``rins-host decode --follow``).

A reader that reaches the end of the data written so far asks :meth:`Follow.wait`
whether to look again: it waits ``poll_s`` and says yes, until the file has not grown
for ``idle_s`` seconds (the recording ended) or ``stop`` is set (Ctrl-C, SIGTERM).
A last line or container still incomplete then is reported as cut, like a file cut
by a killed recorder. A file that became shorter than what was read of it (``shrunk``:
truncated, or a new recording started under its name in place) ends the reading there,
reported as a cut: what follows is not the recording that was being read.
"""

from __future__ import annotations

import os
import threading
import time

DEFAULT_POLL_S = 0.2
DEFAULT_IDLE_S = 5.0


class Follow:
    """When to look again for more data (see the module docstring)."""

    def __init__(self, idle_s: float = DEFAULT_IDLE_S, poll_s: float = DEFAULT_POLL_S,
                 stop: threading.Event | None = None):
        self.idle_s = idle_s
        self.poll_s = poll_s
        self.stop = stop or threading.Event()
        self._grew_at = time.monotonic()

    def grew(self) -> None:
        """The reader found new data."""
        self._grew_at = time.monotonic()

    def wait(self) -> bool:
        """Wait for more data; False when it is time to give up."""
        if self.stop.is_set() or time.monotonic() - self._grew_at >= self.idle_s:
            return False
        return not self.stop.wait(self.poll_s)


def shrunk(f) -> str | None:
    """Why the followed file ``f`` cannot be read on, or None: it is now shorter than the bytes
    read of it (its position), so it was truncated or written again from its start meanwhile,
    and the bytes at the position are not the recording's next ones."""
    read, size = f.tell(), os.fstat(f.fileno()).st_size
    if size >= read:
        return None
    return (f"the log shrank to {size} bytes while it was followed, below the {read} bytes read "
            "(truncated, or a new recording started in it): stopped there")

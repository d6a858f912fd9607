"""Reading a log that is still being written (``rins-host decode --follow``).

A reader that reaches the end of the data written so far asks :meth:`Follow.wait`
whether to look again: it waits ``poll_s`` and says yes, until the file has not grown
for ``idle_s`` seconds (the recording ended) or ``stop`` is set (Ctrl-C, SIGTERM).
A last line or container still incomplete then is reported as cut, like a file cut
by a killed recorder.
"""

from __future__ import annotations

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

"""What SIGINT (Ctrl-C) and SIGTERM do while a block runs.

A command holding a bus or a log open stops the same clean way whether the user presses
Ctrl-C or a supervisor sends SIGTERM; SIGINT is installed explicitly because a job a
non-interactive shell starts in the background inherits SIGINT ignored. Only the main
thread can install handlers; elsewhere the block runs unchanged.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def on_stop_signals(handler: Callable[[int, object], None]):
    """Within the block, ``handler(signum, frame)`` runs on SIGINT and SIGTERM; the previous
    handlers are back after it (a no-op outside the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def stop_on_signals():
    """Within the block, SIGINT (Ctrl-C) and SIGTERM both raise KeyboardInterrupt: run, record,
    send, live inspect and monitor, and decode (not following) stop the same clean way (the CLI
    says "interrupted", exit 130; what the block opened is closed, and temporaries removed, on
    the way out)."""

    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt

    return on_stop_signals(raise_interrupt)

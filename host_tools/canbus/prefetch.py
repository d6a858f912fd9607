"""An iterator run on a thread of its own, a few items ahead of its caller.

What the log readers do per block is mostly zlib and numpy work, which releases the
GIL: on a second core it runs beside the caller's (the decoder's) work instead of
before it. :func:`prefetch` keeps at most ``depth`` items waiting, hands the iterator's
exception to the caller after the items before it, and stops the thread when the
caller stops iterating (``close``, an exception, garbage collection).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from typing import TypeVar

T = TypeVar("T")
_END = object()
POLL_S = 0.1      # how often a producer waiting on a full queue looks whether the caller left


def prefetch(items: Iterator[T], depth: int) -> Iterator[T]:
    """The items of ``items`` (iterated on a new thread), in order, at most ``depth`` ahead."""
    waiting: queue.Queue = queue.Queue(depth)
    stop = threading.Event()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                waiting.put(entry, timeout=POLL_S)
                return True
            except queue.Full:
                pass
        return False

    def run() -> None:
        try:
            for item in items:
                if not put((item, None)):
                    return
            put((_END, None))
        except BaseException as exc:       # handed to the caller, raised there
            put((_END, exc))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()                     # a generator's own clean-up runs on the thread that ran it

    thread = threading.Thread(target=run, name="prefetch", daemon=True)
    thread.start()
    try:
        while True:
            try:   # woken every POLL_S: a signal's Python handler runs only on this (the main) thread,
                # and Ctrl-C while following is what tells the producer to stop waiting for data
                item, exc = waiting.get(timeout=POLL_S)
            except queue.Empty:
                continue
            if item is _END:
                if exc is not None:
                    raise exc
                return
            yield item
    finally:
        stop.set()
        thread.join()

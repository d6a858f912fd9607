"""Fixed-width rows of bytes gathered from a log reader's raw buffer (the BLF object chain,
candump lines that do not follow each other evenly)."""

from __future__ import annotations

import numpy as np


def byte_rows(data: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """The ``width`` bytes at each of ``offsets`` in the 1-D C-contiguous uint8 ``data``, as a new
    (len(offsets), width) array; every row must lie within ``data``. Each row is copied as one
    ``np.void`` item of a stride-1 view: half the time of fancy-indexing a
    ``sliding_window_view`` (1.0 against 2.2 ms for 126 k rows of 16 bytes, 1.2 against 2.6 ms
    of 128; ``np.take`` on the items is 50x slower)."""
    items = np.ndarray((data.size - width + 1,), f"V{width}", buffer=data, strides=(1,))
    return items[offsets].view(np.uint8).reshape(len(offsets), width)

"""Freed memory kept in the process for reuse, not handed back to the kernel (glibc's malloc).

A decode allocates and frees tens of MB of numpy arrays per chunk. glibc hands large
freed blocks back to the kernel at once (those above its mmap threshold, which starts at
128 KiB and rises with the blocks freed, up to 32 MiB) and trims the top of its heap past
twice that threshold; the next chunk then takes fresh pages again, one page fault each.

On a virtual machine whose balloon reports free pages to the host (virtio-balloon free
page reporting, as on the machines this project is measured on), a page the guest has not
used for about 2 s has been handed back to the host, and taking it again costs a fault on
the host too. Measured here (2026-12-16, numpy, 100 MB first touched): 0.8 us per 4 KiB
page for memory freed less than 1 s before, 46-58 us after 2 s or more (THP on: 26 ms per
2 MiB page), about 77 MB/s. A 10-minute decode took 11,000-21,000 fresh pages per call
(``ru_minflt``) in a process that had decoded before.

:func:`keep_freed_memory` fixes glibc's mmap threshold at ``MMAP_THRESHOLD_BYTES`` (the
most its dynamic threshold reaches) and its trim threshold at ``TRIM_THRESHOLD_BYTES``:
freed blocks below 32 MiB stay in the heap and are reused, and the heap is given back
only when more than 256 MiB of it lies free at its top. The cost: the process's RSS stays
near its peak after a decode instead of falling back.
"""

from __future__ import annotations

import os

MMAP_THRESHOLD_BYTES = 32 << 20   # glibc's DEFAULT_MMAP_THRESHOLD_MAX on 64-bit
TRIM_THRESHOLD_BYTES = 256 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3   # glibc's malloc.h
_kept = False


def keep_freed_memory() -> bool:
    """Tell glibc's malloc to keep freed memory for reuse (see the module docstring), once
    per process; whether it is set (False where the C library is not glibc)."""
    global _kept
    if not _kept and _is_glibc():
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt   # (1 when set, 0 when refused)
        mmap_set = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
        trim_set = mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
        _kept = bool(mmap_set and trim_set)
    return _kept


def _is_glibc() -> bool:
    try:
        return os.confstr("CS_GNU_LIBC_VERSION") is not None
    except (ValueError, OSError, AttributeError):   # (no such name: not glibc)
        return False

"""keep_freed_memory: freed arrays are reused, not taken from the kernel again as fresh pages."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PAGE = os.sysconf("SC_PAGE_SIZE")
ARRAY_BYTES = 20 << 20   # below the kept mmap threshold (32 MiB), far above glibc's first one (128 KiB)

# Two 20 MiB arrays freed, then a third taken and written: the page faults of the third.
# numpy's huge pages are off, so that a fault is one 4 KiB page.
PROBE = f"""
import resource, sys
import numpy as np
from host_tools.memory import keep_freed_memory
np._core.multiarray._set_madvise_hugepage(False)
if sys.argv[1] == "keep":
    assert keep_freed_memory()
a, b = np.ones({ARRAY_BYTES}, np.uint8), np.ones({ARRAY_BYTES}, np.uint8)
del a, b
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
c = np.ones({ARRAY_BYTES}, np.uint8)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults_of_the_third_array(mode: str) -> int:
    done = subprocess.run([sys.executable, "-c", PROBE, mode], cwd=REPO, capture_output=True, text=True,
                          timeout=60, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr
    return int(done.stdout)


def test_freed_arrays_are_reused_once_kept_and_taken_afresh_by_default():
    pages = ARRAY_BYTES // PAGE
    assert os.confstr("CS_GNU_LIBC_VERSION"), "these machines run glibc; keep_freed_memory is glibc's mallopt"
    assert _faults_of_the_third_array("default") > pages // 2    # glibc gave the first two back: fresh pages
    assert _faults_of_the_third_array("keep") < pages // 20      # kept: the freed ones again


def test_keep_freed_memory_says_it_is_set_on_every_call():
    from host_tools.memory import keep_freed_memory

    assert keep_freed_memory() is True
    assert keep_freed_memory() is True

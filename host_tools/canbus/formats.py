"""Which log formats the host reads and writes, chosen by the file's suffix (python-can's).

``.asc``, ``.blf``, ``.log`` (candump -L), ``.csv`` always; ``.mf4`` when asammdf is
importable (``pip install -e '.[mf4]'``) are written (``log_suffix``: record, run). Read
(``read_suffix``: decode, inspect, nav, monitor --replay) is every format python-can
reads: also ``.trc``, ``.db`` and the gzipped text formats; ``FORMAT_LOSSES`` says what
each loses. This module imports nothing heavy (no python-can).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from host_tools.exceptions import UsageError

TEXT_SUFFIXES = (".asc", ".log", ".csv", ".trc")
CRASH_SAFE_SUFFIXES = (".asc", ".blf", ".log", ".csv")
HAS_MF4 = importlib.util.find_spec("asammdf") is not None
SUPPORTED_SUFFIXES = CRASH_SAFE_SUFFIXES + ((".mf4",) if HAS_MF4 else ())   # written by record and run
COMPRESSED_SUFFIXES = tuple(f"{s}.gz" for s in (".asc", ".csv", ".log", ".trc"))
READ_SUFFIXES = SUPPORTED_SUFFIXES + (".db", ".trc") + COMPRESSED_SUFFIXES
ROTATING_SUFFIXES = (".asc", ".blf", ".csv", ".log")   # python-can's SizedRotatingLogger's formats, .txt aside
#: What a format loses of this product's frames (python-can 4.6.1, measured round trips).
FORMAT_LOSSES = {
    ".asc": "nothing (timestamps relative to the start of the measurement)",
    ".blf": "nothing (timestamps relative to the start of the measurement)",
    ".log": "nothing",
    ".csv": "the FD and bit-rate-switch flags (lengths kept, so decoding is unaffected)",
    ".mf4": "nothing, but it is written only when the recording stops (not crash-safe)",
    ".db": "the FD and bit-rate-switch flags (lengths kept)",
    ".trc": "python-can's writer drops CAN FD and remote frames; reading keeps what the file has",
}


def read_suffix(path: str | Path) -> str:
    """The log format of ``path`` for reading (``.log.gz`` for a compressed one); UsageError if none."""
    name = Path(path).name.lower()
    for suffix in sorted(READ_SUFFIXES, key=len, reverse=True):
        if name.endswith(suffix):
            return suffix
    hint = " (.mf4 needs: pip install -e '.[mf4]')" if name.endswith(".mf4") else ""
    raise UsageError(f"{path}: unsupported log format {Path(path).suffix or '(no suffix)'!r}; "
                     f"python-can reads {', '.join(READ_SUFFIXES)}{hint}")


def log_suffix(path: str | Path) -> str:
    """The log format of ``path`` from its suffix; UsageError when python-can cannot do it faithfully."""
    suffix = Path(path).suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        hint = " (.mf4 needs: pip install -e '.[mf4]')" if suffix == ".mf4" else ""
        raise UsageError(
            f"{path}: unsupported log format {suffix or '(no suffix)'!r}; "
            f"use one of {', '.join(SUPPORTED_SUFFIXES)}{hint}"
        )
    return suffix

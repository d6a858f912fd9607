"""Which log formats the host reads and writes, chosen by the file's suffix (python-can's).

``.asc``, ``.blf``, ``.log`` (candump -L), ``.csv`` always; ``.mf4`` when asammdf is
importable (``pip install -e '.[mf4]'``). ``.trc`` drops FD frames and ``.db`` the FD
flags, so they are not offered. This module imports nothing heavy (no python-can).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from host_tools.exceptions import UsageError

TEXT_SUFFIXES = (".asc", ".log", ".csv")
CRASH_SAFE_SUFFIXES = (".asc", ".blf", ".log", ".csv")
HAS_MF4 = importlib.util.find_spec("asammdf") is not None
SUPPORTED_SUFFIXES = CRASH_SAFE_SUFFIXES + ((".mf4",) if HAS_MF4 else ())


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

"""Which log formats the host reads and writes, chosen by the file's suffix (python-can's).

``.asc``, ``.blf``, ``.log`` (candump -L), ``.csv`` always; ``.mf4`` when asammdf is
importable (``pip install -e '.[mf4]'``). ``.trc`` drops FD frames and ``.db`` the FD
flags, so they are not offered. ``check_content`` refuses a file whose first bytes show
another format than its suffix. This module imports nothing heavy (no python-can).
"""

from __future__ import annotations

import importlib.util
import re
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


#: What the first bytes of each log format look like (text formats: the first non-blank line).
_SIGNATURES = (
    (".blf", "a Vector BLF", lambda head, line: head.startswith(b"LOGG")),
    (".mf4", "an ASAM MDF", lambda head, line: head.startswith(b"MDF ")),
    (".log", "a candump -L", lambda head, line: re.match(r"\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]+#", line)),
    (".csv", "a python-can CSV", lambda head, line: line.lower().startswith("timestamp,arbitration_id")),
    (".asc", "a Vector ASC", lambda head, line: re.match(r"(date |base |// version|internal events)", line)),
    (".trc", "a PEAK TRC", lambda head, line: line.startswith(";$FILEVERSION")),
)


def sniff_format(path: Path) -> tuple[str, str] | None:
    """(suffix, name) of the log format ``path``'s first bytes show, or None when they show none."""
    with path.open("rb") as f:
        head = f.read(4096)
    text = head.decode("latin-1").lstrip("\ufeff\xef\xbb\xbf")
    line = next((x.strip() for x in text.splitlines() if x.strip()), "")
    for suffix, name, looks_like in _SIGNATURES:
        if looks_like(head, line):
            return suffix, name
    return None


def check_content(path: Path, suffix: str) -> None:
    """UsageError when the content is another log format than the suffix says (python-can
    would read it as its suffix's format: an ASC reader skips every candump line)."""
    found = path.stat().st_size and sniff_format(path)
    if found and found[0] != suffix:
        raise UsageError(f"{path}: the content is {found[1]} log, not {suffix} (format mismatch): "
                         f"name it {path.with_suffix(found[0]).name}")

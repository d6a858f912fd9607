"""Which log formats the host reads and writes, chosen by the file's suffix (python-can's).

``.asc``, ``.blf``, ``.log`` (candump -L), ``.csv`` always; ``.mf4`` when asammdf is
importable (``pip install -e '.[mf4]'``) are written (``log_suffix``: record, run). Read
(``read_suffix``: decode, inspect, nav, monitor --replay) is every format python-can
reads: also ``.trc``, ``.db`` and the gzipped text formats; ``FORMAT_LOSSES`` says what
each loses. ``check_content`` refuses a file whose first bytes show another format than its
suffix. This module imports nothing heavy (no python-can).
"""

from __future__ import annotations

import importlib.util
import re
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

"""The DBC as decoding needs it, cached by content: a decode need not import cantools.

cantools imports python-can, and python-can imports asammdf and pandas when the mf4
extra is installed: most of the start-up of a decode of a short log. What decoding
reads of the DBC (each message's name, ID, extended flag and length, the signal layouts
of ``host_tools.contract.layouts``, the version) is compiled once by cantools and kept
in a small JSON file named by the SHA-256 of the DBC's bytes (and ``FORMAT``), under
``$RINS_CACHE_DIR`` or ``$XDG_CACHE_HOME/rins-gimbal-can`` (default
``~/.cache/rins-gimbal-can``). A DBC whose bytes changed is another file, compiled
again; an unreadable or malformed cache file is ignored and rewritten; a cache that
cannot be written is not an error. A cache entry exists only for a DBC that cantools
loaded through ``load_user_database``, so a bad DBC is refused every time with its
one-line message.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from host_tools.contract.layouts import MessageLayout, SignalLayout, allowed_values

FORMAT = 2   # of the cache file; raise it when CompiledDbc or the layouts change


@dataclass(frozen=True)
class CompiledMessage:
    """A DBC message as decoding names it."""

    name: str
    frame_id: int
    is_extended_frame: bool
    length: int
    tables: dict[str, list[int]] = dataclasses.field(default_factory=dict)     # signal: the values it may take
    ranges: dict[str, list[float]] = dataclasses.field(default_factory=dict)   # signal: [minimum, maximum]

    def allowed(self) -> dict:
        """The allowed values by signal, as ``contract.layouts.allowed_values`` gives them."""
        return {**{k: frozenset(v) for k, v in self.tables.items()}, **{k: tuple(v) for k, v in self.ranges.items()}}


@dataclass(frozen=True)
class CompiledDbc:
    """What decoding needs of a DBC: ``messages`` in the DBC's order, their ``layouts`` by
    frame ID, and ``version`` (the DBC's VERSION string)."""

    version: str
    messages: tuple[CompiledMessage, ...]
    layouts: dict[int, MessageLayout]

    @classmethod
    def from_database(cls, db) -> CompiledDbc:
        """Compile a cantools database."""
        messages = []
        for m in db.messages:
            allowed = allowed_values(m)
            messages.append(CompiledMessage(
                m.name, m.frame_id, bool(m.is_extended_frame), m.length,
                {k: sorted(v) for k, v in allowed.items() if isinstance(v, frozenset)},
                {k: list(v) for k, v in allowed.items() if isinstance(v, tuple)}))
        return cls(db.version or "", tuple(messages),
                   {m.frame_id: MessageLayout.from_cantools(m) for m in db.messages})

    def to_json(self) -> str:
        return json.dumps({"format": FORMAT, "version": self.version,
                           "messages": [dataclasses.asdict(m) for m in self.messages],
                           "layouts": [dataclasses.asdict(layout) for layout in self.layouts.values()]})

    @classmethod
    def from_json(cls, text: str) -> CompiledDbc:
        data = json.loads(text)
        if data["format"] != FORMAT:
            raise ValueError(f"cache format {data['format']}, not {FORMAT}")
        layouts = [MessageLayout(**dict(layout, signals=tuple(SignalLayout(**s) for s in layout["signals"])))
                   for layout in data["layouts"]]
        return cls(data["version"], tuple(CompiledMessage(**m) for m in data["messages"]),
                   {layout.frame_id: layout for layout in layouts})


def cache_dir() -> Path:
    if os.environ.get("RINS_CACHE_DIR"):
        return Path(os.environ["RINS_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rins-gimbal-can"


def compiled_dbc(path: str | Path, load: Callable[[str | Path], object]) -> CompiledDbc:
    """The compiled DBC at ``path``: from the cache, else ``load(path)`` (a cantools
    database, or the one-line error ``load`` raises) compiled and cached."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        return CompiledDbc.from_database(load(path))   # load says what is wrong with the path
    entry = cache_dir() / f"dbc-{hashlib.sha256(data + bytes([FORMAT])).hexdigest()}.json"
    try:
        return CompiledDbc.from_json(entry.read_text(encoding="utf-8"))
    except (OSError, ValueError, KeyError, TypeError):
        pass
    compiled = CompiledDbc.from_database(load(path))
    temporary = None
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=entry.parent, suffix=".tmp", delete=False,
                                         encoding="utf-8") as f:
            temporary = f.name
            f.write(compiled.to_json())
        os.replace(temporary, entry)
    except OSError:
        if temporary is not None:
            Path(temporary).unlink(missing_ok=True)
    return compiled

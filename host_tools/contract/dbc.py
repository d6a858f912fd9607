"""The host's copy of the contract: where the DBC is and how it is loaded."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import cantools

DEFAULT_DBC_PATH = Path(__file__).resolve().parents[2] / "dbc" / "rins_gimbal.dbc"


@lru_cache(maxsize=8)
def load_database(path: str | Path = DEFAULT_DBC_PATH) -> cantools.database.can.Database:
    """Load the DBC strictly (overlapping signals or bad lengths are errors).

    cantools is imported here, not with the module: it imports python-can, which pulls
    asammdf and pandas in when the mf4 extra is installed (``rins-host CMD --help``
    needs none of it)."""
    import cantools

    return cantools.database.load_file(str(path), strict=True)


def dbc_version(db) -> tuple[int, int]:
    """(major, minor) from the DBC's ``VERSION "major.minor"`` line (ValueError otherwise)."""
    parts = (db.version or "").split(".")
    if len(parts) < 2 or not all(p.isdigit() for p in parts[:2]):
        raise ValueError(f'VERSION "{db.version or ""}" is not "major.minor"')
    return int(parts[0]), int(parts[1])


def contract_problem(db) -> str | None:
    """Why ``db`` is not the contract the host speaks, or None: its VERSION must be
    "major.minor" and it must hold every message of ``dbc/rins_gimbal.dbc`` (same name, ID,
    length) with every one of its signals (a DBC may add messages of its own)."""
    try:
        dbc_version(db)
    except ValueError as exc:
        return str(exc)
    theirs = {m.name: m for m in db.messages}
    for ours in load_database().messages:
        message = theirs.get(ours.name)
        if message is None:
            return f"no message {ours.name} (0x{ours.frame_id:X})"
        if (message.frame_id, message.length) != (ours.frame_id, ours.length):
            return (f"message {ours.name} is 0x{message.frame_id:X}, {message.length} bytes; "
                    f"the contract's is 0x{ours.frame_id:X}, {ours.length} bytes")
        names = {signal.name for signal in message.signals}
        missing = [signal.name for signal in ours.signals if signal.name not in names]
        if missing:
            return f"message {ours.name} lacks {', '.join(missing)}"
    return None


def load_user_database(path: str | Path) -> cantools.database.can.Database:
    """``load_database`` for a path from the command line: a missing or unusable file, or a
    DBC that is not the contract (``contract_problem``), is a ``UsageError`` with one line."""
    from host_tools.exceptions import UsageError

    if not Path(path).is_file():
        raise UsageError(f"{path}: no such DBC file")
    try:
        db = load_database(path)
    except Exception as exc:  # noqa: BLE001 - cantools raises several parser error types
        raise UsageError(f"{path}: not a usable DBC ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
    problem = contract_problem(db)
    if problem:
        raise UsageError(f"{path}: not the RINS gimbal contract: {problem}")
    return db


def allowed_values(message) -> dict[str, frozenset[int] | tuple[float, float]]:
    """{signal: the raw values its value table names (a frozenset), or its (minimum, maximum)}
    for the signals of ``message`` whose raw range holds values the DBC does not allow: value
    tables, and integer signals (scale 1, offset 0) with a narrower range. A frame with
    another value passed its CRC by chance: it is corrupt."""
    allowed: dict[str, frozenset[int] | tuple[float, float]] = {}
    for signal in message.signals:
        if signal.choices:
            allowed[signal.name] = frozenset(int(v) for v in signal.choices)
        elif (not signal.is_float and signal.scale == 1 and signal.offset == 0
              and signal.minimum is not None and signal.maximum is not None):
            raw_low = -(1 << (signal.length - 1)) if signal.is_signed else 0
            raw_high = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
            if signal.minimum > raw_low or signal.maximum < raw_high:
                allowed[signal.name] = (float(signal.minimum), float(signal.maximum))
    return allowed


def within_tables(raw: dict, allowed: dict) -> bool:
    """True when the raw signal values of one frame (``message.decode(..., scaling=False)``)
    are all allowed (``allowed_values``)."""
    return all(rule[0] <= raw[name] <= rule[1] if isinstance(rule, tuple) else int(raw[name]) in rule
               for name, rule in allowed.items())


def builtin_sequence_ids(db) -> dict[str, int]:
    """{name: SequenceId} of the device's built-in sequences: HostCommand.SequenceId's value
    table without 0 (UPLOADED, the sequence last uploaded, which is not a name a user gives)."""
    choices = db.get_message_by_name("HostCommand").get_signal_by_name("SequenceId").choices
    return {str(name): int(value) for value, name in choices.items() if int(value) != 0}

"""Loading the DBC, the one file the firmware and the host share."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cantools

DEFAULT_DBC_PATH = Path(__file__).resolve().parents[2] / "dbc" / "rins_gimbal.dbc"


@lru_cache(maxsize=8)
def load_database(path: str | Path = DEFAULT_DBC_PATH) -> cantools.database.can.Database:
    """Load the DBC strictly (overlapping signals or bad lengths are errors)."""
    return cantools.database.load_file(str(path), strict=True)


def dbc_version(db: cantools.database.can.Database) -> tuple[int, int]:
    """(major, minor) from the DBC's ``VERSION "major.minor"`` line (ValueError otherwise)."""
    try:
        major, minor = (int(x) for x in (db.version or "").split(".")[:2])
    except ValueError:
        raise ValueError(f'VERSION "{db.version or ""}" is not "major.minor"') from None
    return major, minor


def contract_problem(db: cantools.database.can.Database) -> str | None:
    """Why ``db`` cannot stand for the contract (``dbc/rins_gimbal.dbc``), or None: its VERSION
    must be "major.minor", and every message and signal of the contract must be there with
    the contract's frame ID and length (the firmware encodes and decodes them all)."""
    try:
        dbc_version(db)
    except ValueError as exc:
        return str(exc)
    shape = {(m.name, m.frame_id, m.length, s.name) for m in db.messages for s in m.signals}
    absent = sorted({(m.name, m.frame_id, m.length, s.name) for m in load_database().messages
                     for s in m.signals} - shape)
    if absent:
        name, frame_id, length, signal = absent[0]
        return (f"no signal {name}.{signal} in a {length}-byte message 0x{frame_id:X}"
                + (f" (and {len(absent) - 1} more)" if len(absent) > 1 else ""))
    return None

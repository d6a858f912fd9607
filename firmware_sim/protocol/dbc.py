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
    """(major, minor) from the DBC's ``VERSION "major.minor"`` line."""
    major, minor = (int(x) for x in db.version.split(".")[:2])
    return major, minor

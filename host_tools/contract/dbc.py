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
    """Load a DBC strictly (overlapping signals or bad lengths are errors), cached.

    cantools is imported here, not with the module: it imports python-can, which pulls
    asammdf and pandas in when the mf4 extra is installed (``rins-host CMD --help``
    needs none of it).

    Parameters
    ----------
    path : str or Path
        The DBC (default: the project's ``dbc/rins_gimbal.dbc``).

    Returns
    -------
    cantools.database.can.Database
    """
    import cantools

    return cantools.database.load_file(str(path), strict=True)


def dbc_version(db) -> tuple[int, int]:
    """The DBC's version.

    Parameters
    ----------
    db : cantools.database.can.Database
        The DBC.

    Returns
    -------
    tuple of int
        (major, minor) from its ``VERSION "major.minor"`` line.
    """
    major, minor = (int(x) for x in db.version.split(".")[:2])
    return major, minor


def dbc_version_text(db) -> str:
    """"major.minor" of the DBC (what a decoded file's ``dbc_version`` must equal)."""
    return "{}.{}".format(*dbc_version(db))


def load_user_database(path: str | Path) -> cantools.database.can.Database:
    """:func:`load_database` for a path from the command line.

    Parameters
    ----------
    path : str or Path
        The DBC the user named.

    Returns
    -------
    cantools.database.can.Database

    Raises
    ------
    UsageError
        One line naming the file, when it is missing or not a usable DBC.
    """
    from host_tools.exceptions import UsageError

    if not Path(path).is_file():
        raise UsageError(f"{path}: no such DBC file")
    try:
        return load_database(path)
    except Exception as exc:  # noqa: BLE001 - cantools raises several parser error types
        raise UsageError(f"{path}: not a usable DBC ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None


def builtin_sequence_ids(db) -> dict[str, int]:
    """{name: SequenceId} of the device's built-in sequences: HostCommand.SequenceId's value
    table without 0 (UPLOADED, the sequence last uploaded, which is not a name a user gives)."""
    choices = db.get_message_by_name("HostCommand").get_signal_by_name("SequenceId").choices
    return {str(name): int(value) for value, name in choices.items() if int(value) != 0}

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

    Raises
    ------
    ValueError
        When the line is not "major.minor" (``VERSION ""``, say).
    """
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
        One line naming the file, when it is missing, not a usable DBC, or not the
        contract (:func:`contract_problem`).
    """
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


def builtin_sequence_ids(db) -> dict[str, int]:
    """{name: SequenceId} of the device's built-in sequences: HostCommand.SequenceId's value
    table without 0 (UPLOADED, the sequence last uploaded, which is not a name a user gives)."""
    choices = db.get_message_by_name("HostCommand").get_signal_by_name("SequenceId").choices
    return {str(name): int(value) for value, name in choices.items() if int(value) != 0}

"""Exceptions that the CLI turns into a one-line error and an exit status.

Both survive a process boundary (``compare`` and ``demo`` run their cases in worker
processes): they pickle as their class, message and attributes, whatever their
subclass's ``__init__`` takes (``device.link.CommandRejected`` needs an ack).
``no_such_file`` is the UsageError for an input path that names no regular file.
"""

from pathlib import Path


def _rebuild(cls, message: str, state: dict):
    """Unpickle an error without calling its class's ``__init__``."""
    error = cls.__new__(cls)
    Exception.__init__(error, message)
    error.__dict__.update(state)
    return error


class _Picklable(Exception):
    def __reduce__(self):
        return _rebuild, (type(self), str(self), self.__dict__)


class UsageError(_Picklable):
    """The user's input is malformed or infeasible (exit status 2)."""


class CommandError(_Picklable):
    """The command could not complete (exit status 1 unless given)."""

    def __init__(self, message: str, exit_status: int = 1):
        super().__init__(message)
        self.exit_status = exit_status


def no_such_file(path: str | Path, what: str = "file") -> UsageError:
    """The error for an input ``path`` that names no regular file, saying what it names instead:
    nothing, a folder, or a pipe, socket or device (reading a pipe would block)."""
    path = Path(path)
    if path.is_dir():
        return UsageError(f"{path}: a folder, not a {what}")
    if path.exists():
        return UsageError(f"{path}: not a regular file (a pipe, a socket or a device), so no {what}")
    return UsageError(f"{path}: no such {what}")

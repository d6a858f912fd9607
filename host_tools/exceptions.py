"""Exceptions that the CLI turns into a one-line error and an exit status."""


class UsageError(Exception):
    """The user's input is malformed or infeasible (exit status 2)."""


class CommandError(Exception):
    """The command could not complete (exit status 1 unless given)."""

    def __init__(self, message: str, exit_status: int = 1):
        super().__init__(message)
        self.exit_status = exit_status

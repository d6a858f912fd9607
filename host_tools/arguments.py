"""The argument-parsing layer of ``rins-host``: every mistake is one line and exit status 2.

- :class:`OneLineParser`: argparse whose errors are one line,
  ``rins-host CMD: error: MESSAGE (see rins-host CMD --help)``, not the usage block;
  subparsers inherit it.
- :func:`number`: an argparse ``type`` for a number within a range; nan, inf and any
  value outside the range are refused by argparse itself, one line naming the flag.
"""

from __future__ import annotations

import argparse
import math
import sys


class OneLineParser(argparse.ArgumentParser):
    """argparse with a one-line error on stderr and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        first = message.splitlines()[0] if message else "bad arguments"
        self.exit(2, f"{self.prog}: error: {first} (see {self.prog} --help)\n")

    def _get_values(self, action, arg_strings):
        # argparse drops a lone "--" value (``--top=--``) and hands the option an empty list,
        # past its type: refuse it as the missing value it is
        if action.nargs is None and action.option_strings and arg_strings == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected one value, got '--'")
        return super()._get_values(action, arg_strings)

    def exit(self, status: int = 0, message: str | None = None):  # type: ignore[override]
        if message:
            sys.stderr.write(message)
        raise SystemExit(status)


def number(kind: type = float, low: float | None = None, high: float | None = None, *,
           low_open: bool = False, high_open: bool = False):
    """An argparse type: a finite ``kind`` (float or int) in [low, high] (open ends if asked).

    The error names the range, e.g. ``argument --rate: must be a finite number > 0 and
    <= 100, got 'nan'``.
    """
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    wanted = ("an integer" if kind is int else "a finite number") + (" " + " and ".join(parts) if parts else "")

    def parse(text: str):
        try:
            value = kind(text)
        except (TypeError, ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}") from None
        ok = math.isfinite(value)
        if ok and low is not None:
            ok = value > low if low_open else value >= low
        if ok and high is not None:
            ok = value < high if high_open else value <= high
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}")
        return value

    parse.__name__ = kind.__name__   # argparse names the type in "invalid <name> value"
    return parse

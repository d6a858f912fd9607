"""Durations on the command line: ``5400``, ``90s``, ``45m``, ``1.5h``, ``3d`` (also ``500ms``).

One meaning everywhere: a bare number is seconds. Whether a command's duration counts
device time (the device's IMU sample counter) or wall time is said in its --help.
"""

from __future__ import annotations

import argparse
import math
import re

from host_tools.exceptions import UsageError

_UNIT_S = {"": 1.0, "ms": 1e-3, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "d": 86400.0}
_PATTERN = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(ms|s|min|m|h|d|)\s*$")


def parse_duration_s(text: str, what: str = "--duration") -> float:
    """Seconds from a number with an optional unit (ms, s, m or min, h, d); > 0 and finite."""
    match = _PATTERN.match(str(text))
    if not match:
        raise UsageError(f"{what} {text!r}: not a duration (a number with s, m, h or d, e.g. 1.5h)")
    seconds = float(match.group(1)) * _UNIT_S[match.group(2)]
    if not (seconds > 0 and math.isfinite(seconds)):
        raise UsageError(f"{what} {text!r}: must be > 0")
    return seconds


def format_duration(seconds: float) -> str:
    """``5400`` -> ``1.5 h``; ``90`` -> ``1.5 min``; ``20`` -> ``20 s``."""
    if seconds >= 3600:
        return f"{seconds / 3600:g} h"
    if seconds >= 60:
        return f"{seconds / 60:g} min"
    return f"{seconds:g} s"


def duration_arg(what: str, allow_zero: bool = False):
    """An argparse ``type`` for a duration option: seconds (float) from ``90s``, ``10m``, ``1.5h``,
    ``3d`` or a bare number of seconds; a bad one is argparse's one-line usage error (exit 2).
    ``allow_zero`` accepts ``0`` (e.g. a dwell)."""
    def parse(text: str) -> float:
        match = _PATTERN.match(str(text))
        if allow_zero and match and float(match.group(1)) == 0:
            return 0.0
        try:
            return parse_duration_s(text, what)
        except UsageError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = "duration"     # argparse names the type in its message
    return parse

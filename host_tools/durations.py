"""Durations on the command line: ``5400``, ``90s``, ``45m``, ``1.5h``, ``3d``."""

from __future__ import annotations

import math
import re

from host_tools.exceptions import UsageError

_UNIT_S = {"": 1.0, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "d": 86400.0}
_PATTERN = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(s|min|m|h|d|)\s*$")


def parse_duration_s(text: str, what: str = "--duration") -> float:
    """Seconds from a number with an optional unit (s, m or min, h, d); > 0 and finite."""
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

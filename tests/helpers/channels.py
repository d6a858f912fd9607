"""Unique python-can ``virtual`` channel names, so that tests never share a bus."""

import itertools
import os

_numbers = itertools.count()


def unique_channel(prefix: str = "test") -> str:
    """A channel name no other test of this or another process uses."""
    return f"{prefix}-{os.getpid()}-{next(_numbers)}"

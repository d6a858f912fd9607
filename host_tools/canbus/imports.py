"""Importing python-can without what a command does not use.

python-can's ``can/io/mf4.py`` imports asammdf (and with it pandas) when it is installed
(the ``mf4`` extra, which the ``test`` extra installs), and ``import can`` imports it:
about 0.3 s of every start-up here, also through cantools, which imports python-can.
A command that reads and writes no ``.mf4`` calls :func:`import_can_without_mf4` before
anything imports python-can: ``can.io.mf4`` then finds no asammdf, as it does when
the extra is not installed, and python-can's MF4 reader and writer say so if used.
"""

from __future__ import annotations

import sys


def import_can_without_mf4() -> None:
    """``import can`` with python-can's mf4 support off (a no-op once python-can is imported)."""
    if "can" in sys.modules or "asammdf" in sys.modules:
        return
    sys.modules["asammdf"] = None          # ``import asammdf`` raises ImportError, which can.io.mf4 catches
    try:
        import can  # noqa: F401
    finally:
        if sys.modules.get("asammdf", 0) is None:
            del sys.modules["asammdf"]


def block_mf4_support() -> None:
    """For the rest of this process, python-can finds no asammdf (as without the mf4 extra)
    and nothing imports it: for a process that reads and writes no ``.mf4``. Imports nothing
    itself; a no-op once python-can or asammdf is imported."""
    if "can" not in sys.modules:
        sys.modules.setdefault("asammdf", None)

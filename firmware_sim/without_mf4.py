"""Imported first by ``rins-fw``: python-can then loads without its mf4 support.

python-can's ``can/io/mf4.py`` imports asammdf, and with it pandas, whenever they are
installed (python-can's ``mf4`` extra, which the test extra installs): about 0.3 s of
every start-up. rins-fw reads and writes no log, so ``import can`` here finds no
asammdf, as when the extra is not installed. A no-op when python-can is already
imported (an emulator built inside a host process).
"""

import sys

if "can" not in sys.modules and "asammdf" not in sys.modules:
    sys.modules["asammdf"] = None      # ``import asammdf`` raises ImportError, which can.io.mf4 catches
    try:
        import can  # noqa: F401
    finally:
        del sys.modules["asammdf"]

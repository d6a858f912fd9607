"""What every table of the emulator's configuration shares: the error type and the gimbal's rate limit.

A module of its own so that the tables parsed elsewhere (``vehicle.py``) and
``config.py``, which assembles them, both import it without a cycle.
"""

MAX_RATE_DPS = 100.0
"""Highest gimbal rate, deg/s: ``[gimbal] rate_dps``, HostCommand SET_RATE and the vehicle's body rates."""


class ConfigError(ValueError):
    """A configuration file or value is invalid; the message is one line naming the key."""

"""What every table of the emulator's configuration shares: the error type and the gimbal's rate limit.

A module of its own so that the tables parsed elsewhere (``vehicle.py``) and
``config.py``, which assembles them, both import it without a cycle.
"""

MAX_RATE_DPS = 100.0
"""Highest gimbal rate, deg/s: ``[gimbal] rate_dps``, HostCommand SET_RATE and the vehicle's body rates."""
MIN_RATE_DPS = 1.0
"""Lowest gimbal rate, deg/s (``[gimbal] rate_dps``, SET_RATE): a 180-degree motion takes at most
3 minutes, so a motion in progress when STOP, RESET or a fault comes ends soon."""


class ConfigError(ValueError):
    """A configuration file or value is invalid; the message is one line naming the key."""

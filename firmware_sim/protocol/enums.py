"""The DBC's value tables as enums, and the protocol's fixed numbers (tests check them
against ``dbc/rins_gimbal.dbc``)."""

from __future__ import annotations

import enum

HOST_COUNTER_MODULUS = 16
"""Host frames carry a 4-bit rolling counter."""

NO_STEP = 255
"""CommandAck.RejectStep when the rejection refers to no step."""


class State(enum.IntEnum):
    """DeviceStatus.State."""
    BOOT = 0
    IDLE = 1
    RUNNING = 2
    STOPPING = 3
    HOMING = 4
    FAULT = 5


class Phase(enum.IntEnum):
    """DeviceStatus.Phase."""
    HOLD = 0
    DWELL = 1
    ROTATING = 2


class Command(enum.IntEnum):
    """HostCommand.CommandCode."""
    START_SEQUENCE = 1
    STOP = 2
    HOME = 3
    CLEAR_FAULT = 4
    SET_RATE = 5
    SET_DWELL = 6
    REQUEST_IDENTITY = 7
    RESET = 8


class RejectReason(enum.IntEnum):
    """CommandAck.RejectReason."""
    NONE = 0
    WRONG_STATE = 1
    UNKNOWN_COMMAND = 2
    BAD_ARGUMENT = 3
    NOT_CHAINED = 4
    NOT_CLOSED = 5
    UNKNOWN_MOTION = 6
    CHECKSUM_MISMATCH = 7
    TRAVEL_LIMIT = 8
    NO_SEQUENCE = 9
    UPLOAD_NOT_OPEN = 10
    STEP_OUT_OF_ORDER = 11
    LENGTH_MISMATCH = 12
    BAD_LENGTH = 13
    FAULT_ACTIVE = 14
    WRONG_START_ATTITUDE = 15
    UNKNOWN_SEQUENCE = 16


MOTION_NONE = 31
"""DeviceStatus.Motion when no motion is in progress."""

HOST_MESSAGES = ("HostCommand", "SeqUploadBegin", "SeqUploadStep", "SeqUploadCommit", "HostHeartbeat")

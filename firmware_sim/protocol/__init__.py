"""The device's side of the CAN contract ``dbc/rins_gimbal.dbc``, one module per job.

- :mod:`.enums`: the value tables as enums (State, Phase, Command, RejectReason) and the
  protocol's fixed numbers;
- :mod:`.dbc`: loading the DBC;
- :mod:`.e2e`: the end-to-end CRCs (per frame with crccheck, per block of frames with numba);
- :mod:`.receive`: validation and decoding of the host's frames (CRC, rolling counter);
- :mod:`.transmit`: encoding of the device's low-rate frames with counter and CRC;
- :mod:`.imu_blocks`: the IMU stream's encoders, a block of samples at a time.

The names the rest of ``firmware_sim`` uses are importable from here. It imports nothing
of ``firmware_sim`` outside this package (and never ``host_tools``).
"""

from .dbc import DEFAULT_DBC_PATH, dbc_version, load_database
from .e2e import crc8_frame, crc8_rows, crc16_fd_frame, crc16_rows, upload_checksum
from .enums import HOST_COUNTER_MODULUS, HOST_MESSAGES, MOTION_NONE, NO_STEP, Command, Phase, RejectReason, State
from .imu_blocks import ClassicImuEncoder, FdImuEncoder, ImuRaw, wrap_angle_raw
from .receive import HostFrame, HostFrameReceiver, RxVerdict
from .transmit import DeviceFrameEncoder, encode_host_frame

__all__ = [
    "DEFAULT_DBC_PATH", "dbc_version", "load_database",
    "crc8_frame", "crc8_rows", "crc16_fd_frame", "crc16_rows", "upload_checksum",
    "HOST_COUNTER_MODULUS", "HOST_MESSAGES", "MOTION_NONE", "NO_STEP", "Command", "Phase", "RejectReason", "State",
    "ClassicImuEncoder", "FdImuEncoder", "ImuRaw", "wrap_angle_raw",
    "HostFrame", "HostFrameReceiver", "RxVerdict",
    "DeviceFrameEncoder", "encode_host_frame",
]

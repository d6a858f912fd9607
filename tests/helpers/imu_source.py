"""Realistic IMU streams for the navigation tests and benchmarks, without CAN.

The generator is the host's direct path through the emulator seam
(``host_tools.emulation.seam.simulated_chunks``: the physics engineer's
``firmware_sim.imu.ImuSimulator`` and ``firmware_sim.quantize``'s carry to the classic
CAN LSBs), re-exported here with the names the tests use; this module adds the decoded
arrays that ``nav`` reads and gap injection.
"""

from __future__ import annotations

import numpy as np

from firmware_sim.sequences import BUILTIN_SEQUENCES
from host_tools.emulation.seam import SequenceRunner, classic_lsbs, simulated_chunks
from host_tools.emulation.seam import host_error_config as host_errors

__all__ = ["OPT16", "DTHETA_LSB_RAD", "DVEL_LSB_MPS", "ENCODER_LSB_DEG", "SequenceRunner", "host_errors",
           "simulated_chunks", "decoded_arrays", "drop_samples"]

OPT16 = " ".join(m.name for m in BUILTIN_SEQUENCES[2].motions)
DTHETA_LSB_RAD, DVEL_LSB_MPS, ENCODER_LSB_DEG = classic_lsbs()


def decoded_arrays(chunks, rate_hz: float, dbc_version: str = "1.0") -> dict[str, np.ndarray]:
    """The keys of docs/decoded-format.md that nav reads, from ImuChunks (as `decode` writes them)."""
    chunks = list(chunks)
    cat = lambda name: np.concatenate([getattr(c, name) for c in chunks])  # noqa: E731
    counter = cat("sample_counter")
    return {"imu_rate_hz": np.float64(rate_hz), "imu_format": np.array("classic"),
            "imu_sample_counter": counter, "imu_time_s": (counter + 1.0) / rate_hz,
            "imu_dtheta_rad": cat("dtheta_rad"), "imu_dvel_mps": cat("dvel_mps"),
            "gimbal_outer_deg": cat("outer_deg"), "gimbal_inner_deg": cat("inner_deg"),
            "gap_start_counter": np.zeros(0, np.int64), "gap_length": np.zeros(0, np.int64),
            "gap_reason": np.zeros(0, dtype="<U7"), "dbc_version": np.array(dbc_version)}


def drop_samples(arrays: dict[str, np.ndarray], start: int, length: int, reason: str = "lost"):
    """A copy of decoded arrays with samples start .. start+length-1 missing (and in the gap table)."""
    keep = (arrays["imu_sample_counter"] < start) | (arrays["imu_sample_counter"] >= start + length)
    out = {k: (v[keep] if k.startswith(("imu_", "gimbal_")) and np.ndim(v) else v) for k, v in arrays.items()}
    out["gap_start_counter"] = np.array([start], np.int64)
    out["gap_length"] = np.array([length], np.int64)
    out["gap_reason"] = np.array([reason])
    return out

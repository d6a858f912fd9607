"""End-to-end protection of the frames: the CRCs (rules in the DBC's top comment).

CRCs come from ``crccheck`` (CRC-8/AUTOSAR for 8-byte frames, CRC-16/CCITT-FALSE for
ImuFd and for the upload checksum). For blocks of frames, :func:`crc8_rows` and
:func:`crc16_rows` run a small numba loop over a 256-entry step table that is itself
*computed by crccheck* (``_crc_step_table``), so they equal crccheck's byte for byte
(``tests/firmware_sim/test_protocol.py`` proves it on random frames).
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np
from crccheck.crc import Crc8Autosar, Crc16CcittFalse


def _id_bytes(frame_id: int) -> bytes:
    return frame_id.to_bytes(2, "little")


def crc8_frame(frame_id: int, data: bytes | bytearray) -> int:
    """E2E CRC of an 8-byte frame: CRC-8/AUTOSAR over the ID (2 bytes LE) and bytes 1..7."""
    return Crc8Autosar.calc(_id_bytes(frame_id) + bytes(data[1:8]))


def crc16_fd_frame(frame_id: int, data: bytes | bytearray) -> int:
    """E2E CRC of ImuFd: CRC-16/CCITT-FALSE over the ID (2 bytes LE) and bytes 2..47."""
    return Crc16CcittFalse.calc(_id_bytes(frame_id) + bytes(data[2:]))


def upload_checksum(motion_codes) -> int:
    """SeqUploadCommit.Checksum: CRC-16/CCITT-FALSE over the motion codes, one byte each."""
    return Crc16CcittFalse.calc(bytes(int(c) for c in motion_codes))


@lru_cache(maxsize=None)
def _crc_step_table(crc_class: type) -> np.ndarray:
    """T[x] = crc_class's register after one byte x from register 0, computed by crccheck.

    For a non-reflected CRC of width w the register update for one byte b is
    ``crc' = ((crc << 8) mod 2^w) ^ T[(crc >> (w - 8)) ^ b]``; T[x] is the CRC of the single
    byte x with initial value 0 and the output XOR undone.
    """
    xor_out = crc_class._xor_output
    return np.array([crc_class.calc(bytes([x]), initvalue=0) ^ xor_out for x in range(256)], dtype=np.int64)


def _crc_register_after(crc_class: type, prefix: bytes) -> int:
    """crc_class's register after ``prefix`` (initial value applied, output XOR not)."""
    return crc_class.calc(prefix) ^ crc_class._xor_output


@numba.njit(cache=True)
def _crc_rows_kernel(table: np.ndarray, registers: np.ndarray, rows: np.ndarray, first_col: int,
                     width: int) -> np.ndarray:
    """Table-driven non-reflected CRC of ``rows[i, first_col:]`` for every row, from
    ``registers[i]`` (the register after that frame's ID prefix); output XOR not applied."""
    n, m = rows.shape
    out = np.empty(n, dtype=np.int64)
    shift = width - 8
    mask = (1 << width) - 1
    for i in range(n):
        crc = registers[i]
        for j in range(first_col, m):
            crc = ((crc << 8) & mask) ^ table[((crc >> shift) ^ rows[i, j]) & 0xFF]
        out[i] = crc
    return out


def id_registers(crc_class: type, frame_ids) -> np.ndarray:
    """crc_class's register after each frame ID's two bytes."""
    return np.array([_crc_register_after(crc_class, _id_bytes(int(f))) for f in frame_ids], dtype=np.int64)


def crc_rows(crc_class: type, registers: np.ndarray, rows: np.ndarray, first_col: int) -> np.ndarray:
    """``crc_class``'s CRC of ``rows[i, first_col:]`` for every row, each from its register
    ``registers[i]`` (:func:`id_registers`: the frame's ID bytes already taken in)."""
    crc = _crc_rows_kernel(_crc_step_table(crc_class), registers, np.ascontiguousarray(rows), first_col,
                           crc_class._width)
    return crc ^ crc_class._xor_output


def crc8_rows(frame_id: int, rows: np.ndarray) -> np.ndarray:
    """Vectorised :func:`crc8_frame` for an (n, 8) uint8 array of frames (column 0 ignored)."""
    registers = np.repeat(id_registers(Crc8Autosar, [frame_id]), rows.shape[0])
    return crc_rows(Crc8Autosar, registers, rows, 1).astype(np.uint8)


def crc16_rows(frame_id: int, rows: np.ndarray) -> np.ndarray:
    """Vectorised :func:`crc16_fd_frame` for an (n, 48) uint8 array of ImuFd frames (columns 0-1 ignored)."""
    registers = np.repeat(id_registers(Crc16CcittFalse, [frame_id]), rows.shape[0])
    return crc_rows(Crc16CcittFalse, registers, rows, 2).astype(np.uint16)

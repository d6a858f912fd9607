"""host_tools.contract.e2e: the DBC's CRC and counter rule, scalar and vectorised."""

import numpy as np
import pytest
from crccheck.crc import Crc8Autosar, Crc16CcittFalse
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from host_tools.contract import e2e
from host_tools.contract.dbc import load_database
from host_tools.contract.e2e import (
    batch_crc_ok,
    batch_frame_crc,
    check_counters,
    crc_ok,
    frame_crc,
    seal,
    upload_checksum,
)


def test_crc_parameters_are_the_ones_the_dbc_comment_names():
    # the DBC comment: CRC-8/AUTOSAR (poly 0x2F, init 0xFF, xorout 0xFF), CRC-16/CCITT-FALSE (0x1021, 0xFFFF)
    assert (Crc8Autosar.poly(), Crc8Autosar.initvalue(), Crc8Autosar.xor_output()) == (0x2F, 0xFF, 0xFF)
    assert (Crc16CcittFalse.poly(), Crc16CcittFalse.initvalue(), Crc16CcittFalse.xor_output()) == (0x1021, 0xFFFF, 0)
    # catalogue check values (reveng): CRC-8/AUTOSAR 0xDF, CRC-16/CCITT-FALSE 0x29B1
    assert Crc8Autosar.calc(b"123456789") == 0xDF
    assert Crc16CcittFalse.calc(b"123456789") == 0x29B1


def test_classic_crc_covers_id_bytes_little_endian_then_bytes_1_to_7():
    data = bytes([0x00, 1, 2, 3, 4, 5, 6, 7])
    assert frame_crc(0x123, data) == Crc8Autosar.calc(bytes([0x23, 0x01, 1, 2, 3, 4, 5, 6, 7]))


def test_fd_crc_covers_id_bytes_then_bytes_2_on():
    data = bytes(range(48))
    assert frame_crc(0x18, data) == Crc16CcittFalse.calc(bytes([0x18, 0x00]) + bytes(range(2, 48)))


def test_seal_writes_crc_and_any_flipped_bit_is_detected():
    for frame_id, length in ((0x10, 8), (0x18, 48)):
        payload = bytearray(range(10, 10 + length))
        sealed = seal(frame_id, payload)
        assert crc_ok(frame_id, sealed)
        for bit in range(8 * length):
            corrupt = bytearray(sealed)
            corrupt[bit // 8] ^= 1 << (bit % 8)
            assert not crc_ok(frame_id, bytes(corrupt)), (frame_id, bit)
        assert not crc_ok(frame_id + 1, sealed)


def test_fd_crc_is_stored_little_endian():
    sealed = seal(0x18, bytearray(48))
    crc = frame_crc(0x18, sealed)
    assert sealed[0] == crc & 0xFF and sealed[1] == crc >> 8


def test_crc_matches_cantools_encoding_of_every_message():
    db = load_database()
    for msg in db.messages:
        data = bytearray(msg.encode({s.name: 1 for s in msg.signals}, scaling=False, strict=False))
        sealed = seal(msg.frame_id, data)
        assert msg.decode(sealed, decode_choices=False)["Crc"] == frame_crc(msg.frame_id, sealed)


def test_too_short_frame_is_not_ok():
    assert not crc_ok(0x10, b"\x00")
    with pytest.raises(ValueError):
        frame_crc(0x10, b"")


@settings(max_examples=60, deadline=None)
@given(
    frame_id=st.integers(0, 0x7FF),
    payloads=st.integers(2, 64).flatmap(
        lambda n: arrays(np.uint8, st.tuples(st.integers(0, 40), st.just(n)))
    ),
)
def test_batch_frame_crc_equals_frame_crc(frame_id, payloads):
    expected = [frame_crc(frame_id, bytes(row)) for row in payloads]
    assert batch_frame_crc(frame_id, payloads).tolist() == expected
    assert batch_crc_ok(frame_id, payloads).tolist() == [crc_ok(frame_id, bytes(r)) for r in payloads]
    block_bytes = e2e.CRC_BLOCK_BYTES
    try:   # rows in blocks of a few (of one row, for the longest frames), as a long batch is
        e2e.CRC_BLOCK_BYTES = 64
        assert batch_frame_crc(frame_id, payloads).tolist() == expected
    finally:
        e2e.CRC_BLOCK_BYTES = block_bytes


def test_batch_crc_ok_on_sealed_frames():
    rng = np.random.default_rng(7)
    rows = rng.integers(0, 256, (100, 48), dtype=np.uint8)
    sealed = np.array([np.frombuffer(seal(0x18, bytearray(r)), np.uint8) for r in rows])
    ok = batch_crc_ok(0x18, sealed)
    assert ok.all()
    sealed[5, 20] ^= 0x10
    assert batch_crc_ok(0x18, sealed).tolist() == [i != 5 for i in range(100)]


def test_counter_errors_with_wrap_and_previous_chunk():
    counters = np.array([14, 15, 0, 1, 3, 4, 4])
    assert check_counters(counters, 16).errors.tolist() == [False, False, False, False, True, False, True]
    assert check_counters(counters, 16, previous=13).errors.tolist()[0] is False
    assert check_counters(counters, 16, previous=12).errors.tolist()[0] is True
    assert check_counters(np.array([], dtype=np.int64), 16).errors.tolist() == []
    assert check_counters(np.array([4095, 0]), 4096).errors.tolist() == [False, False]


def test_counter_rule_ok_repeated_some_lost_and_wrong_sequence():
    """AUTOSAR E2E evaluation: delta 1 OK, 0 REPEATED, 2..m/2 OKSOMELOST (delta - 1 missing),
    beyond that WRONGSEQUENCE (an error, no missing count)."""
    check = check_counters(np.array([5, 6, 6, 9, 2, 3]), 16, previous=4)
    assert check.delta.tolist() == [1, 1, 0, 3, 9, 1]
    assert check.repeated.tolist() == [False, False, True, False, False, False]
    assert check.errors.tolist() == [False, False, True, True, True, False]
    assert check.missing.tolist() == [0, 0, 0, 2, 0, 0]
    assert check_counters(np.array([0, 8]), 16).missing.tolist() == [0, 7]      # m / 2 is still a loss


def test_upload_checksum_is_crc16_over_one_byte_per_code():
    opt8 = [0, 12, 2, 5, 10, 14, 9, 6]  # Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+
    assert upload_checksum(opt8) == Crc16CcittFalse.calc(bytes(opt8))
    assert upload_checksum(opt8) != upload_checksum(opt8[::-1])

"""The batch decoder equals cantools' Message.decode(decode_choices=False), value and type,
for every message of the DBC and for random synthetic signal layouts."""

import math

import numpy as np
import pytest
from cantools.database.can import Message, Signal
from cantools.database.conversion import BaseConversion
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from host_tools.contract.dbc import load_database
from host_tools.contract.layouts import MessageLayout, database_layouts

DB = load_database()


def _assert_equal_to_cantools(message, payloads):
    decoded = MessageLayout.from_cantools(message).decode(payloads)
    assert set(decoded) == {s.name for s in message.signals}
    for i, row in enumerate(payloads):
        reference = message.decode(bytes(row), decode_choices=False)
        for name, expected in reference.items():
            got = decoded[name][i].item() if hasattr(decoded[name][i], "item") else decoded[name][i]
            assert type(got) is type(expected), (message.name, name, got, expected)
            if isinstance(expected, float) and math.isnan(expected):
                assert math.isnan(got)
            else:
                assert got == expected, (message.name, name, got, expected)


@pytest.mark.parametrize("name", [m.name for m in DB.messages])
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_every_dbc_message_decodes_like_cantools(name, data):
    message = DB.get_message_by_name(name)
    payloads = data.draw(arrays(np.uint8, (data.draw(st.integers(1, 30)), message.length)))
    _assert_equal_to_cantools(message, payloads)


@st.composite
def synthetic_messages(draw):
    """A message of one random signal: any byte order, length 1..64, signed or not,
    IEEE float, integer or fractional scale and offset, odd start bits included."""
    length_bytes = draw(st.sampled_from([1, 2, 3, 5, 8, 12, 16, 24, 48, 64]))
    is_float = draw(st.booleans()) and length_bytes * 8 >= 32
    if is_float:
        bits = draw(st.sampled_from([b for b in (32, 64) if b <= 8 * length_bytes]))
    else:
        bits = draw(st.integers(1, min(64, 8 * length_bytes)))
    byte_order = draw(st.sampled_from(["little_endian", "big_endian"]))
    first = draw(st.integers(0, 8 * length_bytes - bits))  # sequential position of the first bit
    start = first if byte_order == "little_endian" else 8 * (first // 8) + 7 - first % 8
    scale = draw(st.sampled_from([1, 2, -3, 0.5, 1e-9, 8.58306884765625e-05, 0.1]))
    offset = draw(st.sampled_from([0, 5, -100, 0.25, -40.0]))
    signal = Signal(
        name="S", start=start, length=bits, byte_order=byte_order,
        is_signed=draw(st.booleans()) and not is_float,
        conversion=BaseConversion.factory(scale, offset, None, is_float),
    )
    return Message(frame_id=0x123, name="Synthetic", length=length_bytes, signals=[signal],
                   is_fd=length_bytes > 8, strict=True)


@settings(max_examples=400, deadline=None)
@given(message=synthetic_messages(), data=st.data())
def test_random_layouts_decode_like_cantools(message, data):
    payloads = data.draw(arrays(np.uint8, (data.draw(st.integers(1, 8)), message.length)))
    _assert_equal_to_cantools(message, payloads)


def test_dtypes_are_int64_for_counters_and_float64_for_scaled_signals():
    layout = database_layouts(DB)[0x18]
    out = layout.decode(np.zeros((3, 48), np.uint8))
    assert out["Counter"].dtype == np.int64 and out["dThetaX"].dtype == np.float64


def test_wrong_payload_width_and_multiplexed_messages_are_refused():
    layout = database_layouts(DB)[0x10]
    with pytest.raises(ValueError, match=r"\(n, 8\)"):
        layout.decode(np.zeros((3, 7), np.uint8))
    mux = Signal("Mux", 0, 8, is_multiplexer=True)
    muxed = Signal("A", 8, 8, multiplexer_ids=[1], multiplexer_signal="Mux")
    with pytest.raises(ValueError, match="multiplexed"):
        MessageLayout.from_cantools(Message(0x1, "M", 8, [mux, muxed], strict=False))


def test_an_empty_batch_decodes_to_empty_columns():
    """Issue 16: an ImuFd batch left empty by the length/CRC checks crashed the strided view."""
    layout = MessageLayout.from_cantools(DB.get_message_by_name("ImuFd"))
    columns = layout.decode(np.zeros((0, layout.length), np.uint8))
    assert all(values.shape == (0,) for values in columns.values())


@pytest.mark.parametrize("name", [m.name for m in DB.messages if any(s.choices for s in m.signals)])
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_rows_decode_with_choices_like_cantools(name, data):
    """decode_rows against Message.decode(decode_choices=True): named values (in the table
    or not), the other signals' numbers, types and key order."""
    message = DB.get_message_by_name(name)
    payloads = data.draw(arrays(np.uint8, (data.draw(st.integers(1, 30)), message.length)))
    choices = {s.name: s.choices for s in message.signals if s.choices}
    rows = MessageLayout.from_cantools(message).decode_rows(payloads, choices)
    for row, payload in zip(rows, payloads):
        reference = message.decode(bytes(payload), decode_choices=True)
        assert list(row) == list(reference)
        assert [(type(v), str(v)) for v in row.values()] == [(type(v), str(v)) for v in reference.values()]

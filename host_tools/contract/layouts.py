"""Batch decoder: whole arrays of CAN payloads to physical signal values, with numpy.

cantools decodes one frame at a time. Here the signal layouts (start bit, length,
byte order, signedness, IEEE float, scale, offset) are read from the cantools
database once, and an ``(n, L)`` uint8 array of payloads of one message is decoded
column-wise. The result equals ``cantools.database.Message.decode(data,
decode_choices=False)`` signal by signal, value and type (int signals as int64,
scaled ones as float64), which tests/host_tools/contract/test_layouts.py proves by property
tests; the scaling rule is cantools' own (``BaseConversion.factory``).

Bit numbering (the DBC's, as cantools reads it): a little-endian (Intel) signal
occupies bits ``start .. start+length-1`` of the payload read as one little-endian
integer; a big-endian (Motorola) signal has its most significant bit at ``start``
in the "sawtooth" numbering (bit ``start % 8`` of byte ``start // 8``) and runs on
in network bit order (byte 0 first, MSB first).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

_U64 = np.uint64


@dataclass(frozen=True)
class SignalLayout:
    """Where one signal sits in the payload and how its raw value scales."""

    name: str
    start: int
    length: int
    byte_order: str  # "little_endian" or "big_endian"
    is_signed: bool
    is_float: bool
    scale: int | float
    offset: int | float
    scaling: str  # "identity": raw; "integer": raw*scale+offset as int; "linear": as float

    @classmethod
    def from_cantools(cls, signal) -> SignalLayout:
        # imported here: cantools imports python-can (see host_tools.contract.compiled)
        from cantools.database.conversion import BaseConversion, IdentityConversion, LinearIntegerConversion

        conversion = BaseConversion.factory(signal.scale, signal.offset, None, signal.is_float)
        if isinstance(conversion, IdentityConversion):
            scaling = "identity"
        elif isinstance(conversion, LinearIntegerConversion):
            scaling = "integer"
        else:
            scaling = "linear"
        return cls(signal.name, signal.start, signal.length, signal.byte_order, signal.is_signed,
                   signal.is_float, conversion.scale, conversion.offset, scaling)

    def _bit_span(self) -> tuple[int, int]:
        """(first bit, one past the last bit) in sequential numbering: little-endian bit
        order for Intel signals, network (MSB-first) order for Motorola signals."""
        if self.byte_order == "little_endian":
            return self.start, self.start + self.length
        msb = 8 * (self.start // 8) + 7 - self.start % 8
        return msb, msb + self.length

    def _word(self, width: int) -> tuple[int, int] | None:
        """(byte offset, lowest bit) of an 8-byte word of a ``width``-byte payload that holds the
        whole signal (read in the signal's byte order; the lowest bit of the signal in that
        word's value), or None when none does. Worked out once per width."""
        plans = self.__dict__.setdefault("_words", {})   # (a frozen dataclass: not a field, not compared)
        if width not in plans:
            first_bit, end_bit = self._bit_span()
            first, last = first_bit // 8, (end_bit - 1) // 8
            window = 8 * (first // 8)   # the aligned word that holds the signal, if one does
            if last - window >= 8 or window + 8 > width:
                window = min(first, width - 8)
            if window >= 0 and last - window < 8:
                low = first_bit - 8 * window if self.byte_order == "little_endian" else 8 * (window + 8) - end_bit
                plans[width] = (window, low)
            else:
                plans[width] = None
        return plans[width]

    def raw(self, payloads: np.ndarray) -> np.ndarray:
        """The raw bit field of every row as uint64 (sign and float not yet applied).

        Fast path: one 8-byte load per row (a strided view, aligned when the signal lies in
        one of the payload's aligned words: every signal of a classic frame) when an 8-byte
        word of the payload holds the whole signal, shifted and masked into one new array;
        else byte by byte. The array returned is always new (``decode`` works in it in place).
        """
        first_bit, end_bit = self._bit_span()
        first, last = first_bit // 8, (end_bit - 1) // 8
        if last >= payloads.shape[1]:
            raise ValueError(f"signal {self.name} ends in byte {last}, beyond {payloads.shape[1]}-byte payloads")
        mask = _U64((1 << self.length) - 1) if self.length < 64 else _U64(0xFFFFFFFFFFFFFFFF)
        if len(payloads) == 0:      # a batch left empty by the length and CRC checks (no buffer to view)
            return np.zeros(0, dtype=_U64)
        word = self._word_view(payloads, "u8")
        if word is not None:
            out = np.right_shift(word, _U64(self._word(payloads.shape[1])[1]), dtype=_U64)
            out &= mask
            return out
        columns = [payloads[:, b].astype(_U64) for b in range(first, last + 1)]
        if self.byte_order == "little_endian":
            shift = first_bit % 8
            acc = np.zeros(len(payloads), dtype=_U64)
            for j, column in enumerate(columns[:8]):
                acc |= column << _U64(8 * j)
            acc >>= _U64(shift)
            if len(columns) == 9:
                acc |= columns[8] << _U64(64 - shift)
        else:
            shift = 8 * (last + 1) - end_bit
            acc = np.zeros(len(payloads), dtype=_U64)
            for column in columns[:8]:
                acc = (acc << _U64(8)) | column
            if len(columns) == 9:
                acc = (acc << _U64(8 - shift)) | (columns[8] >> _U64(shift))
            else:
                acc >>= _U64(shift)
        return acc & mask

    def _word_view(self, payloads: np.ndarray, kind: str) -> np.ndarray | None:
        """The 8-byte word of every row that holds the signal (``_word``), a strided view of
        ``payloads`` as ``kind`` ("u8" or "i8") in the signal's byte order; None when none does."""
        plan = self._word(payloads.shape[1])
        if plan is None or not len(payloads) or not payloads.flags.c_contiguous:
            return None
        endian = "<" if self.byte_order == "little_endian" else ">"
        return np.ndarray((len(payloads),), dtype=endian + kind, buffer=payloads, offset=plan[0],
                          strides=(payloads.shape[1],))

    def _integers(self, payloads: np.ndarray) -> np.ndarray | None:
        """The signal of every row as int64, sign applied, in one new array, for an integer
        signal of fewer than 64 bits that an 8-byte word holds (else None): shifted to the top
        of the word and back (arithmetic shift: the sign comes with it), or shifted down and
        masked; one pass where the signal starts or ends at the word's edge."""
        if self.is_float or self.length == 64:
            return None
        word = self._word_view(payloads, "i8" if self.is_signed else "u8")
        if word is None:
            return None
        low = self._word(payloads.shape[1])[1]
        above = 64 - low - self.length    # bits of the word above the signal
        if self.is_signed:
            if not above:
                return np.right_shift(word, low, dtype=np.int64)
            out = np.left_shift(word.view(word.dtype.byteorder + "u8"), _U64(above), dtype=_U64).view(np.int64)
            out >>= 64 - self.length
            return out
        if not above:
            out = np.right_shift(word, _U64(low), dtype=_U64)
        elif not low:
            out = np.bitwise_and(word, _U64((1 << self.length) - 1), dtype=_U64)
        else:
            out = np.right_shift(word, _U64(low), dtype=_U64)
            out &= _U64((1 << self.length) - 1)
        return out.view(np.int64)   # below 2**length: the same value as int64

    def decode(self, payloads: np.ndarray) -> np.ndarray:
        """Physical values of every row, as cantools' decode(decode_choices=False) gives them."""
        value = self._integers(payloads)
        if value is not None:
            return self._scaled(value)
        raw = self.raw(payloads)   # a new array: worked in place below (the same values, fewer copies)
        if self.is_float:
            if self.length == 32:
                value = raw.astype(np.uint32).view(np.float32).astype(np.float64)
            elif self.length == 64:
                value = raw.view(np.float64)
            else:
                raise ValueError(f"signal {self.name}: a float signal must be 32 or 64 bits")
        elif self.length == 64:
            value = raw.view(np.int64) if self.is_signed else raw  # unsigned: uint64, would not fit int64
        else:
            value = raw.view(np.int64)   # below 2**length: the same value as int64
            if self.is_signed:
                sign = np.int64(1 << (self.length - 1))
                value ^= sign
                value -= sign
        return self._scaled(value)

    def _scaled(self, value: np.ndarray) -> np.ndarray:
        """``value`` (raw, sign applied; a new array, worked in place) scaled by cantools' rule."""
        if self.scaling == "identity":
            return value
        if self.scaling == "integer":
            bound = (1 << self.length) * abs(self.scale) + abs(self.offset)
            if bound < 2**63:
                value = value.astype(np.int64, copy=False)
                value *= np.int64(self.scale)
                value += np.int64(self.offset)
                return value
            return np.array([int(v) * self.scale + self.offset for v in value.tolist()], dtype=object)
        if isinstance(self.scale, int) and not self.is_float:
            # an integer scale with a fractional offset: cantools multiplies the integers
            # exactly and rounds once when it adds the offset; so must we
            if (1 << self.length) * abs(self.scale) < 2**63:
                value = value.astype(np.int64, copy=False)
                value *= np.int64(self.scale)
                scaled = value.astype(np.float64)
                scaled += self.offset
                return scaled
            return np.array([int(v) * self.scale + self.offset for v in value.tolist()], dtype=np.float64)
        # value.astype(float64) * scale + offset, in raw's buffer (cast in place: no new array to page in)
        if value.dtype == np.float64:
            scaled = value
        elif value.dtype.itemsize == 8:
            scaled = value.view(np.float64)
            scaled[...] = value
        else:
            scaled = value.astype(np.float64)
        scaled *= self.scale
        if self.offset or self.is_float or not self.scale > 0:   # (+ 0.0 changes only a -0.0: none here)
            scaled += self.offset
        return scaled


@dataclass(frozen=True)
class MessageLayout:
    """The layouts of one message's signals, read once from the cantools database."""

    name: str
    frame_id: int
    length: int
    is_fd: bool
    signals: tuple[SignalLayout, ...]

    @classmethod
    def from_cantools(cls, message) -> MessageLayout:
        if message.is_multiplexed():
            raise ValueError(f"message {message.name} is multiplexed; the batch decoder does not do multiplexing")
        return cls(message.name, message.frame_id, message.length, message.is_fd,
                   tuple(SignalLayout.from_cantools(s) for s in message.signals))

    def signal(self, name: str) -> SignalLayout:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(f"{self.name} has no signal {name}")

    def decode(self, payloads: np.ndarray, names: tuple[str, ...] | None = None,
               decoded: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Decode an ``(n, length)`` uint8 array: {signal name: (n,) array}, all signals or ``names``
        (those in ``decoded``, already decoded from these payloads, taken from there)."""
        payloads = np.asarray(payloads, dtype=np.uint8)
        if payloads.ndim != 2 or payloads.shape[1] != self.length:
            raise ValueError(f"{self.name}: payloads must be (n, {self.length}), not {payloads.shape}")
        wanted = self.signals if names is None else tuple(self.signal(n) for n in names)
        decoded = decoded or {}
        return {s.name: decoded[s.name] if s.name in decoded else s.decode(payloads) for s in wanted}

    def decode_rows(self, payloads: np.ndarray, choices: dict[str, dict]) -> list[dict]:
        """One dict per row, as cantools' ``Message.decode(data, decode_choices=True)`` gives
        it: Python numbers, and where the raw value of a signal with a value table is in
        ``choices`` ({signal: cantools' ``signal.choices``}) its named value instead."""
        columns = {name: values.tolist() for name, values in self.decode(payloads).items()}
        for name, table in choices.items():
            signal = self.signal(name)
            raw = signal if signal.scaling == "identity" else replace(signal, scale=1, offset=0, scaling="identity")
            named = [table.get(int(value)) for value in raw.decode(payloads).tolist()]
            columns[name] = [value if choice is None else choice for value, choice in zip(columns[name], named)]
        names = list(columns)
        return [dict(zip(names, row)) for row in zip(*columns.values())]


def database_layouts(db) -> dict[int, MessageLayout]:
    """{frame ID: MessageLayout} of every message of a cantools database."""
    return {m.frame_id: MessageLayout.from_cantools(m) for m in db.messages}


def allowed_values(message) -> dict[str, frozenset[int] | tuple[float, float]]:
    """{signal: the raw values its value table names (a frozenset), or its (minimum, maximum)}
    for the signals of ``message`` whose raw range holds values the DBC does not allow: value
    tables, and integer signals (scale 1, offset 0) with a narrower range. A frame with
    another value passed its CRC by chance: it is corrupt."""
    allowed: dict[str, frozenset[int] | tuple[float, float]] = {}
    for signal in message.signals:
        if signal.choices:
            allowed[signal.name] = frozenset(int(v) for v in signal.choices)
        elif (not signal.is_float and signal.scale == 1 and signal.offset == 0
              and signal.minimum is not None and signal.maximum is not None):
            raw_low = -(1 << (signal.length - 1)) if signal.is_signed else 0
            raw_high = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
            if signal.minimum > raw_low or signal.maximum < raw_high:
                allowed[signal.name] = (float(signal.minimum), float(signal.maximum))
    return allowed


def within_tables(raw: dict, allowed: dict) -> bool:
    """True when the raw signal values of one frame (``message.decode(..., scaling=False)``)
    are all allowed (``allowed_values``)."""
    return all(rule[0] <= raw[name] <= rule[1] if isinstance(rule, tuple) else int(raw[name]) in rule
               for name, rule in allowed.items())


def rows_within_tables(layout: MessageLayout, payloads: np.ndarray, allowed: dict) -> np.ndarray:
    """Bool mask of the ``(n, length)`` payloads of one message whose raw signal values are
    all allowed (``allowed_values``): ``within_tables`` for every row at once."""
    ok = np.ones(len(payloads), bool)
    if not len(payloads):
        return ok
    for name, rule in allowed.items():
        signal = layout.signal(name)
        if signal.scaling != "identity":   # the raw value, as cantools' decode(scaling=False) gives it
            signal = replace(signal, scale=1, offset=0, scaling="identity")
        values = signal.decode(payloads)
        if isinstance(rule, tuple):
            ok &= (values >= rule[0]) & (values <= rule[1])
        else:
            ok &= np.isin(values, np.fromiter(rule, np.int64))
    return ok

"""What an independent receiver's recording (candump's log of a vcan) says of the frames:
the E2E figures of a message in the order that receiver got its frames, and whether the
sender lost anything.

Both are written here one frame at a time, apart from the product's numpy rule
(``host_tools.contract.e2e.CounterCheck``), to judge the product's figures against.
"""

from __future__ import annotations

import can

from host_tools.contract.e2e import crc_ok
from host_tools.traffic.inspect import LATE_WINDOW

COUNTER_COLUMNS = ("corrupt", "cnt_err", "lost", "gaps")


def e2e_figures(message, frames: list[can.Message]) -> dict[str, int]:
    """corrupt, cnt_err, lost and gaps of one message's frames in arrival order, as inspect's
    docstring defines them: a corrupt frame (wrong length, or a Crc that fails) keeps no slot;
    each intact Counter is compared with the last intact one (cnt_err), and with the newest
    one (lost: the Counters skipped, less those that came late, less than ``LATE_WINDOW``
    behind; gaps: the jumps not all of whose Counters came late)."""
    modulus = 1 << message.get_signal_by_name("Counter").length
    window = min(LATE_WINDOW, modulus // 2)
    figures = dict.fromkeys(COUNTER_COLUMNS, 0)
    previous = newest = None           # newest: the newest Counter, unwrapped
    skipped: dict[int, int] = {}       # an unwrapped Counter skipped -> the jump that skipped it
    unfilled: dict[int, int] = {}      # a jump -> its Counters that have not come
    for frame in frames:
        if len(frame.data) != message.length or not crc_ok(frame.arbitration_id, bytes(frame.data)):
            figures["corrupt"] += 1
            continue
        counter = message.decode(frame.data)["Counter"]
        if previous is not None and (counter - previous) % modulus != 1:
            figures["cnt_err"] += 1
        previous = counter
        if newest is None:
            newest = counter
            continue
        ahead = (counter - newest) % modulus
        if 0 < ahead <= modulus // 2:
            if ahead > 1:
                jump = len(unfilled)
                unfilled[jump] = ahead - 1
                skipped.update({newest + k: jump for k in range(1, ahead)})
            newest += ahead
        elif ahead > modulus // 2 and modulus - ahead >= window:
            newest, skipped = counter, {}      # out of sequence: the stream again from it
        elif ahead and (jump := skipped.pop(newest - (modulus - ahead), None)) is not None:
            unfilled[jump] -= 1                # came late
    figures["lost"] = sum(unfilled.values())
    figures["gaps"] = sum(1 for left in unfilled.values() if left)
    return figures


def frames_of(message, frames: list[can.Message]) -> list[can.Message]:
    return [m for m in frames if m.arbitration_id == message.frame_id]


def device_messages(db) -> list:
    return [message for message in db.messages if "RINS_Gimbal" in message.senders]


def assert_device_lost_nothing(db, frames: list[can.Message]) -> None:
    """Every frame of the device intact, and its Counters, in the order of the frames'
    timestamps (the kernel takes them as it queues a frame, before any reorder of the
    delivery), without a gap from the first frame to the last."""
    for message in device_messages(db):
        sent = sorted(frames_of(message, frames), key=lambda m: m.timestamp)
        broken = [m for m in sent if len(m.data) != message.length or not crc_ok(m.arbitration_id, bytes(m.data))]
        assert not broken, (message.name, broken[:3])
        modulus = 1 << message.get_signal_by_name("Counter").length
        counters = [message.decode(m.data)["Counter"] for m in sent]
        assert all((b - a) % modulus == 1 for a, b in zip(counters, counters[1:])), (message.name, counters)

"""Rotation sequences: the built-ins the device knows and the assembly of an upload.

Built-in ids (DBC value table SequenceId): 1 OPT8 (optimal, 8 motions, winds the inner
gimbal +720 deg per period), 2 OPT16 (each of the 16 motions once, zero net winding),
3 FLIP_Z (a single-axis two-position flip, not optimal, for comparison); 0 is the
uploaded sequence. The host knows only the names.

Upload protocol (DBC messages SeqUploadBegin/Step/Commit): Begin(length 1..64, start
attitude) opens it, the steps arrive in order 0..length-1, Commit(length, checksum)
validates it: length, checksum (CRC-16/CCITT-FALSE over the motion codes), chain
(each step starts where the previous ended, the first at the start attitude), closure
(ends at the start attitude), travel limits (``gimbal.first_travel_violation`` from the
start attitude's nominal winding). A rejected frame changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

from .gimbal import (
    MOTIONS,
    Attitude,
    Motion,
    TravelLimits,
    Winding,
    first_travel_violation,
    first_unchained_step,
    is_closed,
    parse_motions,
)
from .protocol import NO_STEP, RejectReason, upload_checksum

MAX_UPLOAD_LENGTH = 64
UPLOADED_ID = 0


@dataclass(frozen=True)
class Sequence:
    """A feasible, closed rotation sequence."""
    name: str
    motions: tuple[Motion, ...]

    @property
    def start(self) -> Attitude:
        return self.motions[0].start

    def __len__(self) -> int:
        return len(self.motions)


def _builtin(name: str, text: str) -> Sequence:
    return Sequence(name, tuple(parse_motions(text)))


BUILTIN_SEQUENCES: dict[int, Sequence] = {
    1: _builtin("OPT8", "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"),
    2: _builtin("OPT16", "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+ Az- Dz- Ax- Bz+ Cx- Dx- Cz+ Bx-"),
    3: _builtin("FLIP_Z", "Az+ Dz-"),
}


@dataclass(frozen=True)
class Rejection:
    """Why a frame was rejected: the DBC RejectReason and the step it refers to."""
    reason: RejectReason
    step: int = NO_STEP


class UploadSession:
    """An open upload: Begin has been accepted, steps are being collected."""

    def __init__(self, length: int, start: Attitude) -> None:
        self.length = length
        self.start = start
        self.codes: list[int] = []

    @staticmethod
    def check_begin(length: int, start_attitude: int) -> Rejection | None:
        if not 1 <= length <= MAX_UPLOAD_LENGTH:
            return Rejection(RejectReason.BAD_LENGTH)
        if start_attitude not in tuple(Attitude):
            return Rejection(RejectReason.BAD_ARGUMENT)
        return None

    def add_step(self, index: int, motion_code: int) -> Rejection | None:
        """Accept step ``index`` (must be the next one) or say why not; nothing changes on a reject."""
        if index != len(self.codes) or index >= self.length:
            return Rejection(RejectReason.STEP_OUT_OF_ORDER, min(index, NO_STEP))
        if not 0 <= motion_code < 16:
            return Rejection(RejectReason.UNKNOWN_MOTION, index)
        self.codes.append(motion_code)
        return None

    def commit(self, length: int, checksum: int, limits: TravelLimits) -> Sequence | Rejection:
        """The validated sequence, or the first rule it breaks (order: length, checksum,
        chain, closure, travel limits)."""
        if length != self.length or len(self.codes) != self.length:
            return Rejection(RejectReason.LENGTH_MISMATCH,
                             len(self.codes) if len(self.codes) < self.length else NO_STEP)
        if checksum != upload_checksum(self.codes):
            return Rejection(RejectReason.CHECKSUM_MISMATCH)
        motions = [MOTIONS[code] for code in self.codes]
        bad = first_unchained_step(motions, self.start)
        if bad is not None:
            return Rejection(RejectReason.NOT_CHAINED, bad)
        if not is_closed(motions, self.start):
            return Rejection(RejectReason.NOT_CLOSED, len(motions) - 1)
        bad = first_travel_violation(motions, Winding.of(self.start), limits)
        if bad is not None:
            return Rejection(RejectReason.TRAVEL_LIMIT, min(bad, NO_STEP))
        return Sequence("UPLOADED", tuple(motions))


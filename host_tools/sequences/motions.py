"""Rotation sequences as text: the 16 motions, parsing, feasibility and closure.

Conventions (rins-model.md section 3; the project's fixed conventions):

* attitudes A (alpha=0, beta=0), B (0, 180), C (180, 180), D (180, 0), degrees;
* a motion turns one gimbal by 180 degrees: the outer axis ``z`` links A<->D and
  B<->C, the inner axis ``x`` links A<->B and D<->C; its sign is the sign of the
  change of its gimbal angle;
* motion code = 4*attitude + 2*axis + sign (A=0..D=3, z=0 x=1, +=0 -=1), so
  0 Az+, 1 Az-, 2 Ax+, 3 Ax-, 4 Bz+, ... 15 Dx-;
* text form "Az+ Dx- Cz- ..." (tokens separated by spaces and/or commas).

An odd number of motions can never be closed: write an attitude as the bits
(alpha/180, beta/180); every motion flips exactly one bit, so the parity of the bit
sum alternates step by step and returns to its start only after an even number of
steps.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from host_tools.contract.dbc import builtin_sequence_ids
from host_tools.exceptions import UsageError

ATTITUDES = "ABCD"
#: Gimbal angles (alpha = outer, beta = inner) of each attitude, degrees.
ATTITUDE_ANGLES_DEG = {"A": (0.0, 0.0), "B": (0.0, 180.0), "C": (180.0, 180.0), "D": (180.0, 0.0)}
AXES = "zx"
#: Where a motion about each axis leads, whatever its sign.
_NEIGHBOUR = {
    "z": {"A": "D", "D": "A", "B": "C", "C": "B"},
    "x": {"A": "B", "B": "A", "D": "C", "C": "D"},
}
_TOKEN = re.compile(r"^([A-Za-z])([A-Za-z])([+-])$")


@dataclass(frozen=True)
class Motion:
    """One 180-degree gimbal motion.

    start, end: attitude letters; axis: "z" (outer) or "x" (inner); sign: +1 or -1,
    the sign of the change of the moved gimbal's angle; code: 4*att + 2*axis + sign_bit.
    """

    start: str
    axis: str
    sign: int
    code: int
    end: str

    @property
    def name(self) -> str:
        return f"{self.start}{self.axis}{'+' if self.sign > 0 else '-'}"

    @property
    def angle_change_deg(self) -> tuple[float, float]:
        """(outer, inner) gimbal angle change of this motion, degrees."""
        delta = 180.0 * self.sign
        return (delta, 0.0) if self.axis == "z" else (0.0, delta)

    def __str__(self) -> str:
        return self.name


def _make_motion(code: int) -> Motion:
    start = ATTITUDES[code // 4]
    axis = AXES[(code // 2) % 2]
    sign = -1 if code % 2 else +1
    return Motion(start=start, axis=axis, sign=sign, code=code, end=_NEIGHBOUR[axis][start])


#: The 16 motions, indexed by their code.
MOTIONS: tuple[Motion, ...] = tuple(_make_motion(code) for code in range(16))
_BY_NAME = {m.name: m for m in MOTIONS}


def motion_from(start: str, axis: str, sign: int) -> Motion:
    """The motion that turns ``axis`` with ``sign`` (+1/-1) from attitude ``start``."""
    return MOTIONS[4 * ATTITUDES.index(start) + 2 * AXES.index(axis) + (0 if sign > 0 else 1)]


def format_sequence(motions) -> str:
    """The text form "Az+ Dz+ ..." of a list of motions."""
    return " ".join(m.name for m in motions)


def _token_problem(token: str) -> str:
    match = _TOKEN.match(token)
    if not match:
        return "a motion is an attitude A-D, an axis z or x and a sign + or - (e.g. 'Az+')"
    attitude, axis, _ = match.groups()
    if attitude not in ATTITUDES:
        return f"attitude '{attitude}' is not one of A, B, C, D"
    if axis not in AXES:
        return f"axis '{axis}' is not z (outer) or x (inner)"
    return "not a motion"


def parse_sequence(text: str) -> list[Motion]:
    """Parse "Az+ Dx- Cz- ..." (spaces and/or commas) into motions.

    Raises UsageError naming the first bad token, its 1-based position and why.
    Feasibility is not checked here (see check_chain).
    """
    tokens = [t for t in re.split(r"[\s,]+", text.strip()) if t]
    if not tokens:
        raise UsageError("empty sequence: give motions like 'Az+ Dz+ Ax+ Bz-'")
    motions = []
    for position, token in enumerate(tokens, start=1):
        motion = _BY_NAME.get(token)
        if motion is None:
            raise UsageError(f"unknown motion '{token}' at position {position}: {_token_problem(token)}")
        motions.append(motion)
    return motions


def check_start(start: str) -> str:
    """Return ``start`` if it is an attitude letter, else raise UsageError."""
    if start not in ATTITUDE_ANGLES_DEG:
        raise UsageError(f"start attitude '{start}' is not one of A, B, C, D")
    return start


def check_chain(motions, start: str | None = None, closed: bool = True) -> None:
    """Check that the motions form a feasible chain (and, if ``closed``, a period).

    Feasible: each motion starts where the previous one ended (and the first one at
    ``start`` when given). Closed: the last one ends where the first one started.
    Raises UsageError naming the first step that breaks the chain and why.
    """
    motions = list(motions)
    if not motions:
        raise UsageError("empty sequence: give motions like 'Az+ Dz+ Ax+ Bz-'")
    if start is not None:
        check_start(start)
        if motions[0].start != start:
            raise UsageError(
                f"step 1 '{motions[0].name}' starts at {motions[0].start}, not at the start attitude {start}"
            )
    for step in range(1, len(motions)):
        previous, motion = motions[step - 1], motions[step]
        if motion.start != previous.end:
            raise UsageError(
                f"step {step + 1} '{motion.name}' starts at {motion.start} but step {step} "
                f"'{previous.name}' ends at {previous.end}: each motion must start where the last one ended"
            )
    if closed and motions[-1].end != motions[0].start:
        parity = " (an odd number of motions can never close)" if len(motions) % 2 else ""
        raise UsageError(f"not closed: ends at {motions[-1].end}, started at {motions[0].start}{parity}")


def gimbal_travel_deg(motions) -> dict[str, dict[str, float]]:
    """Net and peak travel of each gimbal over the motions, degrees.

    Returns {"outer": {"net": .., "peak": ..}, "inner": {...}}: net = the sum of the
    signed 180-degree turns; peak = the largest |unwrapped angle - start angle| reached.
    """
    result = {}
    for index, gimbal in enumerate(("outer", "inner")):
        angle = peak = 0.0
        for motion in motions:
            angle += motion.angle_change_deg[index]
            peak = max(peak, abs(angle))
        result[gimbal] = {"net": angle, "peak": peak}
    return result


#: The longest sequence the device takes in one upload (docs/firmware.md: SequenceLength 1..64).
MAX_UPLOAD_STEPS = 64


def resolve_sequence(text: str, db) -> tuple[int, list | None]:
    """(SequenceId, motions to upload or None): a built-in name of the DBC, or steps.

    Raises UsageError (malformed or infeasible steps, naming the token) before anything runs.
    """
    builtins = builtin_sequence_ids(db)
    if text.strip().upper() in builtins:
        return builtins[text.strip().upper()], None
    if text.strip() and not re.search(r"[\s,+-]", text.strip()):     # one word, no motion sign: a name
        raise UsageError(f"--sequence {text.strip()!r}: neither a built-in sequence ({', '.join(builtins)}) "
                         "nor steps like 'Az+ Dz+ Ax+ Bz-'")
    motions = parse_sequence(text)
    check_chain(motions, closed=True)
    if len(motions) > MAX_UPLOAD_STEPS:
        raise UsageError(f"--sequence: {len(motions)} steps; the device takes at most {MAX_UPLOAD_STEPS} "
                         "(SeqUploadBegin.SequenceLength, docs/firmware.md)")
    return 0, motions


def builtin_sequence_steps(db) -> dict[str, str]:
    """{name: steps} of the device's built-in sequences, from the DBC (the contract both sides
    share): the names of SequenceId's value table, the steps from its comment ("OPT8: Az+ ...;")."""
    comment = db.get_message_by_name("HostCommand").get_signal_by_name("SequenceId").comment or ""
    steps = {}
    for name in builtin_sequence_ids(db):
        match = re.search(rf"\b{re.escape(name)}: ((?:[A-D][zx][+-][ ,]*)+)", comment)
        if match:
            steps[name] = match.group(1).strip(" ,")
    return steps


def named_or_steps(text: str) -> tuple[str | None, list[Motion]]:
    """(the built-in name or None, the motions) of a built-in name (OPT8, OPT16, FLIP_Z: the
    DBC's) or of steps "Az+ Dz+ ...". Raises UsageError naming the bad token or name."""
    word = text.strip()
    if word and not re.search(r"[\s,+-]", word):      # one token without a sign: a name
        from host_tools.contract.dbc import load_database
        steps = builtin_sequence_steps(load_database())
        if word.upper() in steps:
            return word.upper(), parse_sequence(steps[word.upper()])
        raise UsageError(f"unknown sequence '{word}': give steps like 'Az+ Dz+ Ax+ Bz-' or a built-in "
                         f"name ({', '.join(steps)})")
    return None, parse_sequence(text)

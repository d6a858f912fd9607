"""host_tools.sequences.motions: the motion codes, parsing and chain checks."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from host_tools.exceptions import UsageError
from host_tools.sequences.motions import (
    MOTIONS,
    check_chain,
    format_sequence,
    gimbal_travel_deg,
    motion_from,
    parse_sequence,
)

OPT8 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"


def test_codes_follow_the_fixed_convention():
    names = [m.name for m in MOTIONS]
    assert names[:6] == ["Az+", "Az-", "Ax+", "Ax-", "Bz+", "Bz-"]
    assert names[15] == "Dx-"
    for code, motion in enumerate(MOTIONS):
        assert motion.code == code == motion_from(motion.start, motion.axis, motion.sign).code


def test_links_between_attitudes():
    ends = {(m.start, m.axis): m.end for m in MOTIONS}
    assert ends == {
        ("A", "z"): "D", ("D", "z"): "A", ("B", "z"): "C", ("C", "z"): "B",
        ("A", "x"): "B", ("B", "x"): "A", ("D", "x"): "C", ("C", "x"): "D",
    }


def test_parse_spaces_and_commas():
    assert format_sequence(parse_sequence(" Az+,Dz+ , Ax+  Bz-")) == "Az+ Dz+ Ax+ Bz-"


@pytest.mark.parametrize(
    "text, message",
    [
        ("Az+ Dz+ Qz+", "unknown motion 'Qz+' at position 3: attitude 'Q'"),
        ("Ay+", "unknown motion 'Ay+' at position 1: axis 'y'"),
        ("Az", "unknown motion 'Az' at position 1: a motion is"),
        ("", "empty sequence"),
        (" , ", "empty sequence"),
    ],
)
def test_parse_errors_name_the_token(text, message):
    with pytest.raises(UsageError, match="^" + message.replace("+", r"\+")):
        parse_sequence(text)


def test_opt8_is_a_closed_chain():
    check_chain(parse_sequence(OPT8), start="A")


@pytest.mark.parametrize(
    "text, start, message",
    [
        ("Az+ Dz+ Ax+ Cz-", None, "step 4 'Cz-' starts at C but step 3 'Ax+' ends at B"),
        ("Az+ Dz+", "B", "step 1 'Az+' starts at A, not at the start attitude B"),
        ("Az+ Dx+", None, "not closed: ends at C, started at A"),
        ("Az+", None, "not closed: ends at D, started at A (an odd number"),
        ("Az+ Dz+", "Q", "start attitude 'Q'"),
    ],
)
def test_chain_errors_name_the_step(text, start, message):
    with pytest.raises(UsageError, match="^" + message.replace("+", r"\+").replace("(", r"\(")):
        check_chain(parse_sequence(text), start=start)


def test_open_chain_allowed_when_not_closed():
    check_chain(parse_sequence("Az+ Dx+"), closed=False)


def test_opt8_winds_inner_720():
    travel = gimbal_travel_deg(parse_sequence(OPT8))
    assert travel["inner"]["net"] == 720.0 and travel["outer"]["net"] == 0.0
    assert travel["inner"]["peak"] == 720.0 and travel["outer"]["peak"] == 360.0


@given(st.lists(st.integers(0, 1), min_size=1, max_size=15).filter(lambda c: len(c) % 2 == 1),
       st.sampled_from("ABCD"))
def test_odd_chains_never_close(choices, start):
    """Attitude parity: every motion flips one angle bit, so odd chains cannot close."""
    motions, attitude = [], start
    for choice in choices:
        motion = motion_from(attitude, "zx"[choice], +1)
        motions.append(motion)
        attitude = motion.end
    with pytest.raises(UsageError, match="not closed"):
        check_chain(motions)

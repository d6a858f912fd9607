"""Built-in sequences and the upload assembly (rins-model.md sections 1 and 7)."""

import collections

from hypothesis import given
from hypothesis import strategies as st

from firmware_sim.gimbal import MOTIONS, Attitude, TravelLimits, Winding, first_unchained_step, is_closed
from firmware_sim.protocol import RejectReason, load_database, upload_checksum
from firmware_sim.sequences import BUILTIN_SEQUENCES, Rejection, Sequence, UploadSession

DB = load_database()


def test_builtin_ids_and_names_match_the_dbc():
    table = DB.get_message_by_name("HostCommand").get_signal_by_name("SequenceId").choices
    assert {i: s.name for i, s in BUILTIN_SEQUENCES.items()} == {int(k): str(v) for k, v in table.items() if k}


def winding_after(seq):
    w = Winding.of(seq.start)
    for m in seq.motions:
        w = w.after(m)
    return w


def test_builtins_are_feasible_and_closed():
    for seq in BUILTIN_SEQUENCES.values():
        assert first_unchained_step(seq.motions, seq.start) is None, seq.name
        assert is_closed(seq.motions, seq.start), seq.name


def test_opt8_winds_the_inner_gimbal_720_and_opt16_uses_each_motion_once_with_zero_winding():
    opt8, opt16, flip = BUILTIN_SEQUENCES[1], BUILTIN_SEQUENCES[2], BUILTIN_SEQUENCES[3]
    assert len(opt8) == 8 and winding_after(opt8) == Winding(0, 4)          # +720 deg inner
    assert len(opt16) == 16 and sorted(m.code for m in opt16.motions) == list(range(16))
    assert winding_after(opt16) == Winding(0, 0)
    assert [m.name for m in flip.motions] == ["Az+", "Dz-"] and winding_after(flip) == Winding(0, 0)


def test_dwell_is_equal_at_the_four_attitudes_for_the_optimal_ones():
    """Condition 2 of section 7: every attitude is dwelt at equally often."""
    for seq in (BUILTIN_SEQUENCES[1], BUILTIN_SEQUENCES[2]):
        ends = collections.Counter(m.end for m in seq.motions)
        assert set(ends.values()) == {len(seq) // 4} and len(ends) == 4


@given(st.lists(st.integers(0, 15), min_size=1, max_size=64), st.integers(0, 3))
def test_commit_agrees_with_the_chain_and_closure_rules(codes, start):
    session = UploadSession(len(codes), Attitude(start))
    for i, c in enumerate(codes):
        assert session.add_step(i, c) is None
    result = session.commit(len(codes), upload_checksum(codes), TravelLimits())
    motions = [MOTIONS[c] for c in codes]
    bad = first_unchained_step(motions, Attitude(start))
    if bad is not None:
        assert result == Rejection(RejectReason.NOT_CHAINED, bad)
    elif not is_closed(motions, Attitude(start)):
        assert result == Rejection(RejectReason.NOT_CLOSED, len(codes) - 1)
    else:
        assert isinstance(result, Sequence) and [m.code for m in result.motions] == codes


def test_checksum_is_checked_before_the_chain():
    session = UploadSession(2, Attitude.A)
    session.add_step(0, 0)
    session.add_step(1, 0)                                                  # not chained
    assert session.commit(2, upload_checksum([0, 1]), TravelLimits()).reason == RejectReason.CHECKSUM_MISMATCH
    assert session.commit(2, upload_checksum([0, 0]), TravelLimits()) == Rejection(RejectReason.NOT_CHAINED, 1)

"""host_tools.sequences.design and rins-host design: the paper's claims, proved by the tool itself."""

import itertools
import math
import re

import numpy as np
import pytest

from host_tools.cli import main
from host_tools.sequences.conditions import ALL_TERMS, nominal_term_sizes, validate_sequence, validate_text
from host_tools.sequences.design import design, dwell_aware_search, enumerate_halves, rank
from host_tools.sequences.motion_errors import exact_motion_errors
from host_tools.sequences.motions import ATTITUDES, MOTIONS, check_chain, parse_sequence
from host_tools.sequences.verdict import largest_term, parse_requirement, residual_scaled


def _brute_force(length, start="A"):
    """Every closed path of ``length`` steps, checked one by one (no meet in the middle)."""
    found = []
    for choices in itertools.product(range(4), repeat=length):
        attitude, codes = start, []
        for choice in choices:
            motion = MOTIONS[4 * ATTITUDES.index(attitude) + choice]
            codes.append(motion.code)
            attitude = motion.end
        if attitude == start and not np.sum([exact_motion_errors(c) for c in codes], axis=0).any():
            found.append(tuple(codes))
    return found


#: The key columns the designer keeps: those some motion's exact error uses.
KEY_COLUMNS = np.flatnonzero(np.array([exact_motion_errors(c).reshape(-1) for c in range(16)]).any(axis=0))


@pytest.fixture(scope="module")
def sixteen():
    return design(16, metrics=False)


def _rows(result):
    return {tuple(r) for r in result.codes(np.arange(result.count)).tolist()}


@pytest.mark.parametrize("length", (2, 4, 6))
def test_no_optimal_sequence_shorter_than_8(length):
    for start in ATTITUDES:
        assert design(length, start).count == 0
    assert _brute_force(length) == []


def test_optimal_8_exist_and_match_brute_force():
    result = design(8)
    assert result.count == 32
    assert _rows(result) == set(_brute_force(8))
    assert result.attitude_cancelled == 32    # every one also has equal dwells (condition 2)
    for row in range(result.count):   # each one passes the validator's attitude and dwell conditions
        v = validate_sequence([MOTIONS[c] for c in result.codes(np.array([row]))[0]], 0.2, 3.0)
        assert v.attitude_ok.all() and v.dwell_ok


def test_every_optimal_8_winds_the_inner_gimbal_720():
    result = design(8)
    inner_net = result.winding_deg[:, 1, 0]
    outer_net = result.winding_deg[:, 0, 0]
    assert sorted(set(inner_net)) == [-720.0, 720.0]
    assert (inner_net == 720.0).sum() == (inner_net == -720.0).sum() == 16
    assert not outer_net.any()


def test_every_start_attitude_has_32():
    assert [design(8, s, metrics=False).count for s in ATTITUDES] == [32] * 4


def test_two_different_optimal_8_in_a_row_are_optimal(sixteen):
    eights = design(8)
    sixteen = _rows(sixteen)
    codes = eights.codes(np.arange(eights.count)).tolist()
    for a, b in itertools.permutations(codes, 2):
        motions = [MOTIONS[c] for c in a + b]
        check_chain(motions, start="A")
        assert not np.sum([exact_motion_errors(m.code) for m in motions], axis=0).any()
        assert tuple(a + b) in sixteen          # and the designer finds it


def _eulerian_count_from(start_degree=4):
    """BEST theorem: Eulerian circuits = t_w prod (deg - 1)!; linear ones from A: x deg(A)."""
    laplacian = np.zeros((4, 4))
    for m in MOTIONS:
        i, j = ATTITUDES.index(m.start), ATTITUDES.index(m.end)
        laplacian[i, i] += 1
        laplacian[i, j] -= 1
    arborescences = round(np.linalg.det(laplacian[1:, 1:]))
    return arborescences * math.factorial(start_degree - 1) ** 4 * start_degree


def test_each_of_the_16_motions_once_always_cancels(sixteen):
    """The designer's 16-motion set holds every sequence of 16 distinct motions (BEST count)."""
    codes = sixteen.codes(np.arange(sixteen.count))
    distinct = np.array([len(set(row)) == 16 for row in codes.tolist()])
    assert distinct.sum() == _eulerian_count_from() == 165888
    assert not np.sum([exact_motion_errors(c) for c in range(16)], axis=0).any()


def test_opt16_is_found_and_lengths_2_mod_4_have_none(sixteen):
    sixteen = _rows(sixteen)
    opt16 = tuple(m.code for m in parse_sequence("Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+ Az- Dz- Ax- Bz+ Cx- Dx- Cz+ Bx-"))
    assert opt16 in sixteen
    assert design(10, metrics=False).count == design(14, metrics=False).count == 0


def test_halves_keys_are_the_sums_of_the_steps():
    halves = enumerate_halves("C", 3, 0.2, 4.0, 9.8)
    assert len(halves.codes) == 64
    for row in (0, 17, 63):
        codes = halves.codes[row]
        check_chain([MOTIONS[c] for c in codes], start="C", closed=False)
        full = np.sum([exact_motion_errors(c).reshape(-1) for c in codes], axis=0)
        assert np.array_equal(halves.keys[row], full[KEY_COLUMNS])
        assert not np.delete(full, KEY_COLUMNS).any()


@pytest.mark.parametrize("rate_dps, dwell_s", [(10.0, 10.0), (30.0, 2.0)])
def test_metrics_equal_the_validator(rate_dps, dwell_s):
    result = design(12, rate_rad_s=math.radians(rate_dps), dwell_s=dwell_s)
    for row in (0, result.count // 2, result.count - 1):
        v = validate_text(result.sequence_text(row), rate_dps, dwell_s)
        assert result.dv_norm_mps[row] == pytest.approx(v.norm(v.dv_mps), rel=1e-9)
        assert result.dp_norm_m[row] == pytest.approx(v.norm(v.dp_m), rel=1e-9)
        for quantity, largest in (("velocity", result.largest_dv_term), ("position", result.largest_dp_term)):
            scaled = residual_scaled(quantity, v.dv_mps, v.dp_m, nominal_term_sizes())
            assert ALL_TERMS[largest[row]] == largest_term(scaled)[0]
        w = v.winding_deg
        assert result.winding_deg[row, 0, 0] == w["outer"]["net"] and result.winding_deg[row, 1, 0] == w["inner"]["net"]
        assert result.peak_travel_deg[row] == max(w["outer"]["peak"], w["inner"]["peak"])


def test_requirements_filter_like_the_validator():
    result = design(12, requirements=(parse_requirement("velocity=250"), parse_requirement("position:m_zx=20")))
    assert 0 < result.meets.sum() < result.count
    for row in (int(np.argmax(result.meets)), int(np.argmin(result.meets))):
        v = validate_text(result.sequence_text(row), 10.0, 10.0)
        dv = residual_scaled("velocity", v.dv_mps, v.dp_m, nominal_term_sizes())
        dp = residual_scaled("position", v.dv_mps, v.dp_m, nominal_term_sizes())
        within = np.sqrt(np.sum(dv**2)) <= 250 and np.hypot(*dp[ALL_TERMS.index("m_zx")]) <= 20
        assert bool(result.meets[row]) == within


def test_rank_orders():
    result = design(12)
    for by, key in (("velocity", result.dv_norm_mps), ("position", result.dp_norm_m),
                    ("winding", result.peak_travel_deg)):
        order = rank(result, by)
        assert np.all(np.diff(key[order]) >= 0)


def test_no_shorter_optimal_sequence_even_with_dwells():
    for length in (2, 4, 6):
        closed, non_bias, found = dwell_aware_search(length)
        assert closed == 2 * 4 ** (length - 1) and found == []
    closed, _, found = dwell_aware_search(8)
    assert {f.text for f in found} == {design(8).sequence_text(r) for r in range(32)}


def _run(capsys, *argv):
    status = main(["design", *argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_count_last_line(capsys):
    status, out, _ = _run(capsys, "--length", "8", "--count")
    assert status == 0 and out.strip().splitlines()[-1] == "32"
    status, out, _ = _run(capsys, "--length", "6", "--count")
    assert out.strip().splitlines()[-1] == "0"


def test_cli_top_lists(capsys):
    status, out, _ = _run(capsys, "--length", "8", "--rank", "position", "--top", "3")
    lines = [line for line in out.splitlines() if re.match(r"\s+\d+\s+[A-D][zx][+-]", line)]
    assert status == 0 and len(lines) == 3


@pytest.mark.parametrize("argv, message", [
    (["--length", "7"], "--length 7 is odd"),
    (["--length", "0"], "--length 0 is out of range: supported are even lengths 2 to 18"),
    (["--length", "20"], "--length 20 is out of range"),
    (["--length", "8", "--start", "Q"], "start attitude 'Q'"),
    (["--length", "8", "--rate", "-3"], "argument --rate: must be a finite number >= 1"),
    (["--length", "8", "--dwell", "0"], "argument --dwell: must be a finite number > 0"),
    (["--length", "8", "--top", "0"], "argument --top: must be an integer >= 1"),
    (["--length", "12", "--with-dwells"], "--length 12 is out of range: supported are even lengths 2 to 10"),
])
def test_cli_bad_input(capsys, argv, message):
    status, out, err = _run(capsys, *argv)
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and message in err


def test_cli_json(capsys):
    import json

    status, out, _ = _run(capsys, "--length", "8", "--json", "--top", "2", "--rank", "winding")
    data = json.loads(out)
    assert status == 0 and data["count"] == 32 and data["search_space"] == 4 ** 8
    assert len(data["top"]) == 2 and all(abs(t["inner_net_deg"]) == 720 for t in data["top"])

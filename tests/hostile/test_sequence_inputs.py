"""Issue 11's inputs attacked: --require, --compare, built-in names, the term names.

Every case is one line on stderr, exit status 2, nothing on stdout, and no file written
(a --plot named beside a bad --require is never created).
"""

from __future__ import annotations

import pytest

from tests.hostile.harness import assert_promise, run_host

OPT8 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"


@pytest.mark.parametrize("argv, message", [
    (["validate", OPT8, "--require", "speed=3"], "unknown key 'speed'"),
    (["validate", OPT8, "--require", "Velocity=3"], "unknown key 'Velocity'"),
    (["validate", OPT8, "--require", "velocity=-1"], "positive number"),
    (["validate", OPT8, "--require", "velocity=-0"], "positive number"),
    (["validate", OPT8, "--require", "position=nan"], "positive number"),
    (["validate", OPT8, "--require", "position=inf"], "positive number"),
    (["validate", OPT8, "--require", "position=1e999"], "positive number"),
    (["validate", OPT8, "--require", "velocity=1,5"], "not a number"),
    (["validate", OPT8, "--require", "velocity="], "not a number"),
    (["validate", OPT8, "--require", "=5"], "unknown key ''"),
    (["validate", OPT8, "--require", "velocity:=5"], "no term after ':'"),
    (["validate", OPT8, "--require", "velocity:b_q=5"], "unknown term 'b_q'"),
    (["validate", OPT8, "--require", "velocity:B_X=5"], "unknown term 'B_X'"),
    (["validate", OPT8, "--require", "position:ba_x:1=5"], "unknown term 'ba_x:1'"),
    (["validate", OPT8, "--require", "velocity==5"], "not a number"),
    (["validate", OPT8, "--require", "velocity=5", "--require", "velocity=6"], "given twice"),
    (["validate", "--compare", "OPT8", "NOPE"], "unknown sequence 'NOPE'"),
    (["validate", "--compare", "OPT8", "Az+ Dx+"], "not closed"),
    (["validate", "--compare", "OPT8", "--model", "full"], "apply to one sequence"),
    (["validate", OPT8, "--compare", "OPT8"], "not both"),
    (["validate", "OPT8 OPT16"], "unknown motion 'OPT8'"),
    (["validate", "opt-8"], "unknown motion 'opt-8'"),
    (["validate", ""], "empty sequence"),
    (["validate", ","], "empty sequence"),
    (["design", "--length", "8", "--require", "velocity=-3"], "positive number"),
    (["design", "--length", "8", "--require", "accel=3"], "unknown key 'accel'"),
    (["design", "--length", "8", "--require", "velocity:zz=3", "--json"], "unknown term 'zz'"),
])
def test_bad_sequence_input_is_one_line(argv, message, tmp_path):
    plot = tmp_path / "p.png"
    extra = ["--plot", plot] if argv[0] == "validate" and "--compare" not in argv else []
    result = run_host(argv + extra, cwd=tmp_path)
    assert_promise(result, (2,))
    assert result.out == "" and message in result.err, result.describe()
    assert not plot.exists() and not list(tmp_path.iterdir())


def test_compare_needs_a_sequence():
    assert_promise(run_host(["validate", "--compare"]), (2,))

"""rins-host validate / design / motions through the CLI: the verdicts of issue 11.

Optimal (the seed paper): feasible, closed, the attitude error of every excited term
cancelled, equal dwell at A, B, C, D -> exit 0; not optimal (each failed condition and term
named) -> 1; velocity and position graded, pass/fail only with --require; bad input -> 2.
"""

import contextlib
import io
import json
import math
import random
import subprocess
import sys

import numpy as np
import pytest

from host_tools.cli import main
from host_tools.sequences.design import design
from host_tools.sequences.motions import ATTITUDES, MOTIONS, format_sequence, parse_sequence

OPT8 = "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"
LITERATURE = [
    "Az+ Dx- Cz- Bx- Ax- Bz- Cx- Dz+",
    "Az+ Dx- Cz- Bx- Ax- Bz- Cx- Dz+ Az- Dx+ Cz+ Bx+ Ax+ Bz+ Cx+ Dz-",
    "Az+ Dx- Cz- Bx- Ax- Bz- Cx- Dz+ Ax+ Bz+ Cx+ Dz- Az- Dx+ Cz+ Bx+",
    "OPT8",
    "OPT16",
]
NAVGRADE_ERRORS = """
[gimbal]
rate_dps = 8.0
dwell_s = 6.0
[site]
latitude_deg = 60.0
[errors.gyro]
bias_dph = [0.02, -0.01, 0.03]
scale_factor_ppm = [10.0, -20.0, 10.0]
misalignment_arcsec = [10.0, -10.0, 30.0, -10.0, 10.0, -5.0]
[errors.accel]
bias_ug = [50.0, -80.0, 50.0]
scale_factor_ppm = [10.0, -10.0, 40.0]
misalignment_arcsec = [20.0, -10.0, 10.0, -10.0, 10.0, -10.0]
"""


def _run(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def _verdict(out: str) -> str:
    return next(line for line in out.splitlines() if line.startswith("verdict:"))


def _each_motion_once(rng: random.Random) -> str:
    """A random Eulerian circuit of the 16 motions from A (each motion exactly once), by
    randomised depth-first search with backtracking."""
    def extend(path, used, at):
        if len(path) == 16:
            return path if at == "A" else None
        choices = [m for m in MOTIONS if m.start == at and m.code not in used]
        rng.shuffle(choices)
        for motion in choices:
            found = extend(path + [motion], used | {motion.code}, motion.end)
            if found:
                return found
        return None
    return format_sequence(extend([], frozenset(), "A"))


@pytest.fixture(scope="module")
def optimal_eights():
    result = design(8, metrics=False)
    return [result.sequence_text(row) for row in range(result.count)]


@pytest.mark.parametrize("steps", LITERATURE)
def test_literature_sequences_are_optimal(capsys, steps):
    status, out, _ = _run(capsys, "validate", steps)
    assert status == 0
    assert _verdict(out) == ("verdict: optimal (feasible, closed, attitude error of every excited term "
                             "cancelled, equal dwell at A, B, C, D)")
    assert "3 velocity (7.3, graded)" in out and "mm/s per" in out and "4 position (7.4, graded)" in out


def test_random_each_motion_once_sequences_are_optimal(capsys):
    rng = random.Random(11)
    sequences = {_each_motion_once(rng) for _ in range(12)}
    assert len(sequences) >= 10
    for steps in sequences:
        assert sorted(m.code for m in parse_sequence(steps)) == list(range(16))
        status, out, _ = _run(capsys, "validate", steps)
        assert status == 0 and _verdict(out).startswith("verdict: optimal ("), steps


def test_pairs_of_different_optimal_eights_are_optimal(capsys, optimal_eights):
    rng = random.Random(8)
    for _ in range(10):
        first, second = rng.sample(optimal_eights, 2)
        status, out, _ = _run(capsys, "validate", f"{first} {second}")
        assert status == 0 and _verdict(out).startswith("verdict: optimal ("), (first, second)


@pytest.mark.parametrize("steps, terms, dwell", [
    ("Az+ Dz+ Az- Dz-", "b_z", True),
    ("Az+ Dx+ Cz+ Bx-", "b_y, s_x, s_z, m_xz, m_zx", False),
])
def test_failing_sequences_name_the_terms_left(capsys, steps, terms, dwell):
    status, out, _ = _run(capsys, "validate", steps)
    assert status == 1
    verdict = _verdict(out)
    assert verdict.startswith(f"verdict: not optimal: 1 attitude: not cancelled for {terms}")
    assert ("2 dwell: unequal (A 20 s, B 0 s, C 0 s, D 20 s)" in verdict) == dwell
    status, out, _ = _run(capsys, "validate", steps, "--json")
    data = json.loads(out)
    assert status == 1 and data["verdict"] == "not optimal" and data["exit_status"] == 1
    assert data["failed"][0]["terms"] == terms.split(", ")


@pytest.fixture(scope="module")
def best_16_velocity_mm_s():
    """The smallest velocity residual norm of any optimal 16-motion sequence, from the designer."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["design", "--length", "16", "--top", "1", "--json"]) == 0
    data = json.loads(out.getvalue())
    assert data["count"] == 272928
    return data["dv_norm_mps_range"][0] * 1e3


@pytest.mark.slow
def test_require_velocity_below_the_best_fails_every_16(capsys, optimal_eights, best_16_velocity_mm_s):
    limit = f"velocity={best_16_velocity_mm_s * 0.999:.6g}"
    status, out, _ = _run(capsys, "design", "--length", "16", "--require", limit, "--count")
    assert status == 1 and out.strip().splitlines()[-1] == "0"      # all 272,928 fail it
    rng = random.Random(16)
    sixteens = LITERATURE[1:3] + ["OPT16", _each_motion_once(rng), " ".join(rng.sample(optimal_eights, 2))]
    for steps in sixteens:
        status, out, _ = _run(capsys, "validate", steps, "--require", limit)
        verdict = _verdict(out)
        assert status == 1 and verdict.startswith("verdict: optimal, requirement not met: 3 velocity: "), verdict
        assert f"exceeds --require {limit}" in verdict


def test_require_above_a_residual_passes(capsys):
    steps = LITERATURE[1]
    data = json.loads(_run(capsys, "validate", steps, "--json")[1])
    dv, dp = data["graded"]["velocity"]["norm"], data["graded"]["position"]["norm"]
    status, out, _ = _run(capsys, "validate", steps, "--require", f"velocity={dv * 1.001:.6g}",
                          "--require", f"position={dp * 1.001:.6g}")
    assert status == 0 and "--require velocity=" in _verdict(out) and " met (" in _verdict(out)
    status, out, _ = _run(capsys, "validate", steps, "--require", f"position={dp * 0.999:.6g}")
    assert status == 1 and "4 position: " in _verdict(out)
    term, largest = data["graded"]["velocity"]["largest_term"], data["graded"]["velocity"]["largest"]
    assert _run(capsys, "validate", steps, "--require", f"velocity:{term}={largest * 1.001:.6g}")[0] == 0
    assert _run(capsys, "validate", steps, "--require", f"velocity:{term}={largest * 0.999:.6g}")[0] == 1


def test_residuals_are_reported_per_term_and_norm_with_units_and_period(capsys):
    status, out, _ = _run(capsys, "validate", OPT8, "--json")
    data = json.loads(out)
    graded = data["graded"]
    assert graded["period_s"] == pytest.approx(224.0)
    assert graded["velocity"]["unit"] == "mm/s per period" and graded["position"]["unit"] == "m per period"
    assert len(graded["velocity"]["per_term"]) == 24 and "ma_xy" in graded["position"]["per_term"]
    per_term = np.array(list(graded["velocity"]["per_term"].values()))
    assert graded["velocity"]["norm"] == pytest.approx(np.sqrt(np.sum(per_term**2)))
    assert data["verdict"] == "optimal" and data["optimal"] and data["failed"] == []
    text = _run(capsys, "validate", OPT8)[1]
    assert "graded, per 224 s period (RSS over the 24 terms at their sizes): 3 velocity 199.1 mm/s" in text


def test_accelerometer_terms_grade_position(capsys):
    """The accelerometer's velocity error cancels over OPT8's period; its position error does not."""
    data = json.loads(_run(capsys, "validate", OPT8, "--json")[1])
    velocity, position = data["graded"]["velocity"]["per_term"], data["graded"]["position"]["per_term"]
    assert all(abs(v) < 1e-9 for name in velocity if name[1] == "a" for v in velocity[name])
    assert max(abs(v) for name in position if name[1] == "a" for v in position[name]) > 0.5   # m
    assert data["never_excited"] == ["s_y", "m_xy", "m_zy", "sa_x", "ma_yx", "ma_zx"]


def test_compare_report_card(capsys):
    status, out, _ = _run(capsys, "validate", "--compare", "OPT8", "OPT16", "Az+ Dz+ Az- Dz-")
    assert status == 1                     # one of them is not optimal
    rows = {line.split()[0]: line for line in out.splitlines()[2:5]}
    assert "optimal" in rows["OPT8"] and "199.1" in rows["OPT8"] and "+720/720" in rows["OPT8"]
    assert " 448 " in rows["OPT16"] and "m_zx" in rows["OPT16"]
    assert "not optimal" in rows["Az+"]
    assert "Az+ Dz+ Az- Dz-: 1 attitude: not cancelled for b_z" in out
    status, out, _ = _run(capsys, "validate", "--compare", "OPT8", LITERATURE[0], "--json")
    data = json.loads(out)
    assert status == 0 and [r["verdict"] for r in data["rows"]] == ["optimal", "optimal"]
    single = json.loads(_run(capsys, "validate", LITERATURE[0], "--json")[1])
    assert data["rows"][1]["dv_norm_mm_s"] == pytest.approx(single["graded"]["velocity"]["norm"], rel=1e-12)


def test_design_ranks_with_the_users_imu(capsys, tmp_path):
    """design --errors FILE --latitude DEG: the same sizes, rate, dwell and g as validate --errors."""
    errors = tmp_path / "imu.toml"
    errors.write_text(NAVGRADE_ERRORS)
    status, out, _ = _run(capsys, "design", "--length", "8", "--errors", errors, "--latitude", "10",
                          "--rank", "position", "--top", "3", "--json")
    data = json.loads(out)
    assert status == 0 and data["rate_dps"] == 8.0 and data["dwell_s"] == 6.0 and data["latitude_deg"] == 10.0
    for row in data["top"]:
        check = json.loads(_run(capsys, "validate", row["sequence"], "--errors", errors, "--latitude", "10",
                                "--json")[1])
        assert row["dp_norm_m"] == pytest.approx(check["graded"]["position"]["norm"], rel=1e-9)
        assert row["dv_norm_mps"] * 1e3 == pytest.approx(check["graded"]["velocity"]["norm"], rel=1e-9)
        assert row["largest_position_term"] == check["graded"]["position"]["largest_term"]
    nominal = json.loads(_run(capsys, "design", "--length", "8", "--rank", "position", "--top", "3",
                              "--json")[1])
    assert nominal["top"][0]["dp_norm_m"] != pytest.approx(data["top"][0]["dp_norm_m"])


def test_design_verdict_and_exit_status(capsys):
    status, out, _ = _run(capsys, "design", "--length", "6")
    assert status == 1 and _verdict(out) == "verdict: no optimal sequence of 6 motions from A"
    status, out, _ = _run(capsys, "design", "--length", "8", "--top", "2")
    assert status == 0 and _verdict(out) == "verdict: 32 optimal sequences of 8 motions from A"
    status, out, _ = _run(capsys, "design", "--length", "8", "--require", "velocity=1", "--count")
    assert status == 1 and out.strip().splitlines()[-1] == "0"


def test_motions_tables(capsys):
    status, out, _ = _run(capsys, "motions")
    assert status == 0
    assert "accelerometer: velocity error dv per motion" in out
    assert "   2 Ax+    A->B   +pi ba_x/W +2 g ma_xy/W" in out and "+pi/2 g ma_yz/W" in out
    assert "closed form vs quadrature" in out and "accelerometer" in out.split("closed form vs quadrature")[-1]
    status, out, _ = _run(capsys, "motions", "--paper-table")
    assert status == 0
    lines = out.splitlines()
    header = next(line for line in lines if line.lstrip().startswith("source"))
    assert header.split()[2:] == ["z+", "z-", "x+", "x-"]
    row = next(line for line in lines if line.startswith("bias") and " A " in line)
    assert "(+2 b_y, -2 b_x, -pi b_z)/W" in row       # Az+: rins-model.md's worked row
    assert sum(line[:4] in ("bias", "SF  ", "MA  ") for line in lines) == 3


# The --require, --compare and name attacks are in tests/hostile/test_sequence_inputs.py.
@pytest.mark.parametrize("argv, message", [
    (["validate", OPT8, "--require", "speed=3"], "unknown key 'speed'"),
    (["validate", OPT8, "--require", "position=0"], "the limit must be a positive number"),
    (["validate", OPT8, "--require", "velocity:q_x=1"], "unknown term 'q_x'"),
    (["validate", "OPT9"], "unknown sequence 'OPT9'"),
    (["validate"], "give the sequence"),
    (["validate", "--compare", "OPT8", "--plot", "x.png"], "apply to one sequence"),
    (["validate", "Az+ Qz+"], "unknown motion 'Qz+' at position 2"),
    (["validate", "Az+ Dx+"], "not closed: ends at C, started at A"),
    (["validate", "Az+ Ax+"], "step 2 'Ax+' starts at A but step 1 'Az+' ends at D"),
    (["validate", OPT8, "--start", "B"], "step 1 'Az+' starts at A, not at the start attitude B"),
    (["validate", OPT8, "--start", "E"], "start attitude 'E'"),
    (["validate", OPT8, "--rate", "0"], "argument --rate: must be a finite number >= 1 and <= 100, got '0'"),
    (["validate", OPT8, "--dwell", "-1"], "argument --dwell: must be a finite number > 0 and <= 86400, got '-1'"),
    (["validate", OPT8, "--latitude", "95"], "argument --latitude: must be a finite number > -90 and < 90"),
    (["validate", OPT8, "--errors", "/nonexistent.toml"], "cannot read"),
    (["design", "--length", "8", "--latitude", "-90"], "argument --latitude"),
])
def test_bad_input_is_one_line_exit_2(capsys, argv, message):
    status, out, err = _run(capsys, *argv)
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and message in err, err


@pytest.mark.slow
def test_exit_statuses_as_processes(tmp_path):
    """The same statuses from the installed entry point's module, a separate process each."""
    def run(*argv):
        return subprocess.run([sys.executable, "-m", "host_tools.cli", *argv], capture_output=True, text=True,
                              timeout=120)
    assert run("validate", LITERATURE[0]).returncode == 0
    assert run("validate", "Az+ Dz+ Az- Dz-").returncode == 1
    bad = run("validate", OPT8, "--require", "velocity:nope=3")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr


def test_errors_file_scales_the_terms(capsys, tmp_path):
    cfg = tmp_path / "e.toml"
    cfg.write_text("[errors.gyro]\nmisalignment_arcsec = [0, 0, 0, 20, 0, 0]\n[errors.accel]\nbias_ug = [0, 0, 7]\n"
                   "[gimbal]\nrate_dps = 5\n")
    status, out, _ = _run(capsys, "validate", OPT8, "--errors", cfg, "--json")
    data = json.loads(out)
    assert data["rate_dps"] == pytest.approx(5.0)
    assert data["term_values"]["m_yz"] == pytest.approx(math.radians(20 / 3600))
    assert data["term_values"]["ba_z"] == pytest.approx(7e-6 * 9.80665)
    assert data["term_values"]["b_x"] == 0.0


def test_plot_and_full_model(capsys, tmp_path):
    png = tmp_path / "p.png"
    assert _run(capsys, "validate", OPT8, "--plot", png)[0] == 0
    assert png.stat().st_size > 10_000
    status, out, _ = _run(capsys, "validate", OPT8, "--model", "full")
    assert status == 0 and "full model" in out and "  ma_zy  phi (" in out


def test_start_attitudes(capsys):
    for attitude in ATTITUDES[1:]:
        eights = design(8, attitude, metrics=False)
        status, out, _ = _run(capsys, "validate", eights.sequence_text(0), "--start", attitude)
        assert status == 0

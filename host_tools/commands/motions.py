"""rins-host motions: the 16 motions, their gyro rates (Table 1), attitude errors (Table 2) and
the accelerometer's velocity errors (the second table); --paper-table: Table 2 in the paper's layout."""

from __future__ import annotations

import json
import math

import numpy as np

from host_tools.arguments import number
from host_tools.earth import normal_gravity
from host_tools.error_config import GIMBAL_RATE_RANGE_DPS
from host_tools.exceptions import CommandError
from host_tools.sequences.accel_errors import (
    ACCEL_SYMBOLS,
    ACCEL_TERMS,
    accel_motion_table,
    accel_never_excited_terms,
    exact_dwell_accel_errors,
)
from host_tools.sequences.motion_errors import (
    BIAS_TERMS,
        TERMS,
    format_axis_errors,
    motion_table,
    never_excited_terms,
)
from host_tools.sequences.motions import ATTITUDES, motion_from

NAME = "motions"
HELP = ("the 16 gimbal motions: gyro rates, the attitude error per gyro term and the velocity error per "
        "accelerometer term (closed form and integrated); --paper-table: the paper's Table 2")

#: Closed form and quadrature must agree to this, rad (m/s) per unit term (the issue's figure).
AGREEMENT = 1e-9
#: The error sources of the paper's Table 2, by the first letter of the term names.
_SOURCES = (("bias", "b"), ("SF", "s"), ("MA", "m"))
_PAPER_COLUMNS = (("z", +1), ("z", -1), ("x", +1), ("x", -1))


def add_arguments(parser) -> None:
    parser.add_argument("--rate", type=number(float, *GIMBAL_RATE_RANGE_DPS), default=10.0, metavar="DEG_S",
                        help="gimbal rate W of every 180-degree motion, deg/s (default 10)")
    parser.add_argument("--latitude", type=number(float, -90, 90, low_open=True, high_open=True), default=37.0,
                        metavar="DEG", help="latitude for g in the accelerometer table, deg (default 37)")
    parser.add_argument("--paper-table", action="store_true",
                        help="Table 2 as the seed paper lays it out: the attitude error per error source (bias, "
                             "SF, MA) and attitude before the motion (A-D) against rotation axis and direction")
    parser.add_argument("--json", action="store_true", help="numbers as JSON instead of the tables")
    parser.epilog = """\
Simplified error model (rins-model.md sections 5-6): phi_dot = -C_p^n dw (gyro terms),
dv_dot = C_p^n df with df = b_a + (S_a + M_a) f^p, f^p = C_p^n^T (0, 0, g) (accelerometer
terms), vehicle level and pointing north (C_b^n = I), ENU axes, earth rate neglected.
W is the gimbal rate in rad/s: the gyro biases b_* scale with 1/W, its scale factors s_*
and misalignments m_ij (output axis i, input axis j) do not; every accelerometer entry
scales with 1/W (a motion lasts pi/W), its scale factors and misalignments with g too.
Gravity stays on the platform z axis through an outer motion (+g at A, D; -g at B, C) and
turns in the platform y-z plane through an inner one, hence the pi/2 entries. Each entry
is computed in closed form and by adaptive quadrature of the gimbal kinematics; the two
must agree to 1e-9 (else exit 1).

examples:
  rins-host motions
  rins-host motions --paper-table
  rins-host motions --rate 20 --json > motions.json
"""


def _rate_text(omega_p: np.ndarray) -> str:
    for axis, value in zip("xyz", omega_p):
        if value:
            return f"{'+' if value > 0 else '-'}W {axis}_p"
    return "0"


def run(args) -> int:
    rate_rad_s = math.radians(args.rate)
    g_mps2 = float(normal_gravity(math.radians(args.latitude)))
    rows = motion_table(rate_rad_s)
    accel_rows = accel_motion_table(rate_rad_s, g_mps2)
    worst = max(float(np.abs(r["closed"] - r["numerical"]).max()) for r in rows)
    worst_accel = max(float(np.abs(r["closed"] - r["numerical"]).max()) for r in accel_rows)
    if args.json:
        print(json.dumps(_as_json(rows, accel_rows, args, g_mps2, worst, worst_accel), indent=1))
    elif args.paper_table:
        _print_paper_table(rows, args.rate)
    else:
        _print_table(rows, args.rate)
        print(f"closed form vs quadrature: max |difference| = {worst:.1e} rad per unit term "
              f"(16 motions x 12 terms x 3 axes)")
        print("never excited by this gimbal (no motion turns about the platform y axis): "
              + ", ".join(never_excited_terms()))
        print()
        _print_accel_table(accel_rows, args.rate, g_mps2)
        print(f"closed form vs quadrature, accelerometer: max |difference| = {worst_accel:.1e} m/s per unit "
              "term (16 motions x 12 terms x 3 axes)")
        print("never excited horizontally (gravity never reaches the platform x axis): "
              + ", ".join(accel_never_excited_terms()))
    for what, value in (("attitude", worst), ("accelerometer", worst_accel)):
        if value > AGREEMENT:
            raise CommandError(f"{what} table: closed form and quadrature disagree by {value:.3e} (> {AGREEMENT:g})")
    return 0


def _print_table(rows, rate_dps: float) -> None:
    print(f"The 16 motions at W = {rate_dps:g} deg/s ({180.0 / rate_dps:g} s per motion); "
          "attitude error dphi in ENU (C_b^n = I)")
    header = f"{'code':>4} {'motion':6} {'path':6} {'gyro rate':10} {'dphi_E':24} {'dphi_N':24} dphi_U"
    print(header)
    print("-" * len(header))
    for row in rows:
        motion = row["motion"]
        axes = [format_axis_errors(row["exact"][:, axis, :]) for axis in range(3)]
        print(f"{motion.code:>4} {motion.name:6} {motion.start + '->' + motion.end:6} "
              f"{_rate_text(row['omega_p']):10} {axes[0]:24} {axes[1]:24} {axes[2]}")


def _print_accel_table(rows, rate_dps: float, g_mps2: float) -> None:
    print(f"accelerometer: velocity error dv per motion in ENU (C_b^n = I), g = {g_mps2:.5f} m/s^2, W in rad/s")
    header = f"{'code':>4} {'motion':6} {'path':6} {'dv_E':27} {'dv_N':42} dv_U"
    print(header)
    print("-" * len(header))
    for row in rows:
        motion = row["motion"]
        axes = [format_axis_errors(row["exact"][:, axis, :], ACCEL_SYMBOLS, half_pi=True) for axis in range(3)]
        print(f"{motion.code:>4} {motion.name:6} {motion.start + '->' + motion.end:6} "
              f"{axes[0]:27} {axes[1]:42} {axes[2]}")
    print("and per dwell of T_d seconds at an attitude (times T_d):")
    for attitude in ATTITUDES:
        axes = [_dwell_axis_text(exact_dwell_accel_errors(attitude)[:, axis]) for axis in range(3)]
        print(f"     {attitude}: dv_E {axes[0]:22} dv_N {axes[1]:22} dv_U {axes[2]}")


def _dwell_axis_text(counts: np.ndarray) -> str:
    pieces = [f"{'+' if c > 0 else '-'}{'' if abs(c) == 1 else abs(c)}{symbol}"
              for c, (symbol, _) in zip(counts, ACCEL_SYMBOLS) if c]
    return " ".join(pieces) if pieces else "0"


def _paper_cell(exact: np.ndarray, kind: str) -> str:
    """One cell of Table 2: the (E, N, U) attitude error of one motion from one error source."""
    only = np.zeros_like(exact)
    rows = [t for t, name in enumerate(TERMS) if name[0] == kind]
    only[rows] = exact[rows]
    symbols = tuple((name, False) for name in TERMS)        # /W factored out of the bias cells
    axes = [format_axis_errors(only[:, axis, :], symbols) for axis in range(3)]
    return f"({', '.join(axes)})" + ("/W" if kind == "b" else "")


def _print_paper_table(rows, rate_dps: float) -> None:
    print("Table 2 (the seed paper's layout): attitude error (E, N, U) of a 180-deg motion, ENU, C_b^n = I;")
    print("rows: error source and attitude before the motion; columns: rotation axis (z outer, x inner) and direction")
    width = 30
    print((f"{'source':6} {'before':6} " + " ".join(f"{axis + ('+' if sign > 0 else '-'):{width}}"
                                                   for axis, sign in _PAPER_COLUMNS)).rstrip())
    for label, kind in _SOURCES:
        for index, attitude in enumerate(ATTITUDES):
            cells = [_paper_cell(rows[motion_from(attitude, axis, sign).code]["exact"], kind)
                     for axis, sign in _PAPER_COLUMNS]
            print((f"{label if index == 0 else '':6} {attitude:6} " + " ".join(f"{c:{width}}" for c in cells)).rstrip())
    print(f"(W = gimbal rate, rad/s: at {rate_dps:g} deg/s, 2/W = {2 / math.radians(rate_dps):.4g} s; "
          "bias b, scale factor s, misalignment m_ij = output axis i senses input axis j)")


def _as_json(rows, accel_rows, args, g_mps2: float, worst: float, worst_accel: float) -> dict:
    return {
        "rate_dps": args.rate, "g_mps2": g_mps2,
        "frame": "ENU, C_b^n = I",
        "units": {"bias": "rad per rad/s of bias", "scale_factor": "rad per unit", "misalignment": "rad per rad",
                  "accelerometer": "m/s per unit term (biases per m/s^2)"},
        "max_closed_vs_numerical_rad": worst,
        "max_closed_vs_numerical_accel_mps": worst_accel,
        "never_excited": list(never_excited_terms()),
        "accel_never_excited": list(accel_never_excited_terms()),
        "motions": [
            {
                "code": row["motion"].code, "name": row["motion"].name, "start": row["motion"].start,
                "end": row["motion"].end, "axis": row["motion"].axis, "sign": row["motion"].sign,
                "omega_p_rad_s": row["omega_p"].tolist(),
                "errors": {
                    term: {
                        "closed": row["closed"][t].tolist(),
                        "numerical": row["numerical"][t].tolist(),
                        "exact_2_pi": row["exact"][t].tolist(),
                        "per_rate": term in BIAS_TERMS,
                    }
                    for t, term in enumerate(TERMS)
                },
                "accel_dv": {
                    term: {
                        "closed": accel["closed"][t].tolist(),
                        "numerical": accel["numerical"][t].tolist(),
                        "exact_2_halfpi": accel["exact"][t].tolist(),
                    }
                    for t, term in enumerate(ACCEL_TERMS)
                },
            }
            for row, accel in zip(rows, accel_rows)
        ],
        "accel_dwell_dv_per_s": {a: {term: exact_dwell_accel_errors(a)[t].tolist() for t, term in enumerate(ACCEL_TERMS)}
                                 for a in ATTITUDES},
        "accel_dwell_units": "per second of dwell: m/s^2 per unit bias (m/s^2), times g for the other terms",
    }

"""rins-host motions: the 16 motions, their gyro rates (Table 1) and attitude errors (Table 2)."""

from __future__ import annotations

import json
import math

import numpy as np

from host_tools.arguments import number
from host_tools.error_config import GIMBAL_RATE_RANGE_DPS
from host_tools.exceptions import CommandError
from host_tools.sequences.motion_errors import BIAS_TERMS, TERMS, format_axis_errors, motion_table, never_excited_terms

NAME = "motions"
HELP = "the 16 gimbal motions: gyro rates and the attitude error per error term (closed form and integrated)"

#: Closed form and quadrature must agree to this, rad per unit term (the issue's figure).
AGREEMENT_RAD = 1e-9


def add_arguments(parser) -> None:
    parser.add_argument("--rate", type=number(float, *GIMBAL_RATE_RANGE_DPS), default=10.0, metavar="DEG_S",
                        help="gimbal rate W of every 180-degree motion, deg/s (default 10)")
    parser.add_argument("--json", action="store_true", help="numbers as JSON instead of the table")
    parser.epilog = """\
Simplified error model (rins-model.md sections 5-6): phi_dot = -C_p^n dw, vehicle level
and pointing north (C_b^n = I), ENU axes, earth rate neglected. W is the gimbal rate in
rad/s; the bias terms b_* scale with 1/W, scale factors s_* and misalignments m_ij
(output axis i, input axis j) do not. Each entry is computed in closed form and by
adaptive quadrature of the gimbal kinematics; the two must agree to 1e-9.

examples:
  rins-host motions
  rins-host motions --rate 20 --json > motions.json
"""


def _rate_text(omega_p: np.ndarray) -> str:
    for axis, value in zip("xyz", omega_p):
        if value:
            return f"{'+' if value > 0 else '-'}W {axis}_p"
    return "0"


def run(args) -> int:
    rate_rad_s = math.radians(args.rate)
    rows = motion_table(rate_rad_s)
    worst = max(float(np.abs(r["closed"] - r["numerical"]).max()) for r in rows)
    if args.json:
        print(json.dumps(_as_json(rows, args.rate, worst), indent=1))
    else:
        _print_table(rows, args.rate)
        print(f"closed form vs quadrature: max |difference| = {worst:.1e} rad per unit term "
              f"(16 motions x 12 terms x 3 axes)")
        print("never excited by this gimbal (no motion turns about the platform y axis): "
              + ", ".join(never_excited_terms()))
    if worst > AGREEMENT_RAD:
        raise CommandError(f"closed form and quadrature disagree by {worst:.3e} rad (> {AGREEMENT_RAD:g})")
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


def _as_json(rows, rate_dps: float, worst: float) -> dict:
    return {
        "rate_dps": rate_dps,
        "frame": "ENU, C_b^n = I",
        "units": {"bias": "rad per rad/s of bias", "scale_factor": "rad per unit", "misalignment": "rad per rad"},
        "max_closed_vs_numerical_rad": worst,
        "never_excited": list(never_excited_terms()),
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
            }
            for row in rows
        ],
    }

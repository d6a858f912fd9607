"""rins-host design: every optimal rotation sequence of a given length, found exhaustively."""

from __future__ import annotations

import json
import math

import numpy as np

from host_tools.arguments import number
from host_tools.error_config import DWELL_RANGE_S, GIMBAL_RATE_RANGE_DPS
from host_tools.sequences.conditions import NORM_DEFINITION
from host_tools.sequences.design import (
    MAX_DWELL_AWARE_LENGTH,
    MAX_LENGTH,
    MIN_LENGTH,
    check_length,
    design,
    dwell_aware_search,
    rank,
)
from host_tools.sequences.motions import check_start

NAME = "design"
HELP = "find every feasible closed sequence of N motions that cancels the attitude error, and rank them"


def add_arguments(parser) -> None:
    parser.add_argument("--length", type=number(int), required=True, metavar="N",
                        help=f"number of motions, even, {MIN_LENGTH} to {MAX_LENGTH}")
    parser.add_argument("--start", default="A", metavar="ATT", help="start attitude A, B, C or D (default A)")
    parser.add_argument("--count", action="store_true", help="print the number of sequences alone on the last line")
    parser.add_argument("--rank", default="velocity", choices=("velocity", "position", "winding"),
                        help="order by the velocity or position norm per period, or by gimbal winding")
    parser.add_argument("--top", type=number(int, 1), default=10, metavar="K", help="list the best K (default 10)")
    parser.add_argument("--rate", type=number(float, *GIMBAL_RATE_RANGE_DPS), default=10.0, metavar="DEG_S",
                        help="gimbal rate, deg/s (default 10)")
    parser.add_argument("--dwell", type=number(float, *DWELL_RANGE_S, low_open=True), default=10.0, metavar="S",
                        help="dwell after every motion, s (default 10)")
    parser.add_argument("--with-dwells", action="store_true",
                        help=f"instead: the closed sequences (N <= {MAX_DWELL_AWARE_LENGTH}) whose attitude error "
                             "including the dwells vanishes at some rate x dwell")
    parser.add_argument("--json", action="store_true", help="numbers as JSON")
    parser.epilog = f"""\
The attitude condition (rins-model.md 7.1) is tested exactly on integer keys; the search
is meet-in-the-middle over the 4^N paths (see host_tools/sequences/design.py). Only even N: an odd
number of motions cannot return to the start attitude (each motion flips the attitude's
parity). Up to N = {MAX_LENGTH}: the half paths of N = 20 would need about 4 GB.
Velocity: dv per period; position: dp after one period (validate --help for the
convention: phi(0) = 0 at the start of motion 1, motion then dwell). Norm: {NORM_DEFINITION}.
Winding: the peak travel of the more-travelled gimbal, then the total |net| travel.
The velocity condition (7.3) counts as met when the norm is below 1e-9 x the largest norm found.

examples:
  rins-host design --length 8 --count
  rins-host design --length 16 --rank velocity --top 5
  rins-host design --length 16 --rank position --rate 20 --dwell 5 --json
  rins-host design --length 6 --with-dwells
"""


def run(args) -> int:
    check_length(args.length, MAX_DWELL_AWARE_LENGTH if args.with_dwells else MAX_LENGTH)
    check_start(args.start)
    if args.with_dwells:
        return _run_with_dwells(args)
    result = design(args.length, args.start, math.radians(args.rate), args.dwell)
    order = rank(result, args.rank) if result.count else np.zeros(0, dtype=int)
    top = order[: args.top]
    threshold = 1e-9 * float(result.dv_norm_mps.max()) if result.count else 0.0
    meets_velocity = int(np.sum(result.dv_norm_mps <= threshold)) if result.count else 0
    if args.json:
        print(json.dumps(_as_json(args, result, top, meets_velocity), indent=1))
    elif args.count:
        print(f"optimal sequences of {args.length} motions from {args.start} (condition 7.1, exhaustive):")
        print(result.count)
    else:
        _print_report(args, result, top, meets_velocity)
    return 0


def _print_report(args, result, top, meets_velocity: int) -> None:
    print(f"optimal sequences of {args.length} motions from {args.start}: {result.count} "
          f"(exhaustive over 4^{args.length} = {4 ** args.length} paths, meet in the middle)")
    if not result.count:
        return
    print(f"  of them with equal dwell at A, B, C, D (7.2): {int(result.dwell_balanced.sum())}")
    print(f"  W = {args.rate:g} deg/s, dwell {args.dwell:g} s, period {result.period_s:g} s")
    print(f"  velocity condition (7.3) met by: {meets_velocity}; smallest dv norm "
          f"{result.dv_norm_mps.min() * 1e3:.4g} mm/s, largest {result.dv_norm_mps.max() * 1e3:.4g} mm/s per period")
    print(f"  smallest dp norm {result.dp_norm_m.min():.4g} m, largest {result.dp_norm_m.max():.4g} m after one period")
    nets = np.unique(result.winding_deg[:, 1, 0])
    print(f"  inner net winding per period over all: {', '.join(f'{n:+g}' for n in nets)} deg")
    print(f"  norm: {NORM_DEFINITION}")
    print(f"best {len(top)} by {args.rank}:")
    print(f"  {'rank':>4}  {'sequence':{4 * args.length}} {'dv mm/s':>9} {'dp m':>9}  outer net/peak  inner net/peak")
    for position, row in enumerate(top, start=1):
        w = result.winding_deg[row]
        outer = f"{w[0, 0]:+g}/{max(w[0, 1], -w[0, 2]):g}"
        inner = f"{w[1, 0]:+g}/{max(w[1, 1], -w[1, 2]):g}"
        print(f"  {position:>4}  {result.sequence_text(row):{4 * args.length}} {result.dv_norm_mps[row] * 1e3:9.4g} "
              f"{result.dp_norm_m[row]:9.4g}  {outer:14}  {inner}")


def _as_json(args, result, top, meets_velocity: int) -> dict:
    return {
        "length": args.length, "start": args.start, "rate_dps": args.rate, "dwell_s": args.dwell,
        "period_s": result.period_s, "search_space": 4 ** args.length, "count": result.count,
        "dwell_balanced": int(result.dwell_balanced.sum()), "meets_velocity": meets_velocity,
        "norm_definition": NORM_DEFINITION, "rank": args.rank,
        "top": [
            {"sequence": result.sequence_text(row), "dv_norm_mps": float(result.dv_norm_mps[row]),
             "dp_norm_m": float(result.dp_norm_m[row]),
             "outer_net_deg": float(result.winding_deg[row, 0, 0]),
             "inner_net_deg": float(result.winding_deg[row, 1, 0]),
             "peak_travel_deg": float(result.peak_travel_deg[row]),
             "dwell_balanced": bool(result.dwell_balanced[row])}
            for row in top
        ],
    }


def _run_with_dwells(args) -> int:
    closed, non_bias, found = dwell_aware_search(args.length, args.start)
    rate_rad_s = math.radians(args.rate)
    if args.json:
        print(json.dumps({"length": args.length, "start": args.start, "closed": closed,
                          "non_bias_cancelled": non_bias,
                          "found": [{"sequence": f.text, "rate_dwell_product_rad": f.rate_dwell_product}
                                    for f in found]}, indent=1))
        return 0
    print(f"closed sequences of {args.length} motions from {args.start}: {closed}; scale factor and "
          f"misalignment cancelled by the motions: {non_bias}")
    print("of those, the total attitude error with a dwell T_d after every motion vanishes for:")
    for item in found:
        if item.rate_dwell_product is None:
            print(f"  {item.text}: any rate and dwell")
        else:
            print(f"  {item.text}: only at W T_d = {item.rate_dwell_product:.6g} rad "
                  f"(dwell {item.rate_dwell_product / rate_rad_s:.6g} s at {args.rate:g} deg/s)")
    if args.count:
        print(len(found))
    elif not found:
        print("  none")
    return 0

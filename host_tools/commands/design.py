"""rins-host design: every optimal rotation sequence of a given length, found exhaustively, ranked."""

from __future__ import annotations

import json
import math

import numpy as np

from host_tools.arguments import number
from host_tools.commands import _sequence_options
from host_tools.sequences.conditions import ALL_TERMS, NORM_DEFINITION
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
from host_tools.sequences.verdict import OPTIMAL_MEANING

NAME = "design"
HELP = "find every optimal sequence of N motions (closed, attitude error cancelled, equal dwells), ranked"


def add_arguments(parser) -> None:
    parser.add_argument("--length", type=number(int), required=True, metavar="N",
                        help=f"number of motions, even, {MIN_LENGTH} to {MAX_LENGTH}")
    parser.add_argument("--start", default="A", metavar="ATT", help="start attitude A, B, C or D (default A)")
    parser.add_argument("--count", action="store_true",
                        help="print the number of optimal sequences (meeting every --require) alone on the last line")
    parser.add_argument("--rank", default="velocity", choices=("velocity", "position", "winding"),
                        help="order by the velocity or position residual norm per period (24 terms), or by "
                             "gimbal winding")
    parser.add_argument("--top", type=number(int, 1), default=10, metavar="K", help="list the best K (default 10)")
    _sequence_options.add_arguments(parser, heading=False)
    parser.add_argument("--with-dwells", action="store_true",
                        help=f"instead: the closed sequences (N <= {MAX_DWELL_AWARE_LENGTH}) whose attitude error "
                             "including the dwells vanishes at some rate x dwell")
    parser.add_argument("--json", action="store_true", help="numbers as JSON")
    parser.epilog = f"""\
optimal = {OPTIMAL_MEANING} (the seed paper's definition; conditions 1 and 2 of
rins-model.md section 7, the numbering validate uses). Condition 1 is tested exactly on
integer keys; the search is meet-in-the-middle over the 4^N paths (see
host_tools/sequences/design.py). Only even N: an odd number of motions cannot return to
the start attitude (each motion flips the attitude's parity). Up to N = {MAX_LENGTH}.
3 velocity and 4 position are graded, not judged: the residual per period of each optimal
sequence (validate --help for the convention: phi(0) = 0 at the start of motion 1, motion
then dwell), ranked by --rank; --require KEY=LIMIT keeps only the sequences within LIMIT.
Norm: {NORM_DEFINITION}.
Winding: the peak travel of the more-travelled gimbal, then the total |net| travel.
exit status: 0 when at least one optimal sequence (meeting every --require) exists, 1 when
none does, 2 bad input.

examples:
  rins-host design --length 8 --count
  rins-host design --length 16 --rank velocity --top 5
  rins-host design --length 16 --errors config/navgrade.toml --latitude 60 --rank position
  rins-host design --length 16 --require velocity=300 --count
  rins-host design --length 16 --rank position --rate 20 --dwell 5 --json
  rins-host design --length 6 --with-dwells
"""


def run(args) -> int:
    check_length(args.length, MAX_DWELL_AWARE_LENGTH if args.with_dwells else MAX_LENGTH)
    check_start(args.start)
    settings = _sequence_options.resolve(args)
    if args.with_dwells:
        return _run_with_dwells(args)
    result = design(args.length, args.start, math.radians(settings.rate_dps), settings.dwell_s,
                    latitude_deg=settings.latitude_deg, values=settings.values,
                    requirements=settings.requirements)
    order = rank(result, args.rank) if result.count else np.zeros(0, dtype=int)
    order = order[result.meets[order]]
    top = order[: args.top]
    status = 0 if len(order) else 1
    if args.json:
        print(json.dumps(_as_json(args, settings, result, top, len(order), status), indent=1))
    elif args.count:
        print(f"optimal sequences of {args.length} motions from {args.start} (conditions 1 and 2, exhaustive)"
              + (f" meeting {_requirements_text(settings)}" if settings.requirements else "") + ":")
        print(len(order))
    else:
        _print_report(args, settings, result, top, len(order))
    return status


def _requirements_text(settings) -> str:
    return ", ".join(str(r) for r in settings.requirements)


def _verdict_line(args, settings, result, meeting: int) -> str:
    what = f"{args.length} motions from {args.start}"
    if not result.count:
        return f"verdict: no optimal sequence of {what}"
    if settings.requirements and not meeting:
        return (f"verdict: none of the {result.count} optimal sequences of {what} meets "
                f"{_requirements_text(settings)}")
    met = f", {meeting} of them meeting {_requirements_text(settings)}" if settings.requirements else ""
    return f"verdict: {result.count} optimal sequences of {what}{met}"


def _print_report(args, settings, result, top, meeting: int) -> None:
    print(f"optimal sequences of {args.length} motions from {args.start}: {result.count} "
          f"(exhaustive over 4^{args.length} = {4 ** args.length} paths, meet in the middle)")
    print(f"  optimal = {OPTIMAL_MEANING}")
    print(f"  attitude error cancelled (1): {result.attitude_cancelled}; of them with equal dwell (2): {result.count}")
    if result.count:
        print(f"  W = {settings.rate_dps:g} deg/s, dwell {settings.dwell_s:g} s, period {result.period_s:g} s, "
              f"latitude {settings.latitude_deg:g} deg; term sizes {settings.sizes_text}")
        print(f"  3 velocity (graded): norm {result.dv_norm_mps.min() * 1e3:.4g} to "
              f"{result.dv_norm_mps.max() * 1e3:.4g} mm/s per period; 4 position (graded): "
              f"{result.dp_norm_m.min():.4g} to {result.dp_norm_m.max():.4g} m per period")
        if settings.requirements:
            print(f"  meeting {_requirements_text(settings)}: {meeting}")
        nets = np.unique(result.winding_deg[:, 1, 0])
        print(f"  inner net winding per period over all: {', '.join(f'{n:+g}' for n in nets)} deg")
        print(f"  norm: {NORM_DEFINITION}")
    if len(top):
        print(f"best {len(top)} by {args.rank}:")
        print(f"  {'rank':>4}  {'sequence':{4 * args.length}} {'dv mm/s':>9} {'dp m':>9}  largest dv, dp  "
              "outer net/peak  inner net/peak")
        for position, row in enumerate(top, start=1):
            w = result.winding_deg[row]
            outer = f"{w[0, 0]:+g}/{max(w[0, 1], -w[0, 2]):g}"
            inner = f"{w[1, 0]:+g}/{max(w[1, 1], -w[1, 2]):g}"
            largest = f"{ALL_TERMS[result.largest_dv_term[row]]}, {ALL_TERMS[result.largest_dp_term[row]]}"
            print(f"  {position:>4}  {result.sequence_text(row):{4 * args.length}} "
                  f"{result.dv_norm_mps[row] * 1e3:9.4g} {result.dp_norm_m[row]:9.4g}  {largest:14}  "
                  f"{outer:14}  {inner}")
    print(_verdict_line(args, settings, result, meeting))


def _as_json(args, settings, result, top, meeting: int, status: int) -> dict:
    return {
        "length": args.length, "start": args.start, "rate_dps": settings.rate_dps, "dwell_s": settings.dwell_s,
        "latitude_deg": settings.latitude_deg, "term_sizes": settings.sizes_text,
        "term_values": dict(zip(ALL_TERMS, settings.values.tolist())),
        "period_s": result.period_s, "search_space": 4 ** args.length,
        "optimal_means": OPTIMAL_MEANING, "attitude_cancelled": result.attitude_cancelled,
        "count": result.count, "requirements": [str(r) for r in settings.requirements],
        "meeting_requirements": meeting, "verdict": _verdict_line(args, settings, result, meeting),
        "exit_status": status, "norm_definition": NORM_DEFINITION, "rank": args.rank,
        "dv_norm_mps_range": [float(result.dv_norm_mps.min()), float(result.dv_norm_mps.max())] if result.count else None,
        "dp_norm_m_range": [float(result.dp_norm_m.min()), float(result.dp_norm_m.max())] if result.count else None,
        "top": [
            {"sequence": result.sequence_text(row), "dv_norm_mps": float(result.dv_norm_mps[row]),
             "dp_norm_m": float(result.dp_norm_m[row]),
             "largest_velocity_term": ALL_TERMS[result.largest_dv_term[row]],
             "largest_position_term": ALL_TERMS[result.largest_dp_term[row]],
             "outer_net_deg": float(result.winding_deg[row, 0, 0]),
             "inner_net_deg": float(result.winding_deg[row, 1, 0]),
             "peak_travel_deg": float(result.peak_travel_deg[row])}
            for row in top
        ],
    }


def _run_with_dwells(args) -> int:
    closed, non_bias, found = dwell_aware_search(args.length, args.start)
    rate_dps = args.rate if args.rate is not None else 10.0
    rate_rad_s = math.radians(rate_dps)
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
                  f"(dwell {item.rate_dwell_product / rate_rad_s:.6g} s at {rate_dps:g} deg/s)")
    if args.count:
        print(len(found))
    elif not found:
        print("  none")
    return 0

"""rins-host validate: judge a rotation sequence by the conditions of rins-model.md section 7.

Optimal (the seed paper): feasible, closed, 1 the attitude error of every excited term
cancelled, 2 equal dwell at A, B, C, D. 3 velocity and 4 position are graded, and judged
only with --require (sequences/verdict.py). ``--compare`` prints a report card instead.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from host_tools.commands import _sequence_options
from host_tools.exceptions import UsageError
from host_tools.outputs import OutputSet
from host_tools.plots import save_figure
from host_tools.sequences.accel_errors import ACCEL_TERMS
from host_tools.sequences.conditions import (
    ALL_TERMS,
    NORM_DEFINITION,
    Validation,
    full_model_period,
    validate_sequence,
)
from host_tools.sequences.motion_errors import TERMS, format_axis_errors
from host_tools.sequences.motions import check_start, format_sequence, named_or_steps
from host_tools.sequences.verdict import (
    GRADED_UNITS,
    OPTIMAL_MEANING,
    Verdict,
    graded_line,
    judge,
    largest_term,
    residual_scaled,
)

NAME = "validate"
HELP = ("judge a rotation sequence: optimal (closed, attitude error cancelled, equal dwells) or not; "
        "velocity and position residuals graded; --compare for a report card")

_URAD = 1e6


def add_arguments(parser) -> None:
    parser.add_argument("steps", metavar="STEPS", nargs="?",
                        help='the sequence, e.g. "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+", or a built-in name (OPT8, OPT16)')
    parser.add_argument("--compare", nargs="+", metavar="SEQ", default=None,
                        help="instead of STEPS: a report card, one row per sequence (steps or names)")
    parser.add_argument("--start", default=None, metavar="ATT", help="required start attitude A, B, C or D")
    _sequence_options.add_arguments(parser)
    parser.add_argument("--model", choices=("simplified", "full"), default="simplified",
                        help="full: also integrate the linear error dynamics with earth rate and Schuler coupling")
    parser.add_argument("--json", action="store_true", help="numbers as JSON")
    parser.add_argument("--plot", default=None, metavar="PNG", help="draw phi(t) and the velocity error over two periods")
    parser.epilog = f"""\
verdict (one numbering, rins-model.md section 7's):
  optimal      = {OPTIMAL_MEANING} (the seed paper's definition): exit 0
  not optimal  = 1 attitude or 2 dwell fails; each failed condition and term is named: exit 1
  optimal, requirement not met = optimal, but a --require below is exceeded: exit 1
  bad input (unknown motion or name, infeasible or open chain, bad option): one line, exit 2
  1 attitude: sum of the motions' dphi per gyro term (exact: units 2 and pi, /W for biases).
  2 dwell: equal total dwell at A, B, C and D (then the dwells' bias terms cancel).
  3 velocity (graded): the velocity error added per period P (mm/s), per term and as the norm.
    Gyro terms: dv_E = -g int_phi_N, dv_N = +g int_phi_E, int_phi = integral of phi over [0, P];
    mean tilt = int_phi / P. Accelerometer terms: dv = integral C_p^n df over [0, P].
  4 position (graded): the position error after one period from zero velocity error (m):
    -g / +g times the double integral of phi (gyro), integral (P - t) C_p^n df dt (accelerometer).
  3 and 4 become pass/fail only with --require velocity=MM_S_PER_PERIOD or position=M_PER_PERIOD
  (the norm) or velocity:TERM=... (one term). A term counts as cancelled when its residual is
  below 1e-9 of its scale (P^k times the total variation).
conventions (simplified model, ENU, earth rate neglected, vehicle at rest and level):
  The period is run as the device runs it: motion 1, dwell 1, ..., motion N, dwell N.
  phi(0) = 0 and dv(0) = 0 at the start of the first motion (the end of alignment at rest).
  Terms: gyro b_x..m_zy and accelerometer ba_x..ma_zy (bias, scale factor, misalignment
  m_ij = output axis i senses input axis j), each at its nominal size or the --errors file's.
  Norm: {NORM_DEFINITION}.
  Unobservable terms (never excited by this gimbal, or by this sequence) are listed apart
  from cancelled ones.

examples:
  rins-host validate "Az+ Dx- Cz- Bx- Ax- Bz- Cx- Dz+"
  rins-host validate OPT16 --require velocity=300 --require position=50
  rins-host validate "Az+,Dz-" --rate 20 --dwell 5 --json
  rins-host validate OPT8 --errors config/navgrade.toml --plot opt8.png
  rins-host validate OPT8 --model full --latitude 37
  rins-host validate --compare OPT8 OPT16 "Az+ Dx- Cz- Bx- Ax- Bz- Cx- Dz+" --errors config/navgrade.toml
"""


def run(args) -> int:
    with OutputSet(inputs=[args.errors]) as outputs:
        if args.plot:
            outputs.add(args.plot, "--plot", suffixes=(".png",))
        return _run(args, outputs)


def _run(args, outputs: OutputSet) -> int:
    settings = _sequence_options.resolve(args)
    if args.start is not None:
        check_start(args.start)
    if args.compare is not None:
        if args.steps is not None:
            raise UsageError("give STEPS or --compare SEQ SEQ ..., not both")
        if args.plot or args.model == "full":
            raise UsageError("--plot and --model full apply to one sequence, not to --compare")
        return _run_compare(args, settings)
    if args.steps is None:
        raise UsageError('give the sequence, e.g. rins-host validate "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+", '
                         "or --compare SEQ SEQ ...")
    name, result = _validate(args.steps, args, settings)
    verdict = judge(result, settings.values, settings.requirements)
    full = full_model_period(result, math.radians(settings.latitude_deg)) if args.model == "full" else None
    if args.plot:
        plot_validation(result, settings.values, outputs.temporary(args.plot))
    if args.json:
        print(json.dumps(_as_json(result, settings, verdict, full, name), indent=1, allow_nan=False))
    else:
        _print_report(result, settings, verdict, full, name)
    return verdict.exit_status


def executed_verdict(steps: str, rate_dps: float, dwell_s: float, errors: str) -> dict:
    """What ``rins-host validate STEPS --rate R --dwell D --errors FILE`` concludes, by the same code:
    its argv, its graded line, its verdict line and the verdict's JSON (for the demo summary)."""
    argv = ["validate", steps, "--rate", repr(float(rate_dps)), "--dwell", repr(float(dwell_s)), "--errors", str(errors)]
    args = argparse.Namespace(steps=steps, rate=float(rate_dps), dwell=float(dwell_s), heading=None, latitude=None,
                              errors=str(errors), require=[], start=None)
    settings = _sequence_options.resolve(args)
    _, result = _validate(steps, args, settings)
    verdict = judge(result, settings.values, settings.requirements)
    return {"validate_argv": argv, "graded_line": graded_line(result, settings.values), "verdict_line": verdict.line,
            **verdict.as_json()}


def _validate(text: str, args, settings) -> tuple[str | None, Validation]:
    name, motions = named_or_steps(text)
    return name, validate_sequence(motions, math.radians(settings.rate_dps), settings.dwell_s, start=args.start,
                                   heading_deg=settings.heading_deg, latitude_deg=settings.latitude_deg)


def _status(ok: bool, term: str, result: Validation, failed: str = "residual") -> str:
    if term in result.never_excited:
        return "unobservable (gimbal)"
    if term in result.not_excited:
        return "unobservable (sequence)"
    return "cancelled" if ok else failed


def _shares(scaled: np.ndarray) -> np.ndarray:
    """(24,) each term's share of the squared norm, %."""
    total = float(np.sum(scaled**2))
    return 100.0 * np.sum(scaled**2, axis=1) / total if total > 0 else np.zeros(len(scaled))


def _print_report(result: Validation, settings, verdict: Verdict, full, name: str | None) -> None:
    n, values = len(result.motions), settings.values
    print(f"sequence: {format_sequence(result.motions)}" + (f"  ({name})" if name else ""))
    print(f"  {n} motions from {result.motions[0].start}, W = {math.degrees(result.rate_rad_s):g} deg/s, "
          f"dwell {result.dwell_s:g} s, period {result.period_s:g} s, g = {result.g_mps2:.5f} m/s^2")
    print(f"  term sizes: {settings.sizes_text}")
    print(f"feasibility: feasible and closed ({result.motions[0].start} -> {result.motions[-1].end})")

    print("1 attitude (rins-model.md 7.1): sum of the motions' dphi per gyro term, exact (ENU)")
    exact_nav = result.motion_residual_exact  # body frame; equal to ENU for heading 0
    for t, term in enumerate(TERMS):
        axes = "  ".join(f"{'ENU'[a]}: {format_axis_errors(_only(exact_nav, t)[:, a, :])}" for a in range(3))
        print(f"  {term:5} {axes:40} {_status(bool(result.attitude_ok[t]), term, result, 'NOT cancelled')}")
    if abs(result.C_b_n[0, 1]) > 1e-12:
        print("  (exact residuals are in body axes; heading only rotates them)")
    print("  (accelerometer errors do not move the attitude error in this model: they enter 3 and 4)")

    times = "  ".join(f"{a}: {t:g} s" for a, t in result.dwell_time_s.items())
    bias_dwell = result.dwell_residual[:3] * values[:3, None] * _URAD
    print(f"2 dwell (7.2): {'equal' if result.dwell_ok else 'NOT equal'}; dwell per attitude {times}")
    print("  dwell dphi of the gyro biases (urad, E N U): "
          + "  ".join(f"{TERMS[t]} ({' '.join(f'{v:+.3g}' for v in bias_dwell[t])})" for t in range(3)))

    dv = residual_scaled("velocity", result.dv_mps, result.dp_m, values) + 0.0
    share = _shares(dv)
    print(f"3 velocity (7.3, graded): velocity error added per period of {result.period_s:g} s, "
          "each term at its size")
    print(f"  gyro   {'int_phi_E':>11} {'int_phi_N':>11} {'tilt_E':>9} {'tilt_N':>9} {'dv_E':>9} {'dv_N':>9} "
          f"{'share':>6}  status   (int_phi urad s, tilt urad, dv mm/s, share of the squared norm %)")
    for t, term in enumerate(TERMS):
        ip = result.int_phi[t] * values[t] * _URAD + 0.0
        tilt = result.mean_tilt[t] * values[t] * _URAD + 0.0
        print(f"  {term:6} {ip[0]:+11.4g} {ip[1]:+11.4g} {tilt[0]:+9.3g} {tilt[1]:+9.3g} "
              f"{dv[t, 0]:+9.3g} {dv[t, 1]:+9.3g} {share[t]:6.2f}  {_status(bool(result.velocity_ok[t]), term, result)}")
    print(f"  {'accel':6} {'dv_E':>9} {'dv_N':>9} {'share':>6}  status   (dv mm/s)")
    for t, term in enumerate(ACCEL_TERMS, start=len(TERMS)):
        print(f"  {term:6} {dv[t, 0]:+9.3g} {dv[t, 1]:+9.3g} {share[t]:6.2f}  "
              f"{_status(bool(result.velocity_ok[t]), term, result)}")
    print(f"  norm: {np.sqrt(np.sum(dv**2)):.4g} mm/s per {result.period_s:g} s period; sum over terms (E, N): "
          f"({dv[:, 0].sum():+.4g}, {dv[:, 1].sum():+.4g}) mm/s")

    dp = residual_scaled("position", result.dv_mps, result.dp_m, values) + 0.0
    share = _shares(dp)
    print("4 position (7.4, graded): position error after one period from zero velocity error, m")
    for t, term in enumerate(ALL_TERMS):
        print(f"  {term:6} dp_E {dp[t, 0]:+10.4g}  dp_N {dp[t, 1]:+10.4g}  share {share[t]:6.2f}  "
              f"{_status(bool(result.position_ok[t]), term, result)}")
    print(f"  norm: {np.sqrt(np.sum(dp**2)):.4g} m per {result.period_s:g} s period")

    w = result.winding_deg
    print(f"winding per period: outer net {w['outer']['net']:+g} deg, peak {w['outer']['peak']:g} deg; "
          f"inner net {w['inner']['net']:+g} deg, peak {w['inner']['peak']:g} deg")
    print(f"unobservable: never excited by this gimbal: {', '.join(result.never_excited)}; "
          f"not excited by this sequence: {', '.join(result.not_excited) or 'none'}")
    if full is not None:
        _print_full(full, values)
    print(graded_line(result, values))
    print(verdict.line)


def _only(exact: np.ndarray, t: int) -> np.ndarray:
    """The exact residual with every term but t zeroed, so format_axis_errors prints one term."""
    out = np.zeros_like(exact)
    out[t] = exact[t]
    return out


def _print_full(full, values: np.ndarray) -> None:
    print(f"full model (linear error dynamics, earth rate at {math.degrees(full.latitude_rad):g} deg, Schuler):")
    print("  per term at its size: full phi_end (urad, E N U), dv after one period (mm/s, E N) "
          "and what the simplified model misses")
    for t, term in enumerate(ALL_TERMS):
        phi = full.phi_end[t] * values[t] * _URAD
        dv = full.dv_end[t, :2] * values[t] * 1e3
        miss_phi = full.missed_phi[t] * values[t] * _URAD
        miss_dv = full.missed_dv[t, :2] * values[t] * 1e3
        print(f"  {term:6} phi ({phi[0]:+9.3g} {phi[1]:+9.3g} {phi[2]:+9.3g})  dv ({dv[0]:+9.3g} {dv[1]:+9.3g})  "
              f"missed: phi ({miss_phi[0]:+9.3g} {miss_phi[1]:+9.3g} {miss_phi[2]:+9.3g}) "
              f"dv ({miss_dv[0]:+9.3g} {miss_dv[1]:+9.3g})")


def _graded_json(result: Validation, values: np.ndarray) -> dict:
    out = {"period_s": result.period_s, "norm_definition": NORM_DEFINITION}
    for quantity, (unit, _) in GRADED_UNITS.items():
        scaled = residual_scaled(quantity, result.dv_mps, result.dp_m, values)
        term, largest = largest_term(scaled)
        out[quantity] = {"unit": unit, "norm": float(np.sqrt(np.sum(scaled**2))),
                         "per_term": {name: scaled[t].tolist() for t, name in enumerate(ALL_TERMS)},
                         "largest_term": term, "largest": largest}
    return out


def _as_json(result: Validation, settings, verdict: Verdict, full, name: str | None) -> dict:
    values = settings.values

    def per_term(array, names=TERMS):
        return {term: np.asarray(array[t]).tolist() for t, term in enumerate(names)}

    out = {
        "sequence": format_sequence(result.motions), "name": name,
        "rate_dps": math.degrees(result.rate_rad_s), "dwell_s": result.dwell_s, "period_s": result.period_s,
        "g_mps2": result.g_mps2, "frame": "ENU",
        "convention": "phi(0)=0, dv(0)=0 at the start of motion 1; motion then dwell",
        "units_per_unit_term": "rad (attitude), rad s (int_phi), rad s^2 (double_int_phi), m/s (dv), m (dp); "
                               "gyro biases per rad/s, accelerometer biases per m/s^2",
        "terms": list(ALL_TERMS),
        "term_values": dict(zip(ALL_TERMS, values.tolist())),
        "feasible": True, "closed": True,
        **verdict.as_json(),
        "attitude_residual": per_term(result.motion_residual),
        "attitude_residual_exact_2_pi": per_term(result.motion_residual_exact),
        "attitude_ok": dict(zip(TERMS, result.attitude_ok.tolist())),
        "dwell_time_s": result.dwell_time_s, "dwell_ok": result.dwell_ok,
        "dwell_residual": per_term(result.dwell_residual),
        "int_phi": per_term(result.int_phi), "mean_tilt": per_term(result.mean_tilt),
        "double_int_phi": per_term(result.double_int_phi),
        "dv_mps": per_term(result.dv_mps, ALL_TERMS), "velocity_cancelled": dict(zip(ALL_TERMS, result.velocity_ok.tolist())),
        "dp_m": per_term(result.dp_m, ALL_TERMS), "position_cancelled": dict(zip(ALL_TERMS, result.position_ok.tolist())),
        "dv_norm_mps": result.norm(result.dv_mps, values), "dp_norm_m": result.norm(result.dp_m, values),
        "graded": _graded_json(result, values),
        "winding_deg": result.winding_deg,
        "never_excited": list(result.never_excited), "not_excited": list(result.not_excited),
    }
    if full is not None:
        out["full_model"] = {"latitude_deg": math.degrees(full.latitude_rad),
                             "phi_end": per_term(full.phi_end, ALL_TERMS),
                             "dv_end_mps": per_term(full.dv_end, ALL_TERMS),
                             "missed_phi": per_term(full.missed_phi, ALL_TERMS),
                             "missed_dv_mps": per_term(full.missed_dv, ALL_TERMS)}
    return out


def _run_compare(args, settings) -> int:
    rows = []
    for text in args.compare:
        name, result = _validate(text, args, settings)
        verdict = judge(result, settings.values, settings.requirements)
        dv = residual_scaled("velocity", result.dv_mps, result.dp_m, settings.values)
        dp = residual_scaled("position", result.dv_mps, result.dp_m, settings.values)
        rows.append({"sequence": name or format_sequence(result.motions), "steps": format_sequence(result.motions),
                     "verdict": verdict.word, "failed": [str(f) for f in verdict.failures],
                     "exit_status": verdict.exit_status,
                     "dv_norm_mm_s": float(np.sqrt(np.sum(dv**2))), "dp_norm_m": float(np.sqrt(np.sum(dp**2))),
                     "largest_velocity_term": largest_term(dv), "largest_position_term": largest_term(dp),
                     "period_s": result.period_s, "winding_deg": result.winding_deg})
    status = max(row["exit_status"] for row in rows)
    if args.json:
        print(json.dumps({"rate_dps": settings.rate_dps, "dwell_s": settings.dwell_s,
                          "term_sizes": settings.sizes_text, "norm_definition": NORM_DEFINITION,
                          "requirements": [str(r) for r in settings.requirements],
                          "exit_status": status, "rows": rows}, indent=1, allow_nan=False))
        return status
    width = max(len("sequence"), *(len(row["sequence"]) for row in rows))
    print(f"report card: W = {settings.rate_dps:g} deg/s, dwell {settings.dwell_s:g} s, term sizes "
          f"{settings.sizes_text}; residuals per period, RSS over the 24 terms"
          + (f"; {', '.join(str(r) for r in settings.requirements)}" if settings.requirements else ""))
    print(f"  {'sequence':{width}}  {'verdict':28} {'dv mm/s':>9} {'dp m':>8} {'period s':>8}  "
          f"{'outer net/peak':14}  {'inner net/peak':14}  largest dv (mm/s)  largest dp (m)")
    for row in rows:
        w = row["winding_deg"]
        (tv, v), (tp, p) = row["largest_velocity_term"], row["largest_position_term"]
        outer, inner = (f"{w[g]['net']:+g}/{w[g]['peak']:g}" for g in ("outer", "inner"))
        print(f"  {row['sequence']:{width}}  {row['verdict']:28} {row['dv_norm_mm_s']:9.4g} {row['dp_norm_m']:8.4g} "
              f"{row['period_s']:8g}  {outer:14}  {inner:14}  {f'{tv} {v:.3g}':17}  {tp} {p:.3g}")
    for row in rows:
        for failure in row["failed"]:
            print(f"  {row['sequence']}: {failure}")
    return status


def plot_validation(result: Validation, values: np.ndarray, path: str) -> None:
    """phi_E, phi_N (urad, gyro terms) and dv_E, dv_N (mm/s, every term) over two periods, one line per excited term."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from host_tools.sequences.conditions import phi_history

    t, phi_b, int_phi_b, accel_dv_b = phi_history(result, periods=2)
    gyro, accel = values[:len(TERMS)], values[len(TERMS):]
    phi = phi_b @ result.C_b_n.T * gyro[None, :, None]
    int_phi = int_phi_b @ result.C_b_n.T * gyro[None, :, None]
    dv = np.concatenate([result.g_mps2 * np.stack([-int_phi[..., 1], int_phi[..., 0]], axis=-1),
                         (accel_dv_b @ result.C_b_n.T * accel[None, :, None])[..., :2]], axis=1)
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for k, term in enumerate(ALL_TERMS):
        if term in result.never_excited or term in result.not_excited or not values[k]:
            continue
        if k < len(TERMS):
            axes[0, 0].plot(t, phi[:, k, 0] * _URAD, label=term)
            axes[0, 1].plot(t, phi[:, k, 1] * _URAD, label=term)
        axes[1, 0].plot(t, dv[:, k, 0] * 1e3, label=term)
        axes[1, 1].plot(t, dv[:, k, 1] * 1e3, label=term)
    for ax, title in zip(axes.flat, ("phi_E (urad)", "phi_N (urad)", "dv_E (mm/s)", "dv_N (mm/s)")):
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        for p in range(1, 3):
            ax.axvline(p * result.period_s, color="k", lw=0.5)
    for ax in axes[1]:
        ax.set_xlabel("time from the start of motion 1 (s)")
    axes[0, 1].legend(fontsize=7, ncol=2)
    axes[1, 1].legend(fontsize=6, ncol=3)
    fig.suptitle(f"{format_sequence(result.motions)}: W {math.degrees(result.rate_rad_s):g} deg/s, "
                 f"dwell {result.dwell_s:g} s (simplified model)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)

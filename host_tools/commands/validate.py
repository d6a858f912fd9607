"""rins-host validate: check a rotation sequence against the conditions of rins-model.md section 7."""

from __future__ import annotations

import json
import math

import numpy as np

from host_tools.arguments import number
from host_tools.error_config import DWELL_RANGE_S, GIMBAL_RATE_RANGE_DPS, load_error_config
from host_tools.outputs import OutputSet
from host_tools.plots import save_figure
from host_tools.sequences.conditions import (
    NORM_DEFINITION,
    Validation,
    full_model_period,
    nominal_term_sizes,
    require_positive,
    term_values,
    validate_text,
)
from host_tools.sequences.motion_errors import TERMS, format_axis_errors
from host_tools.sequences.motions import check_start, format_sequence

NAME = "validate"
HELP = "check a rotation sequence: closure, attitude, dwell, velocity and position conditions, winding"

_URAD = 1e6


def add_arguments(parser) -> None:
    parser.add_argument("steps", metavar="STEPS", help='the sequence, e.g. "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"')
    parser.add_argument("--rate", type=number(float, *GIMBAL_RATE_RANGE_DPS), default=None, metavar="DEG_S",
                        help="gimbal rate of every motion, deg/s (default: --errors file's, else 10)")
    parser.add_argument("--dwell", type=number(float, *DWELL_RANGE_S, low_open=True), default=None, metavar="S",
                        help="dwell after every motion, s (default: --errors file's, else 10)")
    parser.add_argument("--start", default=None, metavar="ATT", help="required start attitude A, B, C or D")
    parser.add_argument("--heading", type=number(float, -360, 360), default=None, metavar="DEG",
                        help="vehicle heading, deg clockwise from north (default 0: C_b^n = I)")
    parser.add_argument("--latitude", type=number(float, -90, 90, low_open=True, high_open=True), default=None,
                        metavar="DEG",
                        help="latitude for g and the full model, deg (default 37)")
    parser.add_argument("--errors", default=None, metavar="FILE",
                        help="the emulator's TOML (docs/config.md): use its gyro errors instead of the nominal sizes")
    parser.add_argument("--model", choices=("simplified", "full"), default="simplified",
                        help="full: also integrate the linear error dynamics with earth rate and Schuler coupling")
    parser.add_argument("--json", action="store_true", help="numbers as JSON")
    parser.add_argument("--plot", default=None, metavar="PNG", help="draw phi(t) and the velocity error over two periods")
    parser.epilog = f"""\
conventions (rins-model.md sections 5-7, simplified model, ENU, earth rate neglected):
  The period is run as the device runs it: motion 1, dwell 1, ..., motion N, dwell N.
  phi(0) = 0 at the start of the first motion (the end of alignment at rest at the start
  attitude, the one instant the attitude error is known to be zero).
  1 attitude: sum of the motions' dphi per term (exact: units 2 and pi, /W for biases).
  2 dwell: equal total dwell at A, B, C and D (then the dwells' bias terms cancel).
  3 velocity: int_phi = integral of phi_E, phi_N over the period [0, P];
    dv_E = -g int_phi_N, dv_N = +g int_phi_E is the velocity error added per period;
    mean tilt = int_phi / P.
  4 position: double integral of phi over [0, P] (= integral (P - t) phi dt);
    dp_E = -g of its N part, dp_N = +g of its E part: the position error after one period.
  3 and 4 hold for a term when |integral| <= 1e-9 P^k V (V: total variation of phi).
  Values are shown with each term at its nominal size (or the --errors file's value);
  the norm: {NORM_DEFINITION}.
  Unobservable terms (never excited by this gimbal, or by this sequence) are listed apart
  from cancelled ones: they never move phi in the simplified model.
exit status: 0 feasible, closed and meets 1-3; 1 feasible but does not; 2 bad input.

examples:
  rins-host validate "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+"
  rins-host validate "Az+,Dz-" --rate 20 --dwell 5 --json
  rins-host validate "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+" --errors config/navgrade.toml --plot opt8.png
  rins-host validate "Az+ Dz+ Ax+ Bz- Cx+ Dx+ Cz- Bx+" --model full --latitude 37
"""


def run(args) -> int:
    with OutputSet(inputs=[args.errors]) as outputs:
        if args.plot:
            outputs.add(args.plot, "--plot", suffixes=(".png",))
        return _validate(args, outputs)


def _validate(args, outputs: OutputSet) -> int:
    config = load_error_config(args.errors) if args.errors else None
    rate_dps = _pick(args.rate, config and config.gimbal_rate_dps, 10.0)
    dwell_s = _pick(args.dwell, config and config.dwell_s, 10.0)
    heading = _pick(args.heading, config and config.site.heading_deg, 0.0)
    latitude = _pick(args.latitude, config and math.degrees(config.site.latitude_rad), 37.0)
    require_positive(rate_dps, "--rate" if args.rate is not None or not config else "[gimbal] rate_dps of --errors")
    require_positive(dwell_s, "--dwell" if args.dwell is not None or not config else "[gimbal] dwell_s of --errors")
    if args.start is not None:
        check_start(args.start)
    result = validate_text(args.steps, rate_dps, dwell_s, start=args.start, heading_deg=heading,
                           latitude_deg=latitude)
    values = term_values(config.gyro) if config else nominal_term_sizes()
    full = None
    if args.model == "full":
        full = full_model_period(result, math.radians(latitude))
    if args.plot:
        plot_validation(result, values, outputs.temporary(args.plot))
    if args.json:
        print(json.dumps(_as_json(result, values, full), indent=1, allow_nan=False))
    else:
        _print_report(result, values, bool(config), full)
    return 0 if result.meets_conditions_1_to_3 else 1


def _pick(value, from_config, default):
    """The command line's value, else the --errors file's (``config and ...`` is None without one)."""
    if value is not None:
        return value
    return default if from_config is None else from_config


def _status(ok: bool, term: str, result: Validation) -> str:
    if term in result.never_excited:
        return "unobservable (gimbal)"
    if term in result.not_excited:
        return "unobservable (sequence)"
    return "cancelled" if ok else "RESIDUAL"


def _print_report(result: Validation, values: np.ndarray, from_file: bool, full) -> None:
    n = len(result.motions)
    print(f"sequence: {format_sequence(result.motions)}")
    print(f"  {n} motions from {result.motions[0].start}, W = {math.degrees(result.rate_rad_s):g} deg/s, "
          f"dwell {result.dwell_s:g} s, period {result.period_s:g} s, g = {result.g_mps2:.5f} m/s^2")
    print(f"  term sizes: {'from the --errors file' if from_file else 'nominal (0.01 deg/h, 10 ppm, 10 arcsec)'}")
    print(f"1 feasibility and closure: feasible and closed ({result.motions[0].start} -> {result.motions[-1].end})")

    print("2 attitude condition (7.1): sum of the motions' dphi, exact (ENU)")
    exact_nav = result.motion_residual_exact  # body frame; equal to ENU for heading 0
    for t, term in enumerate(TERMS):
        axes = "  ".join(f"{'ENU'[a]}: {format_axis_errors(_only(exact_nav, t)[:, a, :])}" for a in range(3))
        print(f"  {term:5} {axes:40} {_status(bool(result.attitude_ok[t]), term, result)}")
    if abs(result.C_b_n[0, 1]) > 1e-12:
        print("  (exact residuals are in body axes; heading only rotates them)")

    times = "  ".join(f"{a}: {t:g} s" for a, t in result.dwell_time_s.items())
    bias_dwell = result.dwell_residual[:3] * values[:3, None] * _URAD
    print(f"3 dwell condition (7.2): {'met' if result.dwell_ok else 'NOT met'}; dwell per attitude {times}")
    print("  dwell dphi of the biases (urad, E N U): "
          + "  ".join(f"{TERMS[t]} ({' '.join(f'{v:+.3g}' for v in bias_dwell[t])})" for t in range(3)))

    print("4 velocity condition (7.3): per term at its size; int_phi in urad s, mean tilt urad, dv mm/s per period")
    print(f"  {'term':5} {'int_phi_E':>11} {'int_phi_N':>11} {'tilt_E':>9} {'tilt_N':>9} {'dv_E':>9} {'dv_N':>9}  status")
    dv = result.dv_mps * values[:, None] * 1e3 + 0.0
    for t, term in enumerate(TERMS):
        ip = result.int_phi[t] * values[t] * _URAD + 0.0
        tilt = result.mean_tilt[t] * values[t] * _URAD + 0.0
        print(f"  {term:5} {ip[0]:+11.4g} {ip[1]:+11.4g} {tilt[0]:+9.3g} {tilt[1]:+9.3g} "
              f"{dv[t, 0]:+9.3g} {dv[t, 1]:+9.3g}  {_status(bool(result.velocity_ok[t]), term, result)}")
    print(f"  norm of dv: {result.norm(result.dv_mps, values) * 1e3:.4g} mm/s per period; "
          f"sum over terms (E, N): ({dv[:, 0].sum():+.4g}, {dv[:, 1].sum():+.4g}) mm/s")

    print("5 position condition (7.4): position error after one period from zero velocity error, m")
    dp = result.dp_m * values[:, None] + 0.0
    for t, term in enumerate(TERMS):
        print(f"  {term:5} dp_E {dp[t, 0]:+10.4g}  dp_N {dp[t, 1]:+10.4g}  "
              f"{_status(bool(result.position_ok[t]), term, result)}")
    print(f"  norm of dp: {result.norm(result.dp_m, values):.4g} m per period")

    w = result.winding_deg
    print(f"6 gimbal winding per period: outer net {w['outer']['net']:+g} deg, peak {w['outer']['peak']:g} deg; "
          f"inner net {w['inner']['net']:+g} deg, peak {w['inner']['peak']:g} deg")
    print(f"7 unobservable: never excited by this gimbal: {', '.join(result.never_excited)}; "
          f"not excited by this sequence: {', '.join(result.not_excited) or 'none'}")
    if full is not None:
        _print_full(full, values)
    verdict = "meets conditions 1 to 3" if result.meets_conditions_1_to_3 else "does NOT meet conditions 1 to 3"
    print(f"verdict: {verdict}"
          f"{' (and 4)' if result.meets_conditions_1_to_3 and result.position_ok.all() else ''}")


def _only(exact: np.ndarray, t: int) -> np.ndarray:
    """The exact residual with every term but t zeroed, so format_axis_errors prints one term."""
    out = np.zeros_like(exact)
    out[t] = exact[t]
    return out


def _print_full(full, values: np.ndarray) -> None:
    print(f"full model (linear error dynamics, earth rate at {math.degrees(full.latitude_rad):g} deg, Schuler):")
    print("  per term at its size: full phi_end (urad, E N U), dv after one period (mm/s, E N) "
          "and what the simplified model misses")
    for t, term in enumerate(TERMS):
        phi = full.phi_end[t] * values[t] * _URAD
        dv = full.dv_end[t, :2] * values[t] * 1e3
        miss_phi = full.missed_phi[t] * values[t] * _URAD
        miss_dv = full.missed_dv[t, :2] * values[t] * 1e3
        print(f"  {term:5} phi ({phi[0]:+9.3g} {phi[1]:+9.3g} {phi[2]:+9.3g})  dv ({dv[0]:+9.3g} {dv[1]:+9.3g})  "
              f"missed: phi ({miss_phi[0]:+9.3g} {miss_phi[1]:+9.3g} {miss_phi[2]:+9.3g}) "
              f"dv ({miss_dv[0]:+9.3g} {miss_dv[1]:+9.3g})")


def _as_json(result: Validation, values: np.ndarray, full) -> dict:
    def per_term(array):
        return {term: np.asarray(array[t]).tolist() for t, term in enumerate(TERMS)}

    out = {
        "sequence": format_sequence(result.motions),
        "rate_dps": math.degrees(result.rate_rad_s), "dwell_s": result.dwell_s, "period_s": result.period_s,
        "g_mps2": result.g_mps2, "frame": "ENU", "convention": "phi(0)=0 at the start of motion 1; motion then dwell",
        "units_per_unit_term": "rad (attitude), rad s (int_phi), rad s^2 (double_int_phi), m/s (dv), m (dp); "
                               "biases per rad/s",
        "term_values": dict(zip(TERMS, values.tolist())),
        "feasible": True, "closed": True,
        "attitude_residual": per_term(result.motion_residual),
        "attitude_residual_exact_2_pi": per_term(result.motion_residual_exact),
        "attitude_ok": dict(zip(TERMS, result.attitude_ok.tolist())),
        "dwell_time_s": result.dwell_time_s, "dwell_ok": result.dwell_ok,
        "dwell_residual": per_term(result.dwell_residual),
        "int_phi": per_term(result.int_phi), "mean_tilt": per_term(result.mean_tilt),
        "dv_mps": per_term(result.dv_mps), "velocity_ok": dict(zip(TERMS, result.velocity_ok.tolist())),
        "double_int_phi": per_term(result.double_int_phi), "dp_m": per_term(result.dp_m),
        "position_ok": dict(zip(TERMS, result.position_ok.tolist())),
        "dv_norm_mps": result.norm(result.dv_mps, values), "dp_norm_m": result.norm(result.dp_m, values),
        "norm_definition": NORM_DEFINITION,
        "winding_deg": result.winding_deg,
        "never_excited": list(result.never_excited), "not_excited": list(result.not_excited),
        "meets_conditions_1_to_3": result.meets_conditions_1_to_3,
    }
    if full is not None:
        out["full_model"] = {"latitude_deg": math.degrees(full.latitude_rad), "phi_end": per_term(full.phi_end),
                             "dv_end_mps": per_term(full.dv_end), "missed_phi": per_term(full.missed_phi),
                             "missed_dv_mps": per_term(full.missed_dv)}
    return out


def plot_validation(result: Validation, values: np.ndarray, path: str) -> None:
    """phi_E, phi_N (urad) and dv_E, dv_N (mm/s) over two periods, one line per excited term."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from host_tools.sequences.conditions import phi_history

    t, phi_b, int_phi_b = phi_history(result.motions, result.rate_rad_s, result.dwell_s, periods=2)
    phi = phi_b @ result.C_b_n.T * values[None, :, None]
    int_phi = int_phi_b @ result.C_b_n.T * values[None, :, None]
    dv = result.g_mps2 * np.stack([-int_phi[..., 1], int_phi[..., 0]], axis=-1)
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for k, term in enumerate(TERMS):
        if term in result.never_excited or term in result.not_excited or not values[k]:
            continue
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
    fig.suptitle(f"{format_sequence(result.motions)}: W {math.degrees(result.rate_rad_s):g} deg/s, "
                 f"dwell {result.dwell_s:g} s (simplified model)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)

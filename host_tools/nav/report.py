"""Navigation results out: the summary text, the decimated npz/csv files.

Files (through ``host_tools.outputs``: written to temporaries, replaced only when the
whole run succeeded):

* ``OUT.npz``: for each model M, ``M.time_s`` (K,), ``M.phi_rad`` (K, 3) attitude error
  E, N, U, ``M.dvel_mps`` (K, 3), ``M.dpos_m`` (K, 2) east/north position error,
  ``M.horizontal_m`` (K,), ``M.heading_error_deg`` (K,); the gap table ``gap_start_counter``,
  ``gap_length``, ``gap_reason``, ``gap_attitude_effect_rad``; ``models``, ``notes``, ``summary``.
* ``OUT.csv``: one file per model, ``OUT.M.csv``, one row per output sample.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from host_tools.earth import NMI_M
from host_tools.exceptions import UsageError
from host_tools.nav import NavErrors
from host_tools.outputs import OutputSet

_CSV_COLUMNS = ("time_s", "phi_e_rad", "phi_n_rad", "phi_u_rad", "dvel_e_mps", "dvel_n_mps",
                "dvel_u_mps", "dpos_e_m", "dpos_n_m", "horizontal_m", "heading_error_deg")


def metres_and_nmi(value_m: float) -> str:
    """A distance as "1,234.5 m (0.667 nmi)"; "-" for nan (a mark the run did not reach)."""
    return "-" if math.isnan(value_m) else f"{value_m:,.1f} m ({value_m / NMI_M:.3f} nmi)"


def nmi_and_metres(value_m: float) -> str:
    """A distance as "0.667 nmi (1,235 m)"; "-" for nan."""
    return "-" if math.isnan(value_m) else f"{value_m / NMI_M:.3f} nmi ({value_m:,.0f} m)"


def _model_lines(r: NavErrors) -> list[str]:
    if len(r.time_s) == 0:
        return [f"{r.model}: no output sample (run shorter than one output interval)"]
    h = r.horizontal_m
    dv_h = np.hypot(r.dvel_mps[:, 0], r.dvel_mps[:, 1])
    hd = r.heading_error_deg
    i_max = int(np.argmax(h))
    return [
        f"{r.model}: {len(r.time_s)} output samples over {(r.time_s[-1] - r.time_s[0]) / 3600:.3f} h",
        f"  horizontal position error: max {h[i_max]:.3f} m ({h[i_max] / NMI_M:.4f} nmi) at "
        f"{r.time_s[i_max] / 3600:.3f} h, final {h[-1]:.3f} m ({h[-1] / NMI_M:.4f} nmi)",
        f"  horizontal velocity error: max {dv_h.max():.4f} m/s, final {dv_h[-1]:.4f} m/s",
        f"  heading error: max |{np.abs(hd).max() * 3600:.2f}| arcsec, final {hd[-1] * 3600:.2f} arcsec",
        f"  tilt error (E, N), final: {np.degrees(r.phi_rad[-1, 0]) * 3600:.2f}, "
        f"{np.degrees(r.phi_rad[-1, 1]) * 3600:.2f} arcsec",
    ]


#: Marks of the error table, hours since the navigation started.
TABLE_MARKS_H = (1.0, 8.0, 24.0, 72.0)


def table_marks_h(duration_s: float) -> list[float]:
    """The marks of :data:`TABLE_MARKS_H` a run of ``duration_s`` reaches (else its end)."""
    return [h for h in TABLE_MARKS_H if h * 3600.0 <= duration_s + 1e-6] or [duration_s / 3600.0]


def error_table_lines(rows: list[tuple[str, NavErrors, int]], marks_h: list[float], title: str) -> list[str]:
    """The Markdown table of ``compare`` and multi-input ``nav``: horizontal position error in nmi (m)
    per run at each mark, the maximum and the IMU gaps; ``rows`` are (label, result, gaps)."""
    header = ["run"] + [f"{h:g} h" for h in marks_h] + ["max", "IMU gaps"]
    lines = [title, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, result, gaps in rows:
        peak = float(result.horizontal_m.max()) if len(result.time_s) else math.nan
        cells = [label] + [nmi_and_metres(result.horizontal_error_at_m(h)) for h in marks_h] + [nmi_and_metres(peak), str(gaps)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def comparison_lines(results: list[NavErrors]) -> list[str]:
    """How far each model departs from the first one (same output samples)."""
    if len(results) < 2:
        return []
    ref = results[0]
    lines = [f"model differences (against {ref.model}):"]
    for r in results[1:]:
        if len(r.time_s) != len(ref.time_s) or not np.allclose(r.time_s, ref.time_s):
            lines.append(f"  {r.model}: output samples differ, not compared")
            continue
        if len(r.time_s) == 0:
            continue
        d = np.hypot(*(r.dpos_m - ref.dpos_m).T)
        scale = max(ref.horizontal_m.max(), 1e-12)
        dphi = np.degrees(np.abs(r.phi_rad - ref.phi_rad).max(axis=0)) * 3600
        lines.append(f"  {r.model}: position difference max {d.max():.3f} m "
                     f"({100 * d.max() / scale:.2f}% of {ref.model}'s max), final {d[-1]:.3f} m; "
                     f"attitude difference max E {dphi[0]:.2f} N {dphi[1]:.2f} U {dphi[2]:.2f} arcsec")
    return lines


def gap_lines(gaps) -> list[str]:
    """One line per bridged gap, or a statement that there were none."""
    if not gaps:
        return ["gaps: none in the IMU stream"]
    lines = [f"gaps: {len(gaps)} bridged by holding the last rate (effect = held rotation minus the "
             "encoder-measured gimbal rotation):"]
    for g in gaps:
        lines.append(f"  sample {g.start_counter}: {g.length} missing ({g.duration_s * 1e3:.1f} ms, "
                     f"{g.reason}), held {g.held_rotation_rad:.3e} rad, encoders {g.encoder_rotation_rad:.3e} rad, "
                     f"attitude effect {g.attitude_effect_rad:.3e} rad "
                     f"({np.degrees(g.attitude_effect_rad) * 3600:.2f} arcsec)")
    return lines


def summary_text(results: list[NavErrors], source: str = "") -> str:
    """The whole summary: per model, the differences, the gaps, the notes."""
    lines = [f"navigation of {source}" if source else "navigation"]
    for r in results:
        lines.extend(_model_lines(r))
    lines.extend(comparison_lines(results))
    lines.extend(gap_lines(results[0].gaps if results else []))
    notes = []
    for r in results:
        notes.extend(f"{r.model}: {n}" for n in r.notes)
    lines.extend(["notes:"] + [f"  {n}" for n in notes])
    return "\n".join(lines)


def output_paths(path: str | os.PathLike, models: list[str]) -> list[Path]:
    """The files ``write_results`` writes: OUT.npz, or OUT.<model>.csv per model."""
    out = Path(path)
    if out.suffix not in (".npz", ".csv"):
        raise UsageError(f"-o {out}: output must end in .npz or .csv")
    if out.suffix == ".npz":
        return [out]
    return [out.with_name(f"{out.stem}.{model}.csv") for model in models]


def write_results(path: str | os.PathLike, results: list[NavErrors], summary: str, outputs: OutputSet) -> list[Path]:
    """Write the npz or the per-model csv files to their temporaries in ``outputs`` (which
    holds ``output_paths``); returns the final paths."""
    out = Path(path)
    if out.suffix == ".npz":
        arrays: dict[str, np.ndarray] = {"models": np.array([r.model for r in results]),
                                         "summary": np.array(summary)}
        for r in results:
            arrays.update({f"{r.model}.time_s": r.time_s, f"{r.model}.phi_rad": r.phi_rad,
                           f"{r.model}.dvel_mps": r.dvel_mps, f"{r.model}.dpos_m": r.dpos_m,
                           f"{r.model}.horizontal_m": r.horizontal_m,
                           f"{r.model}.heading_error_deg": r.heading_error_deg})
        gaps = results[0].gaps if results else []
        arrays["gap_start_counter"] = np.array([g.start_counter for g in gaps], dtype=np.int64)
        arrays["gap_length"] = np.array([g.length for g in gaps], dtype=np.int64)
        arrays["gap_reason"] = np.array([g.reason for g in gaps], dtype=str)
        arrays["gap_attitude_effect_rad"] = np.array([g.attitude_effect_rad for g in gaps])
        arrays["notes"] = np.array([f"{r.model}: {n}" for r in results for n in r.notes], dtype=str)
        np.savez(outputs.temporary(out), **arrays)
        return [out]
    written = []
    for r, final in zip(results, output_paths(out, [r.model for r in results])):
        table = np.column_stack([r.time_s, r.phi_rad, r.dvel_mps, r.dpos_m, r.horizontal_m,
                                 r.heading_error_deg])
        with open(outputs.temporary(final), "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(_CSV_COLUMNS)
            writer.writerows(table.tolist())
        written.append(final)
    return written

"""Navigation from the decoded IMU stream: three models and their common result.

* ``simplified``: the paper's error equations (rins-model.md section 5), driven by the
  sensor errors of ``--errors`` and the encoder angles the device reported;
* ``linear``: the full linearised local-level error dynamics (earth rate, transport
  rate, Schuler coupling), driven the same way;
* ``strapdown``: the full nonlinear mechanization of the measured increments, compared
  with the truth, from the true attitude or a self-alignment (``align.py``).

All three return :class:`NavErrors` on the same time grid (the decimated output
samples), so they can be compared sample by sample. Conventions: ENU navigation frame,
body right-forward-up, attitude error phi by C_hat = (I - [phi x]) C, errors = computed
minus true.

Reads decoded data only (``inputs``: a decoded npz or arrays; the command decodes a raw
log first) and never the DBC. May import the base modules only; the models (``linear``,
``simplified``, ``strapdown``) never import their driver ``navigate``, and the system
matrices (``error_dynamics``) need no numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MODELS = ("simplified", "linear", "strapdown")


@dataclass
class NavErrors:
    """Navigation errors over time (computed minus true), ENU.

    ``time_s`` (M,) on the device's simulation clock; ``phi_rad`` (M, 3) attitude error
    (E, N, U); ``dvel_mps`` (M, 3) velocity error; ``dpos_m`` (M, 2) east and north
    position error. ``notes``: statements about how the result was made (initialisation,
    held channels, neglected terms); ``gaps``: the gap reports (``inputs.GapReport``);
    ``start_s``: the time of the sample the navigation started from (plots and the
    error marks count from it).
    """

    model: str
    time_s: np.ndarray
    phi_rad: np.ndarray
    dvel_mps: np.ndarray
    dpos_m: np.ndarray
    notes: list[str] = field(default_factory=list)
    gaps: list = field(default_factory=list)
    start_s: float = 0.0

    @property
    def horizontal_m(self) -> np.ndarray:
        """Horizontal position error, m."""
        return np.hypot(self.dpos_m[:, 0], self.dpos_m[:, 1])

    @property
    def heading_error_deg(self) -> np.ndarray:
        """Heading error, deg: +phi_U (a computed frame turned by -phi about up reads a larger
        clockwise heading)."""
        return np.degrees(self.phi_rad[:, 2])

    def horizontal_error_at_m(self, hours: float) -> float:
        """Horizontal position error ``hours`` after the navigation started (the output sample
        at or just before it, within 1 s), m; nan when the run is shorter."""
        i = int(np.searchsorted(self.elapsed_s, hours * 3600.0 - 1.0))
        return float(self.horizontal_m[i]) if i < len(self.time_s) else math.nan

    def max_tilt_error_arcsec(self) -> float:
        """Largest |phi_E| or |phi_N| over the run, arcsec."""
        return float(np.degrees(np.abs(self.phi_rad[:, :2]).max()) * 3600)

    def max_heading_error_arcsec(self) -> float:
        """Largest |phi_U| over the run, arcsec."""
        return float(np.degrees(np.abs(self.phi_rad[:, 2]).max()) * 3600)

    @staticmethod
    def concatenate(model: str, parts: list[tuple], notes: list[str], gaps: list,
                    start_s: float = 0.0) -> "NavErrors":
        """Join chunk results ``(time, phi, dvel, dpos)`` into one NavErrors."""
        if not parts:
            empty = np.zeros((0, 3))
            return NavErrors(model, np.zeros(0), empty, empty, np.zeros((0, 2)), notes, gaps, start_s)
        cols = [np.concatenate(c) for c in zip(*parts)]
        return NavErrors(model, *cols, notes=notes, gaps=gaps, start_s=start_s)

    @property
    def elapsed_s(self) -> np.ndarray:
        """Time since the navigation started, s."""
        return self.time_s - self.start_s

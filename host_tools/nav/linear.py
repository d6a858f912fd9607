"""The linear model: linearised local-level (ENU) error dynamics of a static INS.

State x = (phi_E, phi_N, phi_U, dv_E, dv_N, dv_U, dE, dN), attitude error by
C_hat = (I - [phi x]) C, errors computed minus true, position errors in m. For a
vehicle at rest (v = 0) the phi-angle error equations (Titterton & Weston, 2nd ed.,
section 12.3.1, eqs. 12.6-12.10; Groves 2nd ed. section 14.2.4 in NED) reduce to

    phi_dot = -omega_ie^n x phi + d(omega_ie^n) + d(omega_en^n) - C_p^n dw
    dv_dot  =  f^n x phi - 2 omega_ie^n x dv + C_p^n df
    dE_dot, dN_dot = dv_E, dv_N

with d(omega_ie^n) = W_e (0, -sin L, cos L) dN / R_N (the earth rate at the wrong
latitude), d(omega_en^n) = (-dv_N / R_N, dv_E / R_E, dv_E tan L / R_E) (the transport
rate of the velocity error: the Schuler loop, period 2 pi sqrt(R/g), about 84.4 min)
and f^n = (0, 0, g). The vertical channel is held (dv_U = 0), as in the strapdown model.
The forcing C_p^n dw, C_p^n df comes from ``error_forcing`` (earth rate included).

Propagation: between output samples t_j and t_{j+1} = t_j + T, with the per-sample
forcing u_k at times t_k summed exactly,
    x_{j+1} = expm(A T) x_j + sum_k expm(A (t_{j+1} - t_k)) u_k
            ~ expm(A T) x_j + U0 + A U1,   U0 = sum u_k,  U1 = sum (t_{j+1} - t_k) u_k,
which neglects A^2 T^2 / 2 relative terms (g/R T^2 ~ 1.5e-6 at T = 1 s).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from host_tools.nav.error_dynamics import DV, N_STATES, PHI, POS, linear_system_matrix
from host_tools.nav.error_forcing import ErrorForcing
from host_tools.nav.inputs import output_mask, sample_time_s


class ErrorPropagator:
    """x_dot = A x + u, with u given as increments per sample, output at chosen samples.

    ``shape``: of the state, ``(N_STATES,)`` or ``(N_STATES, m)`` for m forcings at once
    (``linear_batch``: one column per unit error term).
    """

    def __init__(self, A: np.ndarray, t0: float, shape: tuple[int, ...] = (N_STATES,)):
        self.A = A
        self.x = np.zeros(shape)
        self.t_start = t0
        self.S0 = np.zeros(shape)
        self.S1 = np.zeros(shape)
        self._transitions: dict[float, np.ndarray] = {}

    def _transition(self, T: float) -> np.ndarray:
        key = round(T, 9)
        if key not in self._transitions:
            self._transitions[key] = expm(self.A * key)
        return self._transitions[key]

    def step(self, t_k: np.ndarray, u: np.ndarray, emit: np.ndarray, t_emit: np.ndarray) -> np.ndarray:
        """Add forcing ``u`` (n, 8) at mid times ``t_k``; return the states (m, 8) at the emit samples.

        ``emit`` (n,) bool marks the samples (interval ends) at which the state is output,
        ``t_emit`` (m,) their times.
        """
        block = np.cumsum(emit) - emit            # output blocks before each sample
        n_blocks = len(t_emit) + 1
        starts = np.concatenate([[self.t_start], t_emit])
        rel = (t_k - starts[block])[:, None] * u
        S0 = np.stack([np.bincount(block, u[:, i], n_blocks) for i in range(N_STATES)], -1)
        S1 = np.stack([np.bincount(block, rel[:, i], n_blocks) for i in range(N_STATES)], -1)
        return self.advance(S0, S1, t_emit)

    def advance(self, S0: np.ndarray, S1: np.ndarray, t_emit: np.ndarray) -> np.ndarray:
        """Propagate over output blocks given their forcing moments; the states at ``t_emit``.

        ``S0[j]``, ``S1[j]`` (shape of the state): sum of u_k and of (t_k - t_start_j) u_k over
        block j, the samples up to output j (the last block, after the last output, stays
        open and is carried to the next call); see the module docstring.
        """
        starts = np.concatenate([[self.t_start], t_emit])
        S0[0] += self.S0
        S1[0] += self.S1
        out = np.empty((len(t_emit),) + self.x.shape)
        for j, t_end in enumerate(t_emit):
            T = float(t_end - starts[j])
            self.x = self._transition(T) @ self.x + S0[j] + self.A @ (T * S0[j] - S1[j])
            out[j] = self.x
        self.S0, self.S1, self.t_start = S0[-1], S1[-1], starts[-1]
        return out


class ErrorModel:
    """x_dot = A x + u driven by the sensor errors along the reported gimbal angles, chunk by chunk.

    ``with_earth_rate``: the gyro errors act on the gimbal rotation plus the earth rate (the
    full model) or on the gimbal rotation alone (the paper's). :meth:`step` returns the
    errors at the chunk's output samples, like ``strapdown.Strapdown.step``.
    """

    common_notes = ("constant sensor errors only (noise, random walk and bias instability of "
                    "--errors are not propagated)",
                    "vehicle at rest at the --errors site; vertical channel held")

    def __init__(self, model: str, A: np.ndarray, with_earth_rate: bool, first, rate_hz: float,
                 output_every: int, errors, notes=()):
        self.model = model
        self.notes = tuple(notes) + self.common_notes
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.output_every = output_every
        self.forcing = ErrorForcing(errors, first.outer_deg[0], first.inner_deg[0], with_earth_rate)
        self.propagator = ErrorPropagator(A, float(sample_time_s(first.sample_counter[0], rate_hz)))

    def step(self, chunk):
        """Propagate over a gap-free chunk; (time_s, phi_rad, dvel_mps, dpos_m) at its output samples."""
        u = np.zeros((len(chunk), N_STATES))
        u[:, :6] = self.forcing.increments(chunk.outer_deg, chunk.inner_deg, self.dt)
        u[:, 5] = 0.0
        emit = output_mask(chunk, self.output_every)
        t_emit = sample_time_s(chunk.sample_counter[emit], self.rate_hz)
        x = self.propagator.step(sample_time_s(chunk.sample_counter, self.rate_hz) - 0.5 * self.dt,
                                 u, emit, t_emit)
        return t_emit, x[:, PHI], x[:, DV], x[:, POS]


def linear_model(first, rate_hz: float, output_every: int, errors) -> ErrorModel:
    """The full linear model (earth rate, transport rate, Schuler coupling)."""
    A = linear_system_matrix(errors.site.latitude_rad, errors.site.height_m)
    return ErrorModel("linear", A, True, first, rate_hz, output_every, errors,
                      notes=["initial errors zero (perfect alignment)"])

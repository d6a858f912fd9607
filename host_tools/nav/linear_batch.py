"""The linear model vectorised over many IMU realisations (Monte Carlo's quick answer).

The linear model (``linear.py``) is linear in the constant sensor errors: its forcing
(``error_forcing.py``, rins-model.md section 5 eqs. 7 and 10)

    d(phi) = -C_p^n [(S_g + M_g) dtheta^p + b_g dt],   d(dv) = C_p^n [(S_a + M_a) f^p + b_a] dt

is a sum over 24 error terms ``p`` (gyro bias 3, gyro S + M 3 x 3, accelerometer bias 3,
accelerometer S + M 3 x 3, :func:`error_terms`) of ``p_i`` times a unit forcing that
depends on the gimbal angles alone, and the propagation ``x_dot = A x + u`` is linear.
So the error state of every realisation is ``x(t) = X(t) p``, with ``X(t)`` (8 x 24) the
response to each unit term along the gimbal angle history, computed once per sequence
(:class:`LinearBasis`: one pass over the angles, the unit forcing summed per output
interval by ``_numba_kernels.error_forcing_basis_chunk``, propagated by the linear
model's own ``ErrorPropagator``); then any number of realisations cost one matrix
product per output sample (:func:`realisation_states`).

Equal to ``linear.linear_model`` run on each realisation up to floating-point rounding
(a test checks it). Like that model it propagates the constant errors only: random
walks and bias instability, and the quantisation the strapdown model sees, are left out.
"""

from __future__ import annotations

import numpy as np

from host_tools.earth import dcm_body_to_nav_deg, normal_gravity, omega_ie_n
from host_tools.nav._numba_kernels import error_forcing_basis_chunk
from host_tools.nav.inputs import output_every_samples, sample_time_s
from host_tools.nav.linear import N_STATES, ErrorPropagator, linear_system_matrix

N_TERMS = 24
"""Error terms: gyro bias (3), gyro S + M (9, row-major), accel bias (3), accel S + M (9)."""


def error_terms(errors) -> np.ndarray:
    """(24,) the constant errors of an ``error_config.ErrorConfig`` in SI, in :data:`N_TERMS` order."""
    return np.concatenate([errors.gyro.bias, errors.gyro.scale_misalignment.reshape(-1),
                           errors.accel.bias, errors.accel.scale_misalignment.reshape(-1)])


class LinearBasis:
    """Responses X (8 x 24) of the linear model to each unit error term, output sample by output sample.

    Parameters
    ----------
    site : error_config.Site
        Latitude, height and the vehicle's attitude (static base).
    rate_hz : float
        IMU sample rate.
    output_interval_s : float
        Outputs at whole multiples of it (as ``navigate``).
    outer_deg0, inner_deg0 : float
        Encoder angles of the first sample (sample 0), whose interval only starts the
        forcing, as in ``navigate`` (``inputs.contiguous_chunks``).
    """

    def __init__(self, site, rate_hz: float, output_interval_s: float, outer_deg0: float, inner_deg0: float):
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.output_every = output_every_samples(rate_hz, output_interval_s)
        self.C_b_n = dcm_body_to_nav_deg(site.heading_deg, site.pitch_deg, site.roll_deg)
        self.omega_ie_n = omega_ie_n(site.latitude_rad)
        self.f_n = np.array([0.0, 0.0, float(normal_gravity(site.latitude_rad, site.height_m))])
        self.propagator = ErrorPropagator(linear_system_matrix(site.latitude_rad, site.height_m),
                                          float(sample_time_s(0, rate_hz)), shape=(N_STATES, N_TERMS))
        self.last_rad = (np.radians(outer_deg0), np.radians(inner_deg0))

    def step(self, sample_counter: np.ndarray, outer_deg: np.ndarray, inner_deg: np.ndarray):
        """Consecutive samples (after sample 0) -> (time_s (m,), X (m, 8, 24)) at their output samples."""
        outer = np.concatenate([[self.last_rad[0]], np.radians(outer_deg)])
        inner = np.concatenate([[self.last_rad[1]], np.radians(inner_deg)])
        self.last_rad = (outer[-1], inner[-1])
        emit = (sample_counter + 1) % self.output_every == 0
        t_emit = sample_time_s(sample_counter[emit], self.rate_hz)
        t_mid = sample_time_s(sample_counter, self.rate_hz) - 0.5 * self.dt
        block = np.cumsum(emit) - emit
        starts = np.concatenate([[self.propagator.t_start], t_emit])
        S0 = np.zeros((len(t_emit) + 1, N_STATES, N_TERMS))
        S1 = np.zeros_like(S0)
        error_forcing_basis_chunk(outer, inner, self.C_b_n, self.omega_ie_n, self.f_n, self.dt,
                                  block, t_mid - starts[block], S0, S1)
        S0[:, 5] = 0.0       # vertical channel held, as linear.ErrorModel
        S1[:, 5] = 0.0
        return t_emit, self.propagator.advance(S0, S1, t_emit)


def realisation_states(X: np.ndarray, terms: np.ndarray) -> np.ndarray:
    """(R, m, 8) error states of R realisations from the basis X (m, 8, 24) and their terms (R, 24)."""
    return np.einsum("msk,rk->rms", X, terms, optimize=False)

"""Gyro and accelerometer errors applied to true increments (rins-model.md section 4).

Per sample interval of length dt, for the gyros (the accelerometers likewise, with the
velocity increment ``dv`` for ``dtheta``)::

    dtheta_meas = (I + S + M) dtheta_true + (b + b_gm,k) dt + n_k

- ``S = diag(s)``: scale-factor errors; ``M``: misalignment, zero diagonal, ``M[i][j] = m_ij``
  the part of input axis j that output axis i senses (order m_xy, m_xz, m_yx, m_yz, m_zx,
  m_zy); ``b``: constant bias. All three are held for the whole run at the configured
  values. Because they are constant, ``integral((I + S + M) w) = (I + S + M) integral(w)``.
- ``n_k ~ N(0, q^2 dt)``: angle (velocity) random walk, ``q`` the ARW in rad/sqrt(s)
  (VRW in m/s/sqrt(s)), i.e. white rate noise of two-sided density q^2.
- ``b_gm``: bias instability, a first-order Gauss-Markov process of standard deviation
  sigma and correlation time tau, exact discretisation
  ``b_gm,k = phi b_gm,k-1 + sigma sqrt(1 - phi^2) w_k``, ``phi = exp(-dt / tau)``, held
  over sample k; its initial value is drawn from the stationary N(0, sigma^2).

Random numbers come from ``numpy.random.Generator(PCG64(seed))``: six for the initial
Gauss-Markov states at construction, then twelve per sample in a fixed order (gyro noise
x y z, accel noise x y z, gyro GM x y z, accel GM x y z), so a seed reproduces a run bit
for bit and the split of a run into blocks does not change it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import AccelErrors, GyroErrors, SensorErrors
from .earth import STANDARD_GRAVITY_MPS2

DEG = math.pi / 180.0
DEG_PER_H = DEG / 3600.0            # deg/h -> rad/s
DEG_PER_SQRT_H = DEG / 60.0         # deg/sqrt(h) -> rad/sqrt(s)
ARCSEC = DEG / 3600.0               # arcsec -> rad
PPM = 1.0e-6
MICRO_G = 1.0e-6 * STANDARD_GRAVITY_MPS2   # ug -> m/s^2; ug/sqrt(Hz) -> m/s/sqrt(s)

NORMALS_PER_SAMPLE = 12


def misalignment_matrix(m: tuple[float, ...]) -> np.ndarray:
    """``M`` from (m_xy, m_xz, m_yx, m_yz, m_zx, m_zy), same unit as m (rins-model.md section 4)."""
    m_xy, m_xz, m_yx, m_yz, m_zx, m_zy = m
    return np.array([[0.0, m_xy, m_xz], [m_yx, 0.0, m_yz], [m_zx, m_zy, 0.0]])


@dataclass(frozen=True)
class TriadErrors:
    """One sensor triad's errors in SI units (rad/s or m/s^2 for rates and biases)."""

    gain: np.ndarray            # (3, 3) I + S + M
    bias: np.ndarray            # (3,) rad/s or m/s^2
    random_walk: np.ndarray     # (3,) rad/sqrt(s) or m/s/sqrt(s)
    gm_sigma: np.ndarray        # (3,) rad/s or m/s^2
    gm_tau_s: float

    @classmethod
    def _from(cls, e: GyroErrors | AccelErrors, bias, random_walk, gm_sigma,
              bias_unit: float, random_walk_unit: float) -> "TriadErrors":
        gain = (np.eye(3) + np.diag(np.array(e.scale_factor_ppm) * PPM)
                + misalignment_matrix(e.misalignment_arcsec) * ARCSEC)
        return cls(gain, np.array(bias) * bias_unit, np.array(random_walk) * random_walk_unit,
                   np.array(gm_sigma) * bias_unit, e.bias_instability_tau_s)

    @classmethod
    def gyro(cls, e: GyroErrors) -> "TriadErrors":
        """From ``[errors.gyro]`` (deg/h, ppm, arcsec, deg/sqrt(h), deg/h, s)."""
        return cls._from(e, e.bias_dph, e.arw_dpsh, e.bias_instability_dph, DEG_PER_H, DEG_PER_SQRT_H)

    @classmethod
    def accel(cls, e: AccelErrors) -> "TriadErrors":
        """From ``[errors.accel]`` (ug, ppm, arcsec, ug/sqrt(Hz), ug, s)."""
        return cls._from(e, e.bias_ug, e.vrw_ug_rthz, e.bias_instability_ug, MICRO_G, MICRO_G)


def _times(gain: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x @ gain.T`` row by row in elementwise arithmetic (bit-identical whatever n is)."""
    return x[:, 0:1] * gain[:, 0] + x[:, 1:2] * gain[:, 1] + x[:, 2:3] * gain[:, 2]


class SensorErrorModel:
    """Applies the configured errors to consecutive blocks of true increments.

    Parameters
    ----------
    errors : SensorErrors
        The ``[errors.*]`` tables.
    dt_s : float
        Sample interval, s.
    rng : numpy.random.Generator
        Source of every random number (see the module docstring for the order).
    """

    def __init__(self, errors: SensorErrors, dt_s: float, rng: np.random.Generator):
        self.gyro = TriadErrors.gyro(errors.gyro)
        self.accel = TriadErrors.accel(errors.accel)
        self.dt_s = float(dt_s)
        self._rng = rng
        self._phi = np.array([math.exp(-self.dt_s / self.gyro.gm_tau_s),
                              math.exp(-self.dt_s / self.accel.gm_tau_s)])
        self._gm_sigma = np.concatenate([self.gyro.gm_sigma, self.accel.gm_sigma])
        self._gm_state = self._gm_sigma * rng.standard_normal(6)   # stationary start

    def _gauss_markov(self, w: np.ndarray) -> np.ndarray:
        """(n, 6) Gauss-Markov biases for the next n samples from (n, 6) unit normals."""
        out = np.zeros_like(w)
        for sl, phi in ((slice(0, 3), self._phi[0]), (slice(3, 6), self._phi[1])):
            if not self._gm_sigma[sl].any():
                continue   # no bias instability: the state stays 0 (the normals are still drawn)
            from scipy.signal import lfilter  # here, not at import: scipy.signal costs rins-fw's start-up
            drive = w[:, sl] * (self._gm_sigma[sl] * math.sqrt(1.0 - phi * phi))
            out[:, sl], _ = lfilter([1.0], [1.0, -phi], drive, axis=0,
                                    zi=(phi * self._gm_state[sl])[None, :])
        if len(out):
            self._gm_state = out[-1].copy()
        return out

    def apply(self, dtheta_true: np.ndarray, dv_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured (dtheta rad, dv m/s), each (n, 3), from the true increments of n samples."""
        n = len(dtheta_true)
        normals = self._rng.standard_normal((n, NORMALS_PER_SAMPLE))
        gm = self._gauss_markov(normals[:, 6:12])
        sqrt_dt = math.sqrt(self.dt_s)
        dtheta = (_times(self.gyro.gain, dtheta_true) + (self.gyro.bias + gm[:, :3]) * self.dt_s
                  + normals[:, 0:3] * (self.gyro.random_walk * sqrt_dt))
        dv = (_times(self.accel.gain, dv_true) + (self.accel.bias + gm[:, 3:]) * self.dt_s
              + normals[:, 3:6] * (self.accel.random_walk * sqrt_dt))
        return dtheta, dv

"""Sensor-error forcing of the error models, from the encoder angles the device reported.

For each sample interval (between the encoder angles of samples k-1 and k) the constant
errors of ``--errors`` (rins-model.md section 4) give the increments that drive the
error equations:

    d(phi)  = -C_p^n [(S_g + M_g) dtheta^p + b_g dt]       (rins-model.md section 5, eq. 7)
    d(dv)   =  C_p^n [(S_a + M_a) f^p + b_a] dt              (section 5, eq. 10)

with C_p^n = C_b^n Rz(alpha) Rx(beta) at the interval's mid angles, the gimbal rotation
dtheta^p = (d beta, sin(beta) d alpha, cos(beta) d alpha) (the gimbal kinematics of
section 3), plus, for the full model, the earth rate C_n^p omega_ie^n dt (section 8), and
the specific force f^p = C_n^p (0, 0, g) of a vehicle at rest. Midpoint rule: exact for
a constant rate about one axis up to O(d angle^2) per sample. The per-sample loop is
``_numba_kernels.error_forcing_chunk``.
"""

from __future__ import annotations

import numpy as np

from host_tools.earth import dcm_body_to_nav_deg, normal_gravity, omega_ie_n
from host_tools.nav._numba_kernels import error_forcing_chunk


def gimbal_rotation_p(d_outer_rad, d_inner_rad, mid_inner_rad) -> np.ndarray:
    """Platform-frame rotation of the gimbal for small angle changes, (..., 3), rad.

    w_bp^p = Rx(beta)^T (0, 0, alpha_dot) + (beta_dot, 0, 0) (rins-model.md section 3),
    integrated with the inner angle at mid-interval.
    """
    return np.stack([d_inner_rad, np.sin(mid_inner_rad) * d_outer_rad,
                     np.cos(mid_inner_rad) * d_outer_rad], -1)


class ErrorForcing:
    """Per-sample forcing increments, chunk by chunk (the last angles are carried).

    ``errors``: ``error_config.ErrorConfig``; ``with_earth_rate``: add the earth rate to
    the rotation the gyro errors act on (the full model) or not (the paper's model).
    """

    def __init__(self, errors, outer_deg0: float, inner_deg0: float, with_earth_rate: bool):
        site = errors.site
        self.C_b_n = dcm_body_to_nav_deg(site.heading_deg, site.pitch_deg, site.roll_deg)
        self.omega_ie_n = omega_ie_n(site.latitude_rad) if with_earth_rate else np.zeros(3)
        self.f_n = np.array([0.0, 0.0, float(normal_gravity(site.latitude_rad, site.height_m))])
        self.gyro = errors.gyro
        self.accel = errors.accel
        self.last = (np.radians(outer_deg0), np.radians(inner_deg0))

    def increments(self, outer_deg: np.ndarray, inner_deg: np.ndarray, dt: float) -> np.ndarray:
        """(n, 6): d(phi) and d(dv) over each sample interval ending at the given angles."""
        outer = np.concatenate([[self.last[0]], np.radians(outer_deg)])
        inner = np.concatenate([[self.last[1]], np.radians(inner_deg)])
        self.last = (outer[-1], inner[-1])
        out = np.empty((len(outer) - 1, 6))
        error_forcing_chunk(outer, inner, self.C_b_n, self.omega_ie_n, self.f_n,
                            self.gyro.scale_misalignment, self.gyro.bias,
                            self.accel.scale_misalignment, self.accel.bias, dt, out)
        return out

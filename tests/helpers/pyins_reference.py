"""The pyins library (``python-ins``, nmayorov/pyins) run on our increments: the independent
reference of the strapdown cross-check (tests) and of the speed benchmark (bench/).

pyins works in NED with its own body axes, so the platform increments are carried into
the right-handed frame p' = T p with T = [[0, 1, 0], [1, 0, 0], [0, 0, -1]] (swap x and y,
flip z), which turns ENU into NED as well: C_p'^NED = T C_p^ENU T. pyins' own two-sample
coning and sculling (``compute_increments_from_imu(..., 'increment')``) and its
``Integrator`` (altitude held, ``with_altitude=False``) do the rest.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from pyins import strapdown, transform
from pyins.util import ACCEL_COLS, GYRO_COLS, LLA_COLS, RPH_COLS, VEL_COLS

from host_tools.earth import dcm_body_to_nav_deg, dcm_platform_to_body, radii_of_curvature

T_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def pyins_inputs(time_s, dtheta_rad, dvel_mps):
    """The increments as pyins' ``Imu`` DataFrame (frame p')."""
    data = np.hstack([dtheta_rad @ T_ENU_NED, dvel_mps @ T_ENU_NED])
    return pd.DataFrame(data, index=pd.Index(time_s, name="time"), columns=GYRO_COLS + ACCEL_COLS)


def pyins_navigate(imu: pd.DataFrame, site, outer_deg0: float, inner_deg0: float):
    """Integrate with pyins from the true initial state; returns its trajectory DataFrame."""
    C_p_n = dcm_body_to_nav_deg(site.heading_deg, site.pitch_deg, site.roll_deg) @ dcm_platform_to_body(
        np.radians(outer_deg0), np.radians(inner_deg0))
    values = [np.degrees(site.latitude_rad), np.degrees(site.longitude_rad), site.height_m, 0.0, 0.0, 0.0,
              *transform.mat_to_rph(T_ENU_NED @ C_p_n @ T_ENU_NED)]
    pva = pd.Series(values, index=LLA_COLS + VEL_COLS + RPH_COLS, dtype=float)
    increments = strapdown.compute_increments_from_imu(imu, "increment")
    integrator = strapdown.Integrator(pva, with_altitude=False)
    return integrator.integrate(increments)


def pyins_errors(trajectory: pd.DataFrame, site, times_s, outer_deg, inner_deg):
    """(dpos_m (E, N), dvel_mps ENU, phi_rad ENU) of pyins' trajectory at ``times_s``."""
    rows = trajectory.loc[times_s]
    lat, lon = np.radians(rows.lat.to_numpy()), np.radians(rows.lon.to_numpy())
    r_n, r_e = radii_of_curvature(site.latitude_rad, site.height_m)
    dpos = np.stack([(lon - site.longitude_rad) * r_e * np.cos(site.latitude_rad),
                     (lat - site.latitude_rad) * r_n], -1)
    dvel = np.stack([rows.VE.to_numpy(), rows.VN.to_numpy(), -rows.VD.to_numpy()], -1)
    C_hat_p_n = T_ENU_NED @ transform.mat_from_rph(rows[RPH_COLS].to_numpy()) @ T_ENU_NED
    C_p_b = dcm_platform_to_body(np.radians(outer_deg), np.radians(inner_deg))
    C_b_n = dcm_body_to_nav_deg(site.heading_deg, site.pitch_deg, site.roll_deg)
    E = C_b_n @ C_p_b @ np.swapaxes(C_hat_p_n, -1, -2)   # C C_hat^T = R(phi)
    phi = np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], -1) / 2
    return dpos, dvel, phi

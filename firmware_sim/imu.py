"""The IMU on the gimbal: true angle and velocity increments plus sensor errors.

Truth model (rins-model.md sections 2, 3, 8; docs/firmware-physics.md):

- the vehicle is static at the site; ``C_b_n`` from heading, pitch and roll
  (``earth.dcm_body_to_nav_rad``); the platform ``C_p_n(t) = C_b_n Rz(alpha(t)) Rx(beta(t))``;
- gyro truth ``omega_ip_p = C_n_p omega_ie_n + omega_bp_p``, with
  ``omega_bp_p = Rx(beta)^T (0, 0, alpha_dot) + (beta_dot, 0, 0)``
  ``= (beta_dot, alpha_dot sin beta, alpha_dot cos beta)``;
- accelerometer truth, the specific force at the IMU centre, a point fixed in the
  platform at ``r_p`` (``[imu] lever_arm_m``) from the gimbal centre:
  ``f_p = C_n_p (0, 0, g) + omega_dot x r_p + omega x (omega x r_p)`` with
  ``omega = omega_ip_p`` (so the earth rate's share of the rigid-body terms is in too) and
  ``g`` the WGS-84 normal gravity (gravitation plus the earth's centrifugal term), the
  gravity gradient over ``r_p`` neglected;
- increments, as a rate-integrating IMU outputs them, in the rotating platform axes and
  without coning or sculling compensation: ``dtheta_k = integral omega_ip_p dt`` and
  ``dv_k = integral f_p dt`` over sample k's interval.

Sample timing (this module's definition, which the node follows): the sample with
counter k covers ``[k / rate, (k + 1) / rate)`` on the simulation clock and its time
stamp ``time_s`` is the end of that interval, ``(k + 1) / rate``; the encoder angles are
latched at that time.

The integrals are evaluated by 3-point Gauss-Legendre quadrature on every sub-interval
between the sample edges and the trajectory's breakpoints (motion start, stop, ramp
ends), where the integrand is analytic; its error is of order ``(W dt)^6`` relative, far
below the LSBs (2e-8 rad / 5e-7 m/s classic, 1e-10 rad / 1e-9 m/s FD). The tangential
lever-arm term is integrated exactly, ``(omega(t_k+1^-) - omega(t_k^-)) x r_p`` (left
limits), which also catches the velocity step of an instant rate change, in the sample
whose interval ``[t_k, t_k+1)`` holds it. It all runs in one numba kernel per block
(``_increments``; compiled, or loaded from numba's cache, when the simulator is built),
since per-call numpy overhead dominated the small blocks the node asks for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .config import FirmwareConfig
from .earth import EARTH_RATE_RAD_S, dcm_body_to_nav_rad, earth_rate_n, normal_gravity_mps2, rot_x, rot_z
from .sensor_errors import SensorErrorModel
from .trajectory import GimbalTrajectory
from .vehicle import VehicleMotion, _radii, vehicle_kinematics
from .vehicle import normal_gravity_nb as _normal_gravity

DEG = math.pi / 180.0
GL_NODES, GL_WEIGHTS = np.polynomial.legendre.leggauss(3)   # 3-point Gauss-Legendre on [-1, 1]


def dcm_platform_to_body(alpha_rad: float, beta_rad: float) -> np.ndarray:
    """``C_p_b = Rz(alpha) Rx(beta)`` (rins-model.md section 3)."""
    return rot_z(alpha_rad) @ rot_x(beta_rad)


@dataclass
class ImuBlock:
    """Consecutive IMU samples, as measured (sensor errors included, before quantisation)."""

    sample_counter: np.ndarray   # (n,) int64, sample k covers [k/rate, (k+1)/rate)
    time_s: np.ndarray           # (n,) end of each interval, (k+1)/rate, s
    dtheta_rad: np.ndarray       # (n, 3) angle increments, platform frame
    dvel_mps: np.ndarray         # (n, 3) velocity increments, platform frame
    outer_deg: np.ndarray        # (n,) unwrapped outer angle alpha at time_s, deg
    inner_deg: np.ndarray        # (n,) unwrapped inner angle beta at time_s, deg


class ImuSimulator:
    """True increments of the gimbal-mounted IMU at the configured site, plus sensor errors.

    Parameters
    ----------
    config : FirmwareConfig
        ``[imu]`` (rate, lever arm), ``[site]`` and ``[errors.*]`` are used.
    seed : int
        Seed of the ``PCG64`` generator behind every random error (bit-for-bit runs).
    rate_hz : int, optional
        Sample rate overriding ``[imu] rate_hz`` (the host's direct path, no bus, may go below
        the CAN output's 100 Hz).
    """

    def __init__(self, config: FirmwareConfig, seed: int = 0, rate_hz: int | None = None):
        self.rate_hz: int = config.imu.rate_hz if rate_hz is None else int(rate_hz)
        self.dt_s: float = 1.0 / self.rate_hz
        site = config.site
        self.C_b_n = dcm_body_to_nav_rad(site.heading_deg * DEG, site.pitch_deg * DEG,
                                     site.roll_deg * DEG)
        self.omega_ie_n = earth_rate_n(site.latitude_deg * DEG)
        self.gravity_mps2 = normal_gravity_mps2(site.latitude_deg * DEG, site.height_m)
        self.f_n = np.array([0.0, 0.0, self.gravity_mps2])   # specific force at rest, ENU
        self._omega_ie_b = self.C_b_n.T @ self.omega_ie_n
        self._f_b = self.C_b_n.T @ self.f_n
        self.lever_arm_p_m = np.array(config.imu.lever_arm_m, dtype=float)
        self.vehicle = VehicleMotion(config.vehicle, site)
        self.errors = SensorErrorModel(config.errors, self.dt_s,
                                       np.random.Generator(np.random.PCG64(seed)))
        self._next_sample: int | None = None
        self._omega_at_next_edge: np.ndarray | None = None
        self.true_increments(GimbalTrajectory(), 0, 0)   # compile (or load) the kernel now, not mid-run

    # --- geometry -------------------------------------------------------------------
    def dcm_platform_to_nav(self, alpha_rad: float, beta_rad: float) -> np.ndarray:
        """True ``C_p_n = C_b_n Rz(alpha) Rx(beta)``."""
        return self.C_b_n @ dcm_platform_to_body(alpha_rad, beta_rad)

    def sample_edges_s(self, first_sample: int, n_samples: int) -> np.ndarray:
        """The n+1 interval edges ``k / rate``, k = first .. first+n, s."""
        return np.arange(first_sample, first_sample + n_samples + 1, dtype=np.float64) / self.rate_hz

    def _truth(self, trajectory: GimbalTrajectory, edges: np.ndarray,
               omega_first_edge: np.ndarray | None):
        """True (dtheta, dv) per interval of ``edges``, omega at the edges, angles at edges[1:].

        The edges are evaluated as left limits, so a rate step at an edge falls in the
        sample that starts there (intervals are closed on the left).
        """
        if edges[0] < trajectory.start_time_s or edges[-1] > trajectory.end_time_s:
            raise ValueError(
                f"generate: samples [{float(edges[0])!r}, {float(edges[-1])!r}] s outside the profile "
                f"[{trajectory.start_time_s!r}, {trajectory.end_time_s!r}] s")
        use_first = omega_first_edge is not None
        gimbal = trajectory.segment_arrays()
        v = self.vehicle
        if v.moving:
            legs = v.leg_arrays(float(edges[-1]))
            breaks = np.union1d(gimbal[0], v.breakpoints(float(edges[0]), float(edges[-1])))
            lat_edges = v.position_rad(edges)[0]
        else:
            legs = tuple(np.zeros(1) for _ in range(5))
            breaks, lat_edges = gimbal[0], edges
        return _increments(edges, breaks, *gimbal, self._omega_ie_b, self._f_b, self.lever_arm_p_m,
                           omega_first_edge if use_first else self._omega_ie_b, use_first,
                           v.moving, lat_edges, v.height0_m, v.mean_attitude_rad, v.sinusoids, *legs)

    def true_increments(self, trajectory: GimbalTrajectory, first_sample: int,
                        n_samples: int) -> tuple[np.ndarray, np.ndarray]:
        """Error-free (dtheta rad, dv m/s), each (n, 3), of samples first .. first+n-1.

        Stateless (the rate at the first edge is its left limit on this trajectory).
        """
        dtheta, dv, *_ = self._truth(trajectory, self.sample_edges_s(first_sample, n_samples), None)
        return dtheta, dv

    def generate(self, trajectory: GimbalTrajectory, first_sample: int, n_samples: int) -> ImuBlock:
        """Measured samples first_sample .. first_sample+n-1 (see the module docstring).

        The trajectory must cover ``[first / rate, (first + n) / rate]``. Calls must come in
        consecutive blocks (the noise stream, the Gauss-Markov biases and the lever-arm
        rate carry over); the block size does not change the result.
        """
        if self._next_sample is not None and first_sample != self._next_sample:
            raise ValueError(f"generate: expected sample {self._next_sample} next, got {first_sample}")
        if n_samples < 0:
            raise ValueError(f"generate: n_samples must be >= 0, got {n_samples}")
        edges = self.sample_edges_s(first_sample, n_samples)
        dtheta, dv, omega_edges, alpha, beta = self._truth(trajectory, edges, self._omega_at_next_edge)
        self._omega_at_next_edge = omega_edges[-1].copy()
        self._next_sample = first_sample + n_samples
        dtheta, dv = self.errors.apply(dtheta, dv)
        counters = np.arange(first_sample, first_sample + n_samples, dtype=np.int64)
        return ImuBlock(sample_counter=counters, time_s=edges[1:].copy(), dtheta_rad=dtheta,
                        dvel_mps=dv, outer_deg=np.degrees(alpha), inner_deg=np.degrees(beta))


@numba.njit(cache=True)
def _increments(edges, breaks, t_start, t_ref, angle_ref, rate_ref, accel, omega_ie_b, f_b, r_p,
                omega_first, use_first, moving, lat_edges, height0, mean_hpr, sinus, leg_t0,
                leg_course0, leg_speed0, leg_rate, leg_accel):
    """The truth of ``ImuSimulator._truth`` (see the module docstring), one pass in numba.

    For each sample interval, each sub-interval between ``breaks`` (the gimbal segments'
    starts and, for a moving vehicle, the legs' starts) gets 3-point Gauss-Legendre
    quadrature of omega_ip_p and of f_p (gravity, vehicle and centripetal terms); the
    tangential term is added from the left-limit rates at the edges. Static vehicle
    (``moving`` False): the body rate and specific force are the constants
    ``omega_ie_b``, ``f_b``; moving: :func:`_body_rate_and_force` at every node, with the
    latitude interpolated linearly between ``lat_edges``.
    """
    n = len(edges) - 1
    n_seg = len(t_start)
    n_br = len(breaks)
    n_leg = len(leg_t0)
    dtheta = np.zeros((n, 3))
    dv = np.zeros((n, 3))
    omega_edges = np.empty((n + 1, 3))
    alpha_end = np.empty(n)
    beta_end = np.empty(n)
    omega = np.empty(3)
    force = np.empty(3)
    w_b = omega_ie_b.copy()
    fb = f_b.copy()
    work = np.empty((5, 3))
    j = 0          # segment of the current time (right-continuous)
    j_left = 0     # segment of the current edge's left limit
    jl = 0         # leg of the current time
    jl_left = 0    # leg of the current edge's left limit
    ib = 0         # next break after the current time
    for k in range(n + 1):
        e = edges[k]
        while j_left + 1 < n_seg and t_start[j_left + 1] < e:
            j_left += 1
        if moving:
            while jl_left + 1 < n_leg and leg_t0[jl_left + 1] < e:
                jl_left += 1
            _body_rate_and_force(e, jl_left, lat_edges[k], height0, mean_hpr, sinus, leg_t0, leg_course0,
                                 leg_speed0, leg_rate, leg_accel, work, w_b, fb)
        alpha, beta = _rates_and_force(e, j_left, t_ref, angle_ref, rate_ref, accel,
                                       w_b, fb, r_p, omega, force)
        omega_edges[k] = omega
        if k > 0:
            alpha_end[k - 1] = alpha
            beta_end[k - 1] = beta
        if k == n:
            break
        lo, b = e, edges[k + 1]
        while True:
            while j + 1 < n_seg and t_start[j + 1] <= lo:
                j += 1
            while jl + 1 < n_leg and leg_t0[jl + 1] <= lo:
                jl += 1
            while ib < n_br and breaks[ib] <= lo:
                ib += 1
            hi = breaks[ib] if (ib < n_br and breaks[ib] < b) else b
            half = 0.5 * (hi - lo)
            mid = 0.5 * (hi + lo)
            for g in range(3):
                t = mid + half * GL_NODES[g]
                if moving:
                    lat = lat_edges[k] + (lat_edges[k + 1] - lat_edges[k]) * (t - e) / (b - e)
                    _body_rate_and_force(t, jl, lat, height0, mean_hpr, sinus, leg_t0, leg_course0,
                                         leg_speed0, leg_rate, leg_accel, work, w_b, fb)
                _rates_and_force(t, j, t_ref, angle_ref, rate_ref, accel, w_b, fb, r_p, omega, force)
                w = half * GL_WEIGHTS[g]
                for i in range(3):
                    dtheta[k, i] += w * omega[i]
                    dv[k, i] += w * force[i]
            if hi >= b:
                break
            lo = hi
    if use_first:
        omega_edges[0] = omega_first
    for k in range(n):
        d0 = omega_edges[k + 1, 0] - omega_edges[k, 0]
        d1 = omega_edges[k + 1, 1] - omega_edges[k, 1]
        d2 = omega_edges[k + 1, 2] - omega_edges[k, 2]
        dv[k, 0] += d1 * r_p[2] - d2 * r_p[1]
        dv[k, 1] += d2 * r_p[0] - d0 * r_p[2]
        dv[k, 2] += d0 * r_p[1] - d1 * r_p[0]
    return dtheta, dv, omega_edges, alpha_end, beta_end


@numba.njit(cache=True, inline="always")
def _body_rate_and_force(t, jl, lat, height0, mean_hpr, sinus, leg_t0, leg_course0, leg_speed0, leg_rate,
                         leg_accel, work, w_b, f_b):
    """omega_ib_b and f_b of the moving vehicle at time t (leg jl, latitude lat), into w_b, f_b.

    omega_ib_b = C_n_b (omega_ie_n + omega_en_n) + omega_nb_b;
    f_b = C_n_b (dv_n/dt + (2 omega_ie_n + omega_en_n) x v_n - g_n), g_n = (0, 0, -gamma(L, h));
    omega_en_n = (-v_N / (R_N + h), v_E / (R_E + h), v_E tan L / (R_E + h)) (Groves eq. 5.44, ENU).
    """
    h = vehicle_kinematics(t, jl, height0, mean_hpr, sinus, leg_t0, leg_course0, leg_speed0, leg_rate,
                           leg_accel, work)
    heading, pitch, roll = work[0, 0], work[0, 1], work[0, 2]
    ve, vn, vu = work[2, 0], work[2, 1], work[2, 2]
    r_n, r_e = _radii(lat, h)
    sl, cl = np.sin(lat), np.cos(lat)
    wie_n, wie_u = EARTH_RATE_RAD_S * cl, EARTH_RATE_RAD_S * sl
    wen_e, wen_n, wen_u = -vn / r_n, ve / r_e, ve * sl / (cl * r_e)
    w_e, w_n, w_u = wen_e, wie_n + wen_n, wie_u + wen_u          # omega_in_n
    c_e, c_n, c_u = wen_e, 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u   # 2 omega_ie + omega_en
    g = _normal_gravity(lat, h)
    fe = work[3, 0] + (c_n * vu - c_u * vn)
    fn = work[3, 1] + (c_u * ve - c_e * vu)
    fu = work[3, 2] + (c_e * vn - c_n * ve) + g
    # C_b_n = Rz(-heading) Rx(pitch) Ry(roll); C_n_b x = Ry^T Rx^T Rz(-heading)^T x
    ch, sh, cp, sp, cr, sr = np.cos(heading), np.sin(heading), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    bx, by, bz = _nav_to_body(ch, sh, cp, sp, cr, sr, w_e, w_n, w_u)
    w_b[0], w_b[1], w_b[2] = bx + work[4, 0], by + work[4, 1], bz + work[4, 2]
    f_b[0], f_b[1], f_b[2] = _nav_to_body(ch, sh, cp, sp, cr, sr, fe, fn, fu)


@numba.njit(cache=True, inline="always")
def _nav_to_body(ch, sh, cp, sp, cr, sr, x, y, z):
    """C_n_b (x, y, z) = Ry(roll)^T Rx(pitch)^T Rz(-heading)^T (x, y, z), from the angles' cos and sin."""
    x1, y1 = ch * x - sh * y, sh * x + ch * y          # Rz(-h)^T = Rz(h)
    y2, z2 = cp * y1 + sp * z, -sp * y1 + cp * z       # Rx(p)^T
    return cr * x1 - sr * z2, y2, sr * x1 + cr * z2    # Ry(r)^T


@numba.njit(cache=True, inline="always")
def _rates_and_force(t, j, t_ref, angle_ref, rate_ref, accel, omega_ie_b, f_b, r_p, omega, force):
    """omega_ip_p and f_p (without the tangential term) at time t on segment j, into the outputs.

    omega_ip_p = Rx(beta)^T Rz(alpha)^T omega_ie_b + (beta_dot, alpha_dot sin beta,
    alpha_dot cos beta); f_p = Rx(beta)^T Rz(alpha)^T f_b + omega x (omega x r_p).
    Returns (alpha, beta).
    """
    dt = t - t_ref[j]
    alpha = angle_ref[j, 0] + (rate_ref[j, 0] + 0.5 * accel[j, 0] * dt) * dt
    beta = angle_ref[j, 1] + (rate_ref[j, 1] + 0.5 * accel[j, 1] * dt) * dt
    alpha_dot = rate_ref[j, 0] + accel[j, 0] * dt
    beta_dot = rate_ref[j, 1] + accel[j, 1] * dt
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    u1 = ca * omega_ie_b[1] - sa * omega_ie_b[0]
    omega[0] = ca * omega_ie_b[0] + sa * omega_ie_b[1] + beta_dot
    omega[1] = cb * u1 + sb * omega_ie_b[2] + alpha_dot * sb
    omega[2] = cb * omega_ie_b[2] - sb * u1 + alpha_dot * cb
    u1 = ca * f_b[1] - sa * f_b[0]
    force[0] = ca * f_b[0] + sa * f_b[1]
    force[1] = cb * u1 + sb * f_b[2]
    force[2] = cb * f_b[2] - sb * u1
    # omega x (omega x r) = omega (omega . r) - r |omega|^2
    o_dot_r = omega[0] * r_p[0] + omega[1] * r_p[1] + omega[2] * r_p[2]
    o_sq = omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]
    for i in range(3):
        force[i] += omega[i] * o_dot_r - r_p[i] * o_sq
    return alpha, beta

"""numba kernels of the strapdown mechanization (kept in one private module, as pyins does).

The per-sample loop is the hot path of ``strapdown.py``: 17.28 million samples for a
24-hour log at 200 Hz. Everything is scalar arithmetic on preallocated arrays; the
state is carried between chunks in small arrays, so memory does not grow with the
duration. Equations: Savage, "Strapdown Inertial Navigation Integration Algorithm
Design" parts 1 and 2 (JGCD 21(1), 21(2), 1998), Groves 2nd ed. section 5.5 (local
navigation frame mechanization), written for ENU axes.
"""

from __future__ import annotations

import numba
import numpy as np

from host_tools.earth import A_M, E2, OMEGA_IE_RAD_S

# State layout (float64 arrays carried between chunks):
#   C (3, 3)      C_p^n, platform to ENU
#   v (3,)        velocity, ENU, m/s
#   pos (3,)      latitude rad, longitude rad, height m
#   prev (6,)     previous sample's angle and velocity increments (coning, sculling)


@numba.njit(cache=True, fastmath=False)
def _rotvec_to_dcm(x, y, z, out):
    """Rodrigues: DCM of the rotation vector (x, y, z), series below 1e-6 rad^2 (Savage part 1 eq. 17)."""
    n2 = x * x + y * y + z * z
    if n2 > 1e-6:
        n = np.sqrt(n2)
        c = np.cos(n)
        k1 = np.sin(n) / n
        k2 = (1.0 - c) / n2
    else:
        c = 1.0 - n2 / 2.0 + n2 * n2 / 24.0
        k1 = 1.0 - n2 / 6.0 + n2 * n2 / 120.0
        k2 = 0.5 - n2 / 24.0 + n2 * n2 / 720.0
    out[0, 0] = k2 * x * x + c
    out[0, 1] = k2 * x * y - k1 * z
    out[0, 2] = k2 * x * z + k1 * y
    out[1, 0] = k2 * y * x + k1 * z
    out[1, 1] = k2 * y * y + c
    out[1, 2] = k2 * y * z - k1 * x
    out[2, 0] = k2 * z * x - k1 * y
    out[2, 1] = k2 * z * y + k1 * x
    out[2, 2] = k2 * z * z + c


@numba.njit(cache=True, fastmath=False)
def _latitude_terms(lat, h):
    """sin L, cos L and the radii R_N + h, R_E + h (Groves eqs. 2.105, 2.106)."""
    s = np.sin(lat)
    w = 1.0 - E2 * s * s
    sw = np.sqrt(w)
    return s, np.cos(lat), A_M * (1.0 - E2) / (w * sw) + h, A_M / sw + h


@numba.njit(cache=True, fastmath=False, inline="always")
def _coning_sculling(ax, ay, az, bx, by, bz, px, py, pz, qx, qy, qz):
    """Two-sample coning and sculling for one sample (a, b) after the previous one (p, q).

    Returns the coning-corrected rotation vector ``r = a + (p x a)/12`` and the sculling
    and rotation compensated specific-force increment ``u = b + (a x b)/2 + (p x b + q x a)/12``,
    both in the platform frame at the sample's start.
    """
    rx = ax + (py * az - pz * ay) / 12.0
    ry = ay + (pz * ax - px * az) / 12.0
    rz = az + (px * ay - py * ax) / 12.0
    ux = bx + 0.5 * (ay * bz - az * by) + ((py * bz - pz * by) + (qy * az - qz * ay)) / 12.0
    uy = by + 0.5 * (az * bx - ax * bz) + ((pz * bx - px * bz) + (qz * ax - qx * az)) / 12.0
    uz = bz + 0.5 * (ax * by - ay * bx) + ((px * by - py * bx) + (qx * ay - qy * ax)) / 12.0
    return rx, ry, rz, ux, uy, uz


@numba.njit(cache=True, fastmath=False)
def strapdown_chunk(dtheta, dvel, emit, dt, C, v, pos, prev, out_C, out_v, out_pos):
    """Integrate one chunk of increments in place; write the state at each ``emit`` sample.

    Per sample (increments over [t_{k-1}, t_k], platform frame):
      alpha  = dtheta_k + dtheta_{k-1} x dtheta_k / 12              two-sample coning
      dv_sf  = dv_k + dtheta_k x dv_k / 2                           rotation compensation
               + (dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12   two-sample sculling
      zeta   = (omega_ie^n + omega_en^n) dt                         nav-frame rotation
      dv^n   = (I - [zeta x] / 2) C_{k-1} dv_sf
      v_k    = v_{k-1} + dv^n + (g^n - (2 omega_ie^n + omega_en^n) x v_{k-1}) dt
      C_k    = R(-zeta) C_{k-1} R(alpha)
      lat, lon from the mean velocity (trapezoid).
    The vertical channel is held (no aiding): v_U = 0 and the height stays,
    so the WGS-84 gravity g^n = (0, 0, -g), exactly vertical in ENU, drops out of the
    horizontal channels; it is used where the error models need f^n (``earth.py``).
    Returns the number of emitted samples.
    """
    R_a = np.empty((3, 3))
    R_z = np.empty((3, 3))
    T = np.empty((3, 3))
    n_out = 0
    px, py, pz, qx, qy, qz = prev[0], prev[1], prev[2], prev[3], prev[4], prev[5]
    s, c, r_n, r_e = _latitude_terms(pos[0], pos[2])
    for k in range(dtheta.shape[0]):
        ax, ay, az = dtheta[k, 0], dtheta[k, 1], dtheta[k, 2]
        bx, by, bz = dvel[k, 0], dvel[k, 1], dvel[k, 2]
        lat = pos[0]
        ve, vn = v[0], v[1]
        # earth rate and transport rate, ENU
        wie_y = OMEGA_IE_RAD_S * c
        wie_z = OMEGA_IE_RAD_S * s
        wen_x = -vn / r_n
        wen_y = ve / r_e
        wen_z = ve * s / (c * r_e)
        zx = wen_x * dt
        zy = (wie_y + wen_y) * dt
        zz = (wie_z + wen_z) * dt
        rx, ry, rz, ux, uy, uz = _coning_sculling(ax, ay, az, bx, by, bz, px, py, pz, qx, qy, qz)
        fx = C[0, 0] * ux + C[0, 1] * uy + C[0, 2] * uz
        fy = C[1, 0] * ux + C[1, 1] * uy + C[1, 2] * uz
        fz = C[2, 0] * ux + C[2, 1] * uy + C[2, 2] * uz
        dvx = fx - 0.5 * (zy * fz - zz * fy)
        dvy = fy - 0.5 * (zz * fx - zx * fz)
        # Coriolis and transport, (2 w_ie + w_en) x v with v_U = 0: its E, N components
        cz = 2.0 * wie_z + wen_z
        ve_new = ve + dvx + cz * vn * dt
        vn_new = vn + dvy - cz * ve * dt
        v[0] = ve_new
        v[1] = vn_new
        v[2] = 0.0
        d_lat = 0.5 * (vn + vn_new) / r_n * dt
        pos[0] = lat + d_lat
        pos[1] = pos[1] + 0.5 * (ve + ve_new) / (r_e * c) * dt
        # sin/cos of the latitude by the angle-sum rule (error d_lat^2 / 2, about 1e-20 per
        # sample); recomputed exactly, with the radii, at every output sample
        s, c = s + c * d_lat, c - s * d_lat
        # attitude: C = R(-zeta) C R(alpha)
        _rotvec_to_dcm(rx, ry, rz, R_a)
        _rotvec_to_dcm(-zx, -zy, -zz, R_z)
        for i in range(3):
            for j in range(3):
                T[i, j] = C[i, 0] * R_a[0, j] + C[i, 1] * R_a[1, j] + C[i, 2] * R_a[2, j]
        for i in range(3):
            for j in range(3):
                C[i, j] = R_z[i, 0] * T[0, j] + R_z[i, 1] * T[1, j] + R_z[i, 2] * T[2, j]
        px, py, pz, qx, qy, qz = ax, ay, az, bx, by, bz
        if emit[k]:
            s, c, r_n, r_e = _latitude_terms(pos[0], pos[2])
            # re-orthonormalise: C <- C - (C C^T - I) C / 2
            for i in range(3):
                for j in range(3):
                    T[i, j] = (C[i, 0] * C[j, 0] + C[i, 1] * C[j, 1] + C[i, 2] * C[j, 2]
                               - (1.0 if i == j else 0.0))
            for i in range(3):
                for j in range(3):
                    R_a[i, j] = C[i, j] - 0.5 * (T[i, 0] * C[0, j] + T[i, 1] * C[1, j]
                                                 + T[i, 2] * C[2, j])
            for i in range(3):
                for j in range(3):
                    C[i, j] = R_a[i, j]
                    out_C[n_out, i, j] = C[i, j]
                out_v[n_out, i] = v[i]
                out_pos[n_out, i] = pos[i]
            n_out += 1
    prev[0], prev[1], prev[2], prev[3], prev[4], prev[5] = px, py, pz, qx, qy, qz
    return n_out


@numba.njit(cache=True, fastmath=False, inline="always")
def _forcing_geometry(outer_rad, inner_rad, k, C_b_n, omega_ie_n, f_n, dt, C_p_b, C, dth, f_p):
    """Sample interval k of the error forcing: C (C_p^n), dth (dtheta^p) and f_p (f^p), in place.

    At the interval's mid angles: C_p^n = C_b^n Rz(alpha) Rx(beta); the rotation
    dtheta^p = (d beta, sin(beta) d alpha, cos(beta) d alpha) + C_n^p omega_ie^n dt;
    the specific force at rest f^p = C_n^p f^n (``error_forcing.py``).
    """
    d_a = outer_rad[k + 1] - outer_rad[k]
    d_b = inner_rad[k + 1] - inner_rad[k]
    a = outer_rad[k] + 0.5 * d_a
    b = inner_rad[k] + 0.5 * d_b
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    C_p_b[0, 0], C_p_b[0, 1], C_p_b[0, 2] = ca, -sa * cb, sa * sb
    C_p_b[1, 0], C_p_b[1, 1], C_p_b[1, 2] = sa, ca * cb, -ca * sb
    C_p_b[2, 0], C_p_b[2, 1], C_p_b[2, 2] = 0.0, sb, cb
    for i in range(3):
        for j in range(3):
            C[i, j] = C_b_n[i, 0] * C_p_b[0, j] + C_b_n[i, 1] * C_p_b[1, j] + C_b_n[i, 2] * C_p_b[2, j]
    for j in range(3):
        dth[j] = (C[0, j] * omega_ie_n[0] + C[1, j] * omega_ie_n[1] + C[2, j] * omega_ie_n[2]) * dt
        f_p[j] = C[0, j] * f_n[0] + C[1, j] * f_n[1] + C[2, j] * f_n[2]
    dth[0] += d_b
    dth[1] += sb * d_a
    dth[2] += cb * d_a


@numba.njit(cache=True, fastmath=False)
def error_forcing_chunk(outer_rad, inner_rad, C_b_n, omega_ie_n, f_n, sm_gyro, b_gyro,
                        sm_accel, b_accel, dt, out):
    """Sensor-error increments d(phi), d(dv) per sample interval (``error_forcing.py``).

    ``outer_rad``/``inner_rad`` (n + 1,): the angles at the interval ends; geometry of
    each interval by ``_forcing_geometry``;
    d(phi) = -C_p^n (SM_g dtheta^p + b_g dt), d(dv) = C_p^n (SM_a f^p + b_a) dt.
    """
    C_p_b = np.empty((3, 3))
    C = np.empty((3, 3))
    dth = np.empty(3)
    f_p = np.empty(3)
    e_g = np.empty(3)
    e_a = np.empty(3)
    for k in range(out.shape[0]):
        _forcing_geometry(outer_rad, inner_rad, k, C_b_n, omega_ie_n, f_n, dt, C_p_b, C, dth, f_p)
        for i in range(3):
            eg = b_gyro[i] * dt
            ea = b_accel[i]
            for j in range(3):
                eg += sm_gyro[i, j] * dth[j]
                ea += sm_accel[i, j] * f_p[j]
            e_g[i] = eg          # the gyro error, platform frame
            e_a[i] = ea * dt     # and the accelerometer error
        for i in range(3):
            out[k, i] = -(C[i, 0] * e_g[0] + C[i, 1] * e_g[1] + C[i, 2] * e_g[2])
            out[k, 3 + i] = C[i, 0] * e_a[0] + C[i, 1] * e_a[1] + C[i, 2] * e_a[2]


@numba.njit(cache=True, fastmath=False)
def error_forcing_basis_chunk(outer_rad, inner_rad, C_b_n, omega_ie_n, f_n, dt, block, rel_t, S0, S1):
    """The forcing of each unit error term, summed per output block (``linear_batch.py``).

    For sample interval k (geometry by ``_forcing_geometry``), the 24 terms in the order of
    ``linear_batch.error_terms``: gyro bias j -> d(phi) -C[:, j] dt; gyro S+M (j, q) ->
    -C[:, j] dtheta^p_q; accel bias j -> d(dv) C[:, j] dt; accel S+M (j, q) -> C[:, j] f^p_q dt.
    Adds them to S0[block[k], state, term] and, times ``rel_t[k]`` (the sample's mid time
    from the block's start), to S1: the moments ``linear.ErrorPropagator.advance`` takes.
    """
    C_p_b = np.empty((3, 3))
    C = np.empty((3, 3))
    dth = np.empty(3)
    f_p = np.empty(3)
    for k in range(block.shape[0]):
        _forcing_geometry(outer_rad, inner_rad, k, C_b_n, omega_ie_n, f_n, dt, C_p_b, C, dth, f_p)
        m, w = block[k], rel_t[k]
        for i in range(3):
            for j in range(3):
                c = C[i, j]
                S0[m, i, j] -= c * dt
                S1[m, i, j] -= w * c * dt
                S0[m, 3 + i, 12 + j] += c * dt
                S1[m, 3 + i, 12 + j] += w * c * dt
                for q in range(3):
                    g = c * dth[q]
                    a = c * f_p[q] * dt
                    S0[m, i, 3 + 3 * j + q] -= g
                    S1[m, i, 3 + 3 * j + q] -= w * g
                    S0[m, 3 + i, 15 + 3 * j + q] += a
                    S1[m, 3 + i, 15 + 3 * j + q] += w * a


@numba.njit(cache=True, fastmath=False)
def inertial_chunk(dtheta, dvel, C, prev, out_V):
    """The platform's attitude and velocity change in the inertial frame of its start (p0), in place.

    Per sample, with the coning and sculling terms of :func:`strapdown_chunk` and no
    navigation-frame rotation: ``V += C_{k-1} dv_sf``, ``C_k = C_{k-1} R(alpha)``;
    ``out_V[k]`` = the integral of the specific force in p0 up to sample k's end
    (inertial-frame coarse alignment, ``align.py``).
    """
    R_a = np.empty((3, 3))
    T = np.empty((3, 3))
    px, py, pz, qx, qy, qz = prev[0], prev[1], prev[2], prev[3], prev[4], prev[5]
    vx, vy, vz = 0.0, 0.0, 0.0
    for k in range(dtheta.shape[0]):
        ax, ay, az = dtheta[k, 0], dtheta[k, 1], dtheta[k, 2]
        bx, by, bz = dvel[k, 0], dvel[k, 1], dvel[k, 2]
        rx, ry, rz, ux, uy, uz = _coning_sculling(ax, ay, az, bx, by, bz, px, py, pz, qx, qy, qz)
        vx += C[0, 0] * ux + C[0, 1] * uy + C[0, 2] * uz
        vy += C[1, 0] * ux + C[1, 1] * uy + C[1, 2] * uz
        vz += C[2, 0] * ux + C[2, 1] * uy + C[2, 2] * uz
        out_V[k, 0], out_V[k, 1], out_V[k, 2] = vx, vy, vz
        _rotvec_to_dcm(rx, ry, rz, R_a)
        for i in range(3):
            for j in range(3):
                T[i, j] = C[i, 0] * R_a[0, j] + C[i, 1] * R_a[1, j] + C[i, 2] * R_a[2, j]
        for i in range(3):
            for j in range(3):
                C[i, j] = T[i, j]
        px, py, pz, qx, qy, qz = ax, ay, az, bx, by, bz
    prev[0], prev[1], prev[2], prev[3], prev[4], prev[5] = px, py, pz, qx, qy, qz

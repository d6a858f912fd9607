"""Self-alignment: the IMU's attitude from its own data over the first seconds of a run.

Frames and conventions as in ``rins-model.md`` and ``alignment-notes.md``: ENU
navigation n, body b (right-forward-up), platform p with ``C_p^b = Rz(alpha) Rx(beta)``
from the encoders; attitude error ``phi`` by ``C_hat = (I - [phi x]) C``.

* **analytic** (coarse): at rest the gyros measure the earth rate and the accelerometers
  the specific force of gravity. Over the dwells of the window (samples whose encoder
  angles do not change) the mean rate and specific force at each gimbal attitude i,
  resolved into the body by the encoders, are ``w_i = C_n^b omega_ie^n + C_p^b_i b_g``
  and ``u_i = C_n^b (0, 0, g) + C_p^b_i b_a``. At one attitude the biases cannot be
  told from the attitude (they are absorbed: the floors below); at attitudes whose
  ``C_p^b`` flip every axis (for instance A, B, C, D) the stacked ``[I, C_p^b_i]`` has
  rank 6 and least squares separates the body vectors from the biases. Then TRIAD on
  (gravity, earth rate) gives ``C_b^n`` (Titterton & Weston 2nd ed. section 10.2.1;
  Groves section 5.6.2).
* **kalman** (fine): from the analytic attitude at the window's start, the strapdown
  mechanization runs over the window with zero-velocity measurements (a static or
  moored base) in an 11-state error-state Kalman filter with feedback: attitude error
  phi (3), horizontal velocity error (2), gyro and accelerometer bias (3 + 3, platform
  axes), the linear error model of ``rins-model.md`` section 5 with the earth rate,
  ``phi_dot = -omega_ie x phi - C_p^n db_g``, ``dv_dot = f^n x phi + C_p^n db_a -
  2 omega_ie x dv``. A gimbal that turns during the window modulates the biases through
  C_p^n, which makes them observable and lowers the heading error below the fixed IMU's
  floor. The filter is 40 lines of numpy (``KalmanFilter``) rather than filterpy: its
  transition matrix changes every step with C_p^n and the estimate is fed back into the
  mechanization, which filterpy's fixed-matrix ``KalmanFilter`` would only wrap; filterpy
  is also not otherwise needed here (no release since 2018 on PyPI).

Floors (fixed IMU, constant biases; alignment-notes.md): tilt ``phi_N = b_aE / g``,
``phi_E = -b_aN / g``; heading ``phi_U = phi_N tan L - b_gE / (W_e cos L)``, with the
biases resolved into n at the first sample's attitude. :func:`floor_errors` expresses
them as roll, pitch and heading errors (estimate minus truth), like :func:`attitude_errors`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from host_tools.earth import OMEGA_IE_RAD_S, dcm_platform_to_body, hpr_from_dcm_deg, normal_gravity, omega_ie_n
from host_tools.exceptions import UsageError
from host_tools.nav._numba_kernels import inertial_chunk, strapdown_chunk
from host_tools.nav.inputs import ImuStream, sample_time_s

METHODS = ("analytic", "kalman")
#: A window whose mean body rate exceeds this (rad/s, 10 x the earth rate) is not static.
STATIC_MAX_BODY_RATE_RAD_S = 10.0 * OMEGA_IE_RAD_S
#: Nor one whose mean specific force departs from normal gravity by more than this (m/s^2, 2 mg).
STATIC_MAX_FORCE_ERROR_MPS2 = 2e-3 * 9.80665
#: A base whose 1-s mean rates depart from their mean by more than this sways (rad/s, 0.01 deg/s):
#: the analytic alignment then works in the inertial frame (``inertial_frame_attitude``).
SWAY_RATE_RAD_S = np.radians(0.01)
#: Shortest dwell used by the analytic alignment, s.
MIN_DWELL_S = 1.0
#: Kalman step (prediction and zero-velocity update), s.
KALMAN_STEP_S = 0.1


@dataclass
class Alignment:
    """The estimated attitude at the end of the window and how it was found.

    ``time_s``: the end of the window's last sample (counter ``last_counter``), where the
    navigation starts; ``C_p_n``/``C_b_n`` the estimated platform and body attitude
    there; ``gyro_bias_p``/``accel_bias_p`` the estimated biases (rad/s, m/s^2, platform
    axes; None where not estimable); ``attitudes`` the number of gimbal attitudes whose
    dwells were used.
    """

    method: str
    window_s: float
    time_s: float
    last_counter: int
    C_p_n: np.ndarray
    C_b_n: np.ndarray
    attitudes: int
    gyro_bias_p: np.ndarray | None = None
    accel_bias_p: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)

    def hpr_deg(self) -> np.ndarray:
        """Estimated heading, pitch, roll of the body, deg."""
        return hpr_from_dcm_deg(self.C_b_n)

    def describe(self) -> str:
        """One line for summaries: method, window, attitudes used."""
        return (f"{self.method} self-alignment over the first {self.window_s:g} s "
                f"({self.attitudes} gimbal attitude{'s' if self.attitudes != 1 else ''})")


@dataclass
class _Window:
    """The samples of the alignment window, in memory."""

    counter: np.ndarray
    dtheta: np.ndarray
    dvel: np.ndarray
    outer_rad: np.ndarray
    inner_rad: np.ndarray
    dt: float


def _window(stream: ImuStream, window_s: float) -> _Window:
    if not (np.isfinite(window_s) and window_s > 0):
        raise UsageError(f"alignment window {window_s!r} s: must be > 0")
    rate = stream.rate_hz
    counter0 = int(stream.sample_counter[0])
    n = int(round(window_s * rate))
    counter = np.asarray(stream.sample_counter[:n])
    log_s = (int(stream.sample_counter[len(stream) - 1]) - counter0 + 1) / rate
    if n > len(stream) or window_s > log_s + 1e-9:
        raise UsageError(f"alignment window {window_s:g} s is longer than the log ({log_s:.3f} s of IMU data)")
    if n < 2:
        raise UsageError(f"alignment window {window_s:g} s: shorter than two IMU samples")
    if int(counter[-1]) - counter0 != n - 1:
        raise UsageError(f"alignment window {window_s:g} s: the IMU stream has a gap in it "
                         f"(sample counter {counter0}..{int(counter[-1])} for {n} samples)")
    return _Window(counter, np.asarray(stream.dtheta_rad[:n], float), np.asarray(stream.dvel_mps[:n], float),
                   np.radians(np.asarray(stream.outer_deg[:n], float)),
                   np.radians(np.asarray(stream.inner_deg[:n], float)), 1.0 / rate)


def _dwells(w: _Window) -> list[tuple[np.ndarray, float, np.ndarray, np.ndarray]]:
    """(C_p^b, duration s, mean rate rad/s, mean specific force m/s^2, mean of |specific force|
    m/s^2, sway rad/s) per gimbal attitude; sway: the largest departure of a 1-s mean rate
    from the mean (the base's motion; on a static base only noise).

    A sample is at rest when its encoder angles equal the previous sample's (the first
    sample: the next one's); the samples at rest are grouped by attitude (angles mod 2 pi).
    """
    still = np.empty(len(w.counter), bool)
    still[1:] = (np.diff(w.outer_rad) == 0) & (np.diff(w.inner_rad) == 0)
    still[0] = still[1]
    key = np.round(np.stack([np.mod(w.outer_rad, 2 * np.pi), np.mod(w.inner_rad, 2 * np.pi)], -1), 6)
    key = np.where(key >= np.round(2 * np.pi, 6), 0.0, key)
    groups = []
    for k in np.unique(key[still], axis=0):
        sel = still & (key == k).all(axis=1)
        duration = sel.sum() * w.dt
        if duration < MIN_DWELL_S:
            continue
        rates = w.dtheta[sel] / w.dt
        per_s = max(1, int(round(1.0 / w.dt)))
        blocks = rates[: len(rates) // per_s * per_s].reshape(-1, per_s, 3).mean(axis=1)
        sway = float(np.sqrt(((blocks - blocks.mean(0)) ** 2).sum(1)).max()) if len(blocks) > 1 else 0.0
        groups.append((dcm_platform_to_body(k[0], k[1]), duration,
                       w.dtheta[sel].sum(0) / duration, w.dvel[sel].sum(0) / duration,
                       float(np.linalg.norm(w.dvel[sel], axis=1).mean() / w.dt), sway))
    return groups


def _triad(u_b: np.ndarray, w_b: np.ndarray, latitude_rad: float, gravity: float) -> np.ndarray:
    """C_b^n from gravity's specific force u_b and the earth rate w_b in body axes (TRIAD)."""
    def frame(up, rate):
        e1 = up / np.linalg.norm(up)
        e2 = np.cross(up, rate)
        e2 /= np.linalg.norm(e2)
        return np.column_stack([e1, e2, np.cross(e1, e2)])
    f_n = np.array([0.0, 0.0, gravity])
    return frame(f_n, omega_ie_n(latitude_rad)) @ frame(u_b, w_b).T


def _check_static(groups, window_s: float, gravity: float) -> None:
    if not groups:
        raise UsageError(f"no static data at the start: no dwell of {MIN_DWELL_S:g} s or more "
                         f"in the first {window_s:g} s")
    total = sum(g[1] for g in groups)
    w_b = sum(g[0] @ g[2] * g[1] for g in groups) / total
    rate = np.linalg.norm(w_b)
    if rate > STATIC_MAX_BODY_RATE_RAD_S:
        raise UsageError(f"no static data at the start: the body turns at {np.degrees(rate) * 3600:.0f} deg/h "
                         f"over the first {window_s:g} s (static: below {np.degrees(STATIC_MAX_BODY_RATE_RAD_S) * 3600:.0f})")
    worst = max(abs(g[4] - gravity) for g in groups)     # |f| per sample: a swaying base stays near g
    if worst > STATIC_MAX_FORCE_ERROR_MPS2:
        raise UsageError(f"no static data at the start: the specific force departs from gravity by "
                         f"{worst / 9.80665e-3:.1f} mg in the first {window_s:g} s (static: below 2 mg)")


def inertial_frame_attitude(w: _Window, latitude_rad: float, gravity: float, window_s: float) -> np.ndarray:
    """C_p^n at the window's start by inertial-frame coarse alignment (a swaying, moored base).

    The gyros carry the platform's attitude from its start frame p0 (``C_p^p0``, coning
    included) and the specific force is integrated there, ``V^p0(t)``; in the navigation
    frame frozen at the start, n0, gravity's specific force turns with the earth,
    ``V^n0(t) = f S + (u x f)(1 - cos W t) / W + u (u . f)(t - S)``, ``S = sin(W t) / W``,
    ``u = (0, cos L, sin L)``, ``f = (0, 0, g)``. ``C_p0^n0`` solves Wahba's problem over
    one epoch a second (SVD; Markley 1988); sway and heave average out of the integrals.
    Refused when the fit leaves more than 2 m/s: the base was not at rest.
    """
    C = np.eye(3)
    prev = np.zeros(6)
    V_p = np.empty((len(w.counter), 3))
    inertial_chunk(w.dtheta, w.dvel, C, prev, V_p)
    t = np.arange(1, len(w.counter) + 1) * w.dt
    every = max(1, int(round(1.0 / w.dt)))
    t, V_p = t[every - 1::every], V_p[every - 1::every]
    W = OMEGA_IE_RAD_S
    u = np.array([0.0, np.cos(latitude_rad), np.sin(latitude_rad)])
    f = np.array([0.0, 0.0, gravity])
    S = np.sin(W * t) / W
    V_n = (f[None] * S[:, None] + np.cross(u, f)[None] * ((1 - np.cos(W * t)) / W)[:, None]
           + u[None] * (u @ f) * (t - S)[:, None])
    U, _, Vt = np.linalg.svd(V_n.T @ V_p)
    C_p0_n0 = U @ np.diag([1.0, 1.0, np.linalg.det(U) * np.linalg.det(Vt)]) @ Vt
    misfit = float(np.linalg.norm(V_n - V_p @ C_p0_n0.T, axis=1).max())
    if misfit > 2.0:
        raise UsageError(f"no static data at the start: the velocity changes by {misfit:.1f} m/s in the first "
                         f"{window_s:g} s (a moored base: below 2)")
    return C_p0_n0


def analytic_body_attitude(groups, latitude_rad: float, gravity: float):
    """(C_b^n, gyro bias, accel bias, separated): least squares over the attitudes, then TRIAD.

    The biases (platform axes) are estimated only when the attitudes separate them
    (stacked ``[I, C_p^b_i]`` of rank 6); else the weighted means are used and the
    biases are None.
    """
    weights = np.sqrt(np.array([g[1] for g in groups]))
    A = np.vstack([np.hstack([np.eye(3), g[0]]) * s for g, s in zip(groups, weights)])
    if np.linalg.matrix_rank(A, tol=1e-6) == 6:
        rhs_w = np.concatenate([g[0] @ g[2] * s for g, s in zip(groups, weights)])
        rhs_f = np.concatenate([g[0] @ g[3] * s for g, s in zip(groups, weights)])
        xw = np.linalg.lstsq(A, rhs_w, rcond=None)[0]
        xf = np.linalg.lstsq(A, rhs_f, rcond=None)[0]
        return _triad(xf[:3], xw[:3], latitude_rad, gravity), xw[3:], xf[3:], True
    total = sum(g[1] for g in groups)
    w_b = sum(g[0] @ g[2] * g[1] for g in groups) / total
    f_b = sum(g[0] @ g[3] * g[1] for g in groups) / total
    return _triad(f_b, w_b, latitude_rad, gravity), None, None, False


class KalmanFilter:
    """A linear Kalman filter, prediction with a given transition and Joseph-form update (numpy)."""

    def __init__(self, P0: np.ndarray):
        self.x = np.zeros(len(P0))
        self.P = P0.copy()

    def predict(self, Phi: np.ndarray, Qd: np.ndarray) -> None:
        self.x = Phi @ self.x
        self.P = Phi @ self.P @ Phi.T + Qd

    def update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
        S = H @ self.P @ H.T + R
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ (z - H @ self.x)
        I_KH = np.eye(len(self.x)) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T


def _carry(w: _Window, C_p_n0: np.ndarray, latitude_rad: float, height_m: float) -> np.ndarray:
    """The attitude C_p^n carried by the strapdown mechanization from the window's start to its end."""
    C = np.ascontiguousarray(C_p_n0.copy())
    emit = np.zeros(len(w.counter) - 1, bool)
    emit[-1] = True
    strapdown_chunk(np.ascontiguousarray(w.dtheta[1:]), np.ascontiguousarray(w.dvel[1:]), emit, w.dt, C,
                    np.zeros(3), np.array([latitude_rad, 0.0, height_m]),
                    np.concatenate([w.dtheta[0], w.dvel[0]]), np.empty((1, 3, 3)), np.empty((1, 3)),
                    np.empty((1, 3)))
    return C


def _fine_align(w: _Window, C_p_n0: np.ndarray, latitude_rad: float, height_m: float, gravity: float,
                errors=None):
    """Zero-velocity Kalman alignment over the window from ``C_p_n0`` (see the module docstring).

    Returns (C_p^n at the end of the window, gyro bias, accel bias), biases in platform axes.
    """
    arw = errors.gyro.noise_density if errors is not None else np.zeros(3)
    vrw = errors.accel.noise_density if errors is not None else np.zeros(3)
    q_phi = max(float(np.max(arw)), 1e-4 * np.radians(1.0) / 60.0) ** 2          # rad^2/s
    q_vel = max(float(np.max(vrw)), 1e-6 * 9.80665) ** 2                          # (m/s)^2/s
    P0 = np.diag([1e-3 ** 2, 1e-3 ** 2, 3e-2 ** 2, 0.1 ** 2, 0.1 ** 2]
                 + [(np.radians(0.1) / 3600.0) ** 2] * 3 + [(500e-6 * 9.80665) ** 2] * 3)
    kf = KalmanFilter(P0)
    R = np.eye(2) * 1e-3 ** 2
    H = np.zeros((2, 11))
    H[0, 3] = H[1, 4] = 1.0
    W = omega_ie_n(latitude_rad)
    Wx = np.array([[0, -W[2], W[1]], [W[2], 0, -W[0]], [-W[1], W[0], 0]])
    C = np.ascontiguousarray(C_p_n0.copy())
    vel = np.zeros(3)
    pos0 = np.array([latitude_rad, 0.0, height_m])
    prev = np.concatenate([w.dtheta[0], w.dvel[0]])
    b_g, b_a = np.zeros(3), np.zeros(3)
    step = max(1, int(round(KALMAN_STEP_S / w.dt)))
    n = len(w.counter)
    for lo in range(1, n, step):
        hi = min(n, lo + step)
        T = (hi - lo) * w.dt
        C_start = C.copy()
        emit = np.zeros(hi - lo, bool)
        emit[-1] = True
        out_C, out_v, out_p = np.empty((1, 3, 3)), np.empty((1, 3)), np.empty((1, 3))
        pos = pos0.copy()
        strapdown_chunk(np.ascontiguousarray(w.dtheta[lo:hi] - b_g * w.dt),
                        np.ascontiguousarray(w.dvel[lo:hi] - b_a * w.dt), emit, w.dt, C, vel, pos, prev,
                        out_C, out_v, out_p)
        C_mid = 0.5 * (C_start + C)
        A = np.zeros((11, 11))
        A[0:3, 0:3] = -Wx
        A[0:3, 5:8] = -C_mid
        A[3, 1], A[4, 0] = -gravity, gravity
        A[3, 4], A[4, 3] = 2 * W[2], -2 * W[2]
        A[3:5, 8:11] = C_mid[0:2]
        AT = A * T
        Phi = np.eye(11) + AT + AT @ AT / 2
        Qd = np.zeros((11, 11))
        Qd[0:3, 0:3] = np.eye(3) * q_phi * T
        Qd[3:5, 3:5] = np.eye(2) * q_vel * T
        kf.predict(Phi, Qd)
        kf.update(vel[:2], H, R)
        x = kf.x
        C[:] = Rotation.from_rotvec(x[0:3]).as_matrix() @ C      # C = (I + [phi x]) C_hat
        vel[0] -= x[3]
        vel[1] -= x[4]
        b_g += x[5:8]
        b_a += x[8:11]
        kf.x = np.zeros(11)
    return C, b_g, b_a


def align(stream: ImuStream, window_s: float, method: str, latitude_rad: float, height_m: float = 0.0,
          errors=None) -> Alignment:
    """Align over the first ``window_s`` seconds of ``stream`` (see the module docstring).

    ``errors`` (``error_config.ErrorConfig``, optional) gives the filter its noise levels.
    Raises UsageError (one line) for a bad method, a window longer than the log, a gap in
    the window, or no static data in it.
    """
    if method not in METHODS:
        raise UsageError(f"alignment method {method!r}: choose from {', '.join(METHODS)}")
    w = _window(stream, window_s)
    gravity = float(normal_gravity(latitude_rad, height_m))
    groups = _dwells(w)
    C_p_b_start = dcm_platform_to_body(w.outer_rad[0], w.inner_rad[0])
    C_p_b_end = dcm_platform_to_body(w.outer_rad[-1], w.inner_rad[-1])
    try:
        _check_static(groups, window_s, gravity)
        swaying = any(g[5] > SWAY_RATE_RAD_S for g in groups)
    except UsageError as exc:
        if not groups or "turns" not in str(exc):
            raise
        swaying = True
    if not swaying:
        C_b_n, b_g, b_a, separated = analytic_body_attitude(groups, latitude_rad, gravity)
        C_p_n_start = C_b_n @ C_p_b_start
        notes = [f"static base: {len(groups)} attitude(s) at rest in the window"
                 + ("; sensor biases separated from the attitude by least squares" if separated else
                    "; one attitude or too few to separate the biases: they are absorbed into the attitude")]
    else:
        C_p_n_start = inertial_frame_attitude(w, latitude_rad, gravity, window_s)
        b_g = b_a = None
        notes = ["swaying base (the body turns): inertial-frame coarse alignment (gyro-carried attitude, "
                 "gravity's rotation with the earth)"]
    if method == "analytic":
        if not swaying:
            C_p_n = C_b_n @ C_p_b_end
        else:
            C_p_n = _carry(w, C_p_n_start, latitude_rad, height_m)
            C_b_n = C_p_n @ C_p_b_end.T
    else:
        C_p_n, b_g, b_a = _fine_align(w, C_p_n_start, latitude_rad, height_m, gravity, errors)
        C_b_n = C_p_n @ C_p_b_end.T
        notes.append("zero-velocity Kalman filter over the window, from the analytic attitude at its start")
    return Alignment(method, float(window_s), float(sample_time_s(w.counter[-1], stream.rate_hz)),
                     int(w.counter[-1]), C_p_n, C_b_n, len(groups), b_g, b_a, notes)


def _hpr_difference_arcsec(C_est: np.ndarray, C_true: np.ndarray) -> dict[str, float]:
    d = hpr_from_dcm_deg(C_est) - hpr_from_dcm_deg(C_true)
    d = (d + 180.0) % 360.0 - 180.0
    return {"roll": float(d[2] * 3600), "pitch": float(d[1] * 3600), "heading": float(d[0] * 3600)}


def attitude_errors(alignment: Alignment, truth) -> dict[str, float]:
    """Estimate minus truth at the alignment's time, arcsec: keys roll, pitch, heading."""
    C_true = truth.at(np.array([alignment.time_s]))[4][0]
    return _hpr_difference_arcsec(alignment.C_b_n, C_true)


def floor_errors(errors, truth, time_s: float, outer_deg0: float, inner_deg0: float,
                 latitude_rad: float) -> dict[str, float]:
    """The fixed IMU's floor (module docstring) as roll/pitch/heading errors, arcsec.

    The constant gyro and accelerometer biases of ``errors`` are resolved into n at the
    true attitude of the platform at the first sample (encoder angles given).
    """
    C_b_n = truth.at(np.array([time_s]))[4][0]
    C_p_n = C_b_n @ dcm_platform_to_body(np.radians(outer_deg0), np.radians(inner_deg0))
    b_g, b_a = C_p_n @ errors.gyro.bias, C_p_n @ errors.accel.bias
    g = float(normal_gravity(latitude_rad, 0.0))
    phi_n = b_a[0] / g
    phi_e = -b_a[1] / g
    phi_u = phi_n * np.tan(latitude_rad) - b_g[0] / (OMEGA_IE_RAD_S * np.cos(latitude_rad))
    C_floor = Rotation.from_rotvec([-phi_e, -phi_n, -phi_u]).as_matrix() @ C_b_n   # C_hat = R(-phi) C
    return _hpr_difference_arcsec(C_floor, C_b_n)



def parse_window(text: str, option: str = "--align") -> float | None:
    """``S`` (seconds > 0) or ``none`` (perfect alignment: None); else UsageError naming ``option``."""
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise UsageError(f"{option} {text!r}: must be a number of seconds > 0, or 'none'")
    return value


def alignment_report(alignment: Alignment, truth, errors=None, outer_deg0: float = 0.0,
                     inner_deg0: float = 0.0) -> dict:
    """The estimate (deg), its error against ``truth`` and, with ``errors``, the fixed-IMU floor
    (arcsec, keys roll, pitch, heading): the JSON of ``rins-host align`` and the summaries."""
    hpr = alignment.hpr_deg()
    report = {"method": alignment.method, "window_s": alignment.window_s, "time_s": alignment.time_s,
              "attitudes": alignment.attitudes,
              "roll_deg": float(hpr[2]), "pitch_deg": float(hpr[1]), "heading_deg": float(hpr[0]),
              "error_arcsec": attitude_errors(alignment, truth)}
    if errors is not None:
        lat = float(truth.at(np.zeros(1))[0][0])
        report["floor_arcsec"] = floor_errors(errors, truth, alignment.time_s, outer_deg0, inner_deg0, lat)
    if alignment.gyro_bias_p is not None:
        report["gyro_bias_dph"] = [float(x) for x in np.degrees(alignment.gyro_bias_p) * 3600]
        report["accel_bias_ug"] = [float(x) for x in alignment.accel_bias_p / 9.80665e-6]
    return report


def report_lines(report: dict) -> list[str]:
    """The report of :func:`alignment_report` as summary lines."""
    e = report["error_arcsec"]
    lines = [f"alignment: {report['method']} over the first {report['window_s']:g} s "
             f"({report['attitudes']} gimbal attitude(s) at rest)",
             f"  estimate at {report['time_s']:.3f} s: roll {report['roll_deg']:.6f}, pitch {report['pitch_deg']:.6f}, "
             f"heading {report['heading_deg']:.6f} deg",
             f"  error (estimate - truth): roll {e['roll']:.2f}, pitch {e['pitch']:.2f}, heading {e['heading']:.2f} arcsec"]
    if "floor_arcsec" in report:
        f = report["floor_arcsec"]
        lines.append(f"  fixed-IMU floor of the biases: roll {f['roll']:.2f}, pitch {f['pitch']:.2f}, "
                     f"heading {f['heading']:.2f} arcsec")
    return lines

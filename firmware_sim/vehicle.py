"""The vehicle that carries the gimbal: ``[vehicle]`` of the TOML and its motion over time.

``[vehicle] motion = "static"`` (the default) keeps the body at the ``[site]``. A
``"profile"`` moves it as a moored or sailing ship moves (docs/firmware-physics.md,
"Vehicle motion"): it starts at the ``[site]``'s position with the site's heading as its
course, sails at ``speed_mps`` along legs of straight runs and turns (``turn_rate_dps``,
``acceleration_mps2``, ``duration_s``; repeated when ``repeat_legs``), while the hull
oscillates about the course and the site's pitch and roll by sinusoidal ``roll``,
``pitch``, ``yaw`` (amplitude, period, phase) and ``heave`` (vertical displacement):

    course(t)  = heading_site + integral of the legs' turn rates     (velocity direction)
    speed(t)   = speed_mps + integral of the legs' accelerations
    v_n(t)     = (speed sin(course), speed cos(course), d(heave)/dt)  ENU, m/s
    heading(t) = course + yaw(t);  pitch(t) = pitch_site + pitch(t);  roll(t) = roll_site + roll(t)
    height(t)  = height_site + heave(t);  sinusoid(t) = A sin(2 pi t / T + phase)
    C_b_n(t)   = Rz(-heading) Rx(pitch) Ry(roll)                       (earth.dcm_body_to_nav_rad)

Latitude and longitude follow from the velocity on the WGS-84 ellipsoid,
``dL/dt = v_N / (R_N + h)``, ``dlambda/dt = v_E / ((R_E + h) cos L)`` (Groves eq. 2.111),
integrated by :class:`VehicleMotion` (Gauss-Legendre quadrature between checkpoints).
Everything the IMU model needs at a time t (attitude, body rate relative to the
navigation frame, velocity and its rate of change) is one numba function,
:func:`vehicle_kinematics`, shared by the IMU kernel (``imu.py``) and the truth output.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from .config_base import MAX_RATE_DPS, ConfigError
from .earth import normal_gravity_mps2, radii_of_curvature_m

DEG = math.pi / 180.0
MOTIONS = ("static", "profile")
#: Spacing of the position checkpoints of :class:`VehicleMotion`, s.
CHECKPOINT_S = 1.0
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(3)


@dataclass(frozen=True)
class Sinusoid:
    """``A sin(2 pi t / period + phase)``: amplitude (deg, or m for heave), period (s), phase (deg)."""

    amplitude: float = 0.0
    period_s: float = 1.0
    phase_deg: float = 0.0

    def peak_rate(self) -> float:
        """Largest |d/dt| of the sinusoid, amplitude units per s."""
        return 2.0 * math.pi * self.amplitude / self.period_s


@dataclass(frozen=True)
class Leg:
    """One leg: ``duration_s`` at a constant turn rate (deg/s, + = clockwise seen from above,
    0 = a straight run) and a constant acceleration along the course (m/s^2)."""

    duration_s: float
    turn_rate_dps: float = 0.0
    acceleration_mps2: float = 0.0


@dataclass(frozen=True)
class VehicleConfig:
    """``[vehicle]``: ``motion`` "static" or "profile", and the profile (see the module docstring)."""

    motion: str = "static"
    speed_mps: float = 0.0
    legs: tuple[Leg, ...] = ()
    repeat_legs: bool = True
    roll: Sinusoid = field(default_factory=Sinusoid)
    pitch: Sinusoid = field(default_factory=Sinusoid)
    yaw: Sinusoid = field(default_factory=Sinusoid)
    heave: Sinusoid = field(default_factory=Sinusoid)

    @property
    def moving(self) -> bool:
        return self.motion == "profile"

    def __post_init__(self) -> None:
        _check_vehicle(self)


_SINUSOID_UNITS = {"roll": "amplitude_deg", "pitch": "amplitude_deg", "yaw": "amplitude_deg",
                   "heave": "amplitude_m"}
_LEG_KEYS = ("duration_s", "turn_rate_dps", "acceleration_mps2")
_TOP_KEYS = ("motion", "speed_mps", "legs", "repeat_legs") + tuple(_SINUSOID_UNITS)


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: must be a finite number")
    return float(value)


def _sinusoid(name: str, data: Any) -> Sinusoid:
    if not isinstance(data, dict):
        raise ConfigError(f"[vehicle] {name} must be a table (amplitude, period_s, phase_deg)")
    amp_key = _SINUSOID_UNITS[name]
    for key in data:
        if key not in (amp_key, "period_s", "phase_deg"):
            raise ConfigError(f"unknown key [vehicle.{name}] {key}")
    values = {k: _number(f"[vehicle.{name}] {k} = {data[k]!r}", data[k]) for k in data}
    return Sinusoid(values.get(amp_key, 0.0), values.get("period_s", 1.0), values.get("phase_deg", 0.0))


def vehicle_config_from_dict(data: Any) -> VehicleConfig:
    """Build the validated :class:`VehicleConfig` from the parsed ``[vehicle]`` table.

    Raises :class:`ConfigError` with one line naming the key.
    """
    if not isinstance(data, dict):
        raise ConfigError("[vehicle] must be a table")
    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigError(f"unknown key [vehicle] {key}")
    motion = data.get("motion", "static")
    if motion not in MOTIONS:
        raise ConfigError(f"[vehicle] motion = {motion!r}: must be \"static\" or \"profile\"")
    if motion == "static":
        given = [k for k in data if k != "motion"]
        if given:
            raise ConfigError(f"[vehicle] {given[0]}: given, but motion = \"static\" "
                              "(set motion = \"profile\")")
        return VehicleConfig()
    repeat = data.get("repeat_legs", True)
    if not isinstance(repeat, bool):
        raise ConfigError(f"[vehicle] repeat_legs = {repeat!r}: must be true or false")
    legs_data = data.get("legs", [])
    if not isinstance(legs_data, list):
        raise ConfigError("[vehicle] legs must be an array of tables ([[vehicle.legs]])")
    legs = []
    for i, leg in enumerate(legs_data):
        if not isinstance(leg, dict):
            raise ConfigError(f"[vehicle] legs[{i}] must be a table")
        for key in leg:
            if key not in _LEG_KEYS:
                raise ConfigError(f"unknown key [vehicle.legs] {key} (leg {i})")
        if "duration_s" not in leg:
            raise ConfigError(f"[vehicle.legs] leg {i}: duration_s missing")
        legs.append(Leg(**{k: _number(f"[vehicle.legs] leg {i} {k} = {v!r}", v) for k, v in leg.items()}))
    sinusoids = {name: _sinusoid(name, data[name]) for name in _SINUSOID_UNITS if name in data}
    return VehicleConfig(motion="profile",
                         speed_mps=_number(f"[vehicle] speed_mps = {data.get('speed_mps')!r}",
                                           data.get("speed_mps", 0.0)),
                         legs=tuple(legs), repeat_legs=repeat, **sinusoids)


def load_vehicle_config(path) -> VehicleConfig:
    """The ``[vehicle]`` table of the TOML at ``path`` (``--vehicle FILE``; other tables ignored,
    a file without one is the static vehicle). Raises ConfigError, one line."""
    where = os.fspath(path)
    try:
        with open(where, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    try:
        return vehicle_config_from_dict(data.get("vehicle", {}))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _check_vehicle(v: VehicleConfig) -> None:
    """The checks of a profile (one line naming the key); a static vehicle has none."""
    if v.motion not in MOTIONS:
        raise ConfigError(f"[vehicle] motion = {v.motion!r}: must be \"static\" or \"profile\"")
    if not (math.isfinite(v.speed_mps) and v.speed_mps >= 0.0):
        raise ConfigError(f"[vehicle] speed_mps = {v.speed_mps!r}: must be >= 0")
    for name in _SINUSOID_UNITS:
        s = getattr(v, name)
        where = f"[vehicle.{name}]"
        if not (math.isfinite(s.period_s) and s.period_s > 0):
            raise ConfigError(f"{where} period_s = {s.period_s!r}: must be > 0")
        if not (math.isfinite(s.amplitude) and s.amplitude >= 0):
            raise ConfigError(f"{where} {_SINUSOID_UNITS[name]} = {s.amplitude!r}: must be >= 0")
        if name in ("roll", "pitch") and s.amplitude >= 45.0:
            raise ConfigError(f"{where} amplitude_deg = {s.amplitude!r}: must be < 45")
        if name != "heave" and s.peak_rate() > MAX_RATE_DPS:
            raise ConfigError(f"{where}: peak rate {s.peak_rate():.1f} deg/s (2 pi amplitude / period) "
                              f"over the gimbal's limit of {MAX_RATE_DPS:g} deg/s")
    speed = v.speed_mps
    for i, leg in enumerate(v.legs):
        where = f"[vehicle.legs] leg {i}"
        if not (leg.duration_s > 0 and math.isfinite(leg.duration_s)):
            raise ConfigError(f"{where} duration_s = {leg.duration_s!r}: must be > 0")
        if abs(leg.turn_rate_dps) + v.yaw.peak_rate() > MAX_RATE_DPS:
            raise ConfigError(f"{where} turn_rate_dps = {leg.turn_rate_dps!r}: with the yaw "
                              f"oscillation, over the gimbal's limit of {MAX_RATE_DPS:g} deg/s")
        speed += leg.acceleration_mps2 * leg.duration_s
        if speed < -1e-9:
            raise ConfigError(f"{where} acceleration_mps2 = {leg.acceleration_mps2!r}: the speed "
                              f"would become negative ({speed:.3f} m/s)")
    if v.repeat_legs and v.legs and abs(speed - v.speed_mps) > 1e-9:
        raise ConfigError(f"[vehicle] repeat_legs: the legs change the speed by {speed - v.speed_mps:g} m/s "
                          "per cycle; repeated legs must return to speed_mps")


class VehicleMotion:
    """The profile of a :class:`VehicleConfig` at the site, evaluated at any time >= 0.

    Parameters
    ----------
    vehicle : VehicleConfig
    site : firmware_sim.config.SiteConfig
        Start position, the initial course (heading) and the mean pitch and roll.
    """

    def __init__(self, vehicle: VehicleConfig, site):
        self.vehicle = vehicle
        self.moving = vehicle.moving
        self.lat0_rad = site.latitude_deg * DEG
        self.lon0_rad = site.longitude_deg * DEG
        self.height0_m = site.height_m
        # sinusoids: rows roll, pitch, yaw, heave; columns amplitude (rad or m), omega (rad/s), phase (rad)
        rows = []
        for name in ("roll", "pitch", "yaw", "heave"):
            s = getattr(vehicle, name)
            amp = s.amplitude if name == "heave" else s.amplitude * DEG
            rows.append((amp, 2.0 * math.pi / s.period_s, s.phase_deg * DEG))
        self.sinusoids = np.array(rows)
        self.mean_attitude_rad = np.array([site.heading_deg, site.pitch_deg, site.roll_deg]) * DEG
        # legs as arrays: start time, course and speed at the start, turn rate, acceleration
        self._cycle = [(leg.duration_s, leg.turn_rate_dps * DEG, leg.acceleration_mps2) for leg in vehicle.legs]
        self._legs = {"t0": [0.0], "course0": [self.mean_attitude_rad[0]], "speed0": [vehicle.speed_mps],
                      "rate": [0.0], "accel": [0.0]}
        self._next_leg = 0
        self._legs_end_s = 0.0 if self._cycle else math.inf
        self._arrays: tuple[np.ndarray, ...] | None = None
        self._checkpoints = [(self.lat0_rad, self.lon0_rad)]   # at k * CHECKPOINT_S

    # --- legs ------------------------------------------------------------------------
    def _cover_legs(self, t_s: float) -> None:
        """Extend the leg table beyond ``t_s`` (the legs repeat, or the last run continues)."""
        legs = self._legs
        while self._legs_end_s <= t_s:
            if self._next_leg >= len(self._cycle) and not self.vehicle.repeat_legs:
                # after the last leg: straight on at the final speed
                self._append_leg(self._legs_end_s, 0.0, 0.0)
                self._legs_end_s = math.inf
                break
            duration, rate, accel = self._cycle[self._next_leg % len(self._cycle)]
            if self._legs_end_s == 0.0:
                legs["rate"][0], legs["accel"][0] = rate, accel   # the first leg starts at t = 0
            else:
                self._append_leg(self._legs_end_s, rate, accel)
            self._legs_end_s += duration
            self._next_leg += 1
        self._arrays = None

    def _append_leg(self, t0: float, rate: float, accel: float) -> None:
        legs = self._legs
        dt = t0 - legs["t0"][-1]
        legs["course0"].append(legs["course0"][-1] + legs["rate"][-1] * dt)
        legs["speed0"].append(legs["speed0"][-1] + legs["accel"][-1] * dt)
        legs["t0"].append(t0)
        legs["rate"].append(rate)
        legs["accel"].append(accel)

    def leg_arrays(self, t_end_s: float) -> tuple[np.ndarray, ...]:
        """(t0, course0, speed0, turn rate, acceleration) of the legs, covering [0, t_end_s]."""
        self._cover_legs(t_end_s)
        if self._arrays is None:
            self._arrays = tuple(np.array(self._legs[k], dtype=np.float64)
                                 for k in ("t0", "course0", "speed0", "rate", "accel"))
        return self._arrays

    def breakpoints(self, t0_s: float, t1_s: float) -> np.ndarray:
        """Leg starts inside (t0, t1): the integrand's kinks, sub-interval edges of the quadrature."""
        t_legs = self.leg_arrays(t1_s)[0]
        return t_legs[(t_legs > t0_s) & (t_legs < t1_s)]

    # --- position --------------------------------------------------------------------
    def position_rad(self, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latitude and longitude (rad) at ``time_s`` (any order, >= 0)."""
        t = np.atleast_1d(np.asarray(time_s, dtype=np.float64))
        if not self.moving:
            return np.full(t.shape, self.lat0_rad), np.full(t.shape, self.lon0_rad)
        if t.size and t.min() < 0:
            raise ValueError(f"vehicle: time {t.min()!r} s before the start of the profile")
        t_max = float(t.max()) if t.size else 0.0
        legs = self.leg_arrays(t_max + CHECKPOINT_S)
        while (len(self._checkpoints) - 1) * CHECKPOINT_S < t_max:
            k = len(self._checkpoints) - 1
            lat, lon = self._checkpoints[-1]
            self._checkpoints.append(tuple(_integrate_position(
                lat, lon, k * CHECKPOINT_S, (k + 1) * CHECKPOINT_S, self.height0_m, self.sinusoids, *legs)))
        cp = np.array(self._checkpoints)
        k = np.minimum((t / CHECKPOINT_S).astype(np.int64), len(cp) - 1)
        lat = np.empty(t.shape)
        lon = np.empty(t.shape)
        _positions_from_checkpoints(t, k, cp, CHECKPOINT_S, self.height0_m, self.sinusoids, *legs, lat, lon)
        return lat, lon

    # --- truth -----------------------------------------------------------------------
    def truth(self, time_s: np.ndarray) -> dict[str, np.ndarray]:
        """The ``--truth`` npz of the host (``nav.strapdown.TRUTH_KEYS``) at ``time_s``."""
        t = np.asarray(time_s, dtype=np.float64)
        lat, lon = self.position_rad(t)
        n = len(t)
        hpr = np.empty((n, 3))
        vel = np.empty((n, 3))
        height = np.empty(n)
        legs = self.leg_arrays(float(t.max()) if n else 0.0)
        work = np.empty((5, 3))
        for i in range(n):
            if self.moving:
                j = int(np.searchsorted(legs[0], t[i], side="right")) - 1
                height[i] = vehicle_kinematics(t[i], j, self.height0_m, self.mean_attitude_rad,
                                               self.sinusoids, *legs, work)
                hpr[i], vel[i] = work[0], work[2]
            else:
                height[i] = self.height0_m
                hpr[i], vel[i] = self.mean_attitude_rad, 0.0
        return {"time_s": t.copy(), "latitude_deg": np.degrees(lat), "longitude_deg": np.degrees(lon),
                "height_m": height, "velocity_enu_mps": vel, "heading_deg": np.degrees(hpr[:, 0]),
                "pitch_deg": np.degrees(hpr[:, 1]), "roll_deg": np.degrees(hpr[:, 2])}


@numba.njit(cache=True, inline="always")
def vehicle_kinematics(t, j, height0, mean_hpr, sinus, leg_t0, leg_course0, leg_speed0, leg_rate,
                       leg_accel, out):
    """The vehicle at time t on leg j, into ``out`` (5, 3); returns the height, m.

    out[0] = (heading, pitch, roll), rad; out[1] = their rates, rad/s;
    out[2] = v_n ENU, m/s; out[3] = dv_n/dt (ENU components), m/s^2;
    out[4] = omega_nb_b, the body's rate relative to n in body axes, rad/s:
    with C_b_n = Rz(-h) Rx(p) Ry(r), omega_nb_b = Ry(r)^T Rx(p)^T (0, 0, -h') + Ry(r)^T (p', 0, 0) + (0, r', 0).
    """
    dt = t - leg_t0[j]
    course = leg_course0[j] + leg_rate[j] * dt
    course_rate = leg_rate[j]
    speed = leg_speed0[j] + leg_accel[j] * dt
    accel = leg_accel[j]
    # sinusoids: value, rate, second derivative
    vals = np.empty(4)
    rates = np.empty(4)
    accs = np.empty(4)
    for i in range(4):
        w = sinus[i, 1]
        arg = w * t + sinus[i, 2]
        a = sinus[i, 0]
        vals[i] = a * np.sin(arg)
        rates[i] = a * w * np.cos(arg)
        accs[i] = -a * w * w * np.sin(arg)
    h = course + vals[2]
    p = mean_hpr[1] + vals[1]
    r = mean_hpr[2] + vals[0]
    hd, pd, rd = course_rate + rates[2], rates[1], rates[0]
    out[0, 0], out[0, 1], out[0, 2] = h, p, r
    out[1, 0], out[1, 1], out[1, 2] = hd, pd, rd
    sc, cc = np.sin(course), np.cos(course)
    out[2, 0] = speed * sc
    out[2, 1] = speed * cc
    out[2, 2] = rates[3]
    out[3, 0] = accel * sc + speed * course_rate * cc
    out[3, 1] = accel * cc - speed * course_rate * sc
    out[3, 2] = accs[3]
    # omega_nb_b: u = Rx(p)^T (0, 0, -hd) + (pd, 0, 0) = (pd, -sin p (-hd)... ) then Ry(r)^T u + (0, rd, 0)
    cp, sp, cr, sr = np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    ux = pd
    uy = sp * (-hd)          # Rx(p)^T (0, 0, z) = (0, sin p z, cos p z)
    uz = cp * (-hd)
    out[4, 0] = cr * ux - sr * uz   # Ry(r)^T (x, y, z) = (cos r x - sin r z, y, sin r x + cos r z)
    out[4, 1] = uy + rd
    out[4, 2] = sr * ux + cr * uz
    return height0 + vals[3]


#: The firmware earth's formulas compiled for the kernels (the same code, no copy).
_radii = numba.njit(cache=True)(radii_of_curvature_m)
normal_gravity_nb = numba.njit(cache=True)(normal_gravity_mps2)


@numba.njit(cache=True)
def _step_position(lat, lon, t0, t1, height0, sinus, leg_t0, leg_course0, leg_speed0, leg_rate, leg_accel):
    """(lat, lon) at t1 from (lat, lon) at t0 on one leg (no leg start inside (t0, t1)).

    3-point Gauss-Legendre of v_N / (R_N + h) and v_E / ((R_E + h) cos L), with L at the
    interval's middle from a first pass (error second order in the latitude change).
    """
    out = np.empty((5, 3))
    mean_hpr = np.zeros(3)
    j = np.searchsorted(leg_t0, 0.5 * (t0 + t1), side="right") - 1
    half, mid = 0.5 * (t1 - t0), 0.5 * (t1 + t0)
    lat_mid = lat
    d_lat = 0.0
    d_lon = 0.0
    for _ in range(2):
        d_lat = 0.0
        d_lon = 0.0
        for g in range(3):
            h = vehicle_kinematics(mid + half * _GL_NODES[g], j, height0, mean_hpr, sinus, leg_t0,
                                   leg_course0, leg_speed0, leg_rate, leg_accel, out)
            r_n, r_e = _radii(lat_mid, h)
            w = half * _GL_WEIGHTS[g]
            d_lat += w * out[2, 1] / r_n
            d_lon += w * out[2, 0] / (r_e * np.cos(lat_mid))
        lat_mid = lat + 0.5 * d_lat
    return lat + d_lat, lon + d_lon


@numba.njit(cache=True)
def _integrate_position(lat, lon, t0, t1, height0, sinus, leg_t0, leg_course0, leg_speed0, leg_rate,
                        leg_accel):
    """(lat, lon) at t1 from t0, split at the leg starts inside (t0, t1)."""
    lo = t0
    while lo < t1:
        j = np.searchsorted(leg_t0, lo, side="right")
        hi = leg_t0[j] if (j < len(leg_t0) and leg_t0[j] < t1) else t1
        lat, lon = _step_position(lat, lon, lo, hi, height0, sinus, leg_t0, leg_course0, leg_speed0,
                                  leg_rate, leg_accel)
        lo = hi
    return np.array([lat, lon])


@numba.njit(cache=True)
def _positions_from_checkpoints(t, k, cp, spacing, height0, sinus, leg_t0, leg_course0, leg_speed0,
                                leg_rate, leg_accel, lat_out, lon_out):
    for i in range(len(t)):
        p = _integrate_position(cp[k[i], 0], cp[k[i], 1], k[i] * spacing, t[i], height0, sinus, leg_t0,
                                leg_course0, leg_speed0, leg_rate, leg_accel)
        lat_out[i] = p[0]
        lon_out[i] = p[1]


class TruthRecorder:
    """The true trajectory at whole multiples of ``interval_s`` (and t = 0), as the host's ``--truth``.

    The node hands it every IMU block's sample counters; a sample whose time
    ``(k + 1) / rate`` is a multiple of the interval adds a row. :meth:`write` saves the
    npz of ``host_tools.nav.strapdown.TRUTH_KEYS`` (through a temporary name).

    Parameters
    ----------
    motion : VehicleMotion
    rate_hz : int
        IMU output rate; ``interval_s * rate_hz`` must be a whole number of samples.
    interval_s : float
        Row spacing, s. The host's navigation outputs at whole multiples of its
        ``--interval``, so any multiple of this interval hits a row exactly.
    """

    def __init__(self, motion: VehicleMotion, rate_hz: int, interval_s: float = 1.0):
        every = interval_s * rate_hz
        if not (interval_s > 0 and math.isfinite(every) and abs(every - round(every)) < 1e-9 and round(every) >= 1):
            raise ConfigError(f"truth interval {interval_s!r} s: must be a whole number of IMU samples "
                              f"(1 / {rate_hz} s)")
        self.motion = motion
        self.rate_hz = rate_hz
        self.every = int(round(every))
        self._times: list[np.ndarray] = [np.zeros(1)]

    def record(self, sample_counter: np.ndarray) -> None:
        """Keep the times of the samples whose end is a multiple of the interval."""
        k = np.asarray(sample_counter)
        keep = (k + 1) % self.every == 0
        if keep.any():
            self._times.append((k[keep] + 1.0) / self.rate_hz)

    def arrays(self) -> dict[str, np.ndarray]:
        """The truth rows recorded so far (``host_tools.nav.strapdown.TRUTH_KEYS``)."""
        return self.motion.truth(np.concatenate(self._times))

    def write(self, path) -> None:
        """Save :meth:`arrays` as an npz at ``path`` (temporary name, then renamed)."""
        path = os.fspath(path)
        tmp = path + ".tmp.npz"
        np.savez(tmp, **self.arrays())
        os.replace(tmp, path)

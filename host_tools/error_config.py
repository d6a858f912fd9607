"""The host's reader of ``--errors FILE``: the emulator's TOML (``docs/config.md``).

Only the ``[site]``, ``[gimbal]`` and ``[errors.gyro]`` / ``[errors.accel]`` tables
are used; ``[imu]``, ``[watchdog]`` and ``[vehicle]`` are accepted and ignored (the
navigation takes a moving vehicle from ``--truth``). An unknown table or
key, a wrong type or length, or a non-finite value is a :class:`UsageError` with one
line naming the key, so a typo never silently leaves an error term at zero.

Values are converted to SI on reading: the error model of ``rins-model.md`` section 4,
``w_meas = (I + S + M) w_ip^p + b + n``, with ``M[i][j] = m_ij``.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field

import numpy as np

from host_tools.earth import G0_MPS2
from host_tools.exceptions import UsageError

_DPH = math.radians(1.0) / 3600.0          # deg/h -> rad/s
_ARCSEC = math.radians(1.0) / 3600.0       # arcsec -> rad
_UG = 1e-6 * G0_MPS2                       # micro-g -> m/s^2
# Misalignment order in the file: m_xy, m_xz, m_yx, m_yz, m_zx, m_zy -> M[i][j].
_MISALIGNMENT_INDEX = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))

# table -> key -> number of values (0 = scalar); these are the keys docs/config.md defines.
_SCHEMA: dict[str, dict[str, int]] = {
    "site": {"latitude_deg": 0, "longitude_deg": 0, "height_m": 0, "heading_deg": 0,
             "pitch_deg": 0, "roll_deg": 0},
    "gimbal": {"rate_dps": 0, "dwell_s": 0, "accel_dps2": 0, "outer_travel_limit_deg": 0,
               "inner_travel_limit_deg": 0},
    "errors.gyro": {"bias_dph": 3, "scale_factor_ppm": 3, "misalignment_arcsec": 6,
                    "arw_dpsh": 3, "bias_instability_dph": 3, "bias_instability_tau_s": 0},
    "errors.accel": {"bias_ug": 3, "scale_factor_ppm": 3, "misalignment_arcsec": 6,
                     "vrw_ug_rthz": 3, "bias_instability_ug": 3, "bias_instability_tau_s": 0},
}
_IGNORED_TABLES = ("imu", "watchdog", "vehicle")
#: Gimbal rates the device takes, deg/s ([gimbal] rate_dps, SET_RATE; docs/firmware.md).
GIMBAL_RATE_RANGE_DPS = (1.0, 100.0)
#: Dwells the device takes, s (SET_DWELL: up to 24 h).
DWELL_RANGE_S = (0.0, 86_400.0)
_INFINITE_OK = ("outer_travel_limit_deg", "inner_travel_limit_deg")


@dataclass(frozen=True)
class Site:
    """``[site]``: position (rad, m) and the vehicle's attitude (deg), defaults of docs/config.md."""

    latitude_rad: float = math.radians(37.0)
    longitude_rad: float = math.radians(127.0)
    height_m: float = 0.0
    heading_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0


@dataclass(frozen=True)
class InstrumentErrors:
    """Constant errors of one triad in SI: bias (rad/s or m/s^2), S + M as one matrix.

    ``noise_density``: angle (rad/sqrt(s)) or velocity (m/s/sqrt(s)) random walk;
    ``instability``/``instability_tau_s``: first-order Gauss-Markov bias. The
    deterministic error models (simplified, linear) propagate the constant terms only.
    """

    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scale_misalignment: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    noise_density: np.ndarray = field(default_factory=lambda: np.zeros(3))
    instability: np.ndarray = field(default_factory=lambda: np.zeros(3))
    instability_tau_s: float = 3600.0

    def error(self, true_p: np.ndarray) -> np.ndarray:
        """Constant-error part (S + M) x + b for true values ``x`` (..., 3) in the platform frame."""
        return true_p @ self.scale_misalignment.T + self.bias


@dataclass(frozen=True)
class ErrorConfig:
    """What navigation needs from the TOML: the site, the gimbal rate/dwell, the sensor errors."""

    site: Site = field(default_factory=Site)
    gimbal_rate_dps: float = 10.0
    dwell_s: float = 10.0
    gyro: InstrumentErrors = field(default_factory=InstrumentErrors)
    accel: InstrumentErrors = field(default_factory=InstrumentErrors)


def _values(where: str, value, length: int) -> np.ndarray:
    items = value if length else [value]
    if length and (not isinstance(value, list) or len(value) != length):
        raise UsageError(f"{where}: must be a list of {length} numbers")
    out = []
    for x in items:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise UsageError(f"{where}: must be {'numbers' if length else 'a number'}")
        out.append(float(x))
    return np.array(out)


def _read_tables(data: dict, path: str) -> dict[str, dict[str, np.ndarray]]:
    tables: dict[str, dict[str, np.ndarray]] = {name: {} for name in _SCHEMA}
    flat: list[tuple[str, object]] = []
    for name, value in data.items():
        if name == "errors" and isinstance(value, dict):
            flat.extend((f"errors.{sub}", sub_value) for sub, sub_value in value.items())
        else:
            flat.append((name, value))
    for name, value in flat:
        if name in _IGNORED_TABLES:
            continue
        if name not in _SCHEMA:
            raise UsageError(f"{path}: unknown table [{name}]" if isinstance(value, dict)
                             else f"{path}: unknown key {name} (outside any table)")
        if not isinstance(value, dict):
            raise UsageError(f"{path}: [{name}] must be a table")
        for key, raw in value.items():
            if key not in _SCHEMA[name]:
                raise UsageError(f"{path}: unknown key [{name}] {key}")
            where = f"{path}: [{name}] {key} = {raw!r}"
            arr = _values(where, raw, _SCHEMA[name][key])
            if not np.all(np.isfinite(arr)) and not (key in _INFINITE_OK and np.all(arr > 0)):
                raise UsageError(f"{where}: must be finite")
            tables[name][key] = arr
    return tables


def _instrument(table: dict[str, np.ndarray], bias_key: str, bias_unit: float,
                noise_key: str, noise_unit: float, instab_key: str) -> InstrumentErrors:
    def get(key: str, n: int) -> np.ndarray:
        return table.get(key, np.zeros(n))

    sm = np.diag(get("scale_factor_ppm", 3) * 1e-6)
    for value, (i, j) in zip(get("misalignment_arcsec", 6), _MISALIGNMENT_INDEX):
        sm[i, j] = value * _ARCSEC
    tau = table.get("bias_instability_tau_s", np.array([3600.0]))[0]
    return InstrumentErrors(bias=get(bias_key, 3) * bias_unit, scale_misalignment=sm,
                            noise_density=get(noise_key, 3) * noise_unit,
                            instability=get(instab_key, 3) * bias_unit,
                            instability_tau_s=float(tau))


def _dwell_s(value: float, path: str) -> float:
    if not DWELL_RANGE_S[0] <= value <= DWELL_RANGE_S[1]:
        raise UsageError(f"{path}: [gimbal] dwell_s = {value:g}: must be >= {DWELL_RANGE_S[0]:g} "
                         f"and <= {DWELL_RANGE_S[1]:g}")
    return float(value)


def error_config_from_dict(data: dict, path: str = "<config>") -> ErrorConfig:
    """Build an :class:`ErrorConfig` from parsed TOML; raises UsageError naming the key."""
    t = _read_tables(data, path)
    site = t["site"]
    lat_deg = site.get("latitude_deg", np.array([37.0]))[0]
    if not -90.0 < lat_deg < 90.0:
        raise UsageError(f"{path}: [site] latitude_deg = {lat_deg:g}: must be > -90 and < 90")
    rate = t["gimbal"].get("rate_dps", np.array([10.0]))[0]
    if not GIMBAL_RATE_RANGE_DPS[0] <= rate <= GIMBAL_RATE_RANGE_DPS[1]:
        raise UsageError(f"{path}: [gimbal] rate_dps = {rate:g}: must be >= {GIMBAL_RATE_RANGE_DPS[0]:g} "
                         f"and <= {GIMBAL_RATE_RANGE_DPS[1]:g}")
    return ErrorConfig(
        site=Site(latitude_rad=math.radians(lat_deg),
                  longitude_rad=math.radians(site.get("longitude_deg", np.array([127.0]))[0]),
                  height_m=site.get("height_m", np.array([0.0]))[0],
                  heading_deg=site.get("heading_deg", np.array([0.0]))[0],
                  pitch_deg=site.get("pitch_deg", np.array([0.0]))[0],
                  roll_deg=site.get("roll_deg", np.array([0.0]))[0]),
        gimbal_rate_dps=float(rate),
        dwell_s=_dwell_s(t["gimbal"].get("dwell_s", np.array([10.0]))[0], path),
        gyro=_instrument(t["errors.gyro"], "bias_dph", _DPH, "arw_dpsh", math.radians(1.0) / 60.0,
                         "bias_instability_dph"),
        accel=_instrument(t["errors.accel"], "bias_ug", _UG, "vrw_ug_rthz", _UG,
                          "bias_instability_ug"),
    )


def load_error_config(path: str | os.PathLike | None) -> ErrorConfig:
    """Read ``--errors FILE``; ``None`` gives the defaults (no errors, docs/config.md site)."""
    if path is None:
        return ErrorConfig()
    where = os.fspath(path)
    try:
        with open(where, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise UsageError(f"{where}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{where}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise UsageError(f"{where}: not a UTF-8 text file (TOML is UTF-8): byte {exc.start}") from None
    return error_config_from_dict(data, where)

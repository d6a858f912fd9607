"""The emulator's configuration: the TOML file of ``docs/config.md`` as frozen dataclasses.

Every dataclass validates itself in ``__post_init__``, so a value built in code or
changed with :func:`dataclasses.replace` is checked exactly like one read from a file::

    cfg = load_config("config/navgrade.toml")
    cfg = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, format="fd"))

A bad value raises :class:`ConfigError` with one line naming the key and why, e.g.
``config.toml: unknown key [gimbal] rat_dps`` or
``config.toml: [gimbal] rate_dps = 200.0: must be > 0 and <= 100``.
Units are those of ``docs/config.md`` (deg, deg/s, deg/h, ppm, arcsec, ug, s, m);
conversion to SI happens where the values are used (``sensor_errors.py``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

import numpy as np

from .config_base import MAX_RATE_DPS, MIN_RATE_DPS, ConfigError
from .vehicle import VehicleConfig, vehicle_config_from_dict

IMU_FORMATS = ("classic", "fd")


# --- value checks: each returns None when fine, else the reason ---------------------------

def _finite(x: float) -> str | None:
    return None if math.isfinite(x) else "must be finite"


def _non_negative(x: float) -> str | None:
    return _finite(x) or (None if x >= 0 else "must be >= 0")


def _positive(x: float) -> str | None:
    return _finite(x) or (None if x > 0 else "must be > 0")


def _positive_or_inf(x: float) -> str | None:
    return None if (x > 0 and not math.isnan(x)) else "must be > 0 (or inf)"


def _range(lo: float, hi: float, lo_open: bool = False) -> Callable[[float], str | None]:
    def check(x: float) -> str | None:
        ok = (lo < x if lo_open else lo <= x) and x <= hi
        if math.isfinite(x) and ok:
            return None
        return f"must be {'>' if lo_open else '>='} {lo:g} and <= {hi:g}"
    return check


def _spec(default: Any, kind: str, check: Callable[[Any], str | None] | None = None,
          length: int = 0) -> Any:
    """A dataclass field with its TOML type ("int", "float", "str", "floats") and check."""
    return field(default=default, metadata={"kind": kind, "check": check, "length": length})


def _zeros(n: int, check: Callable[[float], str | None] = _finite) -> Any:
    return _spec((0.0,) * n, "floats", check, n)


def _coerce(table: str, name: str, value: Any, meta: dict) -> Any:
    """Check the TOML type of one value and convert it (int -> float, list -> tuple)."""
    kind, length = meta["kind"], meta["length"]
    where = f"[{table}] {name} = {value!r}"

    def number(x: Any, what: str) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ConfigError(f"{where}: {what} must be a number")
        return float(x)

    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if not (isinstance(value, float) and value.is_integer()):
                raise ConfigError(f"{where}: must be an integer")
        value = int(value)
    elif kind == "float":
        value = number(value, "value")
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be a string")
    elif kind == "floats":
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise ConfigError(f"{where}: must be a list of {length} numbers")
        value = tuple(number(x, "every element") for x in value)
    check = meta["check"]
    for element in (value if kind == "floats" else (value,)):
        reason = check(element) if check else None
        if reason:
            raise ConfigError(f"{where}: {reason}" if kind != "floats"
                              else f"{where}: every element {reason}")
    return value


class _Table:
    """Mixin: validate and normalise every field of a config table on construction."""

    TABLE: ClassVar[str]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if "kind" in f.metadata:
                value = _coerce(self.TABLE, f.name, getattr(self, f.name), f.metadata)
                object.__setattr__(self, f.name, value)
        self._check_table()

    def _check_table(self) -> None:
        """Checks across fields (none by default)."""


@dataclass(frozen=True)
class ImuConfig(_Table):
    """``[imu]``: output rate (Hz), CAN format and lever arm (platform frame, m)."""

    TABLE: ClassVar[str] = "imu"
    rate_hz: int = _spec(200, "int", _range(100, 1000))
    format: str = _spec("classic", "str",
                        lambda s: None if s in IMU_FORMATS else 'must be "classic" or "fd"')
    lever_arm_m: tuple[float, float, float] = _zeros(3)


@dataclass(frozen=True)
class GimbalConfig(_Table):
    """``[gimbal]``: rate (deg/s), dwell (s), acceleration (deg/s^2; 0 = instant), travel limits (deg)."""

    TABLE: ClassVar[str] = "gimbal"
    rate_dps: float = _spec(10.0, "float", _range(MIN_RATE_DPS, MAX_RATE_DPS))
    dwell_s: float = _spec(10.0, "float", _non_negative)
    accel_dps2: float = _spec(0.0, "float", _non_negative)
    outer_travel_limit_deg: float = _spec(math.inf, "float", _positive_or_inf)
    inner_travel_limit_deg: float = _spec(math.inf, "float", _positive_or_inf)


@dataclass(frozen=True)
class SiteConfig(_Table):
    """``[site]``: geodetic position (deg, m) and the vehicle's heading, pitch, roll (deg).

    Heading: body y (forward) axis from north, clockwise; see ``earth.dcm_body_to_nav_rad``.
    """

    TABLE: ClassVar[str] = "site"
    latitude_deg: float = _spec(37.0, "float", _range(-90, 90))
    longitude_deg: float = _spec(127.0, "float", _range(-180, 360))
    height_m: float = _spec(0.0, "float", _range(-1.0e4, 1.0e5))
    heading_deg: float = _spec(0.0, "float", _finite)
    pitch_deg: float = _spec(0.0, "float", _range(-90, 90))
    roll_deg: float = _spec(0.0, "float", _range(-180, 180))


@dataclass(frozen=True)
class WatchdogConfig(_Table):
    """``[watchdog]``: host heartbeat silence (s) that trips the watchdog."""

    TABLE: ClassVar[str] = "watchdog"
    heartbeat_timeout_s: float = _spec(1.0, "float", _positive)


@dataclass(frozen=True)
class GyroErrors(_Table):
    """``[errors.gyro]`` in deg/h, ppm, arcsec, deg/sqrt(h), s (rins-model.md section 4).

    ``misalignment_arcsec`` = (m_xy, m_xz, m_yx, m_yz, m_zx, m_zy).
    """

    TABLE: ClassVar[str] = "errors.gyro"
    bias_dph: tuple[float, float, float] = _zeros(3)
    scale_factor_ppm: tuple[float, float, float] = _zeros(3)
    misalignment_arcsec: tuple[float, ...] = _zeros(6)
    arw_dpsh: tuple[float, float, float] = _zeros(3, _non_negative)
    bias_instability_dph: tuple[float, float, float] = _zeros(3, _non_negative)
    bias_instability_tau_s: float = _spec(3600.0, "float", _positive)


@dataclass(frozen=True)
class AccelErrors(_Table):
    """``[errors.accel]`` in ug, ppm, arcsec, ug/sqrt(Hz), s (rins-model.md section 4)."""

    TABLE: ClassVar[str] = "errors.accel"
    bias_ug: tuple[float, float, float] = _zeros(3)
    scale_factor_ppm: tuple[float, float, float] = _zeros(3)
    misalignment_arcsec: tuple[float, ...] = _zeros(6)
    vrw_ug_rthz: tuple[float, float, float] = _zeros(3, _non_negative)
    bias_instability_ug: tuple[float, float, float] = _zeros(3, _non_negative)
    bias_instability_tau_s: float = _spec(3600.0, "float", _positive)


@dataclass(frozen=True)
class SensorErrors:
    """``[errors]``: the gyro and accelerometer error tables."""

    gyro: GyroErrors = field(default_factory=GyroErrors)
    accel: AccelErrors = field(default_factory=AccelErrors)


@dataclass(frozen=True)
class FirmwareConfig:
    """The whole configuration; every table is optional in the file."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    gimbal: GimbalConfig = field(default_factory=GimbalConfig)
    site: SiteConfig = field(default_factory=SiteConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    errors: SensorErrors = field(default_factory=SensorErrors)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)


_TOP_TABLES: dict[str, type] = {"imu": ImuConfig, "gimbal": GimbalConfig, "site": SiteConfig,
                                "watchdog": WatchdogConfig}
_ERROR_TABLES: dict[str, type] = {"gyro": GyroErrors, "accel": AccelErrors}


def _build_table(cls: type, table: str, data: Any) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"[{table}] must be a table")
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ConfigError(f"unknown key [{table}] {key}")
    return cls(**data)


def config_from_dict(data: dict[str, Any]) -> FirmwareConfig:
    """Build a validated :class:`FirmwareConfig` from parsed TOML (a dict of tables)."""
    tables: dict[str, Any] = {}
    for name, value in data.items():
        if name == "errors":
            if not isinstance(value, dict):
                raise ConfigError("[errors] must be a table")
            errors = {}
            for sub, sub_value in value.items():
                if sub not in _ERROR_TABLES:
                    raise ConfigError(f"unknown table [errors.{sub}]" if isinstance(sub_value, dict)
                                      else f"unknown key [errors] {sub}")
                errors[sub] = _build_table(_ERROR_TABLES[sub], f"errors.{sub}", sub_value)
            tables["errors"] = SensorErrors(**errors)
        elif name == "vehicle":
            tables["vehicle"] = vehicle_config_from_dict(value)
        elif name in _TOP_TABLES:
            tables[name] = _build_table(_TOP_TABLES[name], name, value)
        elif isinstance(value, dict):
            raise ConfigError(f"unknown table [{name}]")
        else:
            raise ConfigError(f"unknown key {name} (outside any table)")
    return FirmwareConfig(**tables)


def load_config(path: str | os.PathLike | None) -> FirmwareConfig:
    """Read and validate the TOML file at ``path``; ``None`` gives the defaults.

    Raises :class:`ConfigError` (one line, prefixed with the path) on an unreadable file,
    invalid TOML, an unknown table or key, or a bad value.
    """
    if path is None:
        return FirmwareConfig()
    where = os.fspath(path)
    data = _read_toml(where)
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _read_toml(where: str) -> dict[str, Any]:
    """The parsed TOML at ``where``; ConfigError (one line, prefixed with it) if unreadable."""
    try:
        with open(where, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: not a UTF-8 text file (TOML is UTF-8): byte {exc.start}") from None


# --- statistical error files: NAME_sigma, NAME_uniform (docs/config.md) --------------------

DISTRIBUTION_KINDS = {"sigma": "normal", "uniform": "uniform"}
"""Key suffix -> distribution: ``NAME_sigma`` (zero-mean normal), ``NAME_uniform = [low, high]``."""


@dataclass(frozen=True)
class ErrorDistribution:
    """One error key drawn at random: ``value = NAME + draw``, axis by axis, independently.

    ``kind`` "normal": ``params`` are the per-axis 1-sigma (unit of NAME); "uniform":
    ``params`` = (low, high), the same bounds on every axis.
    """

    table: str                  # "gyro" or "accel"
    key: str                    # e.g. "bias_dph"
    kind: str                   # "normal" or "uniform"
    params: tuple[float, ...]


@dataclass(frozen=True)
class StatisticalConfig:
    """A configuration whose errors are known only as distributions.

    ``nominal``: the file with every ``NAME`` as written (distribution keys left out);
    :meth:`draw` gives one realisation, a plain :class:`FirmwareConfig`.
    """

    nominal: FirmwareConfig
    distributions: tuple[ErrorDistribution, ...] = ()

    def draw(self, seed: int) -> FirmwareConfig:
        """One realisation from ``seed`` (a pure function of it).

        Each distributed key has its own stream, ``SeedSequence([seed, DRAW_STREAM,
        table, key])`` (table and key by their order in ``_ERROR_TABLES`` and the
        dataclass), so adding a distribution to one key never changes another key's
        draw, and the draws are independent of the noise stream that ``seed`` also drives
        (``ImuSimulator``: ``PCG64(seed)``).
        """
        if not self.distributions:
            return self.nominal
        tables = {name: getattr(self.nominal.errors, name) for name in _ERROR_TABLES}
        changes: dict[str, dict[str, tuple[float, ...]]] = {name: {} for name in _ERROR_TABLES}
        for d in self.distributions:
            table = tables[d.table]
            names = [f.name for f in dataclasses.fields(table)]
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
                [int(seed), _DRAW_STREAM, list(_ERROR_TABLES).index(d.table), names.index(d.key)])))
            nominal = np.array(getattr(table, d.key))
            if d.kind == "normal":
                drawn = nominal + np.array(d.params) * rng.standard_normal(len(nominal))
            else:
                drawn = nominal + rng.uniform(d.params[0], d.params[1], len(nominal))
            changes[d.table][d.key] = tuple(float(x) for x in drawn)
        errors = SensorErrors(**{name: dataclasses.replace(tables[name], **changes[name])
                                 for name in _ERROR_TABLES})
        return dataclasses.replace(self.nominal, errors=errors)


_DRAW_STREAM = 0x64726177   # "draw": keeps the realisation streams apart from PCG64(seed)


def _distribution(table: str, cls: type, key: str, value: Any) -> ErrorDistribution | None:
    """The distribution a key ``NAME_suffix`` of ``[errors.table]`` states, None for a plain key.

    Raises ConfigError for an unknown suffix, a key that takes no distribution, a negative
    or non-finite sigma, or bad uniform bounds.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if key in fields:
        return None
    base = max((name for name in fields if key.startswith(name + "_")), key=len, default=None)
    if base is None:
        raise ConfigError(f"unknown key [errors.{table}] {key}")
    suffix = key[len(base) + 1:]
    where = f"[errors.{table}] {key} = {value!r}"
    if suffix not in DISTRIBUTION_KINDS:
        raise ConfigError(f"[errors.{table}] {key}: unknown distribution {suffix!r} "
                          f"(use {base}_sigma or {base}_uniform)")
    meta = fields[base].metadata
    if meta.get("kind") != "floats":
        raise ConfigError(f"[errors.{table}] {key}: {base} takes no distribution")
    n = meta["length"]
    non_negative = meta["check"] is _non_negative
    if suffix == "sigma":
        if non_negative:
            raise ConfigError(f"[errors.{table}] {key}: {base} must stay >= 0; "
                              f"a normal draw could be negative (use {base}_uniform)")
        items = value if isinstance(value, list) else [value] * n
        if len(items) != n:
            raise ConfigError(f"{where}: must be a number or a list of {n} numbers")
        sigma = _coerce(table, key, list(items), {"kind": "floats", "length": n, "check": _non_negative})
        return ErrorDistribution(table, base, "normal", sigma)
    low, high = _coerce(table, key, value, {"kind": "floats", "length": 2, "check": _finite})
    if low > high:
        raise ConfigError(f"{where}: low must be <= high")
    if non_negative and low < 0:
        raise ConfigError(f"{where}: {base} must stay >= 0, so low must be >= 0")
    return ErrorDistribution(table, base, "uniform", (low, high))


def statistical_config_from_dict(data: dict[str, Any]) -> StatisticalConfig:
    """Like :func:`config_from_dict`, with ``NAME_sigma`` / ``NAME_uniform`` keys in ``[errors.*]``.

    Refuses two distributions for one key, and unknown suffixes, with one line.
    """
    plain = dict(data)
    found: list[ErrorDistribution] = []
    errors = data.get("errors")
    if isinstance(errors, dict):
        plain["errors"] = dict(errors)
        for sub, table in errors.items():
            if sub not in _ERROR_TABLES or not isinstance(table, dict):
                continue          # config_from_dict names the problem
            kept = {}
            for key, value in table.items():
                d = _distribution(sub, _ERROR_TABLES[sub], key, value)
                if d is None:
                    kept[key] = value
                elif any(o.table == d.table and o.key == d.key for o in found):
                    raise ConfigError(f"[errors.{sub}] {d.key}: more than one distribution "
                                      "(give _sigma or _uniform, not both)")
                else:
                    found.append(d)
            plain["errors"][sub] = kept
    return StatisticalConfig(config_from_dict(plain), tuple(found))


def load_statistical_config(path: str | os.PathLike | None) -> StatisticalConfig:
    """Read a TOML file that may state errors as distributions (see :func:`load_config`)."""
    if path is None:
        return StatisticalConfig(FirmwareConfig())
    where = os.fspath(path)
    try:
        return statistical_config_from_dict(_read_toml(where))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None

"""The options validate and design share: rate, dwell, site, term sizes (--errors) and --require."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host_tools.arguments import number
from host_tools.error_config import DWELL_RANGE_S, GIMBAL_RATE_RANGE_DPS, load_error_config
from host_tools.sequences.conditions import (
    NOMINAL_ACCEL_BIAS_UG,
    NOMINAL_BIAS_DPH,
    NOMINAL_MISALIGNMENT_ARCSEC,
    NOMINAL_SCALE_PPM,
    nominal_term_sizes,
    require_positive,
    term_values,
)
from host_tools.sequences.verdict import REQUIRE_HELP, Requirement, check_requirements, parse_requirement

NOMINAL_SIZES_TEXT = (f"nominal (gyro {NOMINAL_BIAS_DPH:g} deg/h, {NOMINAL_SCALE_PPM:g} ppm, "
                      f"{NOMINAL_MISALIGNMENT_ARCSEC:g} arcsec; accelerometer {NOMINAL_ACCEL_BIAS_UG:g} ug, "
                      f"{NOMINAL_SCALE_PPM:g} ppm, {NOMINAL_MISALIGNMENT_ARCSEC:g} arcsec)")


def add_arguments(parser, heading: bool = True) -> None:
    """--rate, --dwell, --latitude, [--heading], --errors, --require."""
    parser.add_argument("--rate", type=number(float, *GIMBAL_RATE_RANGE_DPS), default=None, metavar="DEG_S",
                        help="gimbal rate of every motion, deg/s (default: --errors file's, else 10)")
    parser.add_argument("--dwell", type=number(float, *DWELL_RANGE_S, low_open=True), default=None, metavar="S",
                        help="dwell after every motion, s (default: --errors file's, else 10)")
    if heading:
        parser.add_argument("--heading", type=number(float, -360, 360), default=None, metavar="DEG",
                            help="vehicle heading, deg clockwise from north (default: --errors file's, else 0)")
    parser.add_argument("--latitude", type=number(float, -90, 90, low_open=True, high_open=True), default=None,
                        metavar="DEG",
                        help="latitude for g (and the full model), deg (default: --errors file's, else 37)")
    parser.add_argument("--errors", default=None, metavar="FILE",
                        help="the emulator's TOML (docs/config.md, what rins-fw --config reads): its gyro and "
                             "accelerometer errors, rate, dwell and site instead of the nominal sizes")
    parser.add_argument("--require", action="append", default=[], metavar="KEY=LIMIT", help=REQUIRE_HELP)


@dataclass(frozen=True)
class Settings:
    """The resolved rate, dwell, site and term values (24,) of ALL_TERMS, and the requirements."""

    rate_dps: float
    dwell_s: float
    heading_deg: float
    latitude_deg: float
    values: np.ndarray
    sizes_text: str
    requirements: tuple[Requirement, ...]


def _pick(value, from_config, default):
    """The command line's value, else the --errors file's (``config and ...`` is None without one)."""
    if value is not None:
        return value
    return default if from_config is None else from_config


def resolve(args) -> Settings:
    """Settings from the command line, then the --errors file, then the defaults; UsageError on bad input."""
    requirements = check_requirements(parse_requirement(text) for text in args.require)
    config = load_error_config(args.errors) if args.errors else None
    rate_dps = _pick(args.rate, config and config.gimbal_rate_dps, 10.0)
    dwell_s = _pick(args.dwell, config and config.dwell_s, 10.0)
    heading = _pick(getattr(args, "heading", None), config and config.site.heading_deg, 0.0)
    latitude = _pick(args.latitude, config and math.degrees(config.site.latitude_rad), 37.0)
    require_positive(rate_dps, "--rate" if args.rate is not None or not config else "[gimbal] rate_dps of --errors")
    require_positive(dwell_s, "--dwell" if args.dwell is not None or not config else "[gimbal] dwell_s of --errors")
    values = term_values(config) if config else nominal_term_sizes()
    sizes = f"from {args.errors}" if config else NOMINAL_SIZES_TEXT
    return Settings(rate_dps, dwell_s, heading, latitude, values, sizes, requirements)

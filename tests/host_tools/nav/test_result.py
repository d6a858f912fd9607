"""NavErrors' figures and the distance formats demo and compare print."""

import math

import numpy as np
import pytest

from host_tools.earth import NMI_M
from host_tools.nav import NavErrors
from host_tools.nav.report import metres_and_nmi, nmi_and_metres


def result():
    t = np.arange(0.0, 7201.0, 600.0)                      # every 10 min for 2 h
    dpos = np.stack([3.0 * t / 600.0, 4.0 * t / 600.0], -1)  # 5 m more every 10 min
    phi = np.zeros((len(t), 3))
    phi[3] = np.radians([-2.0, 1.0, 5.0]) / 3600.0
    return NavErrors("strapdown", t, phi, np.zeros((len(t), 3)), dpos)


def test_horizontal_error_at_takes_the_sample_at_or_after_the_mark():
    r = result()
    assert r.horizontal_error_at_m(1.0) == pytest.approx(30.0)         # t = 3600 s exactly
    assert r.horizontal_error_at_m(0.95) == pytest.approx(30.0)        # next sample: 3600 s
    assert r.horizontal_error_at_m(2.0) == pytest.approx(60.0)
    assert math.isnan(r.horizontal_error_at_m(2.01))                   # beyond the run


def test_max_tilt_and_heading_errors_in_arcsec():
    r = result()
    assert (r.max_tilt_error_arcsec(), r.max_heading_error_arcsec()) == (pytest.approx(2.0), pytest.approx(5.0))


def test_the_two_distance_formats():
    assert metres_and_nmi(1234.56) == f"1,234.6 m ({1234.56 / NMI_M:.3f} nmi)"
    assert nmi_and_metres(1234.56) == f"{1234.56 / NMI_M:.3f} nmi (1,235 m)"
    assert metres_and_nmi(math.nan) == nmi_and_metres(math.nan) == "-"

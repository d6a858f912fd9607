"""host_tools.sequences.accel_errors: the accelerometer's 12 terms per motion and dwell, against quadrature."""

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec

from host_tools.earth import dcm_body_to_nav_deg, dcm_platform_to_body
from host_tools.sequences.accel_errors import (
    ACCEL_ERROR_TERMS,
    ACCEL_TERMS,
    accel_never_excited_terms,
    dwell_accel_moments_b,
    exact_dwell_accel_errors,
    exact_motion_accel_errors,
    motion_accel_closed_form,
    motion_accel_moments_b,
    motion_accel_numerical,
)
from host_tools.sequences.motion_errors import C_p_b_attitude, attitude_angles_rad
from host_tools.sequences.motions import ATTITUDES, MOTIONS, motion_from

G = 9.79905
RATES_DPS = (1.0, 10.0, 73.0)
BIASES = np.array([t.bias for t in ACCEL_ERROR_TERMS])
MATRICES = np.array([t.matrix for t in ACCEL_ERROR_TERMS])


def _accel_error_b(motion, rate, t):
    """(12, 3) C_p^b df at time t into the motion, from the gimbal angles (independent of the module)."""
    alpha0, beta0 = attitude_angles_rad(motion.start)
    turned = motion.sign * rate * t
    C = dcm_platform_to_body(alpha0 + (turned if motion.axis == "z" else 0.0),
                             beta0 + (turned if motion.axis == "x" else 0.0))
    f_p = C.T @ np.array([0.0, 0.0, G])
    return (BIASES + MATRICES @ f_p) @ C.T


@pytest.mark.parametrize("rate_dps", RATES_DPS)
@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.name)
def test_velocity_closed_form_equals_quadrature(motion, rate_dps):
    rate = math.radians(rate_dps)
    closed = motion_accel_closed_form(motion, rate, G)
    assert np.abs(closed - motion_accel_numerical(motion, rate, G)).max() < 1e-9
    assert np.abs(closed).max() > 1.0     # not trivially zero: 2/W at least
    assert np.abs(motion_accel_moments_b(motion, rate, G)[0] - closed).max() < 1e-9


@pytest.mark.parametrize("heading_deg", (30.0, -117.0))
def test_closed_form_equals_quadrature_with_heading(heading_deg):
    C_b_n = dcm_body_to_nav_deg(heading_deg, 0.0, 0.0)
    for motion in MOTIONS:
        a = motion_accel_closed_form(motion, 0.2, G, C_b_n)
        assert np.abs(a - motion_accel_numerical(motion, 0.2, G, C_b_n)).max() < 1e-9


@pytest.mark.parametrize("rate_dps", (1.0, 10.0))
@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.name)
def test_position_moments_equal_quadrature(motion, rate_dps):
    """k = 1, 2: integral (T - t)^k / k! C_p^b df dt over the whole motion and part of it."""
    rate = math.radians(rate_dps)
    for turned in (math.pi, 1.3):
        T = turned / rate
        moments = motion_accel_moments_b(motion, rate, G, turned)
        for k in (1, 2):
            numerical, _ = quad_vec(lambda t: (T - t) ** k / math.factorial(k) * _accel_error_b(motion, rate, t),
                                    0.0, T, epsabs=1e-12, epsrel=1e-13)
            assert np.abs(moments[k] - numerical).max() <= 1e-9 * np.abs(numerical).max()


@pytest.mark.parametrize("attitude", ATTITUDES)
def test_dwell_moments(attitude):
    """A dwell: C b and g C E C^T e_z, constant; gravity along platform z flips between A/D and B/C."""
    C = C_p_b_attitude(attitude)
    assert (C.T @ [0, 0, 1.0])[2] == (1.0 if attitude in "AD" else -1.0)
    moments = dwell_accel_moments_b(attitude, 7.0, G)
    rate = (BIASES + MATRICES @ (C.T @ [0.0, 0.0, G])) @ C.T
    for k in range(3):
        assert np.abs(moments[k] - rate * 7.0 ** (k + 1) / math.factorial(k + 1)).max() < 1e-12


def test_worked_rows():
    """Az+: gravity stays on platform z, so only the biases and the z-input misalignments act;
    Ax+: gravity turns in the y-z plane, the y accelerometer's m_yz gives +pi/2 g/W north."""
    names = {name: t for t, name in enumerate(ACCEL_TERMS)}
    az = exact_motion_accel_errors(motion_from("A", "z", +1).code)
    assert tuple(az[names["ba_x"], 1]) == (1, 0) and tuple(az[names["ba_y"], 0]) == (-1, 0)   # N +2, E -2 (/W)
    assert tuple(az[names["ma_xz"], 1]) == (1, 0) and tuple(az[names["ba_z"], 2]) == (0, 2)   # N +2 g, U +pi
    ax = exact_motion_accel_errors(motion_from("A", "x", +1).code)
    assert tuple(ax[names["ma_yz"], 1]) == (0, 1) and tuple(ax[names["ma_zy"], 1]) == (0, -1)  # N +-pi/2 g
    assert tuple(ax[names["ma_xy"], 0]) == (1, 0)             # E +2 g: gravity reaches the y input
    assert motion_accel_closed_form(motion_from("A", "x", +1), 0.5, G)[names["ma_yz"], 1] == pytest.approx(
        math.pi / 2 * G / 0.5)


def test_never_excited_are_those_of_the_x_input():
    """Gravity never reaches the platform x axis (f^p = g (0, sin beta, cos beta))."""
    assert accel_never_excited_terms() == ("sa_x", "ma_yx", "ma_zx")


def test_equal_dwells_and_all_sixteen_motions_cancel_the_velocity():
    """Horizontal velocity error: the four dwells sum to zero, and so do the 16 motions."""
    assert not sum(exact_dwell_accel_errors(a) for a in ATTITUDES)[:, :2].any()
    assert not sum(exact_motion_accel_errors(c) for c in range(16))[:, :2].any()

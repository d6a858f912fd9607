"""host_tools.sequences.rotation_moments: the attitude along a motion and its moments, against quadrature."""

import math

import numpy as np
import pytest
from scipy.integrate import quad, quad_vec

from host_tools.sequences.motion_errors import C_p_b_motion, exact_motion_integral
from host_tools.sequences.motions import MOTIONS
from host_tools.sequences.rotation_moments import (
    attitude_moments_b,
    gravity_product_moments_b,
    harmonic_moments,
    rotation_terms,
)

TURNED = (math.pi, 1.1, 0.3)


@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.name)
def test_trigonometric_form_is_the_gimbal_attitude(motion):
    a0, a1, b1 = rotation_terms(motion.code)
    assert {int(x) for x in np.unique(np.concatenate([a0, a1, b1]))} <= {-1, 0, 1}
    for u in (0.0, 0.4, 1.7, math.pi):
        assert np.abs(a0 + a1 * math.cos(u) + b1 * math.sin(u) - C_p_b_motion(motion, u)).max() < 1e-15


@pytest.mark.parametrize("n", (0, 1, 2, 3))
@pytest.mark.parametrize("u", TURNED)
def test_harmonic_moments_equal_quadrature(n, u):
    h = harmonic_moments(u, n)
    for k in range(3):
        def weight(v):
            return (u - v) ** k / math.factorial(k)
        cos_part = quad(lambda v: weight(v) * math.cos(n * v), 0.0, u, epsabs=1e-13, epsrel=1e-12)[0]
        sin_part = quad(lambda v: weight(v) * math.sin(n * v), 0.0, u, epsabs=1e-13, epsrel=1e-12)[0]
        assert abs(h[k].real - cos_part) < 1e-12 and abs(h[k].imag - sin_part) < 1e-12


@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.name)
@pytest.mark.parametrize("turned", TURNED)
def test_attitude_moments_equal_quadrature(motion, turned):
    """integral (u - v)^k / k! C_p^b(v) dv for k = 0, 1, 2, full and partial motions."""
    moments = attitude_moments_b(motion, turned)
    for k in range(3):
        numerical, _ = quad_vec(lambda v: (turned - v) ** k / math.factorial(k) * C_p_b_motion(motion, v),
                                0.0, turned, epsabs=1e-13, epsrel=1e-13)
        assert np.abs(moments[k] - numerical).max() < 1e-10


@pytest.mark.parametrize("motion", MOTIONS, ids=lambda m: m.name)
@pytest.mark.parametrize("turned", TURNED)
def test_gravity_product_moments_equal_quadrature(motion, turned):
    """integral (u - v)^k / k! C[i, j](v) C[2, m](v) dv: the second harmonic of an inner motion included."""
    moments = gravity_product_moments_b(motion, turned)

    def product(v):
        C = C_p_b_motion(motion, v)
        return np.einsum("ij,m->ijm", C, C[2])

    for k in range(3):
        numerical, _ = quad_vec(lambda v: (turned - v) ** k / math.factorial(k) * product(v),
                                0.0, turned, epsabs=1e-13, epsrel=1e-13)
        assert np.abs(moments[k] - numerical).max() < 1e-10
    if motion.axis == "x":    # gravity turns in the platform frame: a second harmonic is present
        assert np.abs(moments[0]).max() > 0


def test_whole_motion_integral_is_2_k2_plus_pi_kpi():
    for motion in MOTIONS:
        k2, kpi = exact_motion_integral(motion.code)
        assert np.abs(attitude_moments_b(motion)[0] - (2 * k2 + math.pi * kpi)).max() < 1e-14

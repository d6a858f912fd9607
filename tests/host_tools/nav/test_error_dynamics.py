"""host_tools/nav/error_dynamics.py: the system matrices, without the navigation's numba kernels."""

import subprocess
import sys

import numpy as np
import pytest

from host_tools.earth import normal_gravity, radii_of_curvature
from host_tools.nav.error_dynamics import N_STATES, linear_system_matrix, simplified_system_matrix


@pytest.mark.parametrize("module", ["host_tools.nav.error_dynamics", "host_tools.sequences.conditions"])
def test_the_error_dynamics_and_the_sequence_analysis_do_not_load_numba(module):
    code = f"import sys, {module}; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_linear_model_oscillates_at_the_schuler_and_earth_rate_frequencies():
    """The horizontal channels of A: eigenvalues +-i (w_s +- w_ie sin L) (Foucault-split
    Schuler, Titterton & Weston section 12.3.3) and +-i w_ie (the 24-h mode)."""
    lat = np.radians(37.0)
    A = linear_system_matrix(lat)
    assert A.shape == (N_STATES, N_STATES)
    r_n, r_e = radii_of_curvature(lat, 0.0)
    w_s = np.sqrt(float(normal_gravity(lat, 0.0)) / np.sqrt(r_n * r_e))
    w = np.sort(np.abs(np.linalg.eigvals(A).imag))
    schuler = w[w > 1e-4]
    assert schuler.mean() == pytest.approx(w_s, rel=1e-3)
    assert 2 * np.pi / schuler.mean() / 60 == pytest.approx(84.4, abs=0.2)
    assert schuler.max() - schuler.min() == pytest.approx(2 * 7.292115e-5 * np.sin(lat), rel=0.05)
    assert np.any(np.isclose(w, 7.292115e-5, rtol=1e-3))


def test_simplified_model_is_tilt_to_velocity_to_position_only():
    A = simplified_system_matrix(np.radians(37.0))
    g = float(normal_gravity(np.radians(37.0), 0.0))
    assert (A[3, 1], A[4, 0]) == (pytest.approx(-g), pytest.approx(g))     # f^n x phi, f^n = (0, 0, g)
    assert A[6, 3] == A[7, 4] == 1.0
    assert np.count_nonzero(A) == 4

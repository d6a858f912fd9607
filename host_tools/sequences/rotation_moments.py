"""The platform attitude along one gimbal motion, and its weighted moments in closed form.

During a motion one gimbal angle turns by ``u`` in [0, pi] (``u = W t`` at the gimbal rate
W) from a start angle of 0 or 180 deg, about the body z axis (outer) or the outer gimbal's
x axis (inner), so (rins-model.md section 3) ``C_p^b(u) = L R_k(s u) R`` with constant L
and R (entries 0, +-1), k the turning axis and s the motion's sign. Rodrigues' formula
makes it a first-order trigonometric polynomial with integer matrices::

    C_p^b(u) = A0 + A1 cos u + B1 sin u,   A0 = L k k^T R,  A1 = L (I - k k^T) R,  B1 = s L [k x] R

Every error integral of a motion is a weighted integral of C_p^b or of products of two of
its entries (the accelerometer's ``C f^p = C E C^T f^b``). With the weights
``w_k(v) = (u - v)^k / k!`` on [0, u] (k = 0: the change over the motion; k = 1, 2: the
integral and the double integral, for the velocity and position conditions) they reduce
to the harmonic moments ``h_k(n, u) = integral_0^u (u - v)^k / k! e^(i n v) dv``, which
integration by parts gives exactly::

    n = 0:   h_k = u^(k+1) / (k+1)!
    n != 0:  h_-1 = e^(i n u),   h_k = (h_(k-1) - u^k / k!) / (i n)

(at u = pi: h_0(0) = pi, h_0(1) = 2i, h_0(2) = 0, which is where the 2 and pi of the
paper's Table 2 and the pi/2 of the accelerometer table come from). Checked against
quadrature in tests/host_tools/sequences/.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from host_tools.earth import rotation_x, rotation_z
from host_tools.sequences.motions import ATTITUDE_ANGLES_DEG, MOTIONS, Motion

#: Highest weight order k used anywhere (the double integral of phi).
MAX_ORDER = 2


def _skew(k: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])


@lru_cache(maxsize=None)
def rotation_terms(code: int) -> np.ndarray:
    """(3, 3, 3) int: (A0, A1, B1) with ``C_p^b(u) = A0 + A1 cos u + B1 sin u`` along motion ``code``."""
    motion = MOTIONS[code]
    alpha0, beta0 = (math.radians(a) for a in ATTITUDE_ANGLES_DEG[motion.start])
    if motion.axis == "z":
        left, k, right = rotation_z(alpha0), np.array([0.0, 0.0, 1.0]), rotation_x(beta0)
    else:
        left, k, right = rotation_z(alpha0) @ rotation_x(beta0), np.array([1.0, 0.0, 0.0]), np.eye(3)
    left, right = np.rint(left), np.rint(right)
    along = np.outer(k, k)
    terms = np.rint([left @ along @ right, left @ (np.eye(3) - along) @ right,
                     motion.sign * left @ _skew(k) @ right]).astype(np.int64)
    terms.flags.writeable = False
    return terms


def harmonic_moments(u: float, n: int) -> np.ndarray:
    """(MAX_ORDER + 1,) complex: ``h_k(n, u) = integral_0^u (u - v)^k / k! e^(i n v) dv``, k = 0..2."""
    if n == 0:
        return np.array([u ** (k + 1) / math.factorial(k + 1) for k in range(MAX_ORDER + 1)], dtype=complex)
    out, previous = [], complex(math.cos(n * u), math.sin(n * u))
    for k in range(MAX_ORDER + 1):
        previous = (previous - u**k / math.factorial(k)) / (1j * n)
        out.append(previous)
    return np.array(out)


def attitude_moments_b(motion: Motion, turned_rad: float = math.pi) -> np.ndarray:
    """(3, 3, 3): [k] = integral over v in [0, u] of (u - v)^k / k! C_p^b(v) dv, u = ``turned_rad``."""
    if turned_rad == math.pi:
        return _full_attitude_moments(motion.code)
    return _attitude_moments(motion.code, turned_rad)


def _attitude_moments(code: int, u: float) -> np.ndarray:
    a0, a1, b1 = rotation_terms(code)
    h0, h1 = harmonic_moments(u, 0).real, harmonic_moments(u, 1)
    return (a0[None] * h0[:, None, None] + a1[None] * h1.real[:, None, None]
            + b1[None] * h1.imag[:, None, None])


@lru_cache(maxsize=None)
def _full_attitude_moments(code: int) -> np.ndarray:
    moments = _attitude_moments(code, math.pi)
    moments.flags.writeable = False
    return moments


def _outer(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(3, 3, 3) [i, j, m] = x[i, j] y[m]."""
    return np.einsum("ij,m->ijm", x, y)


def gravity_product_coefficients(code: int) -> tuple[np.ndarray, ...]:
    """``C[i, j](u) C[2, m](u)`` along motion ``code`` as ``P0 + P1c cos u + P1s sin u + P2c cos 2u
    + P2s sin 2u``: five (3, 3, 3) arrays, in halves (integers / 2, so exact in floating point).

    ``C[2, :]`` is the body z row: ``C^T e_z`` is the direction of gravity in the platform frame.
    """
    a0, a1, b1 = (x.astype(float) for x in rotation_terms(code))
    z0, z1, zs = a0[2], a1[2], b1[2]
    return (_outer(a0, z0) + (_outer(a1, z1) + _outer(b1, zs)) / 2.0,
            _outer(a0, z1) + _outer(a1, z0),
            _outer(a0, zs) + _outer(b1, z0),
            (_outer(a1, z1) - _outer(b1, zs)) / 2.0,
            (_outer(a1, zs) + _outer(b1, z1)) / 2.0)


def gravity_product_moments_b(motion: Motion, turned_rad: float = math.pi) -> np.ndarray:
    """(3, 3, 3, 3): [k, i, j, m] = integral over v in [0, u] of (u - v)^k / k! C[i, j](v) C[2, m](v) dv.

    Contracted with a unit error matrix E (``sum_jm [k, i, j, m] E[j, m]``) and times g, this is the
    k-th moment of ``C E C^T (0, 0, g)``: the accelerometer error a matrix term causes while gravity
    turns in the platform frame.
    """
    p0, p1c, p1s, p2c, p2s = gravity_product_coefficients(motion.code)
    h0 = harmonic_moments(turned_rad, 0).real
    h1, h2 = harmonic_moments(turned_rad, 1), harmonic_moments(turned_rad, 2)

    def weighted(p, h):
        return p[None] * h[:, None, None, None]

    return (weighted(p0, h0) + weighted(p1c, h1.real) + weighted(p1s, h1.imag)
            + weighted(p2c, h2.real) + weighted(p2s, h2.imag))

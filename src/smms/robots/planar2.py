r"""Two-link planar revolute arm in a vertical plane (``planar2``).

Joint angles are measured from the horizontal (q1) and relative to link 1 (q2); gravity ``g``
acts along −y, so ``gravity = 0`` is a horizontal arm.

Parameter vector (property P6 of the paper, with g kept outside θ so that θ does not depend on
the gravity setting)::

    θ1 = m1 lc1² + m2 (l1² + lc2²) + I1 + I2
    θ2 = m2 l1 lc2
    θ3 = m2 lc2² + I2
    θ4 = m1 lc1 + m2 l1
    θ5 = m2 lc2

Dynamics (paper eqs. (1)-(2)): ``M(q) q̈ + C(q, q̇) q̇ + G(q) = τ`` with

    M = [[θ1 + 2θ2 cos q2, θ3 + θ2 cos q2], [θ3 + θ2 cos q2, θ3]]
    C = θ2 sin q2 · [[−q̇2, −(q̇1 + q̇2)], [q̇1, 0]]          (Christoffel form: Ṁ − 2C skew, P2)
    G = g [θ4 cos q1 + θ5 cos(q1 + q2), θ5 cos(q1 + q2)]

and the regressor ``Y(q, q̇, a, b)`` with ``M a + C b − G = Y θ`` (P6; note the paper's sign of G).

The scalar kernels (``*_1``) are what the engine calls per agent; the batched functions loop
over a leading agent axis and are what tests and live nodes call. Both are Numba-compiled.

References
----------
Paper, Section II-A, properties P1-P6; Spong, Hutchinson & Vidyasagar, *Robot Modeling and
Control*, 2nd ed., Sec. 6.4 (two-link planar arm).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smms.numerics import sincos

N_JOINTS = 2
N_PARAMS = 5
PHYSICAL_KEYS = ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2")


def theta_from_physical(m1: float, m2: float, l1: float, lc1: float, lc2: float,
                        I1: float, I2: float) -> np.ndarray:  # noqa: N803
    """θ (5,) from the physical parameters (module docstring; property P6)."""
    return np.array([
        m1 * lc1**2 + m2 * (l1**2 + lc2**2) + I1 + I2,
        m2 * l1 * lc2,
        m2 * lc2**2 + I2,
        m1 * lc1 + m2 * l1,
        m2 * lc2,
    ])


# --------------------------------------------------------------------------- scalar kernels
# The ``*_1`` kernels take one agent's arrays and compute its trigonometric terms with the C
# library (:func:`trig_1`); they evaluate the same formulas as the scalar-argument ``*_s``
# kernels at the end of this module, which the engine's vectorized hot path uses.
@njit(cache=True, inline="always")
def trig_1(q0, q1):
    """(cos q1, cos q2, sin q2, cos(q1 + q2)) of one agent (joint angles q1 = q0, q2 = q1)."""
    s1 = math.sin(q0)
    c1 = math.cos(q0)
    s2 = math.sin(q1)
    c2 = math.cos(q1)
    return c1, c2, s2, c1 * c2 - s1 * s2


@njit(cache=True, inline="always")
def mass_1(th, q0, q1):
    """M(q) entries (m11, m12, m22) for one agent (property P1)."""
    c2 = math.cos(q1)
    m12 = th[2] + th[1] * c2
    return th[0] + 2.0 * th[1] * c2, m12, th[2]


@njit(cache=True, inline="always")
def coriolis_times_1(th, q1, dq0, dq1, b0, b1):
    """C(q, q̇) b for one agent, Christoffel form (property P2)."""
    hs = th[1] * math.sin(q1)
    return -hs * (dq1 * b0 + (dq0 + dq1) * b1), hs * dq0 * b0


@njit(cache=True, inline="always")
def gravity_1(th, q0, q1, g):
    """G(q) for one agent (property P5)."""
    c12 = math.cos(q0 + q1)
    return g * (th[3] * math.cos(q0) + th[4] * c12), g * th[4] * c12


@njit(cache=True, inline="always")
def forward_dynamics_1(th, q0, q1, dq0, dq1, u0, u1, g):
    """q̈ = M⁻¹ (u − C q̇ − G) for one agent; u is the total applied torque (τ + f + d)."""
    c1, c2, s2, c12 = trig_1(q0, q1)
    return forward_dynamics_s(th[0], th[1], th[2], th[3], th[4], c1, c2, s2, c12, dq0, dq1, u0,
                              u1, g)


@njit(cache=True, inline="always")
def regressor_into_1(q0, q1, dq0, dq1, a0, a1, b0, b1, g, Y):  # noqa: N803
    """Write Y(q, q̇, a, b) (2 × 5) into ``Y`` for one agent: M a + C b − G = Y θ (P6)."""
    c1, c2, s2, c12 = trig_1(q0, q1)
    Y[0, 0] = a0
    Y[0, 1] = c2 * (2.0 * a0 + a1) - s2 * (dq1 * b0 + (dq0 + dq1) * b1)
    Y[0, 2] = a1
    Y[0, 3] = -g * c1
    Y[0, 4] = -g * c12
    Y[1, 0] = 0.0
    Y[1, 1] = c2 * a0 + s2 * dq0 * b0
    Y[1, 2] = a0 + a1
    Y[1, 3] = 0.0
    Y[1, 4] = -g * c12


@njit(cache=True, inline="always")
def regressor_theta_1(th, q0, q1, dq0, dq1, a0, a1, b0, b1, g):
    """Y(q, q̇, a, b) θ for one agent without forming Y (same value as ``regressor_into_1``)."""
    c1, c2, s2, c12 = trig_1(q0, q1)
    return regressor_theta_s(th[0], th[1], th[2], th[3], th[4], c1, c2, s2, c12, dq0, dq1, a0,
                             a1, b0, b1, g)


@njit(cache=True, inline="always")
def regressor_transpose_1(q0, q1, dq0, dq1, a0, a1, b0, b1, g, r0, r1, out):
    """Write Yᵀ r (5,) into ``out`` for one agent (the adaptation law's direction, eq. (12))."""
    c1, c2, s2, c12 = trig_1(q0, q1)
    w = regressor_transpose_s(c1, c2, s2, c12, dq0, dq1, a0, a1, b0, b1, g, r0, r1)
    for j in range(5):
        out[j] = w[j]


# --------------------------------------------------------------------------- batched kernels
@njit(cache=True)
def mass(theta, q):
    """M(q) for every agent: theta (A, 5), q (A, 2) → (A, 2, 2)."""
    A = q.shape[0]
    out = np.empty((A, 2, 2))
    for k in range(A):
        m11, m12, m22 = mass_1(theta[k], q[k, 0], q[k, 1])
        out[k, 0, 0] = m11
        out[k, 0, 1] = m12
        out[k, 1, 0] = m12
        out[k, 1, 1] = m22
    return out


@njit(cache=True)
def coriolis(theta, q, dq):
    """C(q, q̇) for every agent (Christoffel form): → (A, 2, 2)."""
    A = q.shape[0]
    out = np.empty((A, 2, 2))
    for k in range(A):
        hs = theta[k, 1] * math.sin(q[k, 1])
        out[k, 0, 0] = -hs * dq[k, 1]
        out[k, 0, 1] = -hs * (dq[k, 0] + dq[k, 1])
        out[k, 1, 0] = hs * dq[k, 0]
        out[k, 1, 1] = 0.0
    return out


@njit(cache=True)
def gravity(theta, q, g):
    """G(q) for every agent: → (A, 2)."""
    A = q.shape[0]
    out = np.empty((A, 2))
    for k in range(A):
        g0, g1 = gravity_1(theta[k], q[k, 0], q[k, 1], g)
        out[k, 0] = g0
        out[k, 1] = g1
    return out


@njit(cache=True)
def regressor(q, dq, a, b, g):
    """Y(q, q̇, a, b) for every agent: → (A, 2, 5), with M a + C b − G = Y θ (P6)."""
    A = q.shape[0]
    out = np.empty((A, 2, 5))
    for k in range(A):
        regressor_into_1(q[k, 0], q[k, 1], dq[k, 0], dq[k, 1], a[k, 0], a[k, 1],
                         b[k, 0], b[k, 1], g, out[k])
    return out


@njit(cache=True)
def forward_dynamics(theta, q, dq, u, g):
    """q̈ for every agent given the total torque u (A, 2)."""
    A = q.shape[0]
    out = np.empty((A, 2))
    for k in range(A):
        a0, a1 = forward_dynamics_1(theta[k], q[k, 0], q[k, 1], dq[k, 0], dq[k, 1],
                                    u[k, 0], u[k, 1], g)
        out[k, 0] = a0
        out[k, 1] = a1
    return out


class Planar2:
    """The 2-DOF planar arm as a :class:`~smms.robots.base.RobotModel`."""

    name = "planar2"
    n = N_JOINTS
    p = N_PARAMS
    physical_keys = PHYSICAL_KEYS

    def theta(self, params: dict[str, float]) -> np.ndarray:
        """θ (5,) from a mapping with the keys ``m1 m2 l1 lc1 lc2 I1 I2``."""
        return theta_from_physical(*(float(params[k]) for k in PHYSICAL_KEYS))

    @staticmethod
    def _2d(a: np.ndarray, cols: int) -> np.ndarray:
        a = np.atleast_2d(np.asarray(a, dtype=np.float64))
        return np.ascontiguousarray(a.reshape(-1, cols))

    def mass(self, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        return mass(self._2d(theta, 5), self._2d(q, 2))

    def coriolis(self, theta: np.ndarray, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        return coriolis(self._2d(theta, 5), self._2d(q, 2), self._2d(dq, 2))

    def gravity(self, theta: np.ndarray, q: np.ndarray, g: float) -> np.ndarray:
        return gravity(self._2d(theta, 5), self._2d(q, 2), float(g))

    def regressor(self, q, dq, a, b, g: float) -> np.ndarray:
        return regressor(self._2d(q, 2), self._2d(dq, 2), self._2d(a, 2), self._2d(b, 2), float(g))

    def forward_dynamics(self, theta, q, dq, u, g: float) -> np.ndarray:
        return forward_dynamics(self._2d(theta, 5), self._2d(q, 2), self._2d(dq, 2),
                                self._2d(u, 2), float(g))


# --------------------------------------------------------------------------- scalar-argument
# kernels for the engine's vectorized agent loop: parameters and trigonometric terms as plain
# scalars, results as tuples (registers, no arrays), so LLVM can vectorize over agents.
@njit(cache=True, inline="always")
def trig_s(q0, q1):
    """(cos q1, cos q2, sin q2, cos(q1 + q2)) from the branch-free :func:`~smms.numerics.sincos`."""
    s1, c1 = sincos(q0)
    s2, c2 = sincos(q1)
    return c1, c2, s2, c1 * c2 - s1 * s2


@njit(cache=True, inline="always")
def forward_dynamics_s(t0, t1, t2, t3, t4, c1, c2, s2, c12, dq0, dq1, u0, u1, g):
    """q̈ = M⁻¹ (u − C q̇ − G) with θ = (t0 … t4) and the trigonometric terms as scalars."""
    m12 = t2 + t1 * c2
    m11 = t0 + 2.0 * t1 * c2
    hs = t1 * s2
    r0 = u0 + hs * (dq1 * dq0 + (dq0 + dq1) * dq1) - g * (t3 * c1 + t4 * c12)
    r1 = u1 - hs * dq0 * dq0 - g * t4 * c12
    inv = 1.0 / (m11 * t2 - m12 * m12)
    return (t2 * r0 - m12 * r1) * inv, (m11 * r1 - m12 * r0) * inv


@njit(cache=True, inline="always")
def regressor_theta_s(t0, t1, t2, t3, t4, c1, c2, s2, c12, dq0, dq1, a0, a1, b0, b1, g):
    """Y(q, q̇, a, b) θ with θ = (t0 … t4) as scalars."""
    y0 = (t0 * a0 + t1 * (c2 * (2.0 * a0 + a1) - s2 * (dq1 * b0 + (dq0 + dq1) * b1))
          + t2 * a1 - g * (t3 * c1 + t4 * c12))
    y1 = t1 * (c2 * a0 + s2 * dq0 * b0) + t2 * (a0 + a1) - g * t4 * c12
    return y0, y1


@njit(cache=True, inline="always")
def regressor_transpose_s(c1, c2, s2, c12, dq0, dq1, a0, a1, b0, b1, g, r0, r1):
    """Yᵀ r as a 5-tuple."""
    return (a0 * r0,
            (c2 * (2.0 * a0 + a1) - s2 * (dq1 * b0 + (dq0 + dq1) * b1)) * r0
            + (c2 * a0 + s2 * dq0 * b0) * r1,
            a1 * r0 + (a0 + a1) * r1,
            -g * c1 * r0,
            -g * c12 * (r0 + r1))

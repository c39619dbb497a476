r"""Adaptive controller and adaptation law (velocity-free: uses the virtual system, not remote
velocities).

==============  ================  ===================================================
paper           code              meaning
==============  ================  ===================================================
e_z = q_z − x_z ``e``             position error to the own virtual system (eq. (errors_v))
r_z             ``r``             ``q̇ + λ e`` (eq. (s_variable))
Y_z θ̂_z         ``y``             ``Y(q, q̇, λ ė, λ e) θ̂`` (eq. (Y_z1))
κ_z, λ_z, Γ_z   ``kappa``, ``lam``, ``Gamma``
==============  ================  ===================================================

Controller (eq. (tol_c) when held between control events, eq. (tol_event) when continuous)::

    τ_z = −κ_z r_z − Y_z(q_z, q̇_z, λ(q̇_z − ẋ_z), λ e_z) θ̂_z,      θ̂̇_z = Γ_z Y_zᵀ r_z

:func:`control_law_s` and :func:`adaptation_law_s` take one agent's values as scalars (the
engine's vectorized hot path and a live node's loop call them); the batched functions loop
over a leading agent axis. Only the regressor is model-specific (planar2 here).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from smms.robots.planar2 import regressor_theta_s, regressor_transpose_s, trig_s


@njit(cache=True, inline="always")
def control_law_s(h0, h1, h2, h3, h4, c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1,
                  lam, kappa, g):
    """Controller of one agent: ``(τ0, τ1, r0, r1, y0, y1, a0, a1, b0, b1)``.

    θ̂ = (h0 … h4); (c1, c2, s2, c12) from :func:`~smms.robots.planar2.trig_s`;
    a = λ(q̇ − ẋ), b = λ e are the regressor's arguments (reused by the adaptation law).

    References
    ----------
    Paper eqs. (errors_v), (s_variable), (Y_z1), (tol_c)/(tol_event).
    """
    e0 = q0 - x0
    e1 = q1 - x1
    a0 = lam * (dq0 - dx0)
    a1 = lam * (dq1 - dx1)
    b0 = lam * e0
    b1 = lam * e1
    r0 = dq0 + b0
    r1 = dq1 + b1
    y0, y1 = regressor_theta_s(h0, h1, h2, h3, h4, c1, c2, s2, c12, dq0, dq1, a0, a1, b0, b1, g)
    return -kappa * r0 - y0, -kappa * r1 - y1, r0, r1, y0, y1, a0, a1, b0, b1


@njit(cache=True, inline="always")
def adaptation_law_s(c1, c2, s2, c12, dq0, dq1, a0, a1, b0, b1, r0, r1, Gamma, g):  # noqa: N803
    """θ̂̇ = Γ Yᵀ r of one agent as a 5-tuple (paper eq. (tol_c), second line)."""
    w0, w1, w2, w3, w4 = regressor_transpose_s(c1, c2, s2, c12, dq0, dq1, a0, a1, b0, b1, g,
                                               r0, r1)
    return Gamma * w0, Gamma * w1, Gamma * w2, Gamma * w3, Gamma * w4


@njit(cache=True)
def control_torques(theta_hat, q, dq, x, dx, lam, kappa, g):
    """Batched controller: arrays (A, ·), gains (A,) → τ (A, 2) (paper eq. (tol_event))."""
    A = q.shape[0]
    out = np.empty((A, 2))
    for k in range(A):
        c1, c2, s2, c12 = trig_s(q[k, 0], q[k, 1])
        h = theta_hat[k]
        t0, t1, _, _, _, _, _, _, _, _ = control_law_s(
            h[0], h[1], h[2], h[3], h[4], c1, c2, s2, c12, q[k, 0], q[k, 1], dq[k, 0], dq[k, 1],
            x[k, 0], x[k, 1], dx[k, 0], dx[k, 1], lam[k], kappa[k], g)
        out[k, 0] = t0
        out[k, 1] = t1
    return out


@njit(cache=True)
def adaptation_rates(q, dq, x, dx, lam, Gamma, g):  # noqa: N803
    """Batched adaptation law θ̂̇ = Γ Yᵀ r → (A, 5)."""
    A = q.shape[0]
    out = np.empty((A, 5))
    for k in range(A):
        c1, c2, s2, c12 = trig_s(q[k, 0], q[k, 1])
        _, _, r0, r1, _, _, a0, a1, b0, b1 = control_law_s(
            0.0, 0.0, 0.0, 0.0, 0.0, c1, c2, s2, c12, q[k, 0], q[k, 1], dq[k, 0], dq[k, 1],
            x[k, 0], x[k, 1], dx[k, 0], dx[k, 1], lam[k], 1.0, g)
        w = adaptation_law_s(c1, c2, s2, c12, dq[k, 0], dq[k, 1], a0, a1, b0, b1, r0, r1,
                             Gamma[k], g)
        for j in range(5):
            out[k, j] = w[j]
    return out

r"""Adaptive controller and adaptation law (velocity-free: uses the virtual system, not remote
velocities).

==============  ================  ===================================================
paper           code              meaning
==============  ================  ===================================================
e_z = q_z − x_z ``e``             position error to the own virtual system (eq. (errors_v))
r_z             ``r``             ``q̇ + λ e`` (eq. (s_variable))
Y_z θ̂_z         ``y_theta``       ``Y(q, q̇, λ ė, λ e) θ̂`` (eq. (Y_z1))
κ_z, λ_z, Γ_z   ``kappa``, ``lam``, ``Gamma``
==============  ================  ===================================================

Controller (eq. (tol_c) when held between control events, eq. (tol_event) when continuous)::

    τ_z = −κ_z r_z − Y_z(q_z, q̇_z, λ(q̇_z − ẋ_z), λ e_z) θ̂_z,      θ̂̇_z = Γ_z Y_zᵀ r_z

These kernels are model-specific in Y only; they take the planar2 scalar kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from smms.robots.planar2 import regressor_theta_t, regressor_transpose_t, trig_1


@njit(cache=True, inline="always")
def control_terms_t(theta_hat, c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam, kappa,
                    g):
    """(r, Yθ̂, τ) of one planar2 agent given its trigonometric terms (``trig_1``).

    Returns the 6 scalars r0, r1, y0, y1, tau0, tau1.

    References
    ----------
    Paper eqs. (errors_v), (s_variable), (Y_z1), (tol_c)/(tol_event).
    """
    e0 = q0 - x0
    e1 = q1 - x1
    r0 = dq0 + lam * e0
    r1 = dq1 + lam * e1
    y0, y1 = regressor_theta_t(theta_hat, c1, c2, s2, c12, dq0, dq1,
                               lam * (dq0 - dx0), lam * (dq1 - dx1), lam * e0, lam * e1, g)
    return r0, r1, y0, y1, -kappa * r0 - y0, -kappa * r1 - y1


@njit(cache=True, inline="always")
def control_terms_1(theta_hat, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam, kappa, g):
    """(r, Yθ̂, τ) of one planar2 agent as 6 scalars: r0, r1, y0, y1, tau0, tau1."""
    c1, c2, s2, c12 = trig_1(q0, q1)
    return control_terms_t(theta_hat, c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam,
                           kappa, g)


@njit(cache=True, inline="always")
def adaptation_rate_t(c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam, Gamma, g,
                      out):  # noqa: N803
    """Write θ̂̇ = Γ Yᵀ r (5,) of one planar2 agent into ``out`` (paper eq. (tol_c))."""
    e0 = q0 - x0
    e1 = q1 - x1
    regressor_transpose_t(c1, c2, s2, c12, dq0, dq1, lam * (dq0 - dx0), lam * (dq1 - dx1),
                          lam * e0, lam * e1, g, dq0 + lam * e0, dq1 + lam * e1, out)
    for k in range(out.shape[0]):
        out[k] *= Gamma


@njit(cache=True, inline="always")
def adaptation_rate_1(q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam, Gamma, g, out):  # noqa: N803
    """Write θ̂̇ = Γ Yᵀ r (5,) of one planar2 agent into ``out`` (paper eq. (tol_c))."""
    c1, c2, s2, c12 = trig_1(q0, q1)
    adaptation_rate_t(c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam, Gamma, g, out)


@njit(cache=True)
def control_torques(theta_hat, q, dq, x, dx, lam, kappa, g):
    """Batched controller: arrays (A, ·), gains (A,) → τ (A, 2) (paper eq. (tol_event))."""
    A = q.shape[0]
    out = np.empty((A, 2))
    for k in range(A):
        _, _, _, _, t0, t1 = control_terms_1(theta_hat[k], q[k, 0], q[k, 1], dq[k, 0], dq[k, 1],
                                             x[k, 0], x[k, 1], dx[k, 0], dx[k, 1],
                                             lam[k], kappa[k], g)
        out[k, 0] = t0
        out[k, 1] = t1
    return out


@njit(cache=True)
def adaptation_rates(q, dq, x, dx, lam, Gamma, g):  # noqa: N803
    """Batched adaptation law θ̂̇ = Γ Yᵀ r → (A, 5)."""
    A = q.shape[0]
    out = np.empty((A, 5))
    for k in range(A):
        adaptation_rate_1(q[k, 0], q[k, 1], dq[k, 0], dq[k, 1], x[k, 0], x[k, 1],
                          dx[k, 0], dx[k, 1], lam[k], Gamma[k], g, out[k])
    return out

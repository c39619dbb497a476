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

Controller modes (``ctl``, one code per run, :func:`controller_mode`): what the compiled
kernels apply between step ends:

=====================  ===============================================================
``CTL_HELD``           τ(t_k) = −κ r(t_k) − Y θ̂(t_k) held (Algorithm 1, ``trigger.hold =
                       "torque"``, the paper; also ``periodic``)
``CTL_CONTINUOUS``     −κ r − Y θ̂ at every RK4 stage (Algorithm 2's controller, eq. (tol_event))
``CTL_HELD_MODEL``     −κ r(t) − Y θ̂(t_k): only the model term is held between events,
                       the local damping −κ r runs at every RK4 stage (``trigger.hold =
                       "model"``; the control trigger's κ|ε_z| term is then identically zero)
``CTL_PD``             the P+d baseline (``controller.kind = "pd"``, :func:`pd_law_s`) at
                       every RK4 stage; the agents transmit q, not x
=====================  ===============================================================
"""

from __future__ import annotations

import numpy as np
from numba import njit

from smms.robots.planar2 import regressor_theta_s, regressor_transpose_s, trig_s

CTL_HELD, CTL_CONTINUOUS, CTL_HELD_MODEL, CTL_PD = 0, 1, 2, 3
#: ``trigger.hold``: what Algorithm 1 holds between controller events
HOLDS = ("torque", "model")
#: ``controller.kind``: the paper's adaptive controller, or the P+d baseline
CONTROLLER_KINDS = ("paper", "pd")


def controller_mode(scheme: str, hold: str = "torque", kind: str = "paper") -> int:
    """The controller mode code (``CTL_*``) of a run: ``controller.kind = "pd"`` runs the P+d
    baseline (:func:`pd_law_s`); else ``etcom`` runs the continuous law (eq. (tol_event)) and
    ``etc``/``periodic`` hold τ(t_k) (``hold = "torque"``, eq. (tol_c)) or only its model
    term Y θ̂(t_k) (``hold = "model"``).

    References
    ----------
    Paper eqs. (tol_c), (tol_event); Algorithm 1. ``docs/semantics.md`` (trigger.hold,
    controller.kind).
    """
    if hold not in HOLDS:
        raise ValueError(f"trigger.hold: must be one of {HOLDS}, not {hold!r}")
    if kind not in CONTROLLER_KINDS:
        raise ValueError(f"controller.kind: must be one of {CONTROLLER_KINDS}, not {kind!r}")
    if kind == "pd":
        return CTL_PD
    if scheme == "etcom":
        return CTL_CONTINUOUS
    return CTL_HELD_MODEL if hold == "model" else CTL_HELD


@njit(cache=True, inline="always")
def pd_law_s(h0, h1, h2, h3, h4, c1, c2, s2, c12, q0, q1, dq0, dq1, tg0, tg1, lam, kappa, g):
    """The P+d baseline of one planar2 agent: ``(τ0, τ1)``.

    ``τ = −K_d q̇ − K_p (q − q_d) + Ĝ(q)`` with ``K_d = κ``, ``K_p = κ λ`` (the stiffness and
    damping the paper's controller puts between an arm and its virtual system, so both
    controllers have the same gains), ``q_d`` the received target (the master: the mean of the
    slaves' last received positions q̂_si(t − T_s); slave i: the master's last received
    position q̄_m(t − T_m) plus γ_i) and ``Ĝ(q) = −Y(q, 0, 0, 0) θ̂`` the gravity torque of the
    fixed estimate θ̂ (no adaptation: Γ = 0). Written as ``−κ (q̇ + λ (q − q_d)) − Y(q, 0, 0, 0)
    θ̂``: the paper's −κ r − Y θ̂ with the virtual system replaced by the received position and
    the reference terms dropped.

    References
    ----------
    The P+d scheme of SMMS teleoperation under RR/TOD scheduling that the paper builds on (its
    reference li2019bilateral: Y. Li, K. Liu, W. He, Y. Yin, R. Johansson, K. Zhang, "Bilateral
    teleoperation of multiple robots under scheduling communication", IEEE Trans. Control Syst.
    Technol. 28(5), 2020; the paper's Remark after Theorem 2), itself the P+d of E. Nuño,
    L. Basañez, R. Ortega, M. W. Spong, "Position tracking for non-linear teleoperators with
    variable time delay", Int. J. Robot. Res. 28(7), 2009: P on delayed position errors,
    damping on the arm's own velocity, gravity compensated. Property P6 for Ĝ.
    """
    y0, y1 = regressor_theta_s(h0, h1, h2, h3, h4, c1, c2, s2, c12, 0.0, 0.0, 0.0, 0.0, 0.0,
                               0.0, g)
    return (-kappa * (dq0 + lam * (q0 - tg0)) - y0, -kappa * (dq1 + lam * (q1 - tg1)) - y1)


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

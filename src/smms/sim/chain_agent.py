r"""One agent of the robot-generic engine: its RK4 step and its step-end outputs.

The per-agent half of :mod:`smms.sim.chain_engine` (which owns the loop, the network and the
bookkeeping): the simulator calls these functions for every agent, a live node
(:mod:`smms.sim.agents`) for its own. State row of agent k: ``q | q̇ | x | ẋ | θ̂`` (n, n, n, n, p).

References
----------
Paper eqs. (1)-(2) (plants), (virtual_m_c), (virtual_si_c) (virtual systems), (tol_c),
(tol_event) (controllers, adaptation), (eq:event_iota1) (the control trigger's state part).
"""

from __future__ import annotations

import math

from numba import njit

from smms.laws.control import CTL_CONTINUOUS, CTL_HELD_MODEL, CTL_PD
from smms.laws.observers import observer_accel
from smms.laws.triggers import control_trigger_part
from smms.numerics import NO_REFCOUNT
from smms.plants.physics import friction_torque, stop_torque
from smms.robots.chain import (
    backward_pass,
    cholesky_solve,
    forward_pass,
    kinematics,
    mass_matrix,
    regressor_transpose,
)
from smms.sim.lanes import _wall_1

OPK_NONE, OPK_SPRING, OPK_PULSE = 0, 1, 2


@njit(cache=True, inline="always")
def state_slices(S, k, n):  # noqa: N803
    """Views (q, q̇, x, ẋ, θ̂) of agent k's state row."""
    row = S[k]
    return row[0:n], row[n:2 * n], row[2 * n:3 * n], row[3 * n:4 * n], row[4 * n:]


# --------------------------------------------------------------------------- one agent
@njit(**NO_REFCOUNT)
def _controller_args(q, dq, x, dx, lam, w):
    """Fill w.a = λ(q̇ − ẋ), w.b = λ e and w.rr = r = q̇ + λ e (eqs. (errors_v), (s_variable))."""
    for j in range(q.shape[0]):
        e = q[j] - x[j]
        w.a[j] = lam[j] * (dq[j] - dx[j])
        w.b[j] = lam[j] * e
        w.rr[j] = dq[j] + w.b[j]


@njit(**NO_REFCOUNT, inline="always")
def _controller_torque(ch, cst, agp, k, s, held_tau, target, ctl, with_plant, w):
    """The controller at state ``s``: τ into ``w.u`` by the controller mode ``ctl``
    (:mod:`smms.laws.control`): the held τ(t_k) (eq. (tol_c)), the continuous −κ r − Yθ̂ (eq.
    (tol_event)), the held model term: −κ r − Yθ̂(t_k) (``trigger.hold = "model"``), or the P+d
    baseline towards the received ``target`` (``controller.kind = "pd"``,
    :func:`smms.laws.control.pd_law_s`: −κ (q̇ + λ (q − q_d)) − Y(q, 0, 0, 0) θ̂); with the forward
    pass the adaptation law reads; ``with_plant`` also prepares the plant's pass."""
    n = held_tau.shape[0]
    p = agp.theta.shape[1]
    q = s[0:n]
    dq = s[n:2 * n]
    x = s[2 * n:3 * n]
    dx = s[3 * n:4 * n]
    kap = agp.kappa[k]
    _controller_args(q, dq, x, dx, agp.lam[k], w)
    if ctl == CTL_PD:  # Y(q, q̇, 0, 0) θ̂ = −Ĝ(q): no reference terms (Γ = 0: no adaptation)
        for i in range(n):
            w.a[i] = 0.0
            w.b[i] = 0.0
    kinematics(ch, q, w)
    forward_pass(ch, w, dq, w.a, w.b, w.rr, cst.g0c, cst.g0p, with_plant)
    if ctl == CTL_PD:
        backward_pass(ch, w, s[4 * n:4 * n + p], w.ar, w.vr, w.fc, w.a, w.u)  # −Ĝ(q)
        lam = agp.lam[k]
        for i in range(n):
            w.u[i] = -kap[i] * (dq[i] + lam[i] * (q[i] - target[i])) - w.u[i]
    elif ctl == CTL_CONTINUOUS:
        backward_pass(ch, w, s[4 * n:4 * n + p], w.ar, w.vr, w.fc, w.a, w.u)  # Y θ̂
        for i in range(n):
            w.u[i] = -kap[i] * w.rr[i] - w.u[i]
    elif ctl == CTL_HELD_MODEL:  # held −Yθ̂(t_k), −κ r now
        for i in range(n):
            w.u[i] = held_tau[i] - kap[i] * w.rr[i]
    else:
        for i in range(n):
            w.u[i] = held_tau[i]


@njit(**NO_REFCOUNT, inline="always")
def _controller_rates(ch, cst, agp, k, s, held_tau, target, ctl, with_plant, w, out):
    """:func:`_controller_torque`, then the adaptation law θ̂̇ = Γ Yᵀ r into ``out[4n:]``
    ((tol_c))."""
    _controller_torque(ch, cst, agp, k, s, held_tau, target, ctl, with_plant, w)
    n = held_tau.shape[0]
    p = agp.theta.shape[1]
    th_rate = out[4 * n:4 * n + p]
    regressor_transpose(ch, w, w.a, w.rr, th_rate)
    gam = agp.Gamma[k]
    for c in range(p):
        th_rate[c] *= gam


@njit(**NO_REFCOUNT, inline="always")
def _applied_torque(agp, op, k, q, dq, stage, j, walls, w):
    """``w.y`` = sat(τ) (``w.u`` clipped to τ̄ = min(τ_max, effort limit), per joint) plus
    disturbance, (``walls``) the joint-space walls and (master) the operator's force: the
    plant's input of eqs. (1)-(2); then the plant's unmodelled physics (:func:`_plant_terms`)."""
    n = q.shape[0]
    on = stage[j, 1] if k == 0 else 0.0
    pl = agp.plant
    for i in range(n):
        lim = pl.effort[k, i]
        f = agp.dist_amp[k, i] * stage[j, 0]
        if walls:
            wl = agp.walls[k, i]
            f += _wall_1(q[i], dq[i], wl[0], wl[1], wl[2], wl[3])
        if on != 0.0:
            f += on * (stage[j, 2 + i] + op.K[i] * (stage[j, 2 + n + i] - q[i])
                       - op.B[i] * dq[i])
        w.y[i] = min(max(w.u[i], -lim), lim) + f
    if walls and (pl.friction or pl.joint_stops):
        _plant_terms(pl, k, q, dq, w)


@njit(**NO_REFCOUNT, inline="always")
def _plant_terms(pl, k, q, dq, w):
    """The plant's unmodelled physics (:mod:`smms.plants.physics`) into ``w.y``: − τ_f(q̇)
    (friction) and the joint stops; integrated plants only (an external plant has its own)."""
    for i in range(q.shape[0]):
        if pl.friction:
            fr = pl.fric[k, i]
            w.y[i] -= friction_torque(dq[i], fr[0], fr[1], fr[2])
        if pl.joint_stops:
            st = pl.stops[k, i]
            w.y[i] += stop_torque(q[i], dq[i], st[0], st[1], st[2], st[3])


@njit(**NO_REFCOUNT, inline="always")
def _observer_rates(agp, k, s, target, n, out):
    """ẋ and ẍ of the virtual system ((virtual_m_c) / (virtual_si_c)) into ``out[2n:4n]``."""
    al = agp.alpha[k]
    be = agp.beta[k]
    kap = agp.kappa[k]
    for i in range(n):
        out[2 * n + i] = s[3 * n + i]
        out[3 * n + i] = observer_accel(s[2 * n + i], s[3 * n + i], s[i], target[i], al, kap[i],
                                        be)


@njit(**NO_REFCOUNT)
def agent_rhs(ch, cst, agp, op, k, s, held_tau, target, stage, j, ctl, w, out):
    """dS/dt of agent k at state ``s`` (4n + p) into ``out``: plant (eqs. (1)-(2), τ + f + d),
    virtual system ((virtual_m_c) / (virtual_si_c)), adaptation θ̂̇ = Γ Yᵀ r ((tol_c)).

    ``held_tau`` is the held value (τ(t_k), eq. (tol_c), or −Yθ̂(t_k)), ``ctl`` the controller
    mode (:func:`_controller_torque`);
    ``target`` the agent's virtual-system target; ``stage[j]`` the time-only inputs of this
    RK4 stage (disturbance envelope, operator on, F (n), reference (n)).
    """
    n = held_tau.shape[0]
    q = s[0:n]
    dq = s[n:2 * n]
    pl = agp.plant
    if pl.sensing:  # the controller reads the measured q (held over the step), the plant moves
        sm = _sensed_row(pl, k, s, n)
        _controller_rates(ch, cst, agp, k, sm, held_tau, target, ctl, False, w, out)
        kinematics(ch, q, w)  # the plant's pass at the true q
        forward_pass(ch, w, dq, w.a, w.b, w.rr, cst.g0c, cst.g0p, True)
    else:
        sm = s
        _controller_rates(ch, cst, agp, k, s, held_tau, target, ctl, True, w, out)
    _applied_torque(agp, op, k, q, dq, stage, j, True, w)
    # the plant: C q̇ + G (b = q̇, true θ), then M q̈ = u − C q̇ − G
    th = agp.theta[k]
    backward_pass(ch, w, th, w.arp, w.v, w.fp, w.zero, w.qdd)
    mass_matrix(ch, w, th, w.M)
    for i in range(n):
        w.qdd[i] = w.y[i] - w.qdd[i]
    cholesky_solve(w.M, w.L, w.qdd, out[n:2 * n])
    for i in range(n):
        out[i] = dq[i]
    _observer_rates(agp, k, sm, target, n, out)


@njit(**NO_REFCOUNT, inline="always")
def _sensed_row(pl, k, s, n):
    """``s`` with its q replaced by the measured q of agent k (:func:`smms.plants.physics.sense`),
    in the plant's scratch row."""
    sm = pl.scr
    for c in range(s.shape[0]):
        sm[c] = s[c]
    for i in range(n):
        sm[i] = pl.qm[k, i]
    return sm


@njit(**NO_REFCOUNT)
def measured_input(ch, cst, agp, op, k, S, held_tau, target, stage, ctl, w):  # noqa: N803
    """The plant input to hold over the coming period when the plant is measured, not
    integrated (:mod:`smms.plants.interface`): τ at the row's (measured) state — τ(t_k), or
    the continuous law at t — saturated, plus disturbance and the master's operator force at
    the period's start; no walls (the external plant has its own). Returned in ``w.y``."""
    row = S[k]
    n = held_tau.shape[0]
    _controller_torque(ch, cst, agp, k, row, held_tau, target, ctl, False, w)
    _applied_torque(agp, op, k, row[0:n], row[n:2 * n], stage, 0, False, w)


@njit(**NO_REFCOUNT)
def controller_step(ch, cst, agp, k, S, held_tau, target, q1, dq1, ctl, w, scr):  # noqa: N803
    """One RK4 step of agent k's controller states (x, ẋ, θ̂) driven by a measured plant.

    The row holds the measured (q, q̇) at t; ``q1``, ``dq1`` are the measurements at t + dt.
    The stages see (q, q̇) interpolated linearly between the two samples (exact at the ends,
    second order at the midpoint); the virtual system ((virtual_m_c) / (virtual_si_c)) and
    the adaptation law ((tol_c)) are the functions :func:`agent_rhs` integrates. On return the
    row holds (q1, q̇1, x, ẋ, θ̂) at t + dt.
    """
    row = S[k]
    m = row.shape[0]
    n = held_tau.shape[0]
    dt = cst.dt
    ks = (scr.k1, scr.k2, scr.k3, scr.k4)
    for c in range(m):
        scr.s[c] = row[c]
    for st in range(4):
        if st > 0:
            h = 0.5 * dt if st < 3 else dt
            f = 0.5 if st < 3 else 1.0  # fraction of the period at this stage
            for i in range(n):
                scr.s[i] = row[i] + f * (q1[i] - row[i])
                scr.s[n + i] = row[n + i] + f * (dq1[i] - row[n + i])
            prev = ks[st - 1]
            for c in range(2 * n, m):
                scr.s[c] = row[c] + h * prev[c]
        out = ks[st]
        _controller_rates(ch, cst, agp, k, scr.s, held_tau, target, ctl, False, w, out)
        _observer_rates(agp, k, scr.s, target, n, out)
    sixth = dt / 6.0
    for c in range(2 * n, m):
        row[c] = row[c] + sixth * (scr.k1[c] + 2.0 * scr.k2[c] + 2.0 * scr.k3[c] + scr.k4[c])
    for i in range(n):
        row[i] = q1[i]
        row[n + i] = dq1[i]


@njit(**NO_REFCOUNT)
def agent_step(ch, cst, agp, op, k, S, held_tau, target, stage, ctl, w, scr):  # noqa: N803
    """One classic RK4 step of agent k's row ``S[k]`` (in place), inputs held over the step."""
    row = S[k]
    m = row.shape[0]
    dt = cst.dt
    half = 0.5 * dt
    agent_rhs(ch, cst, agp, op, k, row, held_tau, target, stage, 0, ctl, w, scr.k1)
    for c in range(m):
        scr.s[c] = row[c] + half * scr.k1[c]
    agent_rhs(ch, cst, agp, op, k, scr.s, held_tau, target, stage, 1, ctl, w, scr.k2)
    for c in range(m):
        scr.s[c] = row[c] + half * scr.k2[c]
    agent_rhs(ch, cst, agp, op, k, scr.s, held_tau, target, stage, 1, ctl, w, scr.k3)
    for c in range(m):
        scr.s[c] = row[c] + dt * scr.k3[c]
    agent_rhs(ch, cst, agp, op, k, scr.s, held_tau, target, stage, 2, ctl, w, scr.k4)
    sixth = dt / 6.0
    for c in range(m):
        row[c] = row[c] + sixth * (scr.k1[c] + 2.0 * scr.k2[c] + 2.0 * scr.k3[c] + scr.k4[c])


@njit(**NO_REFCOUNT)
def step_end_outputs(ch, cst, agp, k, ags, target, w):
    """Agent k's step-end quantities: r, Yθ̂, the τ an update would apply (eq. (tol_c)), the
    state part of ι_z with the per-joint generalization ‖K ε_z‖ of κ|ε_z| (eq.
    (eq:event_iota1)), and Σ|S| (divergence screen). With ``trigger.hold = "model"``
    (``cst.ctl``) an update would hold −Yθ̂ and ε_z ≡ 0 (−κ r is never held); with
    ``controller.kind = "pd"`` the τ is the P+d law towards ``target`` (logged only)."""
    n = ags.tau.shape[1]
    p = agp.theta.shape[1]
    q, dq, x, dx, th_hat = state_slices(ags.S, k, n)
    if agp.plant.sensing:  # the controller reads the measured q
        q = agp.plant.qm[k]
    kap = agp.kappa[k]
    model_hold = cst.ctl == CTL_HELD_MODEL
    _controller_args(q, dq, x, dx, agp.lam[k], w)
    kinematics(ch, q, w)
    forward_pass(ch, w, dq, w.a, w.b, w.rr, cst.g0c, cst.g0p, False)
    backward_pass(ch, w, th_hat, w.ar, w.vr, w.fc, w.a, w.u)
    rho2 = 0.0
    keps2 = 0.0
    r2 = 0.0
    for i in range(n):
        r = w.rr[i]
        y = w.u[i]
        ags.r_end[k, i] = r
        ags.y_end[k, i] = y
        d = y - ags.yk[k, i]
        rho2 += d * d
        if model_hold:
            ags.tau_end[k, i] = -y
        else:
            ags.tau_end[k, i] = -kap[i] * r - y
            e = kap[i] * (r - ags.rk[k, i])
            keps2 += e * e
        r2 += r * r
    ags.iota[k] = control_trigger_part(math.sqrt(rho2), math.sqrt(keps2), math.sqrt(r2), 1.0,
                                       agp.sigma[k])
    acc = 0.0
    row = ags.S[k]
    for c in range(4 * n + p):
        acc += abs(row[c])
    ags.absum[k] = acc
    if cst.ctl == CTL_PD:
        if agp.plant.sensing:  # the P+d law reads the measured q too
            row = _sensed_row(agp.plant, k, row, n)
        _controller_torque(ch, cst, agp, k, row, ags.tau[k], target, CTL_PD, False, w)
        for i in range(n):
            ags.tau_end[k, i] = w.u[i]


@njit(cache=True, inline="always")
def take_update(ags, k):
    """A controller event of agent k (eq. (event1)): hold the step-end τ, store Yθ̂(t_k) and
    r(t_k) that ρ_z and ε_z are measured from."""
    for i in range(ags.tau.shape[1]):
        ags.tau[k, i] = ags.tau_end[k, i]
        ags.yk[k, i] = ags.y_end[k, i]
        ags.rk[k, i] = ags.r_end[k, i]


# --------------------------------------------------------------------------- time-only inputs
@njit(**NO_REFCOUNT)
def stage_inputs(cst, op, t, stage):
    """The time-only inputs at the stage times t, t + dt/2, t + dt: disturbance envelope
    e^{−decay τ} sin(2π f τ + φ), and the operator: on (0/1), force F (pulse), reference
    (spring: centre + amplitude sin(2π f (τ − t_on) + phase), active t_on ≤ τ ≤ t_off)."""
    n = op.K.shape[0]
    for j in range(3):
        tj = t + 0.5 * cst.dt * j
        stage[j, 0] = math.exp(-cst.d_decay * tj) * math.sin(
            2.0 * math.pi * cst.d_freq * tj + cst.d_phase)
        active = cst.op_kind != OPK_NONE and cst.op_ton <= tj <= cst.op_toff
        stage[j, 1] = 1.0 if active else 0.0
        for i in range(n):
            stage[j, 2 + i] = 0.0
            stage[j, 2 + n + i] = 0.0
        if not active:
            continue
        if cst.op_kind == OPK_SPRING:
            wt = 2.0 * math.pi * cst.op_freq * (tj - cst.op_ton)
            for i in range(n):
                stage[j, 2 + n + i] = op.center[i] + op.amp[i] * math.sin(wt + op.phase[i])
        else:
            sn = math.sin(math.pi * (tj - cst.op_ton) / (cst.op_toff - cst.op_ton))
            for i in range(n):
                stage[j, 2 + i] = op.amp[i] * sn * sn


@njit(cache=True, inline="always")
def state_abs_sum(ags, k):
    """Σ|S| of agent k into ``ags.absum`` (the divergence screen, without the controller
    outputs)."""
    acc = 0.0
    row = ags.S[k]
    for c in range(row.shape[0]):
        acc += abs(row[c])
    ags.absum[k] = acc

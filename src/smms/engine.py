r"""The compiled hybrid loop: RK4 over every agent, held inputs, and the step-end checks of
triggers, transmissions and controller updates (the DESIGN discrete-time contract).

All state lives in arrays owned by the caller (:class:`~smms.simulate.EngineState`);
:func:`run_chunk` advances it from one step index to another, so long runs can be chunked for
progress reporting and resumed. No Python objects and no allocation per step.

Discrete-time contract (DESIGN §1, ``docs/semantics.md``): base step ``dt``; classic RK4 on
(q, q̇, x, ẋ, θ̂); held torques and every received value are evaluated at the step start and
held over the step; delays are evaluated at the step start; triggers, transmissions and
controller updates are evaluated at step ends (master first, then the slave side); at t = 0
both channels transmit and every controller computes its first torque.

Layout: structure of arrays with the agent axis last — ``S[c, k]`` is quantity ``c`` of
agent ``k`` (0 = master, 1..N = slaves) — and a branch-free per-agent right-hand side
(:func:`_agent_rates`, using a polynomial sin/cos). For many agents (A ≥ :data:`PAR_MIN`) the
right-hand side runs as a Numba parallel loop, which LLVM vectorizes (its arrays are marked
non-aliasing) and spreads over the threads Numba is allowed (``numba.set_num_threads``); for a
few agents a plain loop avoids the thread-pool call overhead (~2 µs)::

    c:  0 q0   1 q1   2 dq0   3 dq1   4 x0   5 x1   6 dx0   7 dx1   8..12 θ̂0..θ̂4

The master's received mean of the slaves' held values is kept incrementally (O(1) per
arrival); TOD and Round-Robin change one held value per instant.
"""

from __future__ import annotations

import math

from numba import njit, prange

from smms.control import adaptation_law_s, control_law_s
from smms.network import (
    P_ALL,
    P_RANDOM,
    P_RR,
    delay_at,
    ring_push,
    ring_ready,
    rr_pick,
    tod_pick,
    xorshift_uniform,
)
from smms.observers import observer_accel
from smms.robots.planar2 import forward_dynamics_s, trig_s
from smms.triggers import (
    comm_trigger,
    control_trigger,
    control_trigger_part,
    heartbeat_due,
    periodic_due,
)

PAR_MIN = 12
NQ = 2
NP = 5
NS = 8 + NP
# gains rows (per agent)
G_KAPPA, G_LAM, G_GAMMA, G_ALPHA, G_BETA, G_SIGMA, G_EPS, G_NU, G_C, G_TAUMAX = range(10)
NGAINS = 10
# float config
F_DT, F_G, F_EPSC, F_NUC, F_PM, F_PS, F_BETAM, F_DIVLIM, F_DFREQ, F_DDECAY, F_DPHASE = range(11)
NFCFG = 11
# int config
(I_SCHEME, I_PROTOCOL, I_HSTEPS, I_LOGEVERY, I_HEARTBEAT, I_OPKIND, I_DKF, I_DKB,
 I_SATURATE, I_NAGENTS, I_FORCES, I_NU_UNIFORM) = range(12)
NICFG = 12
SCHEME_ETC, SCHEME_ETCOM, SCHEME_PERIODIC = 0, 1, 2
SCHEMES = ("etc", "etcom", "periodic")
# int state
(S_STEP, S_LASTSLAVE, S_KSLAVE, S_FHEAD, S_FTAIL, S_BHEAD, S_BTAIL, S_NEV, S_PTRF, S_PTRB,
 S_STATUS, S_BADSTEP, S_BADAGENT, S_BADQTY, S_RNG, S_LOGROW) = range(16)
NISTATE = 16
STATUS_OK, STATUS_DIVERGED, STATUS_OVERFLOW = 0, 1, 2
QUANTITIES = ("q", "q", "dq", "dq", "x", "x", "dx", "dx",
              "theta_hat", "theta_hat", "theta_hat", "theta_hat", "theta_hat")
# event kinds
EV_CONTROL, EV_FORWARD, EV_BACKWARD = 0, 1, 2
# channel statistics columns: [count, last_t, min, max, sum]
ST_COUNT, ST_LAST, ST_MIN, ST_MAX, ST_SUM = range(5)
# operator columns
(OP_K0, OP_K1, OP_B0, OP_B1, OP_A0, OP_A1, OP_FREQ, OP_PH0, OP_PH1, OP_C0, OP_C1,
 OP_TON, OP_TOFF) = range(13)
NOP = 13
OPK_NONE, OPK_SPRING, OPK_PULSE = 0, 1, 2
# rows of the per-agent wall / disturbance array ``wallp``: per joint j, rows 4j..4j+3 are
# the wall's position, side (+1 upper, −1 lower), stiffness K (0: no wall), damping B;
# rows 8, 9 the disturbance amplitudes of joints 1, 2
NWALLP = 10
NSTAGE = 6
NCUR = 8


# --------------------------------------------------------------------------- forces
@njit(cache=True)
def _operator_terms(op, kind, t):
    """Time-only part of the operator force f_m at time t: (F0, F1, ref0, ref1, on).

    The force is ``on · (F + K (ref − q) − B q̇)``: a spring–damper human pulling the master
    along ``ref(t) = center + amplitude sin(2π f (t − t_on) + phase)`` for t_on ≤ t ≤ t_off
    (finite energy), or a smooth pulse ``F = amplitude sin²(π (t − t_on)/width)`` (K = B = 0).
    """
    if kind == OPK_NONE or t < op[OP_TON] or t > op[OP_TOFF]:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if kind == OPK_SPRING:
        w = 2.0 * math.pi * op[OP_FREQ] * (t - op[OP_TON])
        return (0.0, 0.0, op[OP_C0] + op[OP_A0] * math.sin(w + op[OP_PH0]),
                op[OP_C1] + op[OP_A1] * math.sin(w + op[OP_PH1]), 1.0)
    sn = math.sin(math.pi * (t - op[OP_TON]) / (op[OP_TOFF] - op[OP_TON]))
    return op[OP_A0] * sn * sn, op[OP_A1] * sn * sn, 0.0, 0.0, 1.0


@njit(cache=True)
def _stage_inputs(t, dt, op, opkind, fcfg, stage):
    """Per-stage, time-only inputs for the stage times t, t + dt/2, t + dt: the disturbance
    envelope e^{−decay τ} sin(2π f τ + φ) and the operator terms (:func:`_operator_terms`)."""
    for j in range(3):
        tj = t + 0.5 * dt * j
        stage[j, 0] = math.exp(-fcfg[F_DDECAY] * tj) * math.sin(
            2.0 * math.pi * fcfg[F_DFREQ] * tj + fcfg[F_DPHASE])
        f0, f1, r0, r1, on = _operator_terms(op, opkind, tj)
        stage[j, 1] = f0
        stage[j, 2] = f1
        stage[j, 3] = r0
        stage[j, 4] = r1
        stage[j, 5] = on


@njit(cache=True, inline="always")
def _wall_1(q, dq, pos, side, K, B):  # noqa: N803
    """Joint-space wall force, branch-free: a stiff spring–damper that only pushes back
    (K = 0: no wall)."""
    pen = (q - pos) * side
    inside = pen > 0.0
    f = -K * pen - B * dq * side
    f = min(f, 0.0) if inside else 0.0
    return f * side


@njit(cache=True, inline="always")
def _rhs(s, p, w, u, e, g, continuous):
    """dS/dt of one agent as a 13-tuple: plant (eqs. (1)-(2) with τ + f + d), virtual system
    (eqs. (virtual_m_c), (virtual_si_c)), controller ((tol_c) held or (tol_event) continuous)
    and adaptation law θ̂̇ = Γ Yᵀ r.

    ``s`` state (13), ``p`` parameters (θ (5), λ, κ, α, β, Γ, τ_max), ``w`` walls and
    disturbance (pos, side, K, B per joint, amplitude (2)), ``u`` held inputs (τ (2), received
    target (2), operator K (2), B (2), is-master), ``e`` stage inputs (env, F (2), ref (2), on).
    """
    q0, q1, dq0, dq1, x0, x1, dx0, dx1, h0, h1, h2, h3, h4 = s
    t0, t1, t2, t3, t4, lam, kappa, alpha, beta, gam, lim = p
    c1, c2, s2, c12 = trig_s(q0, q1)
    # the controller's τ (continuous, eq. (tol_event)) or the held τ(t_k) (eq. (tol_c)); the
    # regressor product is dead code for held torques and compiled away
    tc0, tc1, r0, r1, _, _, a0, a1, b0, b1 = control_law_s(
        h0, h1, h2, h3, h4, c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam, kappa, g)
    if continuous:
        v0 = tc0
        v1 = tc1
    else:
        v0 = u[0]
        v1 = u[1]
    on = u[8] * e[5]
    f0 = w[8] * e[0] + _wall_1(q0, dq0, w[0], w[1], w[2], w[3]) + on * (
        e[1] + u[4] * (e[3] - q0) - u[6] * dq0)
    f1 = w[9] * e[0] + _wall_1(q1, dq1, w[4], w[5], w[6], w[7]) + on * (
        e[2] + u[5] * (e[4] - q1) - u[7] * dq1)
    v0 = min(max(v0, -lim), lim) + f0
    v1 = min(max(v1, -lim), lim) + f1
    dd0, dd1 = forward_dynamics_s(t0, t1, t2, t3, t4, c1, c2, s2, c12, dq0, dq1, v0, v1, g)
    w0, w1, w2, w3, w4 = adaptation_law_s(c1, c2, s2, c12, dq0, dq1, a0, a1, b0, b1, r0, r1,
                                          gam, g)
    return (dq0, dq1, dd0, dd1, dx0, dx1,
            observer_accel(x0, dx0, q0, u[2], alpha, kappa, beta),
            observer_accel(x1, dx1, q1, u[3], alpha, kappa, beta),
            w0, w1, w2, w3, w4)


@njit(cache=True, inline="always")
def _axpy(s, a, k):
    """s + a·k for 13-tuples."""
    return (s[0] + a * k[0], s[1] + a * k[1], s[2] + a * k[2], s[3] + a * k[3],
            s[4] + a * k[4], s[5] + a * k[5], s[6] + a * k[6], s[7] + a * k[7],
            s[8] + a * k[8], s[9] + a * k[9], s[10] + a * k[10], s[11] + a * k[11],
            s[12] + a * k[12])


@njit(cache=True, inline="always")
def _agent_step(k, S, theta, gains, tau, target, wallp, op, stage, dt, g, continuous):
    """One classic RK4 step of agent k, in registers. Agents are independent within a step:
    received values are held over it and external forces depend on the agent's own state."""
    s = (S[0, k], S[1, k], S[2, k], S[3, k], S[4, k], S[5, k], S[6, k], S[7, k], S[8, k],
         S[9, k], S[10, k], S[11, k], S[12, k])
    p = (theta[0, k], theta[1, k], theta[2, k], theta[3, k], theta[4, k], gains[G_LAM, k],
         gains[G_KAPPA, k], gains[G_ALPHA, k], gains[G_BETA, k], gains[G_GAMMA, k],
         gains[G_TAUMAX, k])
    w = (wallp[0, k], wallp[1, k], wallp[2, k], wallp[3, k], wallp[4, k], wallp[5, k],
         wallp[6, k], wallp[7, k], wallp[8, k], wallp[9, k])
    master = 1.0 if k == 0 else 0.0
    u = (tau[0, k], tau[1, k], target[0, k], target[1, k], op[OP_K0], op[OP_K1], op[OP_B0],
         op[OP_B1], master)
    e0 = (stage[0, 0], stage[0, 1], stage[0, 2], stage[0, 3], stage[0, 4], stage[0, 5])
    e1 = (stage[1, 0], stage[1, 1], stage[1, 2], stage[1, 3], stage[1, 4], stage[1, 5])
    e2 = (stage[2, 0], stage[2, 1], stage[2, 2], stage[2, 3], stage[2, 4], stage[2, 5])
    half = 0.5 * dt
    k1 = _rhs(s, p, w, u, e0, g, continuous)
    k2 = _rhs(_axpy(s, half, k1), p, w, u, e1, g, continuous)
    k3 = _rhs(_axpy(s, half, k2), p, w, u, e1, g, continuous)
    k4 = _rhs(_axpy(s, dt, k3), p, w, u, e2, g, continuous)
    sixth = dt / 6.0
    S[0, k] = s[0] + sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    S[1, k] = s[1] + sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    S[2, k] = s[2] + sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    S[3, k] = s[3] + sixth * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    S[4, k] = s[4] + sixth * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
    S[5, k] = s[5] + sixth * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
    S[6, k] = s[6] + sixth * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
    S[7, k] = s[7] + sixth * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7])
    S[8, k] = s[8] + sixth * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8])
    S[9, k] = s[9] + sixth * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9])
    S[10, k] = s[10] + sixth * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10])
    S[11, k] = s[11] + sixth * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11])
    S[12, k] = s[12] + sixth * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12])


@njit(cache=True, inline="always")
def _agent_end(k, S, gains, g, yk, rk, cur):
    """Step-end quantities of agent k: r, Yθ̂, the τ an update would apply, the state-
    dependent part of ι_z (eq. (eq:event_iota1)) and Σ|S| for the divergence check."""
    r0, r1, y0, y1, t0, t1 = _control_terms(S, k, gains, g)
    p0 = y0 - yk[0, k]
    p1 = y1 - yk[1, k]
    e0 = r0 - rk[0, k]
    e1 = r1 - rk[1, k]
    cur[0, k] = r0
    cur[1, k] = r1
    cur[2, k] = y0
    cur[3, k] = y1
    cur[4, k] = t0
    cur[5, k] = t1
    cur[6, k] = control_trigger_part(math.sqrt(p0 * p0 + p1 * p1), math.sqrt(e0 * e0 + e1 * e1),
                                     math.sqrt(r0 * r0 + r1 * r1), gains[G_KAPPA, k],
                                     gains[G_SIGMA, k])
    acc = 0.0
    for c in range(NS):
        acc += abs(S[c, k])
    cur[7, k] = acc


@njit(cache=True)
def _step_agents(S, theta, gains, tau, target, wallp, op, stage, dt, g, continuous, yk, rk,
                 cur):
    """RK4 step and step-end quantities of every agent, one plain loop (few agents)."""
    for k in range(S.shape[1]):
        _agent_step(k, S, theta, gains, tau, target, wallp, op, stage, dt, g, continuous)
        _agent_end(k, S, gains, g, yk, rk, cur)


@njit(cache=True, parallel=True)
def _step_agents_par(S, theta, gains, tau, target, wallp, op, stage, dt, g, continuous, yk,
                     rk, cur):
    """As :func:`_step_agents`, as a parallel loop that LLVM vectorizes (many agents)."""
    for k in prange(S.shape[1]):
        _agent_step(k, S, theta, gains, tau, target, wallp, op, stage, dt, g, continuous)
        _agent_end(k, S, gains, g, yk, rk, cur)


@njit(cache=True, inline="always")
def _control_terms(S, k, gains, g):
    """(r, Yθ̂, τ) of agent k at state S: eqs. (errors_v), (s_variable), (Y_z1), (tol_c)."""
    q0 = S[0, k]
    q1 = S[1, k]
    c1, c2, s2, c12 = trig_s(q0, q1)
    t0, t1, r0, r1, y0, y1, _, _, _, _ = control_law_s(
        S[8, k], S[9, k], S[10, k], S[11, k], S[12, k], c1, c2, s2, c12, q0, q1, S[2, k],
        S[3, k], S[4, k], S[5, k], S[6, k], S[7, k], gains[G_LAM, k], gains[G_KAPPA, k], g)
    return r0, r1, y0, y1, t0, t1


@njit(cache=True, inline="always")
def _controller_update(S, k, gains, g, tau, yk, rk):
    """Recompute agent k's torque from its current state (an event of eq. (event1)); store the
    values at t_k that ρ_z and ε_z are measured from."""
    r0, r1, y0, y1, t0, t1 = _control_terms(S, k, gains, g)
    tau[0, k] = t0
    tau[1, k] = t1
    yk[0, k] = y0
    yk[1, k] = y1
    rk[0, k] = r0
    rk[1, k] = r1


# --------------------------------------------------------------------------- bookkeeping
@njit(cache=True, inline="always")
def _stat_add(st, row, t):
    """Update inter-event statistics [count, last, min, max, sum] of one agent / channel."""
    if st[row, ST_COUNT] > 0:
        d = t - st[row, ST_LAST]
        if d < st[row, ST_MIN]:
            st[row, ST_MIN] = d
        if d > st[row, ST_MAX]:
            st[row, ST_MAX] = d
        st[row, ST_SUM] += d
    st[row, ST_COUNT] += 1
    st[row, ST_LAST] = t


@njit(cache=True, inline="always")
def _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, t, agent, kind, slave):
    n = ist[S_NEV]
    if n < ev_t.shape[0]:
        ev_t[n] = t
        ev_agent[n] = agent
        ev_kind[n] = kind
        ev_slave[n] = slave
    ist[S_NEV] = n + 1


@njit(cache=True)
def _slave_instant(S, A, t, step, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step, bbuf_slave,
                   bbuf_val, bptr, picks, st_b, ev_t, ev_agent, ev_kind, ev_slave):
    """A slave-side instant s_k: sample every slave, let the protocol pick, send
    (eqs. (updating_x_sk), (weighting_matrices), (greatest_error))."""
    N = A - 1
    protocol = icfg[I_PROTOCOL]
    for i in range(N):
        eta[i, 0] = xhat[i, 0] - S[4, i + 1]
        eta[i, 1] = xhat[i, 1] - S[5, i + 1]
        xbar_s[i, 0] = S[4, i + 1]
        xbar_s[i, 1] = S[5, i + 1]
    kk = ist[S_KSLAVE]
    if protocol == P_ALL:
        for i in range(N):
            xhat[i, 0] = S[4, i + 1]
            xhat[i, 1] = S[5, i + 1]
            if not ring_push(bbuf_step, bbuf_slave, bbuf_val, bptr, step, i,
                             xhat[i, 0], xhat[i, 1]):
                return False
            picks[i] += 1
        pick = -2
    else:
        if protocol == P_RR:
            i = rr_pick(kk, N)
        elif protocol == P_RANDOM:
            i = min(int(xorshift_uniform(ist, S_RNG) * N), N - 1)
        else:
            i = tod_pick(eta, Q)
        xhat[i, 0] = S[4, i + 1]
        xhat[i, 1] = S[5, i + 1]
        if not ring_push(bbuf_step, bbuf_slave, bbuf_val, bptr, step, i, xhat[i, 0], xhat[i, 1]):
            return False
        picks[i] += 1
        pick = i + 1
    ist[S_KSLAVE] = kk + 1
    ist[S_LASTSLAVE] = step
    _stat_add(st_b, 0, t)
    _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, t, pick if pick > 0 else -1,
               EV_BACKWARD, pick)
    return True


@njit(cache=True)
def _master_send(S, t, step, ist, xbar_m, fbuf_step, fbuf_slave, fbuf_val, fptr, st_f,
                 ev_t, ev_agent, ev_kind, ev_slave):
    xbar_m[0] = S[4, 0]
    xbar_m[1] = S[5, 0]
    if not ring_push(fbuf_step, fbuf_slave, fbuf_val, fptr, step, 0, xbar_m[0], xbar_m[1]):
        return False
    _stat_add(st_f, 0, t)
    _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, t, 0, EV_FORWARD, -1)
    return True


@njit(cache=True)
def _log_row(row, t, S, A, tau, gains, saturate, offsets, log_idx, log_t, log_q, log_dq,
             log_x, log_dx, log_th, log_tau, log_sync, log_sync_stats):
    """Write one decimated log row: full states of the logged agents, sync errors of all.
    The logged torque is the applied one (after saturation, before external forces)."""
    log_t[row] = t
    for a in range(log_idx.shape[0]):
        k = log_idx[a]
        for j in range(NQ):
            log_q[row, a, j] = S[j, k]
            log_dq[row, a, j] = S[2 + j, k]
            log_x[row, a, j] = S[4 + j, k]
            log_dx[row, a, j] = S[6 + j, k]
            u = tau[j, k]
            if saturate:
                u = min(max(u, -gains[G_TAUMAX, k]), gains[G_TAUMAX, k])
            log_tau[row, a, j] = u
        for j in range(NP):
            log_th[row, a, j] = S[8 + j, k]
    N = A - 1
    mx = 0.0
    ms = 0.0
    for i in range(N):
        e0 = S[0, 0] - (S[0, i + 1] - offsets[0, i + 1])
        e1 = S[1, 0] - (S[1, i + 1] - offsets[1, i + 1])
        e2 = e0 * e0 + e1 * e1
        ms += e2
        if e2 > mx:
            mx = e2
        if i < log_sync.shape[1]:
            log_sync[row, i] = math.sqrt(e2)
    log_sync_stats[row, 0] = math.sqrt(mx)
    log_sync_stats[row, 1] = ms / N


@njit(cache=True)
def _check(S, A, divlim, ist, step, cur):
    """Stop on a non-finite or exploding state; record step, agent and quantity.

    ``cur[7, k] = Σ_c |S[c, k]|`` flags candidates (NaN and inf propagate); the offending
    quantity is then located exactly (|value| ≥ divlim or non-finite).
    """
    for k in range(A):
        if not (cur[7, k] < divlim):
            for c in range(NS):
                if not (abs(S[c, k]) < divlim):
                    ist[S_STATUS] = STATUS_DIVERGED
                    ist[S_BADSTEP] = step
                    ist[S_BADAGENT] = k
                    ist[S_BADQTY] = c
                    return False
    return True


# --------------------------------------------------------------------------- the loop
@njit(cache=True)
def run_chunk(n_end, S, theta, gains, offsets, Q, fcfg, icfg, dpar, dkt, dkv, dkn,
              op, wallp, ist, tau, yk, rk, xbar_m, xhat, xbar_s, recv_m, recv_hat,
              recv_sum, fbuf_step, fbuf_slave, fbuf_val, fptr, bbuf_step, bbuf_slave, bbuf_val,
              bptr, picks, st_ctrl, st_f, st_b, ev_t, ev_agent, ev_kind, ev_slave,
              log_idx, log_t, log_q, log_dq, log_x, log_dx, log_th, log_tau, log_sync,
              log_sync_stats, target, stage, eta, cur):
    """Advance the closed loop from step ``ist[S_STEP]`` to step ``n_end``.

    Step 0 must have been prepared by :func:`initialize` (t = 0 events). Returns the status
    code (also in ``ist[S_STATUS]``): 0 ok, 1 diverged, 2 ring-buffer overflow.

    References
    ----------
    Paper Algorithm 1 (scheme etc), Algorithm 2 (scheme etcom), closed loops (closed-loop_v_c)
    and (closed-loop_v); DESIGN §1 discrete-time semantics.
    """
    A = icfg[I_NAGENTS]
    N = A - 1
    par = A >= PAR_MIN
    dt = fcfg[F_DT]
    g = fcfg[F_G]
    scheme = icfg[I_SCHEME]
    h_steps = icfg[I_HSTEPS]
    log_every = icfg[I_LOGEVERY]
    continuous = scheme == SCHEME_ETCOM
    saturate = icfg[I_SATURATE] != 0
    opkind = icfg[I_OPKIND]
    forces = icfg[I_FORCES] != 0
    nu_uniform = icfg[I_NU_UNIFORM] != 0
    dkf = icfg[I_DKF]
    dkb = icfg[I_DKB]
    tol = 1e-9
    n = ist[S_STEP]
    while n < n_end:
        t = n * dt
        # ---- step start: delays, deliveries (delayed zero-order hold)
        Tf = delay_at(dkf, dpar, dkt, dkv, dkn, ist[S_PTRF:S_PTRF + 2], 0, t)
        Tb = delay_at(dkb, dpar, dkt, dkv, dkn, ist[S_PTRF:S_PTRF + 2], 1, t)
        cut_f = math.floor(n - Tf / dt + tol)
        cut_b = math.floor(n - Tb / dt + tol)
        while True:
            kf = ring_ready(fbuf_step, fptr, cut_f)
            if kf < 0:
                break
            recv_m[0] = fbuf_val[kf, 0]
            recv_m[1] = fbuf_val[kf, 1]
            fptr[1] += 1
        while True:
            kb = ring_ready(bbuf_step, bptr, cut_b)
            if kb < 0:
                break
            i = bbuf_slave[kb]
            for j in range(NQ):
                recv_sum[j] += bbuf_val[kb, j] - recv_hat[i, j]
                recv_hat[i, j] = bbuf_val[kb, j]
            bptr[1] += 1
        target[0, 0] = recv_sum[0] / N
        target[1, 0] = recv_sum[1] / N
        for k in range(1, A):
            target[0, k] = recv_m[0] + offsets[0, k]
            target[1, k] = recv_m[1] + offsets[1, k]
        # ---- RK4 over the continuous state, agent by agent (decoupled within a step)
        if forces:
            _stage_inputs(t, dt, op, opkind, fcfg, stage)
        if par:
            _step_agents_par(S, theta, gains, tau, target, wallp, op, stage, dt, g, continuous,
                             yk, rk, cur)
        else:
            _step_agents(S, theta, gains, tau, target, wallp, op, stage, dt, g, continuous, yk,
                         rk, cur)
        n += 1
        t = n * dt
        ist[S_STEP] = n
        if not _check(S, A, fcfg[F_DIVLIM], ist, n, cur):
            break
        # ---- step end: transmissions (master first), then controller updates
        if scheme == SCHEME_ETCOM:
            dxs = S[6, 0] * S[6, 0] + S[7, 0] * S[7, 0]
            d0 = S[4, 0] - xbar_m[0]
            d1 = S[5, 0] - xbar_m[1]
            if comm_trigger(d0 * d0 + d1 * d1, gains[G_C, 0], fcfg[F_PM], fcfg[F_BETAM],
                            fcfg[F_EPSC], fcfg[F_NUC], dxs, t) >= 0.0:
                if not _master_send(S, t, n, ist, xbar_m, fbuf_step, fbuf_slave, fbuf_val,
                                    fptr, st_f, ev_t, ev_agent, ev_kind, ev_slave):
                    ist[S_STATUS] = STATUS_OVERFLOW
                    break
            fire = icfg[I_HEARTBEAT] != 0 and heartbeat_due(n, ist[S_LASTSLAVE], h_steps)
            if not fire:
                for i in range(1, A):
                    dxs = S[6, i] * S[6, i] + S[7, i] * S[7, i]
                    d0 = S[4, i] - xbar_s[i - 1, 0]
                    d1 = S[5, i] - xbar_s[i - 1, 1]
                    if comm_trigger(d0 * d0 + d1 * d1, gains[G_C, i], fcfg[F_PS],
                                    fcfg[F_BETAM], fcfg[F_EPSC], fcfg[F_NUC], dxs, t) >= 0.0:
                        fire = True
                        break
            if fire:
                if not _slave_instant(S, A, t, n, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step,
                                      bbuf_slave, bbuf_val, bptr, picks, st_b, ev_t, ev_agent,
                                      ev_kind, ev_slave):
                    ist[S_STATUS] = STATUS_OVERFLOW
                    break
        elif periodic_due(n, h_steps):
            if not _master_send(S, t, n, ist, xbar_m, fbuf_step, fbuf_slave, fbuf_val, fptr,
                                st_f, ev_t, ev_agent, ev_kind, ev_slave):
                ist[S_STATUS] = STATUS_OVERFLOW
                break
            if not _slave_instant(S, A, t, n, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step,
                                  bbuf_slave, bbuf_val, bptr, picks, st_b, ev_t, ev_agent,
                                  ev_kind, ev_slave):
                ist[S_STATUS] = STATUS_OVERFLOW
                break
        if scheme == SCHEME_ETC:
            # ι_z from the step-end quantities of _agent_end; updates are rare
            dec = math.exp(-gains[G_NU, 0] * t)
            for k in range(A):
                if not nu_uniform:
                    dec = math.exp(-gains[G_NU, k] * t)
                iota = control_trigger(cur[6, k], gains[G_EPS, k], dec)  # eq. (event_iota1)
                if iota >= 0.0:
                    rk[0, k] = cur[0, k]
                    rk[1, k] = cur[1, k]
                    yk[0, k] = cur[2, k]
                    yk[1, k] = cur[3, k]
                    tau[0, k] = cur[4, k]
                    tau[1, k] = cur[5, k]
                    _stat_add(st_ctrl, k, t)
                    _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, t, k, EV_CONTROL, -1)
        elif scheme == SCHEME_PERIODIC:
            for k in range(A):
                for j in range(NQ):
                    rk[j, k] = cur[j, k]
                    yk[j, k] = cur[2 + j, k]
                    tau[j, k] = cur[4 + j, k]
                _stat_add(st_ctrl, k, t)
        else:
            # etcom: the continuous controller runs at every loop tick
            for k in range(A):
                _stat_add(st_ctrl, k, t)
        if n % log_every == 0:
            if continuous:
                for k in range(A):  # τ(t) of the continuous controller, for the log
                    tau[0, k] = cur[4, k]
                    tau[1, k] = cur[5, k]
            row = ist[S_LOGROW]
            if row < log_t.shape[0]:
                _log_row(row, t, S, A, tau, gains, saturate, offsets, log_idx, log_t, log_q,
                         log_dq, log_x, log_dx, log_th, log_tau, log_sync, log_sync_stats)
                ist[S_LOGROW] = row + 1
    return ist[S_STATUS]


@njit(cache=True)
def initialize(S, gains, offsets, fcfg, icfg, ist, tau, yk, rk, xbar_m, xhat, xbar_s,
               fbuf_step, fbuf_slave, fbuf_val, fptr, bbuf_step, bbuf_slave, bbuf_val, bptr,
               picks, Q, st_ctrl, st_f, st_b, ev_t, ev_agent, ev_kind, ev_slave, log_idx, log_t,
               log_q, log_dq, log_x, log_dx, log_th, log_tau, log_sync, log_sync_stats, eta):
    """The t = 0 events: both channels transmit (s_0 = 0), every controller computes τ(0)
    (t_0 = 0), and the first log row is written. ``xhat`` holds the initial hold already."""
    A = icfg[I_NAGENTS]
    g = fcfg[F_G]
    for k in range(S.shape[1]):
        _controller_update(S, k, gains, g, tau, yk, rk)
    for k in range(A):
        _stat_add(st_ctrl, k, 0.0)
        if icfg[I_SCHEME] == SCHEME_ETC:
            _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, 0.0, k, EV_CONTROL, -1)
    if not _master_send(S, 0.0, 0, ist, xbar_m, fbuf_step, fbuf_slave, fbuf_val, fptr, st_f,
                        ev_t, ev_agent, ev_kind, ev_slave):
        ist[S_STATUS] = STATUS_OVERFLOW
    if not _slave_instant(S, A, 0.0, 0, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step, bbuf_slave,
                          bbuf_val, bptr, picks, st_b, ev_t, ev_agent, ev_kind, ev_slave):
        ist[S_STATUS] = STATUS_OVERFLOW
    _log_row(0, 0.0, S, A, tau, gains, icfg[I_SATURATE] != 0, offsets, log_idx, log_t, log_q,
             log_dq, log_x, log_dx, log_th, log_tau, log_sync, log_sync_stats)
    ist[S_LOGROW] = 1
    return ist[S_STATUS]

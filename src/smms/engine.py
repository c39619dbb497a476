r"""The compiled hybrid loop: RK4 over every agent, held inputs, and the step-end checks of
triggers, transmissions and controller updates (the DESIGN discrete-time contract).

All state lives in arrays owned by the caller (:class:`EngineState` in :mod:`smms.simulate`);
:func:`run_chunk` advances it from one step index to another, so long runs can be chunked for
progress reporting and resumed. No Python objects and no allocation per step.

Discrete-time contract (DESIGN §1): base step ``dt``; classic RK4 on (q, q̇, x, ẋ, θ̂); held
torques and every received value are evaluated at the step start and held over the step; delays
are evaluated at the step start; triggers, transmissions and controller updates are evaluated at
step ends (master first, then the slave side); at t = 0 both channels transmit and every
controller computes its first torque.

State layout ``S[k, :]`` of agent k (0 = master, 1..N = slaves)::

    q0 q1 dq0 dq1 x0 x1 dx0 dx1 θ̂0 … θ̂4
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smms.control import adaptation_rate_t, control_terms_1, control_terms_t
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
from smms.robots.planar2 import forward_dynamics_t, trig_1
from smms.triggers import comm_trigger, control_trigger, heartbeat_due, periodic_due

# state columns
NQ = 2
NP = 5
NS = 8 + NP
# gains columns (per agent)
G_KAPPA, G_LAM, G_GAMMA, G_ALPHA, G_BETA, G_SIGMA, G_EPS, G_NU, G_C, G_TAUMAX = range(10)
NGAINS = 10
# float config
F_DT, F_G, F_EPSC, F_NUC, F_PM, F_PS, F_BETAM, F_DIVLIM = range(8)
NFCFG = 8
# int config
(I_SCHEME, I_PROTOCOL, I_HSTEPS, I_LOGEVERY, I_HEARTBEAT, I_MAXEV, I_OPKIND, I_NWALLS,
 I_DKF, I_DKB, I_SATURATE, I_NLOG) = range(12)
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
# channel statistics rows: [count, last_t, min, max, sum]
ST_COUNT, ST_LAST, ST_MIN, ST_MAX, ST_SUM = range(5)
# operator columns
(OP_K0, OP_K1, OP_B0, OP_B1, OP_A0, OP_A1, OP_FREQ, OP_PH0, OP_PH1, OP_C0, OP_C1,
 OP_TON, OP_TOFF) = range(13)
NOP = 13
OPK_NONE, OPK_SPRING, OPK_PULSE = 0, 1, 2
# wall columns
W_AGENT, W_JOINT, W_POS, W_SIDE, W_K, W_B = range(6)
NWALL = 6
# disturbance columns (per agent)
DI_A0, DI_A1, DI_FREQ, DI_DECAY, DI_PHASE = range(5)
NDIST = 5


@njit(cache=True, inline="always")
def _operator_force(op, kind, t, q0, q1, dq0, dq1):
    """f_m: none, a spring–damper human pulling along a sinusoidal reference, or a pulse."""
    if kind == OPK_NONE or t < op[OP_TON] or t > op[OP_TOFF]:
        return 0.0, 0.0
    if kind == OPK_SPRING:
        w = 2.0 * math.pi * op[OP_FREQ] * (t - op[OP_TON])
        r0 = op[OP_C0] + op[OP_A0] * math.sin(w + op[OP_PH0])
        r1 = op[OP_C1] + op[OP_A1] * math.sin(w + op[OP_PH1])
        return op[OP_K0] * (r0 - q0) - op[OP_B0] * dq0, op[OP_K1] * (r1 - q1) - op[OP_B1] * dq1
    s = math.sin(math.pi * (t - op[OP_TON]) / (op[OP_TOFF] - op[OP_TON]))
    return op[OP_A0] * s * s, op[OP_A1] * s * s


@njit(cache=True)
def _deriv(t, S, out, theta, gains, g, tau, target, op, opkind, walls, nwalls, dist,
           continuous, saturate, ydot):
    """dS/dt for every agent; ``tau`` is the held torque unless ``continuous`` (etcom)."""
    A = S.shape[0]
    for k in range(A):
        q0 = S[k, 0]
        q1 = S[k, 1]
        dq0 = S[k, 2]
        dq1 = S[k, 3]
        x0 = S[k, 4]
        x1 = S[k, 5]
        dx0 = S[k, 6]
        dx1 = S[k, 7]
        lam = gains[k, G_LAM]
        kappa = gains[k, G_KAPPA]
        c1, c2, s2, c12 = trig_1(q0, q1)
        if continuous:
            _, _, _, _, u0, u1 = control_terms_t(S[k, 8:], c1, c2, s2, c12, q0, q1, dq0, dq1,
                                                 x0, x1, dx0, dx1, lam, kappa, g)
        else:
            u0 = tau[k, 0]
            u1 = tau[k, 1]
        if saturate:
            lim = gains[k, G_TAUMAX]
            u0 = min(max(u0, -lim), lim)
            u1 = min(max(u1, -lim), lim)
        # external forces: operator (master), walls (slaves), disturbance (all)
        if k == 0 and opkind != OPK_NONE:
            f0, f1 = _operator_force(op, opkind, t, q0, q1, dq0, dq1)
            u0 += f0
            u1 += f1
        da0 = dist[k, DI_A0]
        da1 = dist[k, DI_A1]
        if da0 != 0.0 or da1 != 0.0:
            env = math.exp(-dist[k, DI_DECAY] * t) * math.sin(
                2.0 * math.pi * dist[k, DI_FREQ] * t + dist[k, DI_PHASE])
            u0 += da0 * env
            u1 += da1 * env
        if nwalls > 0:
            u0, u1 = _walls(k, walls, nwalls, q0, q1, dq0, dq1, u0, u1)
        dd0, dd1 = forward_dynamics_t(theta[k], c1, c2, s2, c12, dq0, dq1, u0, u1, g)
        alpha = gains[k, G_ALPHA]
        beta = gains[k, G_BETA]
        out[k, 0] = dq0
        out[k, 1] = dq1
        out[k, 2] = dd0
        out[k, 3] = dd1
        out[k, 4] = dx0
        out[k, 5] = dx1
        out[k, 6] = observer_accel(x0, dx0, q0, target[k, 0], alpha, kappa, beta)
        out[k, 7] = observer_accel(x1, dx1, q1, target[k, 1], alpha, kappa, beta)
        adaptation_rate_t(c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam,
                          gains[k, G_GAMMA], g, ydot)
        for j in range(NP):
            out[k, 8 + j] = ydot[j]


@njit(cache=True, inline="always")
def _walls(k, walls, nwalls, q0, q1, dq0, dq1, u0, u1):
    """Add the stiff joint-space walls acting on agent k (environment force f_si) to u."""
    for w in range(nwalls):
        if int(walls[w, W_AGENT]) != k:
            continue
        j = int(walls[w, W_JOINT])
        qj = q0 if j == 0 else q1
        dqj = dq0 if j == 0 else dq1
        pen = (qj - walls[w, W_POS]) * walls[w, W_SIDE]
        if pen > 0.0:
            # push back only (no sticky wall): the force never pulls into the wall
            f = -walls[w, W_K] * pen - walls[w, W_B] * dqj * walls[w, W_SIDE]
            if f > 0.0:
                f = 0.0
            f *= walls[w, W_SIDE]
            if j == 0:
                u0 += f
            else:
                u1 += f
    return u0, u1


@njit(cache=True)
def wall_forces(S, walls, nwalls):
    """Environment force on every agent at state S (for logging): → (A, 2)."""
    A = S.shape[0]
    out = np.zeros((A, 2))
    for w in range(nwalls):
        k = int(walls[w, W_AGENT])
        j = int(walls[w, W_JOINT])
        pen = (S[k, j] - walls[w, W_POS]) * walls[w, W_SIDE]
        if pen > 0.0:
            f = -walls[w, W_K] * pen - walls[w, W_B] * S[k, 2 + j] * walls[w, W_SIDE]
            if f > 0.0:
                f = 0.0
            out[k, j] += f * walls[w, W_SIDE]
    return out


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
def _controller_update(S, k, gains, g, tau, yk, rk):
    """Recompute agent k's torque from its current state (event of eq. (event1)); store the
    values at t_k that ρ_z and ε_z are measured from."""
    r0, r1, y0, y1, t0, t1 = control_terms_1(S[k, 8:], S[k, 0], S[k, 1], S[k, 2], S[k, 3],
                                             S[k, 4], S[k, 5], S[k, 6], S[k, 7],
                                             gains[k, G_LAM], gains[k, G_KAPPA], g)
    tau[k, 0] = t0
    tau[k, 1] = t1
    yk[k, 0] = y0
    yk[k, 1] = y1
    rk[k, 0] = r0
    rk[k, 1] = r1


@njit(cache=True)
def _slave_instant(S, t, step, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step, bbuf_slave,
                   bbuf_val, bptr, picks, st_b, ev_t, ev_agent, ev_kind, ev_slave):
    """A slave-side instant s_k: sample every slave, let the protocol pick, send (eqs. (3)-(5))."""
    N = S.shape[0] - 1
    protocol = icfg[I_PROTOCOL]
    for i in range(N):
        eta[i, 0] = xhat[i, 0] - S[i + 1, 4]
        eta[i, 1] = xhat[i, 1] - S[i + 1, 5]
        xbar_s[i, 0] = S[i + 1, 4]
        xbar_s[i, 1] = S[i + 1, 5]
    kk = ist[S_KSLAVE]
    if protocol == P_ALL:
        for i in range(N):
            xhat[i, 0] = S[i + 1, 4]
            xhat[i, 1] = S[i + 1, 5]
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
        xhat[i, 0] = S[i + 1, 4]
        xhat[i, 1] = S[i + 1, 5]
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
    xbar_m[0] = S[0, 4]
    xbar_m[1] = S[0, 5]
    if not ring_push(fbuf_step, fbuf_slave, fbuf_val, fptr, step, 0, xbar_m[0], xbar_m[1]):
        return False
    _stat_add(st_f, 0, t)
    _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, t, 0, EV_FORWARD, -1)
    return True


@njit(cache=True)
def _log_row(row, t, S, tau, gains, saturate, offsets, log_idx, log_t, log_q, log_dq, log_x,
             log_dx, log_th, log_tau, log_sync, log_sync_stats):
    """Write one decimated log row: full states of the logged agents, sync errors of all.
    The logged torque is the applied one (after saturation, before external forces)."""
    log_t[row] = t
    for a in range(log_idx.shape[0]):
        k = log_idx[a]
        for j in range(NQ):
            log_q[row, a, j] = S[k, j]
            log_dq[row, a, j] = S[k, 2 + j]
            log_x[row, a, j] = S[k, 4 + j]
            log_dx[row, a, j] = S[k, 6 + j]
            u = tau[k, j]
            if saturate:
                u = min(max(u, -gains[k, G_TAUMAX]), gains[k, G_TAUMAX])
            log_tau[row, a, j] = u
        for j in range(NP):
            log_th[row, a, j] = S[k, 8 + j]
    N = S.shape[0] - 1
    mx = 0.0
    ms = 0.0
    for i in range(N):
        e0 = S[0, 0] - (S[i + 1, 0] - offsets[i + 1, 0])
        e1 = S[0, 1] - (S[i + 1, 1] - offsets[i + 1, 1])
        e2 = e0 * e0 + e1 * e1
        ms += e2
        if e2 > mx:
            mx = e2
        if i < log_sync.shape[1]:
            log_sync[row, i] = math.sqrt(e2)
    log_sync_stats[row, 0] = math.sqrt(mx)
    log_sync_stats[row, 1] = ms / N


@njit(cache=True)
def _check(S, divlim, ist, step):
    """Stop on a non-finite or exploding state; record step, agent and quantity."""
    A = S.shape[0]
    for k in range(A):
        s = 0.0
        for c in range(NS):
            s += abs(S[k, c])
        if not (s < divlim):
            for c in range(NS):
                v = S[k, c]
                if not (abs(v) < divlim):
                    ist[S_STATUS] = STATUS_DIVERGED
                    ist[S_BADSTEP] = step
                    ist[S_BADAGENT] = k
                    ist[S_BADQTY] = c
                    return False
            ist[S_STATUS] = STATUS_DIVERGED
            ist[S_BADSTEP] = step
            ist[S_BADAGENT] = k
            ist[S_BADQTY] = 0
            return False
    return True


@njit(cache=True)
def run_chunk(n_end, S, theta, gains, offsets, Q, fcfg, icfg, dpar, dkt, dkv, dkn,
              op, walls, dist, ist, tau, yk, rk, xbar_m, xhat, xbar_s, recv_m, recv_hat,
              recv_sum, fbuf_step, fbuf_slave, fbuf_val, fptr, bbuf_step, bbuf_slave, bbuf_val,
              bptr, picks, st_ctrl, st_f, st_b, ev_t, ev_agent, ev_kind, ev_slave,
              log_idx, log_t, log_q, log_dq, log_x, log_dx, log_th, log_tau, log_sync,
              log_sync_stats, k1, k2, k3, k4, tmp, target, eta, ydot):
    """Advance the closed loop from step ``ist[S_STEP]`` to step ``n_end``.

    Step 0 must have been prepared by :func:`initialize` (t = 0 events). Returns the status
    code (also in ``ist[S_STATUS]``): 0 ok, 1 diverged, 2 ring-buffer overflow.

    References
    ----------
    Paper Algorithm 1 (scheme etc), Algorithm 2 (scheme etcom), closed loops (closed-loop_v_c)
    and (closed-loop_v); DESIGN §1 discrete-time semantics.
    """
    A = S.shape[0]
    N = A - 1
    dt = fcfg[F_DT]
    g = fcfg[F_G]
    scheme = icfg[I_SCHEME]
    h_steps = icfg[I_HSTEPS]
    log_every = icfg[I_LOGEVERY]
    continuous = scheme == SCHEME_ETCOM
    saturate = icfg[I_SATURATE] != 0
    opkind = icfg[I_OPKIND]
    nwalls = icfg[I_NWALLS]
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
        target[0, 1] = recv_sum[1] / N
        for i in range(N):
            target[i + 1, 0] = recv_m[0] + offsets[i + 1, 0]
            target[i + 1, 1] = recv_m[1] + offsets[i + 1, 1]
        # ---- RK4 over the continuous state
        _deriv(t, S, k1, theta, gains, g, tau, target, op, opkind, walls, nwalls, dist,
               continuous, saturate, ydot)
        for k in range(A):
            for c in range(NS):
                tmp[k, c] = S[k, c] + 0.5 * dt * k1[k, c]
        _deriv(t + 0.5 * dt, tmp, k2, theta, gains, g, tau, target, op, opkind, walls, nwalls,
               dist, continuous, saturate, ydot)
        for k in range(A):
            for c in range(NS):
                tmp[k, c] = S[k, c] + 0.5 * dt * k2[k, c]
        _deriv(t + 0.5 * dt, tmp, k3, theta, gains, g, tau, target, op, opkind, walls, nwalls,
               dist, continuous, saturate, ydot)
        for k in range(A):
            for c in range(NS):
                tmp[k, c] = S[k, c] + dt * k3[k, c]
        _deriv(t + dt, tmp, k4, theta, gains, g, tau, target, op, opkind, walls, nwalls, dist,
               continuous, saturate, ydot)
        for k in range(A):
            for c in range(NS):
                S[k, c] += dt / 6.0 * (k1[k, c] + 2.0 * k2[k, c] + 2.0 * k3[k, c] + k4[k, c])
        n += 1
        t = n * dt
        ist[S_STEP] = n
        if not _check(S, fcfg[F_DIVLIM], ist, n):
            break
        # ---- step end: transmissions (master first), then controller updates
        if scheme == SCHEME_ETCOM:
            dxs = S[0, 6] * S[0, 6] + S[0, 7] * S[0, 7]
            d0 = S[0, 4] - xbar_m[0]
            d1 = S[0, 5] - xbar_m[1]
            if comm_trigger(d0 * d0 + d1 * d1, gains[0, G_C], fcfg[F_PM], fcfg[F_BETAM],
                            fcfg[F_EPSC], fcfg[F_NUC], dxs, t) >= 0.0:
                if not _master_send(S, t, n, ist, xbar_m, fbuf_step, fbuf_slave, fbuf_val,
                                    fptr, st_f, ev_t, ev_agent, ev_kind, ev_slave):
                    ist[S_STATUS] = STATUS_OVERFLOW
                    break
            fire = icfg[I_HEARTBEAT] != 0 and heartbeat_due(n, ist[S_LASTSLAVE], h_steps)
            if not fire:
                for i in range(1, A):
                    dxs = S[i, 6] * S[i, 6] + S[i, 7] * S[i, 7]
                    d0 = S[i, 4] - xbar_s[i - 1, 0]
                    d1 = S[i, 5] - xbar_s[i - 1, 1]
                    if comm_trigger(d0 * d0 + d1 * d1, gains[i, G_C], fcfg[F_PS], fcfg[F_BETAM],
                                    fcfg[F_EPSC], fcfg[F_NUC], dxs, t) >= 0.0:
                        fire = True
                        break
            if fire:
                if not _slave_instant(S, t, n, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step,
                                      bbuf_slave, bbuf_val, bptr, picks, st_b, ev_t, ev_agent,
                                      ev_kind, ev_slave):
                    ist[S_STATUS] = STATUS_OVERFLOW
                    break
        elif periodic_due(n, h_steps):
            if not _master_send(S, t, n, ist, xbar_m, fbuf_step, fbuf_slave, fbuf_val, fptr,
                                st_f, ev_t, ev_agent, ev_kind, ev_slave):
                ist[S_STATUS] = STATUS_OVERFLOW
                break
            if not _slave_instant(S, t, n, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step,
                                  bbuf_slave, bbuf_val, bptr, picks, st_b, ev_t, ev_agent,
                                  ev_kind, ev_slave):
                ist[S_STATUS] = STATUS_OVERFLOW
                break
        if scheme == SCHEME_ETC:
            for k in range(A):
                r0, r1, y0, y1, _, _ = control_terms_1(
                    S[k, 8:], S[k, 0], S[k, 1], S[k, 2], S[k, 3], S[k, 4], S[k, 5], S[k, 6],
                    S[k, 7], gains[k, G_LAM], gains[k, G_KAPPA], g)
                p0 = y0 - yk[k, 0]
                p1 = y1 - yk[k, 1]
                e0 = r0 - rk[k, 0]
                e1 = r1 - rk[k, 1]
                iota = control_trigger(math.sqrt(p0 * p0 + p1 * p1), math.sqrt(e0 * e0 + e1 * e1),
                                       math.sqrt(r0 * r0 + r1 * r1), gains[k, G_KAPPA],
                                       gains[k, G_SIGMA], gains[k, G_EPS], gains[k, G_NU], t)
                if iota >= 0.0:
                    _controller_update(S, k, gains, g, tau, yk, rk)
                    _stat_add(st_ctrl, k, t)
                    _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, t, k, EV_CONTROL, -1)
        elif scheme == SCHEME_PERIODIC:
            for k in range(A):
                _controller_update(S, k, gains, g, tau, yk, rk)
                _stat_add(st_ctrl, k, t)
        else:
            # etcom: the continuous controller runs at every loop tick
            for k in range(A):
                _stat_add(st_ctrl, k, t)
        if n % log_every == 0:
            if continuous:
                for k in range(A):
                    _controller_update(S, k, gains, g, tau, yk, rk)  # τ(t) for the log
            row = ist[S_LOGROW]
            if row < log_t.shape[0]:
                _log_row(row, t, S, tau, gains, saturate, offsets, log_idx, log_t, log_q,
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
    A = S.shape[0]
    g = fcfg[F_G]
    for k in range(A):
        _controller_update(S, k, gains, g, tau, yk, rk)
        _stat_add(st_ctrl, k, 0.0)
        if icfg[I_SCHEME] == SCHEME_ETC:
            _log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, 0.0, k, EV_CONTROL, -1)
    if not _master_send(S, 0.0, 0, ist, xbar_m, fbuf_step, fbuf_slave, fbuf_val, fptr, st_f,
                        ev_t, ev_agent, ev_kind, ev_slave):
        ist[S_STATUS] = STATUS_OVERFLOW
    if not _slave_instant(S, 0.0, 0, icfg, ist, Q, xhat, xbar_s, eta, bbuf_step, bbuf_slave,
                          bbuf_val, bptr, picks, st_b, ev_t, ev_agent, ev_kind, ev_slave):
        ist[S_STATUS] = STATUS_OVERFLOW
    _log_row(0, 0.0, S, tau, gains, icfg[I_SATURATE] != 0, offsets, log_idx, log_t, log_q,
             log_dq, log_x, log_dx, log_th, log_tau, log_sync, log_sync_stats)
    ist[S_LOGROW] = 1
    return ist[S_STATUS]

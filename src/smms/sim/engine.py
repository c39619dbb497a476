r"""The compiled hybrid loop: RK4 over every agent, held inputs, and the step-end checks of
triggers, transmissions and controller updates (the DESIGN discrete-time contract).

All state lives in arrays owned by the caller (:class:`~smms.sim.build.EngineState`);
:func:`run_chunk` advances it from one step index to another, so long runs can be chunked for
progress reporting and resumed. No Python objects and no allocation per step.

Discrete-time contract (DESIGN §1, ``docs/semantics.md``): base step ``dt``; classic RK4 on
(q, q̇, x, ẋ, θ̂); held torques and every received value are evaluated at the step start and
held over the step; delays are evaluated at the step start; triggers, transmissions and
controller updates are evaluated at step ends (master first, then the slave side); at t = 0
both channels transmit and every controller computes its first torque.

Layout: every per-agent quantity lives in one flat *blocked* array ``ag`` (agent 0 = master,
1..N = slaves), 4 or 8 agents per block, so that the continuous part of a step — the same RK4
program for each agent, agents being decoupled within a step — runs as SIMD code over agent
lanes (:mod:`smms.sim.lanes`; row ``r`` of agent ``k`` is ``ag[lanes.index(lg, k, r)]``). For
many agents and more than one thread, the blocks are shared by Numba's threads.

The master's received mean of the slaves' held values is kept incrementally (O(1) per
arrival); TOD and Round-Robin change one held value per instant.
"""

from __future__ import annotations

import math

from numba import njit

from smms.laws.control import CTL_HELD_MODEL, CTL_PD, pd_law_s
from smms.laws.triggers import (
    NTP,
    TK_DYNAMIC,
    comm_trigger,
    control_trigger,
    family_event,
    heartbeat_due,
    periodic_due,
)
from smms.numerics import NO_REFCOUNT
from smms.robots.planar2 import trig_s
from smms.sim.books import (  # noqa: F401 - the shared books, re-exported for E.<name>
    EV_BACKWARD,
    EV_CONTROL,
    EV_FORWARD,
    NISTATE,
    S_BADAGENT,
    S_BADQTY,
    S_BADSTEP,
    S_BHEAD,
    S_BTAIL,
    S_FHEAD,
    S_FTAIL,
    S_KSLAVE,
    S_LASTSLAVE,
    S_LOGROW,
    S_NEV,
    S_PTRB,
    S_PTRF,
    S_RNG,
    S_STATUS,
    S_STEP,
    SCHEME_ETC,
    SCHEME_ETCOM,
    SCHEME_PERIODIC,
    SCHEMES,
    ST_COUNT,
    ST_LAST,
    ST_MAX,
    ST_MIN,
    ST_SUM,
    STATUS_DIVERGED,
    STATUS_OK,
    STATUS_OVERFLOW,
    TR_ETA_COMM,
    TR_ETA_CONTROL,
    Books,
    Network,
    deliver,
    log_event,
    master_send,
    slave_instant,
    stat_add,
)
from smms.sim.lanes import (
    C_ABS,
    C_IOTA,
    C_R,
    C_TAU,
    C_Y,
    G_C,
    G_EPS,
    G_KAPPA,
    G_LAM,
    G_NU,
    NP,
    NQ,
    NS,
    R_CUR,
    R_DQ,
    R_DX,
    R_GAIN,
    R_OFF,
    R_PHYS,
    R_Q,
    R_RK,
    R_S,
    R_TAU,
    R_THHAT,
    R_X,
    R_YK,
    control_terms,
    friction_on,
    index,
    load_state,
    step_lanes4,
    step_lanes8,
    step_lanes8_par,
)

__all__ = ["initialize", "run_chunk"]
# float config
F_DT, F_G, F_EPSC, F_NUC, F_PM, F_PS, F_BETAM, F_DIVLIM, F_DFREQ, F_DDECAY, F_DPHASE = range(11)
# trigger-family parameters (smms.laws.triggers.family_event): control at F_TPAR, communication at
# F_CPAR, NTP values each (floor, τ_min, λ_η, θ_η)
F_TPAR = 11
F_CPAR = F_TPAR + NTP
NFCFG = F_CPAR + NTP
# int config (I_LANESLOG2: log2 of the lanes per block; I_CHUNKS: > 1 shares the blocks
# among that many threads, 0 or 1 keeps them on one)
(I_SCHEME, I_PROTOCOL, I_HSTEPS, I_LOGEVERY, I_HEARTBEAT, I_OPKIND, I_DKF, I_DKB,
 I_SATURATE, I_NAGENTS, I_FORCES, I_NU_UNIFORM, I_LANESLOG2, I_NBLOCKS, I_CHUNKS, I_TKIND,
 I_CKIND) = range(17)
NICFG = 18
# the controller mode (smms.laws.control.CTL_*: held τ, continuous, held model term, P+d)
I_CTL = 17
QUANTITIES = ("q", "q", "dq", "dq", "x", "x", "dx", "dx",
              "theta_hat", "theta_hat", "theta_hat", "theta_hat", "theta_hat")
# operator columns
(OP_K0, OP_K1, OP_B0, OP_B1, OP_A0, OP_A1, OP_FREQ, OP_PH0, OP_PH1, OP_C0, OP_C1,
 OP_TON, OP_TOFF) = range(13)
NOP = 13
OPK_NONE, OPK_SPRING, OPK_PULSE = 0, 1, 2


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
def _get(ag, lg, k, r):
    """Row r of agent k."""
    return ag[index(lg, k, r)]


@njit(cache=True, inline="always")
def _state(ag, lg, k):
    """The 13 state values of agent k as a tuple."""
    return load_state(ag, index(lg, k, R_S), 1 << lg)


@njit(cache=True)
def _controller_update(ag, lg, k, g, ctl):
    """Recompute agent k's torque from its current state (an event of eq. (event1)); store the
    values at t_k that ρ_z and ε_z are measured from. With ``ctl = CTL_HELD_MODEL`` the held
    value is the model term −Yθ̂(t_k) only (``trigger.hold = "model"``)."""
    r0, r1, y0, y1, t0, t1 = control_terms(_state(ag, lg, k), _get(ag, lg, k, R_GAIN + G_LAM),
                                           _get(ag, lg, k, R_GAIN + G_KAPPA), g)
    if ctl == CTL_HELD_MODEL:
        t0 = -y0
        t1 = -y1
        ag[index(lg, k, R_CUR + C_R)] = r0  # the logged τ(0) = −κ r(0) − Yθ̂(0)
        ag[index(lg, k, R_CUR + C_R + 1)] = r1
    ag[index(lg, k, R_TAU)] = t0
    ag[index(lg, k, R_TAU + 1)] = t1
    ag[index(lg, k, R_YK)] = y0
    ag[index(lg, k, R_YK + 1)] = y1
    ag[index(lg, k, R_RK)] = r0
    ag[index(lg, k, R_RK + 1)] = r1


@njit(cache=True)
def pd_initial_torque(ag, lg, k, tg0, tg1, g):
    """τ(0) of agent k under ``controller.kind = "pd"`` (:func:`smms.laws.control.pd_law_s`)
    towards the target (tg0, tg1) (the initial hold; a slave's includes γ_i), into ``R_TAU``
    (for the first log row)."""
    s = _state(ag, lg, k)
    c1, c2, s2, c12 = trig_s(s[0], s[1])
    t0, t1 = pd_law_s(s[8], s[9], s[10], s[11], s[12], c1, c2, s2, c12, s[0], s[1], s[2],
                      s[3], tg0, tg1, _get(ag, lg, k, R_GAIN + G_LAM),
                      _get(ag, lg, k, R_GAIN + G_KAPPA), g)
    ag[index(lg, k, R_TAU)] = t0
    ag[index(lg, k, R_TAU + 1)] = t1


@njit(cache=True, inline="always")
def _take_update(ag, lg, k):
    """Apply the step-end controller outputs of agent k: τ(t_k) and the values at t_k."""
    ag[index(lg, k, R_TAU)] = ag[index(lg, k, R_CUR + C_TAU)]
    ag[index(lg, k, R_TAU + 1)] = ag[index(lg, k, R_CUR + C_TAU + 1)]
    ag[index(lg, k, R_YK)] = ag[index(lg, k, R_CUR + C_Y)]
    ag[index(lg, k, R_YK + 1)] = ag[index(lg, k, R_CUR + C_Y + 1)]
    ag[index(lg, k, R_RK)] = ag[index(lg, k, R_CUR + C_R)]
    ag[index(lg, k, R_RK + 1)] = ag[index(lg, k, R_CUR + C_R + 1)]


# --------------------------------------------------------------------------- transmissions
@njit(**NO_REFCOUNT)
def _master_send(ag, lg, t, step, net, bk, xr):
    """Copy the master's sent row (``xr``, see :func:`_slave_instant`) out of the lanes into
    ``net.xbar_m`` and broadcast it (:func:`master_send`)."""
    net.xbar_m[0] = _get(ag, lg, 0, xr)
    net.xbar_m[1] = _get(ag, lg, 0, xr + 1)
    return master_send(net, bk, t, step)


@njit(**NO_REFCOUNT)
def _slave_instant(ag, lg, A, t, step, protocol, net, bk, xr):
    """Copy every slave's sent row (``xr``: R_X, the virtual system, the paper; R_Q, the
    position, for the P+d baseline) out of the lanes into ``net.xbar_s``; the instant itself
    is :func:`slave_instant`."""
    for i in range(A - 1):
        net.xbar_s[i, 0] = _get(ag, lg, i + 1, xr)
        net.xbar_s[i, 1] = _get(ag, lg, i + 1, xr + 1)
    return slave_instant(net, bk, protocol, t, step)


# --------------------------------------------------------------------------- bookkeeping
@njit(**NO_REFCOUNT)
def _log_row(row, t, ag, lg, A, saturate, net, bk, ctl):
    """Write one decimated log row: full states of the logged agents, sync errors of all
    (max and mean square over slaves), and the network-induced error |x̂_i − x_si| (max, mean).
    The logged torque is the applied one at the step end (with ``trigger.hold = "model"`` the
    held −Yθ̂(t_k) minus κ r; after saturation, before external forces)."""
    log_idx, log_q, log_dq, log_x, log_dx = bk.log_idx, bk.log_q, bk.log_dq, bk.log_x, bk.log_dx
    log_th, log_tau, log_sync, log_sync_stats = bk.log_th, bk.log_tau, bk.log_sync, \
        bk.log_sync_stats
    xhat = net.xhat
    bk.log_t[row] = t
    for a in range(log_idx.shape[0]):
        k = log_idx[a]
        for j in range(NQ):
            lim = _get(ag, lg, k, R_PHYS + j)  # τ̄: min(limits.tau_max, plant.effort_limit)
            log_q[row, a, j] = _get(ag, lg, k, R_Q + j)
            log_dq[row, a, j] = _get(ag, lg, k, R_DQ + j)
            log_x[row, a, j] = _get(ag, lg, k, R_X + j)
            log_dx[row, a, j] = _get(ag, lg, k, R_DX + j)
            u = _get(ag, lg, k, R_TAU + j)
            if ctl == CTL_HELD_MODEL:
                u -= _get(ag, lg, k, R_GAIN + G_KAPPA) * _get(ag, lg, k, R_CUR + C_R + j)
            if saturate:
                u = min(max(u, -lim), lim)
            log_tau[row, a, j] = u
        for j in range(NP):
            log_th[row, a, j] = _get(ag, lg, k, R_THHAT + j)
    N = A - 1
    mx = 0.0
    ms = 0.0
    m0 = _get(ag, lg, 0, R_Q)
    m1 = _get(ag, lg, 0, R_Q + 1)
    for i in range(N):
        e0 = m0 - (_get(ag, lg, i + 1, R_Q) - _get(ag, lg, i + 1, R_OFF))
        e1 = m1 - (_get(ag, lg, i + 1, R_Q + 1) - _get(ag, lg, i + 1, R_OFF + 1))
        e2 = e0 * e0 + e1 * e1
        ms += e2
        if e2 > mx:
            mx = e2
        if i < log_sync.shape[1]:
            log_sync[row, i] = math.sqrt(e2)
    log_sync_stats[row, 0] = math.sqrt(mx)
    log_sync_stats[row, 1] = ms / N
    # the network-induced error |x̂_i − x_si| (what TOD weighs, eq. (greatest_error))
    nmx = 0.0
    nsum = 0.0
    xr = R_Q if ctl == CTL_PD else R_X
    for i in range(N):
        d0 = xhat[i, 0] - _get(ag, lg, i + 1, xr)
        d1 = xhat[i, 1] - _get(ag, lg, i + 1, xr + 1)
        d = math.sqrt(d0 * d0 + d1 * d1)
        nsum += d
        if d > nmx:
            nmx = d
    log_sync_stats[row, 2] = nmx
    log_sync_stats[row, 3] = nsum / N


@njit(**NO_REFCOUNT)
def _check(ag, lg, A, divlim, ist, step):
    """Stop on a non-finite or exploding state; record step, agent and quantity.

    The lanes' Σ_c |S_c| (step-end output ``C_ABS``) flags candidates (NaN and inf
    propagate); the offending quantity is then located exactly (|value| ≥ divlim or
    non-finite).
    """
    for k in range(A):
        if not (_get(ag, lg, k, R_CUR + C_ABS) < divlim):
            for c in range(NS):
                if not (abs(_get(ag, lg, k, R_S + c)) < divlim):
                    ist[S_STATUS] = STATUS_DIVERGED
                    ist[S_BADSTEP] = step
                    ist[S_BADAGENT] = k
                    ist[S_BADQTY] = c
                    return False
    return True


@njit(cache=True, inline="always")
def _stage(stage, j):
    return (stage[j, 0], stage[j, 1], stage[j, 2], stage[j, 3], stage[j, 4], stage[j, 5])


# --------------------------------------------------------------------------- the loop
# Longer than the ~80-line rule, on purpose: one step's phases (deliveries, RK4 over every
# agent, the step-end checks of triggers, transmissions and controller updates) share a dozen
# hot locals, and each phase already calls compiled helpers (smms.sim.books for the network).
# Splitting hot code into further non-inlined calls was measured once: the per-agent rate
# helpers of chain_agent cost ~10 % per robot-step split (ur5-etc 7.6 → 8.4 µs, commit
# ab207a7), so the step stays one function.
# The loop never allocates: compiled without reference counting (as the lane kernels), so
# that reading an array out of the Network/Books tuples costs no atomic refcount per access.
@njit(**NO_REFCOUNT)
def run_chunk(n_end, ag, fcfg, icfg, op, net, bk, stage):
    """Advance the closed loop from step ``ist[S_STEP]`` to step ``n_end``.

    ``ag`` is the blocked agent array (:mod:`smms.sim.lanes`), ``fcfg``/``icfg`` the run's
    constants (slots ``F_*``/``I_*``), ``op`` the operator's, ``net`` the :data:`Network`,
    ``bk`` the :data:`Books`, ``stage`` scratch for the time-only stage inputs. Step 0 must have
    been prepared by :func:`initialize` (t = 0 events). Returns the status code (also in
    ``bk.ist[S_STATUS]``): 0 ok, 1 diverged, 2 ring-buffer overflow.

    References
    ----------
    Paper Algorithm 1 (scheme etc), Algorithm 2 (scheme etcom), closed loops (closed-loop_v_c)
    and (closed-loop_v); DESIGN §1 discrete-time semantics.
    """
    A = icfg[I_NAGENTS]
    N = A - 1
    lg = icfg[I_LANESLOG2]
    nblk = icfg[I_NBLOCKS]
    chunks = icfg[I_CHUNKS]
    small = lg == 2
    dt = fcfg[F_DT]
    g = fcfg[F_G]
    scheme = icfg[I_SCHEME]
    h_steps = icfg[I_HSTEPS]
    log_every = icfg[I_LOGEVERY]
    continuous = scheme == SCHEME_ETCOM
    ctl = icfg[I_CTL]
    xr = R_Q if ctl == CTL_PD else R_X  # the row the agents transmit
    saturate = icfg[I_SATURATE] != 0
    opkind = icfg[I_OPKIND]
    forces = icfg[I_FORCES] != 0
    nu_uniform = icfg[I_NU_UNIFORM] != 0
    dkf = icfg[I_DKF]
    dkb = icfg[I_DKB]
    opk = (op[OP_K0], op[OP_K1], op[OP_B0], op[OP_B1])
    nu0 = _get(ag, lg, 0, R_GAIN + G_NU)
    tkind = icfg[I_TKIND]
    ckind = icfg[I_CKIND]
    tpar = fcfg[F_TPAR:F_TPAR + NTP]
    cpar = fcfg[F_CPAR:F_CPAR + NTP]
    ist = bk.ist
    st_ctrl, st_f, st_b, trig = bk.st_ctrl, bk.st_f, bk.st_b, bk.trig
    xbar_m, xbar_s, recv_m, recv_sum = net.xbar_m, net.xbar_s, net.recv_m, net.recv_sum
    protocol = icfg[I_PROTOCOL]
    friction = friction_on(ag, lg, A)  # the plant's friction (smms.plants.physics)
    n = ist[S_STEP]
    while n < n_end:
        t = n * dt
        # ---- step start: delays, deliveries (delayed zero-order hold)
        deliver(dkf, dkb, dt, net, bk, n, t)
        # the master's target (mean of the held slave values) and the received master value
        # (a slave adds its offset γ_i in the lane kernel)
        tgt = (recv_sum[0] / N, recv_sum[1] / N, recv_m[0], recv_m[1])
        # ---- RK4 over the continuous state, agent lanes (decoupled within a step)
        if forces:
            _stage_inputs(t, dt, op, opkind, fcfg, stage)
        e0 = _stage(stage, 0)
        e1 = _stage(stage, 1)
        e2 = _stage(stage, 2)
        if small:
            step_lanes4(ag, nblk, e0, e1, e2, opk, tgt, dt, g, continuous, friction, ctl)
        elif chunks > 1:
            step_lanes8_par(ag, nblk, chunks, e0, e1, e2, opk, tgt, dt, g, continuous,
                            friction, ctl)
        else:
            step_lanes8(ag, nblk, e0, e1, e2, opk, tgt, dt, g, continuous, friction, ctl)
        n += 1
        t = n * dt
        ist[S_STEP] = n
        if not _check(ag, lg, A, fcfg[F_DIVLIM], ist, n):
            break
        # ---- step end: transmissions (master first), then controller updates
        if scheme == SCHEME_ETCOM:
            v0 = _get(ag, lg, 0, R_DX)
            v1 = _get(ag, lg, 0, R_DX + 1)
            d0 = _get(ag, lg, 0, R_X) - xbar_m[0]
            d1 = _get(ag, lg, 0, R_X + 1) - xbar_m[1]
            iota_m = comm_trigger(d0 * d0 + d1 * d1, _get(ag, lg, 0, R_GAIN + G_C), fcfg[F_PM],
                                  fcfg[F_BETAM], fcfg[F_EPSC], fcfg[F_NUC], v0 * v0 + v1 * v1,
                                  t)
            send, trig[0, TR_ETA_COMM] = family_event(ckind, iota_m, t, st_f[0, ST_LAST],
                                                      trig[0, TR_ETA_COMM], cpar, dt)
            if send:
                if not _master_send(ag, lg, t, n, net, bk, xr):
                    ist[S_STATUS] = STATUS_OVERFLOW
                    break
            fire = icfg[I_HEARTBEAT] != 0 and heartbeat_due(n, ist[S_LASTSLAVE], h_steps)
            if not fire or ckind == TK_DYNAMIC:  # dynamic: every η advances every step
                for i in range(1, A):
                    v0 = _get(ag, lg, i, R_DX)
                    v1 = _get(ag, lg, i, R_DX + 1)
                    d0 = _get(ag, lg, i, R_X) - xbar_s[i - 1, 0]
                    d1 = _get(ag, lg, i, R_X + 1) - xbar_s[i - 1, 1]
                    iota_s = comm_trigger(d0 * d0 + d1 * d1, _get(ag, lg, i, R_GAIN + G_C),
                                          fcfg[F_PS], fcfg[F_BETAM], fcfg[F_EPSC], fcfg[F_NUC],
                                          v0 * v0 + v1 * v1, t)
                    ev, trig[i, TR_ETA_COMM] = family_event(ckind, iota_s, t, st_b[0, ST_LAST],
                                                            trig[i, TR_ETA_COMM], cpar, dt)
                    if ev:
                        fire = True
                        if ckind != TK_DYNAMIC:
                            break
            if fire:
                if not _slave_instant(ag, lg, A, t, n, protocol, net, bk, xr):
                    ist[S_STATUS] = STATUS_OVERFLOW
                    break
        elif periodic_due(n, h_steps):
            if not _master_send(ag, lg, t, n, net, bk, xr):
                ist[S_STATUS] = STATUS_OVERFLOW
                break
            if not _slave_instant(ag, lg, A, t, n, protocol, net, bk, xr):
                ist[S_STATUS] = STATUS_OVERFLOW
                break
        if scheme == SCHEME_ETC:
            # ι_z from the lanes' step-end outputs; updates are rare
            dec = math.exp(-nu0 * t)
            for k in range(A):
                if not nu_uniform:
                    dec = math.exp(-_get(ag, lg, k, R_GAIN + G_NU) * t)
                iota = control_trigger(_get(ag, lg, k, R_CUR + C_IOTA),
                                       _get(ag, lg, k, R_GAIN + G_EPS), dec)  # (event_iota1)
                ev, trig[k, TR_ETA_CONTROL] = family_event(tkind, iota, t, st_ctrl[k, ST_LAST],
                                                           trig[k, TR_ETA_CONTROL], tpar, dt)
                if ev:
                    _take_update(ag, lg, k)
                    stat_add(st_ctrl, k, t)
                    log_event(bk.ev_t, bk.ev_agent, bk.ev_kind, bk.ev_slave, ist, t, k,
                               EV_CONTROL, -1)
        elif scheme == SCHEME_PERIODIC:
            for k in range(A):
                _take_update(ag, lg, k)
                stat_add(st_ctrl, k, t)
        else:
            # etcom: the continuous controller runs at every loop tick
            for k in range(A):
                stat_add(st_ctrl, k, t)
        if n % log_every == 0:
            if continuous:
                for k in range(A):  # τ(t) of the continuous controller, for the log
                    ag[index(lg, k, R_TAU)] = _get(ag, lg, k, R_CUR + C_TAU)
                    ag[index(lg, k, R_TAU + 1)] = _get(ag, lg, k, R_CUR + C_TAU + 1)
            row = ist[S_LOGROW]
            if row < bk.log_t.shape[0]:
                _log_row(row, t, ag, lg, A, saturate, net, bk, ctl)
                ist[S_LOGROW] = row + 1
    return ist[S_STATUS]


@njit(cache=True)
def initialize(ag, fcfg, icfg, net, bk):
    """The t = 0 events: both channels transmit (s_0 = 0), every controller computes τ(0)
    (t_0 = 0), and the first log row is written. ``net.xhat`` holds the initial hold already."""
    A = icfg[I_NAGENTS]
    lg = icfg[I_LANESLOG2]
    g = fcfg[F_G]
    ist = bk.ist
    ctl = icfg[I_CTL]
    for k in range(A):
        _controller_update(ag, lg, k, g, ctl)
        if ctl == CTL_PD:  # the logged τ(0): the P+d law at the initial hold
            if k == 0:
                pd_initial_torque(ag, lg, k, net.recv_sum[0] / (A - 1),
                                  net.recv_sum[1] / (A - 1), g)
            else:
                pd_initial_torque(ag, lg, k, net.recv_m[0] + _get(ag, lg, k, R_OFF),
                                  net.recv_m[1] + _get(ag, lg, k, R_OFF + 1), g)
    for k in range(A):
        stat_add(bk.st_ctrl, k, 0.0)
        if icfg[I_SCHEME] == SCHEME_ETC:
            log_event(bk.ev_t, bk.ev_agent, bk.ev_kind, bk.ev_slave, ist, 0.0, k, EV_CONTROL,
                       -1)
    xr = R_Q if ctl == CTL_PD else R_X
    if not _master_send(ag, lg, 0.0, 0, net, bk, xr):
        ist[S_STATUS] = STATUS_OVERFLOW
    if not _slave_instant(ag, lg, A, 0.0, 0, icfg[I_PROTOCOL], net, bk, xr):
        ist[S_STATUS] = STATUS_OVERFLOW
    _log_row(0, 0.0, ag, lg, A, icfg[I_SATURATE] != 0, net, bk, ctl)
    ist[S_LOGROW] = 1
    return ist[S_STATUS]

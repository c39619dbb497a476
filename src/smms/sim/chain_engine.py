r"""The robot-generic compiled hybrid loop: any serial arm (n joints, p parameters).

Same discrete-time contract as :mod:`smms.sim.engine` (DESIGN §1, ``docs/semantics.md``): classic
RK4 at ``dt`` on (q, q̇, x, ẋ, θ̂); held torques, received values and delays evaluated at the
step start; triggers, transmissions and controller updates at step ends (master first); at
t = 0 both channels transmit and every controller computes τ(0). planar2 keeps its SIMD fast
path (:mod:`smms.sim.lanes`); this loop serves every model through :mod:`smms.robots.chain`, and
planar2 too (``plant.dynamics = "recursive"``, equal to the closed form to ~1e-13).

Data, in Pinocchio's model/data spirit — constants in named tuples, state in arrays:

* ``ch`` (:class:`~smms.robots.chain.Chain`): the robot; ``cst`` (:data:`Consts`): scalars of
  the run; ``agp`` (:data:`AgentParams`): per-agent constants (θ, gains, walls, offsets);
  ``op`` (:data:`Operator`): the operator's per-joint constants;
* ``ags`` (:data:`AgentState`): per-agent state ``S`` (A, 4n + p) laid out as
  ``q | q̇ | x | ẋ | θ̂`` (see :func:`state_slices`), the held torque and the values at t_k;
* ``net`` (:data:`Network`): delays, channel ring buffers, held and received values, picks;
* ``bk`` (:data:`Books`): counters, statistics, the event log and the decimated log;
* ``w`` (:class:`~smms.robots.chain.Work`) and ``scr`` (:data:`Scratch`): scratch.

The per-agent kernels (:func:`agent_step`, :func:`step_end_outputs`, ...) live in
:mod:`smms.sim.chain_agent` and are re-exported here; a live node calls them for its own agents.

References
----------
Paper Algorithm 1 (scheme etc), Algorithm 2 (scheme etcom), eqs. (1)-(2) (plants),
(virtual_m_c), (virtual_si_c) (virtual systems), (tol_c), (tol_event) (controllers,
adaptation), (eq:event_iota1) (control trigger), (eq:event_iota2) (communication trigger).
"""

from __future__ import annotations

import math
from collections import namedtuple

from numba import njit

from smms.laws.control import CTL_HELD, CTL_HELD_MODEL, CTL_PD
from smms.laws.triggers import (
    TK_DYNAMIC,
    comm_trigger,
    control_trigger,
    family_event,
    heartbeat_due,
    periodic_due,
)
from smms.numerics import NO_REFCOUNT
from smms.plants.physics import count_violations, sense
from smms.sim.books import (
    EV_CONTROL,
    S_BADAGENT,
    S_BADQTY,
    S_BADSTEP,
    S_LASTSLAVE,
    S_LOGROW,
    S_STATUS,
    S_STEP,
    SCHEME_ETC,
    SCHEME_ETCOM,
    SCHEME_PERIODIC,
    ST_LAST,
    STATUS_DIVERGED,
    STATUS_OVERFLOW,
    TR_ETA_COMM,
    TR_ETA_CONTROL,
    deliver,
    log_event,
    master_send,
    slave_instant,
    stat_add,
)
from smms.sim.chain_agent import (  # noqa: F401 - the per-agent kernels, re-exported
    OPK_NONE,
    OPK_PULSE,
    OPK_SPRING,
    agent_step,
    controller_step,
    measured_input,
    stage_inputs,
    state_abs_sum,
    state_slices,
    step_end_outputs,
    take_update,
)

__all__ = ["initialize", "run_chunk", "agent_step", "step_end_outputs"]


#: Scalars of a run: base step, gravity vectors for Yθ̂ (+g) and the plant (−g), scheme,
#: protocol, h in steps, log decimation, heartbeat, operator kind and timing, delay kinds of the
#: forward/backward channels, saturation, external forces on, uniform ν, Algorithm 2 constants
#: (ε′, ν′, p_m, p_s, β_m), divergence limit, disturbance frequency/decay/phase, and the
#: trigger families (kinds and parameters of :func:`smms.laws.triggers.family_event`), and
#: the controller mode ``ctl`` (:func:`smms.laws.control.controller_mode`).
Consts = namedtuple("Consts", [
    "dt", "g0c", "g0p", "scheme", "protocol", "h_steps", "log_every", "heartbeat", "op_kind",
    "op_freq", "op_ton", "op_toff", "dkf", "dkb", "saturate", "forces", "nu_uniform", "eps_c",
    "nu_c", "p_m", "p_s", "beta_m", "divlim", "d_freq", "d_decay", "d_phase", "tkind", "ckind",
    "tpar", "cpar", "ctl"])
#: Per-agent constants (leading axis A): θ (A, p), κ and λ per joint (A, n), Γ, α, β, σ, ε, ν,
#: c, τ_max (A,), formation offsets γ (A, n), walls (A, n, 4: position, side, K, B), disturbance
#: amplitudes (A, n), and the plant's unmodelled physics (:data:`smms.plants.physics.Plant`).
AgentParams = namedtuple("AgentParams", [
    "theta", "kappa", "lam", "Gamma", "alpha", "beta", "sigma", "epsilon", "nu", "c",
    "tau_max", "offsets", "walls", "dist_amp", "plant"])
#: The operator's per-joint constants: spring K, damping B, amplitude, phase, centre (n,).
Operator = namedtuple("Operator", ["K", "B", "amp", "phase", "center"])
#: Per-agent state: S (A, 4n + p), held τ(t_k) (A, n), Yθ̂ and r at t_k (A, n), and the
#: step-end outputs r, Yθ̂, the τ an update would apply (A, n), the state part of ι_z and
#: Σ|S| (A,).
AgentState = namedtuple("AgentState", [
    "S", "tau", "yk", "rk", "r_end", "y_end", "tau_end", "iota", "absum"])
#: The network and the bookkeeping are the tuples of :mod:`smms.sim.books` (:data:`Network`,
#: :data:`Books`), shared with the planar2 engine.
#: RK4 scratch: k1..k4 and the stage state (4n + p each), stage inputs (3, 2 + 2n: disturbance
#: envelope, operator on, operator force F (n), reference (n)), the agent's target (n).
Scratch = namedtuple("Scratch", ["k1", "k2", "k3", "k4", "s", "stage", "target"])


# --------------------------------------------------------------------------- network
@njit(**NO_REFCOUNT)
def send_master(ags, net, bk, t, step, xc):
    """Copy x_m into ``net.xbar_m`` and broadcast it (:func:`smms.sim.books.master_send`);
    ``xc`` is the block of the state row sent: 2 (x, the paper) or 0 (q, the P+d baseline)."""
    n = ags.tau.shape[1]
    for j in range(n):
        net.xbar_m[j] = ags.S[0, xc * n + j]
    return master_send(net, bk, t, step)


@njit(**NO_REFCOUNT)
def sample_slaves(ags, net, bk, protocol, t, step, xc):
    """Copy every x_si (``xc`` as in :func:`send_master`) into ``net.xbar_s``; the instant
    itself is :func:`smms.sim.books.slave_instant`."""
    n = ags.tau.shape[1]
    for i in range(net.xhat.shape[0]):
        for j in range(n):
            net.xbar_s[i, j] = ags.S[i + 1, xc * n + j]
    return slave_instant(net, bk, protocol, t, step)


@njit(**NO_REFCOUNT)
def agent_target(agp, net, k, out):
    """The virtual-system target of agent k: the mean of the received slave values (master,
    eq. (virtual_m_c)), or the received master value plus γ_i (slave i, eq. (virtual_si_c))."""
    N = net.xhat.shape[0]
    for j in range(out.shape[0]):
        if k == 0:
            out[j] = net.recv_sum[j] / N
        else:
            out[j] = net.recv_m[j] + agp.offsets[k, j]


# --------------------------------------------------------------------------- bookkeeping
@njit(**NO_REFCOUNT)
def log_row(row, t, agp, ags, net, bk, saturate, ctl):
    """One decimated log row: full states of the logged agents (applied torque at the step
    end, after saturation; with ``trigger.hold = "model"`` the held −Yθ̂(t_k) minus κ r),
    sync errors |q_m − (q_si − γ_i)| of every slave."""
    n = ags.tau.shape[1]
    p = agp.theta.shape[1]
    A = ags.S.shape[0]
    bk.log_t[row] = t
    for a in range(bk.log_idx.shape[0]):
        k = bk.log_idx[a]
        for j in range(n):
            bk.log_q[row, a, j] = ags.S[k, j]
            bk.log_dq[row, a, j] = ags.S[k, n + j]
            bk.log_x[row, a, j] = ags.S[k, 2 * n + j]
            bk.log_dx[row, a, j] = ags.S[k, 3 * n + j]
            u = ags.tau[k, j]
            if ctl == CTL_HELD_MODEL:
                u -= agp.kappa[k, j] * ags.r_end[k, j]
            agp.plant.log_cmd[row, a, j] = u  # the controller's τ; log_tau: the applied sat(τ)
            if saturate:
                lim = agp.plant.effort[k, j]
                u = min(max(u, -lim), lim)
            bk.log_tau[row, a, j] = u
        for c in range(p):
            bk.log_th[row, a, c] = ags.S[k, 4 * n + c]
    mx = 0.0
    ms = 0.0
    for i in range(1, A):
        e2 = 0.0
        for j in range(n):
            e = ags.S[0, j] - (ags.S[i, j] - agp.offsets[i, j])
            e2 += e * e
        ms += e2
        if e2 > mx:
            mx = e2
        if i - 1 < bk.log_sync.shape[1]:
            bk.log_sync[row, i - 1] = math.sqrt(e2)
    bk.log_sync_stats[row, 0] = math.sqrt(mx)
    bk.log_sync_stats[row, 1] = ms / (A - 1)
    # the network-induced error |x̂_i − x_si| (what TOD weighs, eq. (greatest_error))
    nmx = 0.0
    nsum = 0.0
    xc = 0 if ctl == CTL_PD else 2
    for i in range(1, A):
        e2 = 0.0
        for j in range(n):
            e = net.xhat[i - 1, j] - ags.S[i, xc * n + j]
            e2 += e * e
        d = math.sqrt(e2)
        nsum += d
        if d > nmx:
            nmx = d
    bk.log_sync_stats[row, 2] = nmx
    bk.log_sync_stats[row, 3] = nsum / (A - 1)


@njit(**NO_REFCOUNT)
def check_state(ags, bk, divlim, step):
    """Stop on a non-finite or exploding state; record step, agent and quantity (the column of
    S: ``smms.sim.build.quantity_name`` turns it into a name and a joint)."""
    A, m = ags.S.shape
    for k in range(A):
        if not (ags.absum[k] < divlim):
            for c in range(m):
                if not (abs(ags.S[k, c]) < divlim):
                    bk.ist[S_STATUS] = STATUS_DIVERGED
                    bk.ist[S_BADSTEP] = step
                    bk.ist[S_BADAGENT] = k
                    bk.ist[S_BADQTY] = c
                    return False
    return True


@njit(**NO_REFCOUNT)
def _comm_iota(cst, agp, ags, k, ref, p_rate, t):
    """ι′_z of agent k against its last transmitted/sampled value ``ref`` (n,)."""
    n = ags.tau.shape[1]
    d2 = 0.0
    v2 = 0.0
    for j in range(n):
        d = ags.S[k, 2 * n + j] - ref[j]
        d2 += d * d
        v = ags.S[k, 3 * n + j]
        v2 += v * v
    return comm_trigger(d2, agp.c[k], p_rate, cst.beta_m, cst.eps_c, cst.nu_c, v2, t)


@njit(**NO_REFCOUNT)
def plant_step_end(pl, agp, ags, step, t, continuous, logging, ctl):
    """The plant's step end (:mod:`smms.plants.physics`): every agent's measured q for the
    controller, and its limit books — against the held τ(t_k) applied over the step, or
    (any other controller mode ``ctl``) the step-end τ, at logged steps only when the
    controller is continuous (``continuous``: only those compute it). With ``trigger.hold =
    "model"`` that τ is the held −Yθ̂(t_k) minus κ r at the last step end."""
    for k in range(ags.S.shape[0]):
        if pl.sensing:
            sense(pl, ags.S, k, step)
        if pl.check:
            if ctl == CTL_HELD_MODEL:  # tau_end is recomputed by this step's step_end_outputs
                for j in range(ags.tau.shape[1]):
                    ags.tau_end[k, j] = ags.tau[k, j] - agp.kappa[k, j] * ags.r_end[k, j]
            count_violations(pl, ags.S, ags.tau if ctl == CTL_HELD else ags.tau_end, k, t,
                             not continuous or logging)


# --------------------------------------------------------------------------- the loop
# Longer than the ~80-line rule, on purpose: one step's phases (deliveries, RK4 over every
# agent, the step-end checks of triggers, transmissions and controller updates) share a dozen
# hot locals, and each phase already calls compiled helpers (smms.sim.books, chain_agent).
# Splitting hot code into further non-inlined calls was measured once: the per-agent rate
# helpers of chain_agent cost ~10 % per robot-step split (ur5-etc 7.6 → 8.4 µs, commit
# ab207a7), so the step stays one function.
@njit(**NO_REFCOUNT)
def run_chunk(n_end, ch, cst, agp, op, ags, net, bk, w, scr):
    """Advance the closed loop from step ``bk.ist[S_STEP]`` to step ``n_end``.

    Step 0 must have been prepared by :func:`initialize`. Returns the status code (0 ok,
    1 diverged, 2 ring-buffer overflow), also in ``bk.ist[S_STATUS]``.

    References
    ----------
    Paper Algorithm 1 (scheme etc), Algorithm 2 (scheme etcom); DESIGN §1.
    """
    A = ags.S.shape[0]
    scheme = cst.scheme
    continuous = scheme == SCHEME_ETCOM
    pd = cst.ctl == CTL_PD
    xc = 0 if pd else 2  # what the agents transmit: q (P+d) or x
    nu0 = agp.nu[0]
    n = bk.ist[S_STEP]
    while n < n_end:
        t = n * cst.dt
        deliver(cst.dkf, cst.dkb, cst.dt, net, bk, n, t)
        if cst.forces:
            stage_inputs(cst, op, t, scr.stage)
        for k in range(A):
            agent_target(agp, net, k, scr.target)
            agent_step(ch, cst, agp, op, k, ags.S, ags.tau[k], scr.target, scr.stage,
                       cst.ctl, w, scr)
        n += 1
        t = n * cst.dt
        bk.ist[S_STEP] = n
        logging = n % cst.log_every == 0
        if agp.plant.sensing or agp.plant.check:
            plant_step_end(agp.plant, agp, ags, n, t, continuous, logging, cst.ctl)
        for k in range(A):
            if scheme != SCHEME_ETCOM or logging:
                if pd:
                    agent_target(agp, net, k, scr.target)
                step_end_outputs(ch, cst, agp, k, ags, scr.target, w)
            else:
                state_abs_sum(ags, k)
        if not check_state(ags, bk, cst.divlim, n):
            break
        # ---- step end: transmissions (master first), then controller updates
        if scheme == SCHEME_ETCOM:
            send, bk.trig[0, TR_ETA_COMM] = family_event(
                cst.ckind, _comm_iota(cst, agp, ags, 0, net.xbar_m, cst.p_m, t), t,
                bk.st_f[0, ST_LAST], bk.trig[0, TR_ETA_COMM], cst.cpar, cst.dt)
            if send and not send_master(ags, net, bk, t, n, xc):
                bk.ist[S_STATUS] = STATUS_OVERFLOW
                break
            fire = cst.heartbeat != 0 and heartbeat_due(n, bk.ist[S_LASTSLAVE], cst.h_steps)
            if not fire or cst.ckind == TK_DYNAMIC:  # dynamic: every η advances every step
                for i in range(1, A):
                    ev, bk.trig[i, TR_ETA_COMM] = family_event(
                        cst.ckind, _comm_iota(cst, agp, ags, i, net.xbar_s[i - 1], cst.p_s, t),
                        t, bk.st_b[0, ST_LAST], bk.trig[i, TR_ETA_COMM], cst.cpar, cst.dt)
                    if ev:
                        fire = True
                        if cst.ckind != TK_DYNAMIC:
                            break
            if fire and not sample_slaves(ags, net, bk, cst.protocol, t, n, xc):
                bk.ist[S_STATUS] = STATUS_OVERFLOW
                break
        elif periodic_due(n, cst.h_steps):
            if not (send_master(ags, net, bk, t, n, xc)
                    and sample_slaves(ags, net, bk, cst.protocol, t, n, xc)):
                bk.ist[S_STATUS] = STATUS_OVERFLOW
                break
        if scheme == SCHEME_ETC:
            dec = math.exp(-nu0 * t)
            for k in range(A):
                if not cst.nu_uniform:
                    dec = math.exp(-agp.nu[k] * t)
                iota = control_trigger(ags.iota[k], agp.epsilon[k], dec)  # (event_iota1)
                ev, bk.trig[k, TR_ETA_CONTROL] = family_event(
                    cst.tkind, iota, t, bk.st_ctrl[k, ST_LAST], bk.trig[k, TR_ETA_CONTROL],
                    cst.tpar, cst.dt)
                if ev:
                    take_update(ags, k)
                    stat_add(bk.st_ctrl, k, t)
                    log_event(bk.ev_t, bk.ev_agent, bk.ev_kind, bk.ev_slave, bk.ist, t, k,
                               EV_CONTROL, -1)
        elif scheme == SCHEME_PERIODIC:
            for k in range(A):
                take_update(ags, k)
                stat_add(bk.st_ctrl, k, t)
        else:
            for k in range(A):
                stat_add(bk.st_ctrl, k, t)
        if logging:
            if continuous:
                for k in range(A):  # τ(t) of the continuous controller, for the log
                    for j in range(ags.tau.shape[1]):
                        ags.tau[k, j] = ags.tau_end[k, j]
            row = bk.ist[S_LOGROW]
            if row < bk.log_t.shape[0]:
                log_row(row, t, agp, ags, net, bk, cst.saturate != 0, cst.ctl)
                bk.ist[S_LOGROW] = row + 1
    return bk.ist[S_STATUS]


@njit(cache=True)
def initialize(ch, cst, agp, ags, net, bk, w, target):
    """The t = 0 events: both channels transmit (s_0 = 0), every controller computes τ(0)
    (t_0 = 0), and the first log row is written. ``net.xhat`` holds the initial hold already;
    ``target`` (n,) is scratch."""
    A = ags.S.shape[0]
    if agp.plant.sensing:
        for k in range(A):
            sense(agp.plant, ags.S, k, 0)
    xc = 0 if cst.ctl == CTL_PD else 2
    for k in range(A):
        agent_target(agp, net, k, target)
        step_end_outputs(ch, cst, agp, k, ags, target, w)
        take_update(ags, k)
        stat_add(bk.st_ctrl, k, 0.0)
        if cst.scheme == SCHEME_ETC:
            log_event(bk.ev_t, bk.ev_agent, bk.ev_kind, bk.ev_slave, bk.ist, 0.0, k,
                       EV_CONTROL, -1)
    if not (send_master(ags, net, bk, 0.0, 0, xc)
            and sample_slaves(ags, net, bk, cst.protocol, 0.0, 0, xc)):
        bk.ist[S_STATUS] = STATUS_OVERFLOW
    log_row(0, 0.0, agp, ags, net, bk, cst.saturate != 0, cst.ctl)
    bk.ist[S_LOGROW] = 1
    return bk.ist[S_STATUS]




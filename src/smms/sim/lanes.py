r"""The per-agent kernel: one classic RK4 step of every agent, vectorized over agent *lanes*.

Agents are decoupled within a step (every received value is held over it, DESIGN §1), so the
continuous part of a step is the same small program run once per agent. This module lays the
per-agent data out so that LLVM turns that program into SIMD code, several agents per
instruction:

* **One flat array** ``ag`` holds everything a lane reads or writes (state, θ, gains, walls,
  held torque, formation offset, the values at the last controller update, and the step-end
  outputs). It is cut into blocks of ``L`` agents (``L`` = 4 or 8 lanes); inside a block,
  quantity ``r`` of lane ``l`` sits at ``r·L + l``::

      ag[b·NR·L + r·L + l]  =  row r of agent b·L + l

  With a single array and compile-time constant distances between rows, LLVM proves that the
  lanes do not overlap and vectorizes the whole RK4 step without runtime alias checks. (With
  one array per quantity it gives up: too many pairwise checks.)
* The kernels are compiled without reference counting (they never allocate; see
  ``_KERNEL``) and with ``error_model="numpy"`` (a singular mass matrix gives inf/NaN, caught by the
  divergence check, instead of a branch out of the vector loop).
* The last block is padded with inert arms at rest (:func:`pack`); padding lanes are
  computed with their block and never read.

Rows (``R_*``)::

    0..12   S: q0 q1 q̇0 q̇1 x0 x1 ẋ0 ẋ1 θ̂0..θ̂4        (R_S + c, c < NS)
    13..17  θ (true parameters, planar2)                (R_TH)
    18..27  gains, columns G_*                            (R_GAIN + G_*)
    28..37  walls (4 per joint), disturbance amplitudes (2) (R_WALL, see NWALLP)
    38..39  held torque τ(t_k)                            (R_TAU)
    40..41  formation offset γ (0 for the master)         (R_OFF)
    42      1 for the master, else 0                      (R_MASTER)
    43..46  Yθ̂ and r at the last update (ρ, ε of ι)      (R_YK, R_RK)
    47..54  step-end outputs, columns C_*                 (R_CUR)
    55..62  the plant's unmodelled physics: effort bound τ̄ (2), viscous b (2), Coulomb c
            (2), smoothing s (2) per joint               (R_PHYS, :mod:`smms.plants.physics`)

References
----------
Paper eqs. (1)-(2) (plants), (virtual_m_c), (virtual_si_c) (virtual systems), (tol_c) and
(tol_event) (controllers, adaptation), (eq:event_iota1) (trigger state part).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from smms.laws.control import (
    CTL_HELD,
    CTL_HELD_MODEL,
    CTL_PD,
    adaptation_law_s,
    control_law_s,
    pd_law_s,
)
from smms.laws.observers import observer_accel
from smms.laws.triggers import control_trigger_part
from smms.numerics import NO_REFCOUNT
from smms.plants.physics import friction_torque
from smms.robots.planar2 import forward_dynamics_s, trig_s

NQ = 2
NP = 5
NS = 8 + NP
# gains columns (per agent)
G_KAPPA, G_LAM, G_GAMMA, G_ALPHA, G_BETA, G_SIGMA, G_EPS, G_NU, G_C, G_TAUMAX = range(10)
NGAINS = 10
# walls / disturbance: per joint j, 4j..4j+3 = wall position, side (+1 upper, −1 lower),
# stiffness K (0: no wall), damping B; 8, 9 = disturbance amplitudes of joints 1, 2
NWALLP = 10
# step-end outputs: r (2), Yθ̂ (2), the τ an update would apply (2), the state part of ι_z,
# Σ_c |S_c| (divergence screen)
C_R, C_Y, C_TAU, C_IOTA, C_ABS = 0, 2, 4, 6, 7
NCUR = 8
# rows of the blocked array
R_S = 0
# the state block's rows by name: q, q̇, x, ẋ (NQ each), θ̂ (NP)
R_Q, R_DQ, R_X, R_DX, R_THHAT = R_S, R_S + NQ, R_S + 2 * NQ, R_S + 3 * NQ, R_S + 4 * NQ
R_TH = R_S + NS
R_GAIN = R_TH + NP
R_WALL = R_GAIN + NGAINS
R_TAU = R_WALL + NWALLP
R_OFF = R_TAU + NQ
R_MASTER = R_OFF + NQ
R_YK = R_MASTER + 1
R_RK = R_YK + NQ
R_CUR = R_RK + NQ
R_PHYS = R_CUR + NCUR
NPHYS = 4 * NQ
NR = R_PHYS + NPHYS
LANES_SMALL = 4
LANES = 8
# The lane kernels never allocate, so they run without reference counting: Numba's refcount
# calls on the array inside the lane loop would otherwise stop LLVM from vectorizing it.
# ``_nrt`` is a Numba option without a public name; should a Numba release drop it, the
# kernels still compile (with refcounting), only slower.
_KERNEL = {**NO_REFCOUNT, "error_model": "numpy"}
# time-only stage inputs (per RK4 stage time t, t + dt/2, t + dt): disturbance envelope,
# operator force F (2), operator reference (2), operator on (0/1)
NSTAGE = 6


def lanes_for(A: int) -> int:
    """Lane count of a run with A agents: 4 up to four agents (no padding at N = 3), else 8."""
    return LANES_SMALL if A <= LANES_SMALL else LANES


def n_blocks(A: int, L: int) -> int:
    return -(-A // L)


def pack(cols: dict[int, np.ndarray], A: int, L: int) -> np.ndarray:
    """The blocked array from per-row agent vectors ``{row: (A,)}``; other rows are 0.

    Padding lanes (agents A … of the last block) get an inert arm: the master's parameters,
    hanging at rest (q = (−π/2, 0), a stable equilibrium of the unactuated arm), with no
    adaptation (Γ = 0), no disturbance and no operator. The arm stays at rest for any run
    length and its virtual system, a stable filter of the received master value, stays
    bounded. They are computed with the block and never read.
    """
    nb = n_blocks(A, L)
    full = np.zeros((NR, nb * L))
    for r, v in cols.items():
        full[r, :A] = v
    if nb * L > A:
        pad = full[:, A:]
        pad[:] = full[:, :1]
        pad[R_S:R_S + NS - NP] = 0.0
        pad[R_Q] = pad[R_X] = -0.5 * math.pi  # q0 = x0 = −π/2, the rest zero
        pad[R_GAIN + G_GAMMA] = 0.0
        pad[R_WALL + 8:R_WALL + 10] = 0.0
        pad[R_TAU:R_TAU + NQ] = 0.0
        pad[R_OFF:R_OFF + NQ] = 0.0
        pad[R_MASTER] = 0.0
    return np.ascontiguousarray(full.reshape(NR, nb, L).transpose(1, 0, 2)).reshape(-1)


def unpack(ag: np.ndarray, A: int, L: int, rows: slice | int, *, padding: bool = False
           ) -> np.ndarray:
    """Rows of the blocked array as (rows, A), or (A,) for one row (a copy); with
    ``padding`` the padding lanes are kept (A rounded up to whole blocks)."""
    nb = ag.size // (NR * L)
    full = ag.reshape(nb, NR, L).transpose(1, 0, 2).reshape(NR, nb * L)
    return np.array(full[rows, :] if padding else full[rows, :A])


@njit(cache=True, inline="always")
def index(lg, k, r):
    """Flat index of row r of agent k, for 2**lg lanes."""
    return ((((k >> lg) * NR) + r) << lg) + (k & ((1 << lg) - 1))


# --------------------------------------------------------------------------- dynamics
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
def _friction_2(v0, v1, dq0, dq1, fr):
    """τ − τ_f(q̇) on both joints, τ_f = b q̇ + c tanh(q̇/s) (:mod:`smms.plants.physics`);
    ``fr`` = (b0, b1, c0, c1, s0, s1)."""
    return (v0 - friction_torque(dq0, fr[0], fr[2], fr[4]),
            v1 - friction_torque(dq1, fr[1], fr[3], fr[5]))


@njit(cache=True, inline="always")
def _rhs(s, p, w, u, e, g, continuous, fr, friction, ctl, variant):
    """dS/dt of one agent as a 13-tuple: plant (eqs. (1)-(2) with τ + f + d), virtual system
    (eqs. (virtual_m_c), (virtual_si_c)), controller ((tol_c) held or (tol_event) continuous)
    and adaptation law θ̂̇ = Γ Yᵀ r; ``ctl`` the controller mode (:mod:`smms.laws.control`).

    ``s`` state (13), ``p`` parameters (θ (5), λ, κ, α, β, Γ, τ̄ (2): the effort bound per
    joint), ``w`` walls and disturbance (pos, side, K, B per joint, amplitude (2)), ``u`` held
    inputs (τ (2), received target (2), operator K (2), B (2), is-master), ``e`` stage inputs
    (env, F (2), ref (2), on); with ``friction`` the plant's friction ``fr`` (b, c, s per
    joint) acts too (the controller does not know it).
    """
    q0, q1, dq0, dq1, x0, x1, dx0, dx1, h0, h1, h2, h3, h4 = s
    t0, t1, t2, t3, t4, lam, kappa, alpha, beta, gam, lim, lim1 = p
    c1, c2, s2, c12 = trig_s(q0, q1)
    # the controller's τ (continuous, eq. (tol_event)), the held τ(t_k) (eq. (tol_c)), or the
    # held model term Y θ̂(t_k) with −κ r at every stage (ctl: smms.laws.control.CTL_*)
    tc0, tc1, r0, r1, _, _, a0, a1, b0, b1 = control_law_s(
        h0, h1, h2, h3, h4, c1, c2, s2, c12, q0, q1, dq0, dq1, x0, x1, dx0, dx1, lam, kappa, g)
    if variant and ctl == CTL_HELD_MODEL:  # trigger.hold = "model": −κ r(t) − Yθ̂(t_k)
        v0 = u[0] - kappa * r0
        v1 = u[1] - kappa * r1
    elif variant and ctl == CTL_PD:  # controller.kind = "pd": P on the received position
        v0, v1 = pd_law_s(h0, h1, h2, h3, h4, c1, c2, s2, c12, q0, q1, dq0, dq1, u[2], u[3],
                          lam, kappa, g)
    elif continuous:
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
    v1 = min(max(v1, -lim1), lim1) + f1
    if friction:
        v0, v1 = _friction_2(v0, v1, dq0, dq1, fr)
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
def _rk4(s, k1, k2, k3, k4, dt):
    """The classic RK4 combination s + dt/6 (k1 + 2 k2 + 2 k3 + k4) of 13-tuples."""
    h = dt / 6.0
    return (s[0] + h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            s[1] + h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            s[2] + h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            s[3] + h * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            s[4] + h * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            s[5] + h * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
            s[6] + h * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
            s[7] + h * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
            s[8] + h * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
            s[9] + h * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
            s[10] + h * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
            s[11] + h * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]),
            s[12] + h * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12]))


@njit(cache=True, inline="always")
def control_terms(s, lam, kappa, g):
    """(r, Yθ̂, τ) of one agent at state tuple s: eqs. (errors_v), (s_variable), (Y_z1),
    (tol_c)."""
    c1, c2, s2, c12 = trig_s(s[0], s[1])
    t0, t1, r0, r1, y0, y1, _, _, _, _ = control_law_s(
        s[8], s[9], s[10], s[11], s[12], c1, c2, s2, c12, s[0], s[1], s[2], s[3], s[4], s[5],
        s[6], s[7], lam, kappa, g)
    return r0, r1, y0, y1, t0, t1


@njit(cache=True, inline="always")
def load_state(ag, j, L):  # noqa: N803
    """The 13 state values (rows R_S …) of the agent whose row 0 is at flat index j."""
    return (ag[j], ag[j + L], ag[j + 2 * L], ag[j + 3 * L], ag[j + 4 * L], ag[j + 5 * L],
            ag[j + 6 * L], ag[j + 7 * L], ag[j + 8 * L], ag[j + 9 * L], ag[j + 10 * L],
            ag[j + 11 * L], ag[j + 12 * L])


@njit(cache=True, inline="always")
def _lane(ag, j, L, e0, e1, e2, opk, tgt, dt, g, continuous, friction, ctl,  # noqa: N803
          variant):
    """RK4 step and step-end outputs of the agent at flat index j (row 0) with L lanes.

    ``continuous``, ``friction`` and ``variant`` are compile-time flags where the loops pass
    literals (:func:`step_lanes4`); with ``variant`` the controller mode ``ctl``
    (``CTL_HELD_MODEL`` or ``CTL_PD``) decides the controller instead of ``continuous``.

    ``tgt`` = (master's target (2), received master value (2)): a slave's target is the
    received master value plus its offset γ_i.
    """
    s = load_state(ag, j, L)
    t = j + R_TH * L
    gn = j + R_GAIN * L
    p = (ag[t], ag[t + L], ag[t + 2 * L], ag[t + 3 * L], ag[t + 4 * L],
         ag[gn + G_LAM * L], ag[gn + G_KAPPA * L], ag[gn + G_ALPHA * L], ag[gn + G_BETA * L],
         ag[gn + G_GAMMA * L], ag[j + R_PHYS * L], ag[j + (R_PHYS + 1) * L])
    ph = j + (R_PHYS + NQ) * L
    fr = (ag[ph], ag[ph + L], ag[ph + 2 * L], ag[ph + 3 * L], ag[ph + 4 * L], ag[ph + 5 * L])
    wl = j + R_WALL * L
    w = (ag[wl], ag[wl + L], ag[wl + 2 * L], ag[wl + 3 * L], ag[wl + 4 * L], ag[wl + 5 * L],
         ag[wl + 6 * L], ag[wl + 7 * L], ag[wl + 8 * L], ag[wl + 9 * L])
    master = ag[j + R_MASTER * L]
    ismaster = master > 0.5
    tg0 = tgt[0] if ismaster else tgt[2] + ag[j + R_OFF * L]
    tg1 = tgt[1] if ismaster else tgt[3] + ag[j + (R_OFF + 1) * L]
    u = (ag[j + R_TAU * L], ag[j + (R_TAU + 1) * L], tg0, tg1, opk[0], opk[1], opk[2], opk[3],
         master)
    half = 0.5 * dt
    k1 = _rhs(s, p, w, u, e0, g, continuous, fr, friction, ctl, variant)
    k2 = _rhs(_axpy(s, half, k1), p, w, u, e1, g, continuous, fr, friction, ctl, variant)
    k3 = _rhs(_axpy(s, half, k2), p, w, u, e1, g, continuous, fr, friction, ctl, variant)
    k4 = _rhs(_axpy(s, dt, k3), p, w, u, e2, g, continuous, fr, friction, ctl, variant)
    n = _rk4(s, k1, k2, k3, k4, dt)
    for c in range(NS):
        ag[j + c * L] = n[c]
    # step-end quantities: r, Yθ̂, the τ an update would apply, ι_z's state part, Σ|S|
    r0, r1, y0, y1, t0, t1 = control_terms(n, p[5], p[6], g)
    p0 = y0 - ag[j + R_YK * L]
    p1 = y1 - ag[j + (R_YK + 1) * L]
    d0 = r0 - ag[j + R_RK * L]
    d1 = r1 - ag[j + (R_RK + 1) * L]
    if variant and ctl == CTL_HELD_MODEL:  # only −Yθ̂ is held: an update holds −Yθ̂, and ε_z ≡ 0
        t0 = -y0
        t1 = -y1
        d0 = 0.0
        d1 = 0.0
    elif variant and ctl == CTL_PD:  # the P+d torque at the step end (logged)
        c1, c2, s2, c12 = trig_s(n[0], n[1])
        t0, t1 = pd_law_s(n[8], n[9], n[10], n[11], n[12], c1, c2, s2, c12, n[0], n[1], n[2],
                          n[3], tg0, tg1, p[5], p[6], g)
    cu = j + R_CUR * L
    ag[cu + C_R * L] = r0
    ag[cu + (C_R + 1) * L] = r1
    ag[cu + C_Y * L] = y0
    ag[cu + (C_Y + 1) * L] = y1
    ag[cu + C_TAU * L] = t0
    ag[cu + (C_TAU + 1) * L] = t1
    ag[cu + C_IOTA * L] = control_trigger_part(
        math.sqrt(p0 * p0 + p1 * p1), math.sqrt(d0 * d0 + d1 * d1), math.sqrt(r0 * r0 + r1 * r1),
        p[6], ag[gn + G_SIGMA * L])
    acc = 0.0
    for c in range(NS):
        acc += abs(n[c])
    ag[cu + C_ABS * L] = acc


# The block loops start at 0 so that LLVM knows every index is non-negative (Numba's
# negative-index wraparound then folds away and the lane accesses stay contiguous).
# Each loop is compiled in two copies: the paper's controllers (held τ / continuous) on the
# ideal plant with compile-time flags (literal arguments of the inlined _lane), and one loop
# with friction and the controller mode at run time (``trigger.hold = "model"``,
# ``controller.kind = "pd"``, a plant with friction). One loop with the mode at run time cost
# +21 % per step on paper-etc (LLVM no longer unswitches it), so the paper's loop keeps its
# own copy; a third copy (friction apart from the variants) cost ~1/3 more compile time of
# the planar2 engine (its largest part: Numba's inlining of _lane, ~15-30 CPU-s a copy).
@njit(**_KERNEL)
def step_lanes4(ag, nblk, e0, e1, e2, opk, tgt, dt, g, continuous, friction=False,
                ctl=CTL_HELD):
    """Advance the agents of the first ``nblk`` blocks one step, 4 lanes per block.

    ``e0, e1, e2`` are the stage inputs at t, t + dt/2, t + dt (:data:`NSTAGE` each),
    ``opk`` the operator's (K0, K1, B0, B1), ``tgt`` the targets (see :func:`_lane`);
    ``continuous`` selects eq. (tol_event) (etcom) over the held torque of eq. (tol_c);
    ``friction`` adds the plant's friction (rows ``R_PHYS``); ``ctl`` the controller mode
    (:func:`smms.laws.control.controller_mode`): ``CTL_HELD_MODEL`` (the held model term) and
    ``CTL_PD`` (the P+d baseline) run in their own loop and override ``continuous``.
    """
    if friction or ctl == CTL_HELD_MODEL or ctl == CTL_PD:
        variant = ctl == CTL_HELD_MODEL or ctl == CTL_PD
        for b in range(nblk):
            for k in range(LANES_SMALL):
                _lane(ag, b * (NR * LANES_SMALL) + k, LANES_SMALL, e0, e1, e2, opk, tgt, dt,
                      g, continuous, friction, ctl, variant)
        return
    for b in range(nblk):
        for k in range(LANES_SMALL):
            _lane(ag, b * (NR * LANES_SMALL) + k, LANES_SMALL, e0, e1, e2, opk, tgt, dt, g,
                  continuous, False, CTL_HELD, False)


@njit(**_KERNEL)
def step_lanes8(ag, nblk, e0, e1, e2, opk, tgt, dt, g, continuous, friction=False,
                ctl=CTL_HELD):
    """As :func:`step_lanes4`, 8 lanes per block."""
    if friction or ctl == CTL_HELD_MODEL or ctl == CTL_PD:
        variant = ctl == CTL_HELD_MODEL or ctl == CTL_PD
        for b in range(nblk):
            for k in range(LANES):
                _lane(ag, b * (NR * LANES) + k, LANES, e0, e1, e2, opk, tgt, dt, g, continuous,
                      friction, ctl, variant)
        return
    for b in range(nblk):
        for k in range(LANES):
            _lane(ag, b * (NR * LANES) + k, LANES, e0, e1, e2, opk, tgt, dt, g, continuous,
                  False, CTL_HELD, False)


@njit(cache=True, parallel=True)
def step_lanes8_par(ag, nblk, nchunk, e0, e1, e2, opk, tgt, dt, g, continuous, friction=False,
                    ctl=CTL_HELD):
    """As :func:`step_lanes8` over ``nblk`` blocks cut into ``nchunk`` contiguous chunks
    that Numba's threads share (many agents). Each chunk is a view starting at its first
    block, so the vectorized serial kernel runs on it unchanged."""
    for c in prange(nchunk):
        lo = c * nblk // nchunk
        hi = (c + 1) * nblk // nchunk
        step_lanes8(ag[lo * (NR * LANES):hi * (NR * LANES)], hi - lo, e0, e1, e2, opk, tgt,
                    dt, g, continuous, friction, ctl)


@njit(cache=True)
def friction_on(ag, lg, A):  # noqa: N803
    """Whether any agent's friction rows (b or c, ``R_PHYS``) are non-zero (2**lg lanes)."""
    for k in range(A):
        for r in range(R_PHYS + NQ, R_PHYS + 3 * NQ):
            if ag[index(lg, k, r)] != 0.0:
                return True
    return False

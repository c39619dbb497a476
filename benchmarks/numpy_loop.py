"""Plain-NumPy reference simulator for SMMS teleoperation (planar 2-link arms).

An independent implementation of the model and of the discrete-time contract in
``DESIGN.md`` (shared design notes), written from the paper and the design notes only: it
imports nothing from ``smms``. It has two jobs:

1. the baseline of the speed benchmark, in two forms: the *per-agent* loop (``per_agent=True``:
   one Python iteration per step and per agent, the paper's per-agent equations on NumPy
   2-vectors, the plain transcription) and the *agent-vectorised* loop (the default: one
   Python iteration per step, NumPy over all agents at once, a much stronger baseline for many
   agents). Both do the same floating-point operations per agent, so they agree bit for bit;
2. an independent cross-check of the compiled engine.

Discrete-time contract (DESIGN.md, "Discrete-time semantics"), as implemented here:

- one base step ``dt``; classic RK4 on the continuous state (q, q̇, x, ẋ, θ̂) of all agents;
- held torques and every received network value are evaluated at the start of a step and held
  over it; delays are evaluated at the start of the step; a value sent at step index ``j`` is
  received at step start ``n`` iff it is the latest with ``j <= n - T(n dt)/dt + 1e-9``;
- triggers, transmissions and controller updates are evaluated at step ends (an instant is the
  step-end time); at one instant the master transmits first, then the slaves;
- at t = 0 both channels transmit and every controller computes its first torque (counted).

Usage as a benchmark::

    python benchmarks/numpy_loop.py [SCENARIO.toml] [--slaves N] [--steps K]
"""

from __future__ import annotations

import argparse
import bisect
import math
import time
import tomllib
from pathlib import Path

import numpy as np

PARAM_KEYS = ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2")
DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "tests" / "reference" / "golden-etc.toml"

# Column layout of the packed per-agent state row.
_Q = slice(0, 2)
_DQ = slice(2, 4)
_X = slice(4, 6)
_DX = slice(6, 8)
_TH = slice(8, 13)
NSTATE = 13


# ----------------------------------------------------------------------------- robot model


def planar2_theta(p: dict) -> np.ndarray:
    """True dynamic parameters θ (5,) of a planar 2-link arm from its physical parameters."""
    m1, m2, l1, lc1, lc2, i1, i2 = (float(p[k]) for k in PARAM_KEYS)
    return np.array(
        [
            m1 * lc1**2 + m2 * (l1**2 + lc2**2) + i1 + i2,
            m2 * l1 * lc2,
            m2 * lc2**2 + i2,
            m1 * lc1 + m2 * l1,
            m2 * lc2,
        ]
    )


def planar2_mcg(theta, q, dq, g):
    """M (A,2,2), C (A,2,2), G (A,2) from θ (A,5), q, dq (A,2) (used by the tests)."""
    theta = np.atleast_2d(theta)
    q = np.atleast_2d(q)
    dq = np.atleast_2d(dq)
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    t1, t2, t3, t4, t5 = theta.T
    a = len(q)
    M = np.empty((a, 2, 2))
    M[:, 0, 0] = t1 + 2 * t2 * c2
    M[:, 0, 1] = M[:, 1, 0] = t3 + t2 * c2
    M[:, 1, 1] = t3
    h = t2 * s2
    C = np.zeros((a, 2, 2))
    C[:, 0, 0] = -h * dq[:, 1]
    C[:, 0, 1] = -h * (dq[:, 0] + dq[:, 1])
    C[:, 1, 0] = h * dq[:, 0]
    c12 = np.cos(q[:, 0] + q[:, 1])
    G = np.stack([g * (t4 * np.cos(q[:, 0]) + t5 * c12), g * t5 * c12], axis=1)
    return M, C, G


def planar2_regressor(q, dq, a, b, g):
    """Y (A,2,5) with M(q) a + C(q, dq) b − G(q) = Y θ."""
    q = np.atleast_2d(q)
    dq = np.atleast_2d(dq)
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    Y = np.zeros((len(q), 2, 5))
    Y[:, 0, 0] = a[:, 0]
    Y[:, 0, 1] = c2 * (2 * a[:, 0] + a[:, 1]) - s2 * (
        dq[:, 1] * b[:, 0] + (dq[:, 0] + dq[:, 1]) * b[:, 1]
    )
    Y[:, 0, 2] = a[:, 1]
    Y[:, 0, 3] = -g * c1
    Y[:, 0, 4] = -g * c12
    Y[:, 1, 1] = c2 * a[:, 0] + s2 * dq[:, 0] * b[:, 0]
    Y[:, 1, 2] = a[:, 0] + a[:, 1]
    Y[:, 1, 4] = -g * c12
    return Y


# ----------------------------------------------------------------------------- network


class Delay:
    """Delay model T(t) with its bound d and rate bound p (kinds none, constant, sine)."""

    def __init__(self, spec: dict | None):
        spec = dict(spec or {"kind": "none"})
        self.kind = spec.get("kind", "none")
        if self.kind == "none":
            self.bound, self.rate = 0.0, 0.0
        elif self.kind == "constant":
            self.value = float(spec.get("value", spec.get("bound", 0.0)))
            self.bound, self.rate = float(spec.get("bound", self.value)), 0.0
        elif self.kind == "sine":
            self.bound = float(spec["bound"])
            self.period = float(spec["period"])
            self.phase = float(spec.get("phase", 0.0))
            self.rate = math.pi * self.bound / self.period
        else:
            raise NotImplementedError(f"delay kind {self.kind!r} not supported by numpy_loop")

    def __call__(self, t: float) -> float:
        if self.kind == "none":
            return 0.0
        if self.kind == "constant":
            return self.value
        return 0.5 * self.bound * (1.0 + math.sin(2.0 * math.pi * t / self.period + self.phase))


class HoldChannel:
    """Delayed zero-order hold: the latest value sent at or before t − T(t).

    Send times are step indices (the instant of step end ``j`` is ``j·dt``). ``receive(n, T)``
    returns what the receiver holds over the step starting at index ``n`` when the delay is ``T``.
    """

    def __init__(self, init: np.ndarray, dt: float):
        self.init = np.array(init, dtype=float)
        self.dt = dt
        self.steps: list[int] = []
        self.values: list[np.ndarray] = []

    def send(self, step: int, value: np.ndarray) -> None:
        self.steps.append(step)
        self.values.append(np.array(value, dtype=float))

    def receive(self, n: int, delay: float) -> np.ndarray:
        thr = n - delay / self.dt + 1e-9
        idx = bisect.bisect_right(self.steps, thr) - 1
        return self.init if idx < 0 else self.values[idx]


def tod_pick(eta: np.ndarray, Q: np.ndarray) -> int:
    """TOD (Definition 1): argmax_i η_iᵀ Q_i η_i, ties to the lowest index.

    eta: (N, n); Q: (N,) scalar weights or (N, n, n) matrices.
    """
    if Q.ndim == 1:
        w = Q * np.einsum("ij,ij->i", eta, eta)
    else:
        w = np.einsum("ij,ijk,ik->i", eta, Q, eta)
    return int(np.argmax(w))  # np.argmax returns the first maximum


# ----------------------------------------------------------------------------- config


def _per_slave(value, n_slaves: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n_slaves, float(arr))
    if arr.shape != (n_slaves,):
        raise ValueError(f"{name}: expected a scalar or {n_slaves} values, got shape {arr.shape}")
    return arr


def _slaves(plant: dict) -> list[dict]:
    if "slaves" in plant:
        return list(plant["slaves"])
    if "slave" in plant:
        s = dict(plant["slave"])
        count = int(s.pop("count", 1))
        if float(s.pop("q0_spread", 0.0)) != 0.0:
            raise NotImplementedError("plant.slave.q0_spread is not supported by numpy_loop")
        return [dict(s) for _ in range(count)]
    raise ValueError("plant: need [[plant.slaves]] or [plant.slave]")


def _offsets(cfg: dict, n_slaves: int) -> np.ndarray:
    form = cfg.get("formation", {})
    if "offsets" in form:
        off = np.asarray(form["offsets"], dtype=float)
        if off.shape != (n_slaves, 2):
            raise ValueError(f"formation.offsets: expected shape ({n_slaves}, 2), got {off.shape}")
        return off
    if "radius" in form:
        ang = 2.0 * np.pi * np.arange(n_slaves) / n_slaves
        return float(form["radius"]) * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return np.zeros((n_slaves, 2))


# ----------------------------------------------------------------------------- simulator


def simulate_numpy(cfg: dict, max_steps: int | None = None, per_agent: bool = False) -> dict:
    """Simulate a scenario (parsed TOML dict) with a plain NumPy per-step loop.

    ``per_agent=True`` loops over the agents inside each step (RK4 and controller updates one
    agent at a time); the default vectorises each step over all agents.

    Returns a dict with ``final_sync_error``, ``t_log``, ``sync_error``, ``control_updates``
    (master first, t = 0 included), ``transmissions`` {forward, backward} (t = 0 included),
    ``tod_picks`` (per slave), ``steps``, ``t_final`` and ``wall_time_s``.
    """
    scheme = cfg.get("scheme", "etc")
    if scheme not in ("etc", "etcom", "periodic"):
        raise ValueError(f"scheme: unknown {scheme!r}")
    dt = float(cfg.get("dt", 1e-3))
    duration = float(cfg["duration"])
    log_dt = float(cfg.get("log_dt", dt))
    plant = cfg["plant"]
    if plant.get("model", "planar2") != "planar2":
        raise NotImplementedError("only model planar2")
    g = float(plant.get("gravity", 9.81))
    slaves = _slaves(plant)
    N = len(slaves)
    A = N + 1
    agents = [plant["master"], *slaves]
    theta_true = np.array([planar2_theta(p) for p in agents])
    t1, t2, t3, t4, t5 = (theta_true[:, j].copy() for j in range(5))
    offsets = _offsets(cfg, N)

    gains = cfg["gains"]
    kappa = float(gains["kappa"])
    lam = float(gains["lam"])
    Gamma = float(gains["Gamma"])
    beta_m = float(gains["beta_m"])
    alpha = np.concatenate([[float(gains["alpha_m"])], _per_slave(gains["alpha_s"], N, "alpha_s")])
    beta = np.concatenate([[beta_m], _per_slave(gains["beta_s"], N, "beta_s")])

    trig = cfg.get("trigger", {})
    # trigger.hold = "model": only Y θ̂(t_k) is held between controller events, −κ r is applied
    # at every RK4 stage (docs/semantics.md); "torque" (the paper) holds the whole τ(t_k)
    hold = trig.get("hold", "torque")
    if hold not in ("torque", "model"):
        raise ValueError(f"trigger.hold: unknown {hold!r}")
    hold_model = hold == "model" and scheme != "etcom"
    # controller.kind = "pd": the P+d baseline (scheme periodic): τ = −κ (q̇ + λ (q − q_d))
    # + G(q) with the gravity of a fixed θ̂ (Γ = 0), evaluated at every RK4 stage; the agents
    # transmit q instead of x
    ctrl = cfg.get("controller", {})
    pd = ctrl.get("kind", "paper") == "pd"
    if pd and scheme != "periodic":
        raise ValueError("controller.kind = 'pd' needs scheme = 'periodic'")
    net = cfg.get("network", {})
    protocol = net.get("protocol", "tod")
    if protocol not in ("tod", "rr", "random", "all"):
        raise ValueError(f"network.protocol: unknown {protocol!r}")
    H = round(float(net["h"]) / dt)
    if H < 1 or abs(H * dt - float(net["h"])) > 1e-9 * max(1.0, float(net["h"])):
        raise ValueError("network.h: must be a positive whole multiple of dt")
    Qraw = np.asarray(net.get("Q", 1.0), dtype=float)
    if Qraw.ndim == 0:
        Q = np.full(N, float(Qraw))
    elif Qraw.ndim == 1:
        Q = _per_slave(Qraw, N, "network.Q")
    else:
        Q = Qraw.reshape(N, 2, 2)
    heartbeat = bool(net.get("heartbeat", True))
    hold_init = net.get("hold_init", "zero")
    if hold_init not in ("zero", "initial"):
        raise ValueError(f"network.hold_init: unknown {hold_init!r}")
    fwd_delay = Delay(net.get("forward"))
    bwd_delay = Delay(net.get("backward"))
    rng = np.random.default_rng(cfg.get("seed", 0))

    # initial state
    S = np.zeros((A, NSTATE))
    S[:, _Q] = np.array([p["q0"] for p in agents], dtype=float)
    S[:, _DQ] = np.array([p.get("dq0", [0.0, 0.0]) for p in agents], dtype=float)
    S[:, _X] = S[:, _Q]
    if "theta0" in gains:
        S[:, _TH] = np.broadcast_to(np.asarray(gains["theta0"], dtype=float), (A, 5))
    if pd:  # the P+d's fixed gravity estimate (controller.gravity)
        grav = ctrl.get("gravity", "true")
        if grav == "true":
            S[:, _TH] = theta_true
        elif grav == "none":
            S[:, _TH] = 0.0

    total_steps = round(duration / dt)
    steps = total_steps if max_steps is None else min(int(max_steps), total_steps)
    L = max(1, round(log_dt / dt))

    # ---- kernels (closures over the per-agent constants)
    def yth_r(X):
        """Controller terms at packed state X: (Y θ̂ components u1,u2, r1,r2, Y pieces)."""
        q1, q2 = X[:, 0], X[:, 1]
        dq1, dq2 = X[:, 2], X[:, 3]
        e1, e2 = q1 - X[:, 4], q2 - X[:, 5]
        a1, a2 = lam * (dq1 - X[:, 6]), lam * (dq2 - X[:, 7])
        b1, b2 = lam * e1, lam * e2
        c2, s2 = np.cos(q2), np.sin(q2)
        gc1, gc12 = g * np.cos(q1), g * np.cos(q1 + q2)
        y12 = c2 * (2.0 * a1 + a2) - s2 * (dq2 * b1 + (dq1 + dq2) * b2)
        y22 = c2 * a1 + s2 * dq1 * b1
        y23 = a1 + a2
        h1, h2, h3, h4, h5 = X[:, 8], X[:, 9], X[:, 10], X[:, 11], X[:, 12]
        u1 = a1 * h1 + y12 * h2 + a2 * h3 - gc1 * h4 - gc12 * h5
        u2 = y22 * h2 + y23 * h3 - gc12 * h5
        r1, r2 = dq1 + lam * e1, dq2 + lam * e2
        return u1, u2, r1, r2, (a1, a2, y12, y22, y23, gc1, gc12, c2, s2)

    def deriv(X, tgt, tau, sl):
        """Time derivative of the packed state of agents ``sl``; tau held, or None =
        continuous."""
        u1, u2, r1, r2, (a1, a2, y12, y22, y23, gc1, gc12, c2, s2) = yth_r(X)
        if pd:  # gravity of θ̂: Y(q, 0, 0, 0) θ̂ = −gc1 θ̂4 − gc12 θ̂5, −gc12 θ̂5
            g1 = -gc1 * X[:, 11] - gc12 * X[:, 12]
            g2 = -gc12 * X[:, 12]
            tau1 = -kappa * (X[:, 2] + lam * (X[:, 0] - tgt[:, 0])) - g1
            tau2 = -kappa * (X[:, 3] + lam * (X[:, 1] - tgt[:, 1])) - g2
        elif tau is None:
            tau1, tau2 = -kappa * r1 - u1, -kappa * r2 - u2
        else:
            tau1, tau2 = tau[:, 0], tau[:, 1]
            if hold_model:  # the held value is −Y θ̂(t_k); the damping −κ r is not held
                tau1, tau2 = tau1 - kappa * r1, tau2 - kappa * r2
        dq1, dq2 = X[:, 2], X[:, 3]
        p1, p2, p3, p4, p5 = t1[sl], t2[sl], t3[sl], t4[sl], t5[sl]
        hs = p2 * s2
        # rhs = τ − C q̇ − G
        f1 = tau1 + hs * (dq2 * dq1 + (dq1 + dq2) * dq2) - (p4 * gc1 + p5 * gc12)
        f2 = tau2 - hs * dq1 * dq1 - p5 * gc12
        m11 = p1 + 2.0 * p2 * c2
        m12 = p3 + p2 * c2
        det = m11 * p3 - m12 * m12
        D = np.empty_like(X)
        D[:, 0:2] = X[:, 2:4]
        D[:, 2] = (p3 * f1 - m12 * f2) / det
        D[:, 3] = (m11 * f2 - m12 * f1) / det
        D[:, 4:6] = X[:, 6:8]
        D[:, 6:8] = (
            -alpha[sl, None] * X[:, 6:8]
            - kappa * (X[:, 4:6] - X[:, 0:2])
            - beta[sl, None] * (X[:, 4:6] - tgt)
        )
        gam = 0.0 if pd else Gamma  # the P+d does not adapt
        D[:, 8] = gam * a1 * r1
        D[:, 9] = gam * (y12 * r1 + y22 * r2)
        D[:, 10] = gam * (a2 * r1 + y23 * r2)
        D[:, 11] = -gam * gc1 * r1
        D[:, 12] = -gam * gc12 * (r1 + r2)
        return D

    def sync_err(X):
        d = X[0, _Q][None, :] - (X[1:, _Q] - offsets)
        return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))))

    # ---- network state
    xm0 = S[0, _X].copy()
    xs0 = S[1:, _X].copy()
    init_recv_m = xm0 if hold_init == "initial" else np.zeros(2)
    init_recv_s = xs0 if hold_init == "initial" else np.zeros((N, 2))
    fwd = HoldChannel(init_recv_m, dt)
    bwd = HoldChannel(init_recv_s, dt)
    xhat = init_recv_s.copy()  # sender-side held vector x̂ (slave side)
    xbar_m = xm0.copy()  # master's last sent value
    xbar_s = xs0.copy()  # slaves' samples at the last slave-side instant
    tod_picks = np.zeros(N, dtype=np.int64)
    n_fwd = 0
    n_bwd = 0
    k_slave = 0  # slave-side instant counter
    last_slave_step = 0

    sent = _Q if pd else _X  # what the agents transmit

    def master_send(step):
        nonlocal n_fwd, xbar_m
        xbar_m = S[0, sent].copy()
        fwd.send(step, xbar_m)
        n_fwd += 1

    def slave_instant(step):
        nonlocal n_bwd, k_slave, last_slave_step, xbar_s
        xs = S[1:, sent]
        if protocol == "all":
            xhat[:] = xs
            tod_picks[:] += 1
        else:
            if protocol == "tod":
                i = tod_pick(xhat - xs, Q)
            elif protocol == "rr":
                i = k_slave % N
            else:
                i = int(rng.integers(N))
            xhat[i] = xs[i]
            tod_picks[i] += 1
        xbar_s = xs.copy()
        bwd.send(step, xhat)
        n_bwd += 1
        k_slave += 1
        last_slave_step = step

    # etcom thresholds
    if scheme == "etcom":
        c_m = float(trig["c_m"])
        c_s = _per_slave(trig["c_s"], N, "trigger.c_s")
        eps_c = float(trig["epsilon_c"])
        nu_c = float(trig["nu_c"])
        km = 2.0 * c_m * (1.0 - fwd_delay.rate) / beta_m
        ks = 2.0 * c_s * (1.0 - bwd_delay.rate) / beta_m  # β_m, as in the paper's proof
    if scheme == "etc":
        sigma = float(trig["sigma"])
        eps_t = float(trig["epsilon"])
        nu_t = float(trig["nu"])

    # ---- t = 0: both channels transmit, every controller computes its first torque
    t_start = time.perf_counter()
    master_send(0)
    slave_instant(0)
    u1, u2, r1, r2, _ = yth_r(S)
    kh = 0.0 if hold_model else kappa  # the κ of the held part of τ
    tau = np.stack([-kh * r1 - u1, -kh * r2 - u2], axis=1)
    ref_u = np.stack([u1, u2], axis=1)
    ref_r = np.stack([r1, r2], axis=1)
    updates = np.ones(A, dtype=np.int64)

    n_log = steps // L + 1
    t_log = np.arange(n_log) * L * dt
    sync_log = np.empty(n_log)
    sync_log[0] = sync_err(S)
    tgt = np.empty((A, 2))
    half = 0.5 * dt
    sixth = dt / 6.0
    cont = scheme == "etcom"
    # agents handled together: one agent at a time (per-agent loop) or all at once
    groups = [slice(k, k + 1) for k in range(A)] if per_agent else [slice(None)]

    for n in range(steps):
        t = n * dt
        # received values at step start, held over the step
        xm_recv = fwd.receive(n, fwd_delay(t))
        xs_recv = bwd.receive(n, bwd_delay(t))
        tgt[0] = xs_recv.mean(axis=0)
        tgt[1:] = offsets + xm_recv
        for sl in groups:
            X = S[sl]
            tg = tgt[sl]
            tau_arg = None if cont else tau[sl]
            k1 = deriv(X, tg, tau_arg, sl)
            k2 = deriv(X + half * k1, tg, tau_arg, sl)
            k3 = deriv(X + half * k2, tg, tau_arg, sl)
            k4 = deriv(X + dt * k3, tg, tau_arg, sl)
            X += sixth * (k1 + 2.0 * (k2 + k3) + k4)

        n1 = n + 1
        t1_ = n1 * dt
        # network at the step end: master first, then the slaves
        if scheme == "etcom":
            dm = S[0, _X] - xbar_m
            vm = S[0, _DX]
            decay = eps_c * math.exp(-nu_c * t1_)
            if dm @ dm >= km * (vm @ vm) + decay:
                master_send(n1)
            ds = S[1:, _X] - xbar_s
            vs = S[1:, _DX]
            fire = np.einsum("ij,ij->i", ds, ds) >= ks * np.einsum("ij,ij->i", vs, vs) + decay
            if fire.any() or (heartbeat and n1 - last_slave_step >= H):
                slave_instant(n1)
        elif n1 % H == 0:
            master_send(n1)
            slave_instant(n1)

        # controllers at the step end
        if scheme == "etc":
            dec = eps_t * math.exp(-nu_t * t1_)
            for sl in groups:
                u1, u2, r1, r2, _ = yth_r(S[sl])
                ru, rr = ref_u[sl], ref_r[sl]
                rho = np.hypot(u1 - ru[:, 0], u2 - ru[:, 1])
                eps = np.hypot(r1 - rr[:, 0], r2 - rr[:, 1])
                iota = rho + kh * eps - 0.5 * sigma * np.hypot(r1, r2)
                iota -= dec
                upd = iota >= 0.0
                if upd.any():
                    ta = tau[sl]
                    ta[upd, 0] = -kh * r1[upd] - u1[upd]
                    ta[upd, 1] = -kh * r2[upd] - u2[upd]
                    ru[upd, 0], ru[upd, 1] = u1[upd], u2[upd]
                    rr[upd, 0], rr[upd, 1] = r1[upd], r2[upd]
                    updates[sl] += upd
        elif scheme == "periodic":
            for sl in groups:
                u1, u2, r1, r2, _ = yth_r(S[sl])
                ta = tau[sl]
                ta[:, 0] = -kh * r1 - u1
                ta[:, 1] = -kh * r2 - u2

        if n1 % L == 0:
            sync_log[n1 // L] = sync_err(S)

    wall = time.perf_counter() - t_start
    if scheme != "etc":
        updates = np.full(A, steps + 1, dtype=np.int64)
    return {
        "final_sync_error": sync_err(S),
        "t_log": t_log,
        "sync_error": sync_log,
        "control_updates": [int(v) for v in updates],
        "transmissions": {"forward": int(n_fwd), "backward": int(n_bwd)},
        "tod_picks": [int(v) for v in tod_picks],
        "steps": int(steps),
        "t_final": steps * dt,
        "wall_time_s": wall,
        "state": S.copy(),
    }


# ----------------------------------------------------------------------------- benchmark


def scaled_scenario(cfg: dict, n_slaves: int) -> dict:
    """A copy of ``cfg`` with ``n_slaves`` slaves (cycled from its list), offsets on a circle."""
    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cfg.items()}
    plant = dict(cfg["plant"])
    base = _slaves(plant)
    plant.pop("slave", None)
    plant["slaves"] = [dict(base[i % len(base)]) for i in range(n_slaves)]
    cfg["plant"] = plant
    cfg["formation"] = {"radius": 0.3}
    net = dict(cfg.get("network", {}))
    if np.ndim(net.get("Q", 1.0)) == 1:
        net["Q"] = [1.0] * n_slaves
    cfg["network"] = net
    gains = dict(cfg["gains"])
    for key in ("alpha_s", "beta_s"):
        if np.ndim(gains[key]) == 1:
            gains[key] = float(np.mean(gains[key]))
    cfg["gains"] = gains
    return cfg


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO))
    ap.add_argument("--slaves", type=int, nargs="*", default=[3, 100])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--per-agent", action="store_true",
                    help="loop over the agents inside each step (default: vectorised)")
    args = ap.parse_args(argv)
    with open(args.scenario, "rb") as fh:
        cfg = tomllib.load(fh)
    for n in args.slaves:
        res = simulate_numpy(scaled_scenario(cfg, n), max_steps=args.steps,
                             per_agent=args.per_agent)
        sps = res["steps"] / res["wall_time_s"]
        print(
            f"{cfg.get('name', '?')} scheme={cfg.get('scheme')} N={n}: {res['steps']} steps in "
            f"{res['wall_time_s']:.3f} s -> {sps:,.0f} steps/s, "
            f"{sps * (n + 1):,.0f} robot-steps/s"
        )


if __name__ == "__main__":
    main()

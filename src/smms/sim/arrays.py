"""Scenario → the arrays both engines share: network, books, trigger families, forces.

One builder for both state layouts: :mod:`smms.sim.planar_state` (planar2's SIMD lanes) and
:mod:`smms.sim.chain_state` (any serial chain) take every array that does not depend on the
layout from here — the delay parameters and ring buffers of both channels, the TOD weights and
held values (:func:`network_arrays`), the counters, statistics, event log and decimated log
(:func:`book_arrays`), the trigger families' constants (:func:`trigger_families`), the
operator's force (:func:`operator_spec`) and the walls and disturbance amplitudes
(:func:`walls_and_disturbance`) — and only pack them into their own layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from smms.laws.network import P_ALL, PROTOCOLS
from smms.scenario import Scenario
from smms.sim import books as B

#: operator kinds, the codes both engines read
OPK_NONE, OPK_SPRING, OPK_PULSE = 0, 1, 2


def _stats(A: int) -> np.ndarray:
    st = np.zeros((A, 5))
    st[:, B.ST_MIN] = np.inf
    return st



def tod_weights(sc: Scenario, Q: np.ndarray | None) -> np.ndarray:
    """The TOD weights of a run: ``Q`` if given, else the scenario's (``network.Q =
    "certificate"`` needs them passed: :func:`simulate` computes them)."""
    if Q is not None:
        return Q
    if isinstance(sc.Q, str):
        raise ValueError("network.Q = 'certificate': pass the certificate's weights "
                         "(smms.simulate.simulate does this)")
    return sc.Q


def network_arrays(sc: Scenario, Q: np.ndarray) -> dict[str, np.ndarray]:
    """The network's arrays of a run (any n): delay parameters and knots, TOD weights, the
    broadcast and held values, the initial holds, the channels' ring buffers, picks and η."""
    N, n = sc.N, sc.n
    protocol = PROTOCOLS.index(sc.protocol)
    dpar = np.vstack([sc.forward.params(), sc.backward.params()])
    K = max(sc.forward.knots_t.size, sc.backward.knots_t.size)
    dkt = np.zeros((2, K))
    dkv = np.zeros((2, K))
    dkn = np.zeros(2, dtype=np.int64)
    for ch, dm in enumerate((sc.forward, sc.backward)):
        dkn[ch] = dm.knots_t.size
        dkt[ch, : dm.knots_t.size] = dm.knots_t
        dkv[ch, : dm.knots_v.size] = dm.knots_v
    # initial hold (Definition 1: zero; or the initial state)
    xhat = np.zeros((N, n))
    recv_m = np.zeros(n)
    if sc.data["network"]["hold_init"] == "initial":
        xhat[:] = sc.q0[1:]
        recv_m[:] = sc.q0[0]
    # ring buffers: entries in flight within one delay bound, per instant 1 (or N for 'all')
    cap_f = int(math.ceil(sc.forward.bound / sc.dt)) + 4
    cap_b = (int(math.ceil(sc.backward.bound / sc.dt)) + 4) * (N if protocol == P_ALL else 1)
    return dict(
        Q=np.ascontiguousarray(Q, dtype=float), dpar=dpar, dkt=dkt, dkv=dkv, dkn=dkn,
        xbar_m=np.zeros(n), xhat=xhat, xbar_s=np.zeros((N, n)), recv_m=recv_m,
        recv_hat=xhat.copy(), recv_sum=xhat.sum(axis=0),
        fbuf_step=np.zeros(cap_f, dtype=np.int64), fbuf_slave=np.zeros(cap_f, dtype=np.int64),
        fbuf_val=np.zeros((cap_f, n)), fptr=np.zeros(2, dtype=np.int64),
        bbuf_step=np.zeros(cap_b, dtype=np.int64), bbuf_slave=np.zeros(cap_b, dtype=np.int64),
        bbuf_val=np.zeros((cap_b, n)), bptr=np.zeros(2, dtype=np.int64),
        picks=np.zeros(N, dtype=np.int64), eta=np.zeros((N, n)))


def book_arrays(sc: Scenario) -> dict[str, np.ndarray]:
    """Counters, statistics, the event log and the decimated log of a run (any n, p)."""
    N, n, A = sc.N, sc.n, sc.N + 1
    ist = np.zeros(B.NISTATE, dtype=np.int64)
    ist[B.S_RNG] = (sc.seed * 0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D) % (2**63 - 1) or 1
    L = sc.n_steps // sc.log_every + 1
    la = len(sc.log_agents)
    n_sync = min(N, 64)
    # the event log never needs more room than the events a run can have: controller updates
    # (etc only) of every agent and one event per channel instant, at most one per step each
    max_ev = min(sc.data["log"]["max_events"],
                 ((A if sc.scheme == "etc" else 0) + 2) * (sc.n_steps + 1))
    return dict(
        ist=ist, st_ctrl=_stats(A), st_f=_stats(1), st_b=_stats(1),
        ev_t=np.zeros(max_ev), ev_agent=np.zeros(max_ev, dtype=np.int64),
        ev_kind=np.zeros(max_ev, dtype=np.int64), ev_slave=np.zeros(max_ev, dtype=np.int64),
        log_idx=sc.log_agents, log_t=np.full(L, np.nan), log_q=np.full((L, la, n), np.nan),
        log_dq=np.full((L, la, n), np.nan), log_x=np.full((L, la, n), np.nan),
        log_dx=np.full((L, la, n), np.nan), log_th=np.full((L, la, sc.p), np.nan),
        log_tau=np.full((L, la, n), np.nan), log_sync=np.full((L, n_sync), np.nan),
        log_sync_stats=np.full((L, 4), np.nan), trig=np.zeros((A, 2)))


def trigger_families(sc: Scenario) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(control kind, communication kind, control parameters, communication parameters) for
    :func:`smms.laws.triggers.family_event`: (floor, τ_min, λ_η, θ_η) each; the communication
    floor is given as a distance (rad) and used squared, as ι′ compares squared norms."""
    from smms.laws.triggers import TRIGGER_KINDS

    tr = sc.data["trigger"]
    tpar = np.array([tr["floor"], tr["tau_min"], tr["lambda_eta"], tr["theta_eta"]])
    cpar = np.array([tr["floor_c"] ** 2, tr["tau_min_c"], tr["lambda_eta_c"],
                     tr["theta_eta_c"]])
    return (TRIGGER_KINDS.index(tr["kind"]), TRIGGER_KINDS.index(tr["comm_kind"]), tpar, cpar)


@dataclass(frozen=True)
class OperatorSpec:
    """The operator's force on the master (``[operator]``), per joint (n,) arrays: spring
    stiffness ``K``, damping ``B``, amplitude, phase and centre of the pulled reference, its
    frequency and active interval [t_on, t_off]; ``kind`` is an ``OPK_*`` code."""

    kind: int
    K: np.ndarray  # noqa: N815
    B: np.ndarray  # noqa: N815
    amp: np.ndarray
    phase: np.ndarray
    center: np.ndarray
    freq: float
    t_on: float
    t_off: float


def operator_spec(sc: Scenario) -> OperatorSpec:
    """The operator of ``sc`` (``none`` | ``spring`` | ``pulse``) as per-joint arrays."""
    o = sc.data["operator"]
    n = sc.n
    z = np.zeros(n)
    kind = o["kind"]
    if kind == "none":
        return OperatorSpec(OPK_NONE, z, z.copy(), z.copy(), z.copy(), z.copy(), 0.0, 0.0, 0.0)

    def vec(key):
        return np.broadcast_to(np.asarray(o[key], dtype=float), (n,)).copy()

    if kind == "pulse":
        return OperatorSpec(OPK_PULSE, z, z.copy(), vec("amplitude"), z.copy(), z.copy(), 0.0,
                            float(o["t_on"]), float(o["t_on"] + o["width"]))
    return OperatorSpec(OPK_SPRING, vec("stiffness"), vec("damping"), vec("amplitude"),
                        vec("phase"), np.asarray(o["center"], dtype=float),
                        float(o["frequency"]), float(o["t_on"]), float(o["t_off"]))


def walls_and_disturbance(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Walls (A, n, 4: position, side (+1 upper, −1 lower), K (0: none), B) and disturbance
    amplitudes (A, n)."""
    A, n = sc.N + 1, sc.n
    walls = np.zeros((A, n, 4))
    walls[:, :, 1] = 1.0
    for wall in sc.data["environment"].get("walls", []):
        k, j = wall["slave"], wall["joint"] - 1
        walls[k, j] = (wall["position"], 1.0 if wall["side"] == "upper" else -1.0,
                       wall["stiffness"], wall["damping"])
    d = sc.data["disturbance"]
    amp = np.zeros((A, n))
    amp[disturbed_agents(d, A)] = np.broadcast_to(d["amplitude"], (n,))
    return walls, amp


def disturbed_agents(d: dict, A: int) -> np.ndarray:
    """Indices of the agents that ``[disturbance].agents`` names (all, master, slaves, list)."""
    agents = d["agents"]
    if agents == "all":
        return np.arange(A)
    if agents == "master":
        return np.array([0])
    if agents == "slaves":
        return np.arange(1, A)
    return np.array(agents, dtype=int)



"""Scenario → the planar2 engine's arrays (:class:`EngineState`, :mod:`smms.sim.engine`).

The layout-free arrays (network, books, trigger families, operator, walls) come from
:mod:`smms.sim.arrays`, shared with the chain engine's builder; this module packs the agents'
rows into SIMD lanes (:mod:`smms.sim.lanes`) and the operator and walls into the planar
engine's flat columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smms.laws.control import controller_mode
from smms.laws.network import PROTOCOLS
from smms.scenario import Scenario
from smms.sim import engine as E
from smms.sim import lanes as La
from smms.sim.arrays import (
    OPK_NONE,
    OperatorSpec,
    book_arrays,
    network_arrays,
    operator_spec,
    tod_weights,
    trigger_families,
    walls_and_disturbance,
)


@dataclass
class EngineState:
    """All arrays of one run (inputs, state, outputs, scratch); see :mod:`smms.sim.engine`."""

    ag: np.ndarray
    Q: np.ndarray
    fcfg: np.ndarray
    icfg: np.ndarray
    dpar: np.ndarray
    dkt: np.ndarray
    dkv: np.ndarray
    dkn: np.ndarray
    op: np.ndarray
    ist: np.ndarray
    xbar_m: np.ndarray
    xhat: np.ndarray
    xbar_s: np.ndarray
    recv_m: np.ndarray
    recv_hat: np.ndarray
    recv_sum: np.ndarray
    fbuf_step: np.ndarray
    fbuf_slave: np.ndarray
    fbuf_val: np.ndarray
    fptr: np.ndarray
    bbuf_step: np.ndarray
    bbuf_slave: np.ndarray
    bbuf_val: np.ndarray
    bptr: np.ndarray
    picks: np.ndarray
    st_ctrl: np.ndarray
    st_f: np.ndarray
    st_b: np.ndarray
    ev_t: np.ndarray
    ev_agent: np.ndarray
    ev_kind: np.ndarray
    ev_slave: np.ndarray
    log_idx: np.ndarray
    log_t: np.ndarray
    log_q: np.ndarray
    log_dq: np.ndarray
    log_x: np.ndarray
    log_dx: np.ndarray
    log_th: np.ndarray
    log_tau: np.ndarray
    log_sync: np.ndarray
    log_sync_stats: np.ndarray
    trig: np.ndarray
    stage: np.ndarray
    eta: np.ndarray

    @property
    def n_agents(self) -> int:
        return int(self.icfg[E.I_NAGENTS])

    @property
    def lanes(self) -> int:
        """Agents per block of :attr:`ag` (:mod:`smms.sim.lanes`)."""
        return 1 << int(self.icfg[E.I_LANESLOG2])

    def rows(self, rows: slice | int) -> np.ndarray:
        """Rows of the blocked agent array as (rows, A), padding dropped (a copy)."""
        return La.unpack(self.ag, self.n_agents, self.lanes, rows)

    @property
    def S(self) -> np.ndarray:  # noqa: N802
        """State (13, A): q, q̇, x, ẋ, θ̂ (a copy)."""
        return self.rows(slice(La.R_S, La.R_S + La.NS))

    @property
    def tau(self) -> np.ndarray:
        """Held torques τ(t_k), (2, A) (a copy)."""
        return self.rows(slice(La.R_TAU, La.R_TAU + La.NQ))

    def agent_state(self) -> np.ndarray:
        """The state of the real agents as an (A, 13) array (a copy; padding dropped)."""
        return np.ascontiguousarray(self.S.T)

    @property
    def net(self) -> E.Network:
        """The network's arrays as the engine's :data:`smms.sim.engine.Network` (views)."""
        return E.Network(*(getattr(self, f) for f in E.Network._fields))

    @property
    def bk(self) -> E.Books:
        """The bookkeeping arrays as the engine's :data:`smms.sim.engine.Books` (views)."""
        return E.Books(*(getattr(self, f) for f in E.Books._fields))

    def chunk_args(self) -> tuple:
        """Arguments of :func:`smms.sim.engine.run_chunk` after ``n_end``, in order."""
        return (self.ag, self.fcfg, self.icfg, self.op, self.net, self.bk, self.stage)

    def init_args(self) -> tuple:
        """Arguments of :func:`smms.sim.engine.initialize`."""
        return (self.ag, self.fcfg, self.icfg, self.net, self.bk)


def build_state(sc: Scenario, Q: np.ndarray | None = None, *, lanes: int | None = None,
                chunks: int = 0) -> EngineState:
    """Allocate and fill every engine array for scenario ``sc``.

    Parameters
    ----------
    sc : Scenario
    Q : ndarray, optional
        TOD weights instead of the scenario's (used when ``network.Q = "certificate"``).
    lanes : {4, 8}, optional
        Agents per SIMD block (default :func:`smms.sim.lanes.lanes_for`, or 8 when ``chunks``
        > 1). Results do not depend on it (tested); it is a speed choice.
    chunks : int
        Threads that share one step's agent blocks (8 lanes only): 0 lets
        :func:`smms.simulate.run_state` choose (:func:`smms.sim.build.thread_chunks`), 1 keeps
        a run on one thread (the batch kernel's runs are parallel already).
    """
    A = sc.N + 1
    lanes, chunks = _lanes_and_chunks(A, lanes, chunks)
    spec = operator_spec(sc)
    wallp = _wall_disturbance_array(*walls_and_disturbance(sc))
    icfg = _int_config(sc, spec.kind, wallp, lanes, chunks)
    return EngineState(
        ag=La.pack(_agent_columns(sc, wallp), A, lanes), fcfg=_float_config(sc), icfg=icfg,
        op=_operator_array(spec), **network_arrays(sc, tod_weights(sc, Q)), **book_arrays(sc),
        stage=np.zeros((3, La.NSTAGE)),
    )


def _lanes_and_chunks(A: int, lanes: int | None, chunks: int) -> tuple[int, int]:
    """Validated (lanes per block, threads per step) of a run with ``A`` agents."""
    if isinstance(chunks, bool) or not isinstance(chunks, int | np.integer) or chunks < 0:
        raise ValueError(f"chunks: must be a whole number >= 0, not {chunks!r}")
    chunks = int(chunks)
    if lanes is None:
        lanes = La.LANES if chunks > 1 else La.lanes_for(A)
    if (isinstance(lanes, bool) or not isinstance(lanes, int | np.integer)
            or lanes not in (La.LANES_SMALL, La.LANES)):
        raise ValueError(f"lanes: must be {La.LANES_SMALL} or {La.LANES}, not {lanes!r}")
    lanes = int(lanes)
    if lanes == La.LANES_SMALL and chunks > 1:
        raise ValueError(f"chunks: threads share 8-lane blocks only (lanes = {lanes})")
    return lanes, chunks


def _agent_columns(sc: Scenario, wallp: np.ndarray) -> dict[int, np.ndarray]:
    """Every per-agent row of the lanes: the state (q, q̇, x, ẋ, θ̂; x(0) = q(0), ẋ(0) = 0),
    θ, the gains, walls and disturbance, the formation offsets γ and the master flag."""
    A = sc.N + 1
    S0 = np.zeros((A, La.NS))
    S0[:, 0:2] = sc.q0
    S0[:, 2:4] = sc.dq0
    S0[:, 4:6] = sc.q0  # x(0) = q(0), ẋ(0) = 0
    S0[:, 8:] = sc.theta0
    G = np.zeros((A, La.NGAINS))
    G[:, La.G_KAPPA] = sc.kappa
    G[:, La.G_LAM] = sc.lam
    G[:, La.G_GAMMA] = sc.Gamma
    G[:, La.G_ALPHA] = sc.alpha
    G[:, La.G_BETA] = sc.beta
    G[:, La.G_SIGMA] = sc.sigma
    G[:, La.G_EPS] = sc.epsilon
    G[:, La.G_NU] = sc.nu
    G[:, La.G_C] = sc.c
    G[:, La.G_TAUMAX] = sc.tau_max if sc.tau_max is not None else np.inf
    cols = {La.R_S + c: S0[:, c] for c in range(La.NS)}
    cols.update({La.R_TH + c: sc.theta[:, c] for c in range(La.NP)})
    cols.update({La.R_GAIN + c: G[:, c] for c in range(La.NGAINS)})
    cols.update({La.R_WALL + c: wallp[c] for c in range(La.NWALLP)})
    cols.update({La.R_OFF + j: sc.offsets[:, j] for j in range(sc.n)})
    cols[La.R_MASTER] = (np.arange(A) == 0).astype(float)
    cols.update(_physics_rows(sc))
    return cols


def _physics_rows(sc: Scenario) -> dict[int, np.ndarray]:
    """The lanes' ``R_PHYS`` rows (:mod:`smms.sim.lanes`): effort bound τ̄ = min(τ_max, effort
    limit) and friction b, c, s per joint (:mod:`smms.plants.physics`)."""
    from smms.plants.physics import effort_bounds, friction_arrays

    A = sc.N + 1
    bound = effort_bounds(sc.data["plant"], None, A, La.NQ, sc.tau_max)
    fric, _ = friction_arrays(sc.data["plant"], A, La.NQ)
    rows = {La.R_PHYS + j: bound[:, j] for j in range(La.NQ)}
    for c in range(3):
        rows.update({La.R_PHYS + La.NQ * (1 + c) + j: fric[:, j, c] for j in range(La.NQ)})
    return rows


def _float_config(sc: Scenario) -> np.ndarray:
    """The run's float constants (``E.F_*``): dt, g, Algorithm 2's ε′, ν′, p_m, p_s, β_m, the
    divergence limit, the disturbance's frequency, decay and phase, the trigger families."""
    data = sc.data
    dist = data["disturbance"]
    fcfg = np.zeros(E.NFCFG)
    fcfg[E.F_DT] = sc.dt
    fcfg[E.F_G] = sc.gravity
    fcfg[E.F_EPSC] = data["trigger"]["epsilon_c"]
    fcfg[E.F_NUC] = data["trigger"]["nu_c"]
    fcfg[E.F_PM] = sc.forward.rate
    fcfg[E.F_PS] = sc.backward.rate
    fcfg[E.F_BETAM] = sc.beta[0]
    fcfg[E.F_DIVLIM] = data["limits"]["divergence"]
    fcfg[E.F_DFREQ] = dist["frequency"]
    fcfg[E.F_DDECAY] = dist["decay"]
    fcfg[E.F_DPHASE] = dist["phase"]
    _tkind, _ckind, tpar, cpar = trigger_families(sc)
    fcfg[E.F_TPAR:E.F_TPAR + len(tpar)] = tpar
    fcfg[E.F_CPAR:E.F_CPAR + len(cpar)] = cpar
    return fcfg


def _int_config(sc: Scenario, opkind: int, wallp: np.ndarray, lanes: int,
                chunks: int) -> np.ndarray:
    """The run's integer constants (``E.I_*``): scheme, protocol, h and log decimation in
    steps, heartbeat, operator and delay kinds, saturation, the agents and their blocks, and
    the trigger families' kinds."""
    A = sc.N + 1
    tkind, ckind, _tpar, _cpar = trigger_families(sc)
    icfg = np.zeros(E.NICFG, dtype=np.int64)
    icfg[E.I_SCHEME] = E.SCHEMES.index(sc.scheme)
    icfg[E.I_PROTOCOL] = PROTOCOLS.index(sc.protocol)
    icfg[E.I_HSTEPS] = sc.h_steps
    icfg[E.I_LOGEVERY] = sc.log_every
    icfg[E.I_HEARTBEAT] = int(sc.data["network"]["heartbeat"])
    icfg[E.I_OPKIND] = opkind
    icfg[E.I_DKF] = sc.forward.code
    icfg[E.I_DKB] = sc.backward.code
    bound = _physics_rows(sc)
    icfg[E.I_SATURATE] = int(any(bool(np.any(np.isfinite(bound[La.R_PHYS + j])))
                                 for j in range(La.NQ)))
    icfg[E.I_NAGENTS] = A
    icfg[E.I_FORCES] = int(opkind != OPK_NONE or bool(np.any(wallp[8:] != 0)))
    icfg[E.I_NU_UNIFORM] = int(np.all(sc.nu == sc.nu[0]))
    icfg[E.I_LANESLOG2] = lanes.bit_length() - 1
    icfg[E.I_NBLOCKS] = La.n_blocks(A, lanes)
    icfg[E.I_CHUNKS] = chunks
    icfg[E.I_TKIND] = tkind
    icfg[E.I_CKIND] = ckind
    icfg[E.I_CTL] = controller_mode(sc.scheme, sc.data["trigger"]["hold"],
                                    sc.data["controller"]["kind"])
    return icfg


def _operator_array(spec: OperatorSpec) -> np.ndarray:
    """The operator's constants in the planar engine's columns (``E.OP_*``; two joints)."""
    arr = np.zeros(E.NOP)
    if spec.kind == OPK_NONE:
        return arr
    arr[E.OP_A0], arr[E.OP_A1] = spec.amp[:2]
    arr[E.OP_TON] = spec.t_on
    arr[E.OP_TOFF] = spec.t_off
    arr[E.OP_K0], arr[E.OP_K1] = spec.K[:2]
    arr[E.OP_B0], arr[E.OP_B1] = spec.B[:2]
    arr[E.OP_PH0], arr[E.OP_PH1] = spec.phase[:2]
    arr[E.OP_C0], arr[E.OP_C1] = spec.center[:2]
    arr[E.OP_FREQ] = spec.freq
    return arr


def _wall_disturbance_array(walls: np.ndarray, amp: np.ndarray) -> np.ndarray:
    """Walls (A, 2, 4) and disturbance amplitudes (A, 2) as the lanes' rows (10, A):
    position, side, K, B of joint 1, then of joint 2, then both amplitudes."""
    A = walls.shape[0]
    arr = np.empty((La.NWALLP, A))
    for j in range(2):
        arr[4 * j: 4 * j + 4] = walls[:, j].T
    arr[8:10] = amp.T
    return arr

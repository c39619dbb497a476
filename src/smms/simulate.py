"""Scenario → engine arrays → compiled loop → :class:`~smms.result.Result`.

:class:`EngineState` owns every array the engine reads or writes; :func:`simulate` allocates
it from a scenario, runs :func:`smms.engine.run_chunk` in chunks (progress on stderr for long
runs) and wraps the outcome. A diverging run stops with time, agent and quantity, and keeps
what it computed.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smms import engine as E
from smms import lanes as La
from smms.network import P_ALL, PROTOCOLS
from smms.result import Result
from smms.scenario import Scenario


@dataclass
class EngineState:
    """All arrays of one run (inputs, state, outputs, scratch); see :mod:`smms.engine`."""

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
        """Agents per block of :attr:`ag` (:mod:`smms.lanes`)."""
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
        """The network's arrays as the engine's :data:`smms.engine.Network` (views)."""
        return E.Network(*(getattr(self, f) for f in E.Network._fields))

    @property
    def bk(self) -> E.Books:
        """The bookkeeping arrays as the engine's :data:`smms.engine.Books` (views)."""
        return E.Books(*(getattr(self, f) for f in E.Books._fields))

    def chunk_args(self) -> tuple:
        """Arguments of :func:`smms.engine.run_chunk` after ``n_end``, in order."""
        return (self.ag, self.fcfg, self.icfg, self.op, self.net, self.bk, self.stage)

    def init_args(self) -> tuple:
        """Arguments of :func:`smms.engine.initialize`."""
        return (self.ag, self.fcfg, self.icfg, self.net, self.bk)


def _stats(A: int) -> np.ndarray:
    st = np.zeros((A, 5))
    st[:, E.ST_MIN] = np.inf
    return st


def build_state(sc: Scenario, Q: np.ndarray | None = None, *, lanes: int | None = None,
                chunks: int = 0) -> EngineState:
    """Allocate and fill every engine array for scenario ``sc``.

    Parameters
    ----------
    sc : Scenario
    Q : ndarray, optional
        TOD weights instead of the scenario's (used when ``network.Q = "certificate"``).
    lanes : {4, 8}, optional
        Agents per SIMD block (default :func:`smms.lanes.lanes_for`, or 8 when ``chunks``
        > 1). Results do not depend on it (tested); it is a speed choice.
    chunks : int
        Threads that share one step's agent blocks (8 lanes only): 0 lets
        :func:`run_state` choose (:func:`thread_chunks`), 1 keeps a run on one thread (the
        batch kernel's runs are parallel already).
    """
    n, A = sc.n, sc.N + 1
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
    Q = tod_weights(sc, Q)
    data = sc.data
    dist = data["disturbance"]
    protocol = PROTOCOLS.index(sc.protocol)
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
    tkind, ckind, tpar, cpar = trigger_families(sc)
    fcfg[E.F_TPAR:E.F_TPAR + len(tpar)] = tpar
    fcfg[E.F_CPAR:E.F_CPAR + len(cpar)] = cpar
    op, opkind = _operator_array(data["operator"])
    walls = data["environment"].get("walls", [])
    wallp = _wall_disturbance_array(walls, dist, A)
    icfg = np.zeros(E.NICFG, dtype=np.int64)
    icfg[E.I_SCHEME] = E.SCHEMES.index(sc.scheme)
    icfg[E.I_PROTOCOL] = protocol
    icfg[E.I_HSTEPS] = sc.h_steps
    icfg[E.I_LOGEVERY] = sc.log_every
    icfg[E.I_HEARTBEAT] = int(data["network"]["heartbeat"])
    icfg[E.I_OPKIND] = opkind
    icfg[E.I_DKF] = sc.forward.code
    icfg[E.I_DKB] = sc.backward.code
    icfg[E.I_SATURATE] = int(sc.tau_max is not None)
    icfg[E.I_NAGENTS] = A
    icfg[E.I_FORCES] = int(opkind != E.OPK_NONE or bool(np.any(wallp[8:] != 0)))
    icfg[E.I_NU_UNIFORM] = int(np.all(sc.nu == sc.nu[0]))
    icfg[E.I_LANESLOG2] = lanes.bit_length() - 1
    icfg[E.I_NBLOCKS] = La.n_blocks(A, lanes)
    icfg[E.I_CHUNKS] = chunks
    icfg[E.I_TKIND] = tkind
    icfg[E.I_CKIND] = ckind
    net = network_arrays(sc, Q)
    books = book_arrays(sc)
    cols = {La.R_S + c: S0[:, c] for c in range(La.NS)}
    cols.update({La.R_TH + c: sc.theta[:, c] for c in range(La.NP)})
    cols.update({La.R_GAIN + c: G[:, c] for c in range(La.NGAINS)})
    cols.update({La.R_WALL + c: wallp[c] for c in range(La.NWALLP)})
    cols.update({La.R_OFF + j: sc.offsets[:, j] for j in range(n)})
    cols[La.R_MASTER] = (np.arange(A) == 0).astype(float)
    return EngineState(
        ag=La.pack(cols, A, lanes), fcfg=fcfg, icfg=icfg, op=op, **net, **books,
        stage=np.zeros((3, La.NSTAGE)),
    )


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
    ist = np.zeros(E.NISTATE, dtype=np.int64)
    ist[E.S_RNG] = (sc.seed * 0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D) % (2**63 - 1) or 1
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
    :func:`smms.triggers.family_event`: (floor, τ_min, λ_η, θ_η) each; the communication
    floor is given as a distance (rad) and used squared, as ι′ compares squared norms."""
    from smms.triggers import TRIGGER_KINDS

    tr = sc.data["trigger"]
    tpar = np.array([tr["floor"], tr["tau_min"], tr["lambda_eta"], tr["theta_eta"]])
    cpar = np.array([tr["floor_c"] ** 2, tr["tau_min_c"], tr["lambda_eta_c"],
                     tr["theta_eta_c"]])
    return (TRIGGER_KINDS.index(tr["kind"]), TRIGGER_KINDS.index(tr["comm_kind"]), tpar, cpar)


def _operator_array(op: dict) -> tuple[np.ndarray, int]:
    arr = np.zeros(E.NOP)
    kind = op["kind"]
    if kind == "none":
        return arr, E.OPK_NONE
    amp = np.broadcast_to(op["amplitude"], (2,))
    arr[E.OP_A0], arr[E.OP_A1] = amp
    arr[E.OP_TON] = op["t_on"]
    if kind == "pulse":
        arr[E.OP_TOFF] = op["t_on"] + op["width"]
        return arr, E.OPK_PULSE
    arr[E.OP_K0], arr[E.OP_K1] = np.broadcast_to(op["stiffness"], (2,))
    arr[E.OP_B0], arr[E.OP_B1] = np.broadcast_to(op["damping"], (2,))
    arr[E.OP_PH0], arr[E.OP_PH1] = np.broadcast_to(op["phase"], (2,))
    arr[E.OP_C0], arr[E.OP_C1] = op["center"]
    arr[E.OP_FREQ] = op["frequency"]
    arr[E.OP_TOFF] = op["t_off"]
    return arr, E.OPK_SPRING


def _wall_disturbance_array(walls: list[dict], d: dict, A: int) -> np.ndarray:
    """Per-agent walls (position, side, K, B per joint; K = 0: none) and disturbance
    amplitudes, shape (10, A); the disturbance's frequency, decay and phase are shared."""
    arr = np.zeros((La.NWALLP, A))
    arr[1] = arr[5] = 1.0
    for wall in walls:
        k, j = wall["slave"], wall["joint"] - 1
        arr[4 * j: 4 * j + 4, k] = (wall["position"], 1.0 if wall["side"] == "upper" else -1.0,
                                   wall["stiffness"], wall["damping"])
    arr[8:10, disturbed_agents(d, A)] = np.broadcast_to(d["amplitude"], (2,))[:, None]
    return arr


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


PAR_MIN_AGENTS = 256
_IMPORT_PID = os.getpid()


def thread_chunks(A: int) -> int:
    """How many threads share one run's agent blocks: all of Numba's threads
    (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``) from :data:`PAR_MIN_AGENTS` agents on,
    where the work of a step outweighs the thread pool's start-up (a few µs); else 1 (also
    in a process forked from the one that imported smms)."""
    import numba

    if os.getpid() != _IMPORT_PID:
        # a forked worker (a pool already runs runs in parallel): OpenMP cannot start its
        # threads again after fork() in a process that used them, so stay on one thread
        return 1
    threads = numba.get_num_threads()
    return threads if A >= PAR_MIN_AGENTS and threads > 1 else 1


def run_state(st, n_steps: int, *, progress: bool | None = None,
              chunk: int | None = None) -> float:
    """Run the t = 0 events and then ``n_steps`` steps on ``st`` (an :class:`EngineState`
    or a :class:`smms.chain_run.ChainState`); returns wall time (s)."""
    t0 = time.perf_counter()
    A = st.n_agents
    if isinstance(st, EngineState):
        if st.icfg[E.I_CHUNKS] == 0 and st.lanes == La.LANES:
            st.icfg[E.I_CHUNKS] = thread_chunks(A)
        E.initialize(*st.init_args())
        advance = lambda nxt: E.run_chunk(nxt, *st.chunk_args())  # noqa: E731
        per_step = A
    else:
        from smms import chain_engine as CE

        CE.initialize(*st.init_args())
        advance = lambda nxt: CE.run_chunk(nxt, *st.run_args())  # noqa: E731
        per_step = A * st.model.n * st.model.n
    if chunk is None:
        chunk = max(100, int(2e7 // max(per_step, 1)))
    done = 0
    shown = False
    while done < n_steps and st.ist[E.S_STATUS] == E.STATUS_OK:
        nxt = min(n_steps, done + chunk)
        advance(nxt)
        done = int(st.ist[E.S_STEP])
        elapsed = time.perf_counter() - t0
        show = progress if progress is not None else (elapsed > 2.0 and sys.stderr.isatty())
        if show and done < n_steps:
            eta = elapsed / done * (n_steps - done)
            sys.stderr.write(f"\r  step {done}/{n_steps} ({100 * done / n_steps:5.1f} %), "
                             f"{elapsed:6.1f} s elapsed, ~{eta:6.1f} s left")
            sys.stderr.flush()
            shown = True
    if shown:
        sys.stderr.write("\n")
    return time.perf_counter() - t0


def build_any(sc: Scenario, Q: np.ndarray | None = None):
    """The engine state of ``sc``: planar2's closed-form :class:`EngineState`, or the
    robot-generic :class:`smms.chain_run.ChainState` for every other model."""
    if sc.closed_form:
        return build_state(sc, Q=Q)
    from smms.chain_run import build_chain_state

    return build_chain_state(sc, Q=Q)


def simulate(scenario: Scenario, *, progress: bool | None = None,
             Q: np.ndarray | None = None, check_step: bool = True) -> Result:
    """Simulate ``scenario`` and return its :class:`~smms.result.Result`.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (:func:`smms.scenario.load_scenario`).
    progress : bool, optional
        Show progress on stderr (default: only for runs longer than ~2 s on a terminal).
    Q : ndarray, optional
        TOD weights to use instead of the scenario's; with ``network.Q = "certificate"`` the
        certificate's weights are computed here when not given.
    check_step : bool
        Refuse, before any work, a ``dt`` that RK4 cannot integrate
        (:func:`smms.stiffness.check_step_size`); ``False`` runs anyway (to watch a divergence,
        which stops the run with time, agent and quantity).

    References
    ----------
    Paper Algorithms 1 and 2; DESIGN §1 (discrete-time contract).
    """
    if scenario.data["plant"].get("engine", "model") != "model":
        from smms.scenario import ScenarioError

        raise ScenarioError("plant.engine", f"{scenario.data['plant']['engine']!r}: the "
                            "compiled simulator integrates the smms model only; run an "
                            "external plant with `smms live SCENARIO --lockstep` (the same "
                            "outputs) or smms.agents.run_local")
    if check_step:
        from smms.stiffness import check_step_size

        check_step_size(scenario)
    cert_info = None
    if Q is None and isinstance(scenario.Q, str):
        from smms.certificates import certificate_weights

        Q, cert_info = certificate_weights(scenario)
    startup = warm_up(scenario, Q)
    st = build_any(scenario, Q=Q)
    wall = run_state(st, scenario.n_steps, progress=progress)
    res = Result.from_state(scenario, st, wall, Q_used=st.Q.copy(), certificate=cert_info)
    res.summary["startup_s"] = startup
    faults = scenario.data["network"].get("faults") or {}
    if any(faults.get(k, 0.0) > 0 for k in ("loss", "duplicate", "reorder", "corrupt")):
        res.summary.setdefault("notes", []).append(
            "network.faults are applied by the live runtime's network emulator (smms live); "
            "the simulator's channels are lossless, so this run has no packet faults")
    return res


_WARM: set[bool] = set()


def warm_up(scenario: Scenario, Q: np.ndarray | None = None) -> float:
    """Load (or compile) the scenario's engine once per process with a one-step run, so that
    ``wall_time_s`` measures the run itself. Returns the seconds it took (0 if warm). One
    compiled robot-generic engine serves every serial chain (the robot is data)."""
    kind = scenario.closed_form
    if kind in _WARM:
        return 0.0
    name = "engine.run_chunk" if kind else "chain_engine.run_chunk"
    cache = Path(os.environ.get("SMMS_NUMBA_CACHE", Path(E.__file__).parent / "__pycache__"))
    if not any(cache.rglob(f"{name}-*.nbi")):
        sys.stderr.write("smms: compiling the simulation engine (first run only; about a "
                         "minute, then cached)...\n")
    t0 = time.perf_counter()
    run_state(build_any(scenario, Q=Q), 1, progress=False)
    _WARM.add(kind)
    return time.perf_counter() - t0

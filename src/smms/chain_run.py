"""Scenario → robot-generic engine (:mod:`smms.chain_engine`) → arrays of one run.

:class:`ChainState` holds the named tuples the compiled loop reads and writes and exposes the
same fields as :class:`smms.simulate.EngineState` where :class:`~smms.result.Result` reads
them (``ist``, statistics, events, logs, ``agent_state()``), so both engines share one result
type. :func:`build_chain_state` allocates everything before any step runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smms import chain_engine as CE
from smms import engine as E
from smms.network import PROTOCOLS
from smms.robots.chain import ChainModel, make_work
from smms.scenario import Scenario

#: state blocks of S, in order (each n wide except θ̂, p wide)
BLOCKS = ("q", "dq", "x", "dx", "theta_hat")


@dataclass
class ChainState:
    """All arrays of one run of the robot-generic engine (see :mod:`smms.chain_engine`)."""

    model: ChainModel
    cst: tuple
    agp: tuple
    op: tuple
    ags: tuple
    net: tuple
    bk: tuple
    work: tuple
    scr: tuple

    def __getattr__(self, name: str):
        # Result reads the network's and the books' arrays by name (EngineState's fields)
        for group in ("bk", "net", "ags"):
            tup = self.__dict__.get(group)
            if tup is not None and name in tup._fields:
                return getattr(tup, name)
        raise AttributeError(name)

    @property
    def n_agents(self) -> int:
        return int(self.ags.S.shape[0])

    @property
    def log_idx(self) -> np.ndarray:
        return self.bk.log_idx

    def agent_state(self) -> np.ndarray:
        """(A, 4n + p): q, q̇, x, ẋ, θ̂ of every agent (a copy)."""
        return self.ags.S.copy()

    def quantity_name(self, column: int) -> str:
        """The name of state column ``column`` (for divergence reports), e.g. ``dq[3]``."""
        n = self.model.n
        block = min(column // n, 4)
        j = column - block * n
        return f"{BLOCKS[block]}[{j}]"

    def run_args(self) -> tuple:
        m = self.model
        return (m.chain, self.cst, self.agp, self.op, self.ags, self.net, self.bk, self.work,
                self.scr)

    def init_args(self) -> tuple:
        m = self.model
        return (m.chain, self.cst, self.agp, self.ags, self.net, self.bk, self.work)


def _walls_and_disturbance(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Walls (A, n, 4: position, side (+1 upper, −1 lower), K (0: none), B) and disturbance
    amplitudes (A, n)."""
    A, n = sc.N + 1, sc.n
    walls = np.zeros((A, n, 4))
    walls[:, :, 1] = 1.0
    for wall in sc.data["environment"].get("walls", []):
        k, j = wall["slave"], wall["joint"] - 1
        walls[k, j] = (wall["position"], 1.0 if wall["side"] == "upper" else -1.0,
                       wall["stiffness"], wall["damping"])
    from smms.simulate import disturbed_agents

    d = sc.data["disturbance"]
    amp = np.zeros((A, n))
    amp[disturbed_agents(d, A)] = np.broadcast_to(d["amplitude"], (n,))
    return walls, amp


def _operator(sc: Scenario) -> tuple[tuple, int, float, float, float]:
    """(Operator tuple, kind code, frequency, t_on, t_off) from ``[operator]``."""
    o = sc.data["operator"]
    n = sc.n
    z = np.zeros(n)
    kind = o["kind"]
    if kind == "none":
        return CE.Operator(z, z.copy(), z.copy(), z.copy(), z.copy()), CE.OPK_NONE, 0.0, 0.0, 0.0
    amp = np.broadcast_to(np.asarray(o["amplitude"], dtype=float), (n,)).copy()
    if kind == "pulse":
        return (CE.Operator(z, z.copy(), amp, z.copy(), z.copy()), CE.OPK_PULSE, 0.0,
                float(o["t_on"]), float(o["t_on"] + o["width"]))

    def vec(key):
        return np.broadcast_to(np.asarray(o[key], dtype=float), (n,)).copy()

    return (CE.Operator(vec("stiffness"), vec("damping"), amp, vec("phase"),
                        np.asarray(o["center"], dtype=float)),
            CE.OPK_SPRING, float(o["frequency"]), float(o["t_on"]), float(o["t_off"]))


def build_chain_state(sc: Scenario, Q: np.ndarray | None = None) -> ChainState:
    """Allocate and fill every array of a robot-generic run of scenario ``sc``.

    Parameters
    ----------
    sc : Scenario
        A scenario whose ``sc.model`` is a :class:`~smms.robots.chain.ChainModel`.
    Q : ndarray, optional
        TOD weights instead of the scenario's (``network.Q = "certificate"``).
    """
    from smms.simulate import book_arrays, network_arrays, tod_weights, trigger_families

    model = sc.model
    if not isinstance(model, ChainModel):
        raise ValueError(f"plant.model = {sc.data['plant']['model']!r} runs on the "
                         "closed-form engine (smms.simulate.build_state), not on chains")
    _N, n, A, p = sc.N, sc.n, sc.N + 1, sc.p
    Q = tod_weights(sc, Q)
    data = sc.data
    dist = data["disturbance"]
    op, opkind, op_freq, op_ton, op_toff = _operator(sc)
    walls, amp = _walls_and_disturbance(sc)
    g = sc.gravity
    tkind, ckind, tpar, cpar = trigger_families(sc)
    cst = CE.Consts(
        dt=sc.dt, g0c=model.g0(g), g0p=-model.g0(g), scheme=E.SCHEMES.index(sc.scheme),
        protocol=PROTOCOLS.index(sc.protocol), h_steps=sc.h_steps, log_every=sc.log_every,
        heartbeat=int(data["network"]["heartbeat"]), op_kind=opkind, op_freq=op_freq,
        op_ton=op_ton, op_toff=op_toff, dkf=sc.forward.code, dkb=sc.backward.code,
        saturate=int(sc.tau_max is not None),
        forces=int(opkind != CE.OPK_NONE or bool(np.any(amp != 0))),
        nu_uniform=int(np.all(sc.nu == sc.nu[0])), eps_c=float(data["trigger"]["epsilon_c"]),
        nu_c=float(data["trigger"]["nu_c"]), p_m=sc.forward.rate, p_s=sc.backward.rate,
        beta_m=float(sc.beta[0]), divlim=float(data["limits"]["divergence"]),
        d_freq=float(dist["frequency"]), d_decay=float(dist["decay"]),
        d_phase=float(dist["phase"]), tkind=tkind, ckind=ckind, tpar=tpar, cpar=cpar)
    def f(a, dtype):  # copies: run-time changes (AgentKernels.set_trigger) never reach sc
        return np.array(a, dtype=dtype, order="C")

    agp = CE.AgentParams(
        theta=f(sc.theta, dtype=float), kappa=f(sc.kappa_joint, dtype=float),
        lam=f(sc.lam_joint, dtype=float), Gamma=f(sc.Gamma, dtype=float),
        alpha=f(sc.alpha, dtype=float), beta=f(sc.beta, dtype=float),
        sigma=f(sc.sigma, dtype=float), epsilon=f(sc.epsilon, dtype=float),
        nu=f(sc.nu, dtype=float), c=f(sc.c, dtype=float),
        tau_max=f(sc.tau_max if sc.tau_max is not None else np.full(A, np.inf), dtype=float),
        offsets=f(sc.offsets, dtype=float), walls=walls, dist_amp=amp)
    S0 = np.zeros((A, 4 * n + p))
    S0[:, 0:n] = sc.q0
    S0[:, n:2 * n] = sc.dq0
    S0[:, 2 * n:3 * n] = sc.q0  # x(0) = q(0), ẋ(0) = 0
    S0[:, 4 * n:] = sc.theta0
    z = lambda: np.zeros((A, n))  # noqa: E731
    ags = CE.AgentState(S=S0, tau=z(), yk=z(), rk=z(), r_end=z(), y_end=z(), tau_end=z(),
                        iota=np.zeros(A), absum=np.zeros(A))
    net_d = network_arrays(sc, Q)
    net = CE.Network(**{k: net_d[k] for k in CE.Network._fields})
    bk_d = book_arrays(sc)
    bk = CE.Books(**{k: bk_d[k] for k in CE.Books._fields})
    m = 4 * n + p
    scr = CE.Scratch(np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m),
                     np.zeros((3, 2 + 2 * n)), np.zeros(n))
    return ChainState(model=model, cst=cst, agp=agp, op=op, ags=ags, net=net, bk=bk,
                      work=make_work(n), scr=scr)

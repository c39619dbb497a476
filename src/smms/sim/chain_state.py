"""Scenario → the robot-generic engine's arrays (:class:`ChainState`, :mod:`smms.sim.chain_engine`).

:class:`ChainState` holds the named tuples the compiled loop reads and writes and exposes the
same fields as :class:`smms.sim.planar_state.EngineState` where :class:`~smms.result.Result`
reads them (``ist``, statistics, events, logs, ``agent_state()``), so both engines share one
result type. The layout-free arrays come from :mod:`smms.sim.arrays`, shared with the planar
builder; :func:`build_chain_state` allocates everything before any step runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smms.laws.control import controller_mode
from smms.laws.network import PROTOCOLS
from smms.plants.physics import plant_tuple, violation_report
from smms.robots.chain import ChainModel, make_work
from smms.scenario import Scenario
from smms.sim import chain_engine as CE
from smms.sim.arrays import (
    OPK_NONE,
    book_arrays,
    network_arrays,
    operator_spec,
    tod_weights,
    trigger_families,
    walls_and_disturbance,
)
from smms.sim.books import SCHEMES, Books, Network

#: state blocks of S, in order (each n wide except θ̂, p wide)
BLOCKS = ("q", "dq", "x", "dx", "theta_hat")


@dataclass
class ChainState:
    """All arrays of one run of the robot-generic engine (see :mod:`smms.sim.chain_engine`)."""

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

    def plant_summary(self, agent_name) -> dict:
        """The summary's ``plant`` entry: limit violations per agent and joint (steps beyond
        the position and velocity limits and the effort bound, first times)."""
        return {"limits": violation_report(self.agp.plant, self.model.desc.joint_names,
                                           agent_name)}

    @property
    def tau_cmd(self) -> np.ndarray:
        """The controller's τ at the log rows (the applied sat(τ) is ``log_tau``)."""
        return self.agp.plant.log_cmd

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
        return (m.chain, self.cst, self.agp, self.ags, self.net, self.bk, self.work,
                self.scr.target)


def build_chain_state(sc: Scenario, Q: np.ndarray | None = None) -> ChainState:
    """Allocate and fill every array of a robot-generic run of scenario ``sc``.

    Parameters
    ----------
    sc : Scenario
        A scenario whose ``sc.model`` is a :class:`~smms.robots.chain.ChainModel`.
    Q : ndarray, optional
        TOD weights instead of the scenario's (``network.Q = "certificate"``).
    """
    model = sc.model
    if not isinstance(model, ChainModel):
        raise ValueError(f"plant.model = {sc.data['plant']['model']!r} runs on the "
                         "closed-form engine (smms.sim.build.build_state), not on chains")
    _N, n, A, p = sc.N, sc.n, sc.N + 1, sc.p
    Q = tod_weights(sc, Q)
    data = sc.data
    dist = data["disturbance"]
    spec = operator_spec(sc)
    op = CE.Operator(spec.K, spec.B, spec.amp, spec.phase, spec.center)
    walls, amp = walls_and_disturbance(sc)
    g = sc.gravity
    tkind, ckind, tpar, cpar = trigger_families(sc)
    pl = plant_tuple(sc, model.desc)
    cst = CE.Consts(
        dt=sc.dt, g0c=model.g0(g), g0p=-model.g0(g), scheme=SCHEMES.index(sc.scheme),
        protocol=PROTOCOLS.index(sc.protocol), h_steps=sc.h_steps, log_every=sc.log_every,
        heartbeat=int(data["network"]["heartbeat"]), op_kind=spec.kind, op_freq=spec.freq,
        op_ton=spec.t_on, op_toff=spec.t_off, dkf=sc.forward.code, dkb=sc.backward.code,
        saturate=int(bool(np.any(np.isfinite(pl.effort)))),
        forces=int(spec.kind != OPK_NONE or bool(np.any(amp != 0))),
        nu_uniform=int(np.all(sc.nu == sc.nu[0])), eps_c=float(data["trigger"]["epsilon_c"]),
        nu_c=float(data["trigger"]["nu_c"]), p_m=sc.forward.rate, p_s=sc.backward.rate,
        beta_m=float(sc.beta[0]), divlim=float(data["limits"]["divergence"]),
        d_freq=float(dist["frequency"]), d_decay=float(dist["decay"]),
        d_phase=float(dist["phase"]), tkind=tkind, ckind=ckind, tpar=tpar, cpar=cpar,
        ctl=controller_mode(sc.scheme, data["trigger"]["hold"], data["controller"]["kind"]))
    def f(a, dtype):  # copies: run-time changes (AgentKernels.set_trigger) never reach sc
        return np.array(a, dtype=dtype, order="C")

    agp = CE.AgentParams(
        theta=f(sc.theta, dtype=float), kappa=f(sc.kappa_joint, dtype=float),
        lam=f(sc.lam_joint, dtype=float), Gamma=f(sc.Gamma, dtype=float),
        alpha=f(sc.alpha, dtype=float), beta=f(sc.beta, dtype=float),
        sigma=f(sc.sigma, dtype=float), epsilon=f(sc.epsilon, dtype=float),
        nu=f(sc.nu, dtype=float), c=f(sc.c, dtype=float),
        tau_max=f(sc.tau_max if sc.tau_max is not None else np.full(A, np.inf), dtype=float),
        offsets=f(sc.offsets, dtype=float), walls=walls, dist_amp=amp, plant=pl)
    S0 = np.zeros((A, 4 * n + p))
    S0[:, 0:n] = sc.q0
    S0[:, n:2 * n] = sc.dq0
    S0[:, 2 * n:3 * n] = sc.q0  # x(0) = q(0), ẋ(0) = 0
    S0[:, 4 * n:] = sc.theta0
    z = lambda: np.zeros((A, n))  # noqa: E731
    ags = CE.AgentState(S=S0, tau=z(), yk=z(), rk=z(), r_end=z(), y_end=z(), tau_end=z(),
                        iota=np.zeros(A), absum=np.zeros(A))
    net_d = network_arrays(sc, Q)
    net = Network(**{k: net_d[k] for k in Network._fields})
    bk_d = book_arrays(sc)
    bk = Books(**{k: bk_d[k] for k in Books._fields})
    m = 4 * n + p
    scr = CE.Scratch(np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m),
                     np.zeros((3, 2 + 2 * n)), np.zeros(n))
    return ChainState(model=model, cst=cst, agp=agp, op=op, ags=ags, net=net, bk=bk,
                      work=make_work(n), scr=scr)

r"""Per-agent access to the simulator's compiled kernels, for processes that own some agents.

A live node (``smms.live``) steps only its own agents and learns everything else from messages.
:class:`AgentKernels` gives it exactly the functions the simulator runs — planar2's lane kernel
(:mod:`smms.sim.lanes`) or the robot-generic :mod:`smms.sim.chain_engine` — on the simulator's own
arrays, built from the same scenario by the same code (:func:`smms.sim.build.build_any`), so no
equation is written twice and a node's agent evolves bit for bit as in ``smms run``.

Per step n (DESIGN §1), a node:

1. sets what its agents received (:meth:`AgentKernels.set_received`: the mean of the slaves'
   held values for the master, the master's broadcast for a slave);
2. advances them one RK4 step (:meth:`AgentKernels.step`);
3. at the step end: :meth:`AgentKernels.step_end` (controller outputs, divergence screen), the
   communication guards (:meth:`AgentKernels.comm_fires`), and the controller events
   (:meth:`AgentKernels.control_event`, Algorithm 1) or updates (periodic).

:func:`smms.sim.local.run_local` drives every agent through this interface in one process with
the simulator's network bookkeeping replaced by plain Python; it reproduces
:func:`smms.simulate` exactly (tested), which is what a lockstep live run over a real
transport must also do.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smms.laws.control import CTL_HELD_MODEL, CTL_PD, controller_mode
from smms.laws.triggers import TK_DYNAMIC, comm_trigger, control_trigger, family_event
from smms.plants.physics import sense
from smms.scenario import Scenario
from smms.sim import chain_engine as CE
from smms.sim import engine as E
from smms.sim import lanes as La
from smms.sim.lanes import _lane, index

#: :func:`smms.sim.lanes.index` as plain Python, for the lookups made from Python: a compiled
#: function called from Python pays Numba's dispatch at every call (one state read, 14 of them,
#: took 12.9 µs; with precomputed indices 0.8 µs — timeit, in process)
_flat = index.py_func


@njit(cache=True)
def _step_planar2(ag, agents, lg, e0, e1, e2, opk, tgt, dt, g, continuous, ctl):
    """RK4 step of the listed agents of planar2's blocked array (the simulator's lane code,
    with the plant's friction when on; ``ctl``: the controller mode,
    :func:`smms.laws.control.controller_mode`)."""
    L = 1 << lg
    top = 0
    for a in range(agents.shape[0]):
        top = max(top, agents[a] + 1)
    friction = La.friction_on(ag, lg, top)
    variant = ctl == CTL_HELD_MODEL or ctl == CTL_PD
    for a in range(agents.shape[0]):
        _lane(ag, index(lg, agents[a], 0), L, e0, e1, e2, opk, tgt, dt, g, continuous,
              friction, ctl, variant)


@njit(cache=True)
def _measured_input(ch, cst, agp, op, ags, k, target, stage, ctl, w):
    """The plant input of agent k for the coming period (a measured plant, no walls)."""
    CE.measured_input(ch, cst, agp, op, k, ags.S, ags.tau[k], target, stage, ctl, w)


@njit(cache=True)
def _controller_step(ch, cst, agp, ags, k, target, q1, dq1, ctl, w, scr):
    """x, ẋ, θ̂ of agent k over one period, driven by the measured (q, q̇) at both ends."""
    CE.controller_step(ch, cst, agp, k, ags.S, ags.tau[k], target, q1, dq1, ctl, w, scr)


@njit(cache=True)
def _step_chain(ch, cst, agp, op, ags, agents, targets, stage, ctl, w, scr):
    """RK4 step of the listed agents of a serial-chain run (the simulator's agent_step)."""
    for a in range(agents.shape[0]):
        k = agents[a]
        CE.agent_step(ch, cst, agp, op, k, ags.S, ags.tau[k], targets[k], stage, ctl, w, scr)


class AgentKernels:
    """The compiled per-agent kernels of one scenario (module docstring).

    Parameters
    ----------
    sc : Scenario
    Q : ndarray, optional
        TOD weights (``network.Q = "certificate"``); the kernels themselves do not use them.
    """

    def __init__(self, sc: Scenario, Q: np.ndarray | None = None):
        from smms.sim.build import build_any, trigger_families

        self.sc = sc
        if Q is None and not isinstance(sc.Q, str):
            Q = sc.Q
        self.st = build_any(sc, Q=Q if Q is not None else np.ones(sc.N))
        self.closed_form = sc.closed_form
        self.n = sc.n
        self.A = sc.N + 1
        self.dt = sc.dt
        self.continuous = sc.scheme == "etcom"
        self._n_step = 0  # the step the agents reach next (the sensor model's counter)
        # the controller mode the kernels run (smms.laws.control.CTL_*: held τ, continuous, held
        # model term with trigger.hold = "model")
        self.ctl = controller_mode(sc.scheme, sc.data["trigger"]["hold"],
                                   sc.data["controller"]["kind"])
        self._recv_mean = np.zeros(self.n)
        self._recv_master = np.zeros(self.n)
        if sc.data["network"]["hold_init"] == "initial":  # what is held before any arrival
            self._recv_mean[:] = sc.q0[1:].mean(axis=0)
            self._recv_master[:] = sc.q0[0]
        if self.closed_form:
            self.lg = int(self.st.icfg[E.I_LANESLOG2])
            self._state_index: dict[int, np.ndarray] = {}
        else:
            self._targets = np.zeros((self.A, self.n))
        self._operator: tuple[np.ndarray, float, float, np.ndarray] | None = None
        self.c = np.array(sc.c, dtype=float)  # ι′ thresholds c_k, changeable at run time
        # trigger families (smms.laws.triggers.family_event): kinds, parameters, per-agent state
        self.tkind, self.ckind, self.tpar, self.cpar = trigger_families(sc)
        self.dynamic_comm = self.ckind == TK_DYNAMIC
        self.eta_control = np.zeros(self.A)  # η of the control trigger per agent
        self.eta_comm = np.zeros(self.A)  # η of the communication trigger per agent
        self.last_control = np.zeros(self.A)  # time of each agent's last controller event
        if not self.closed_form:
            self._op_saved = (self.st.op.K.copy(), self.st.op.B.copy())
        self.engine = sc.data["plant"].get("engine", "model")
        self._plants: dict[int, object] = {}

    def plant(self, k: int):
        """Agent k's external plant (:class:`smms.plants.interface.RobotInterface`), built on
        first use, or ``None`` for the smms model (``plant.engine = "model"``)."""
        if self.engine == "model":
            return None
        if k not in self._plants:
            from smms.plants.mujoco_plant import plants_for

            self._plants.update(plants_for(self.sc, [k], self.st.agp.walls))
        return self._plants[k]

    # ------------------------------------------------------------------ state
    def _row(self, k: int, r: int) -> float:
        return float(self.st.ag[_flat(self.lg, k, r)])

    def _state_at(self, k: int) -> np.ndarray:
        """Flat indices of agent k's state rows (q, q̇, x, ẋ, θ̂) in the blocked lane array."""
        at = self._state_index.get(k)
        if at is None:
            at = self._state_index[k] = np.array(
                [_flat(self.lg, k, La.R_S + c) for c in range(La.NS)], dtype=np.int64)
        return at

    def state(self, k: int) -> np.ndarray:
        """(q, q̇, x, ẋ, θ̂) of agent k as one vector (a copy)."""
        if self.closed_form:
            return self.st.ag[self._state_at(k)]
        return self.st.ags.S[k].copy()

    def _part(self, k: int, first: int, stop: int) -> np.ndarray:
        """Entries ``first:stop`` of agent k's state (a copy)."""
        if self.closed_form:
            return self.st.ag[self._state_at(k)[first:stop]]
        return self.st.ags.S[k, first:stop].copy()

    def x(self, k: int) -> np.ndarray:
        """The virtual-system position x_k (what agent k transmits)."""
        n = self.n
        return self._part(k, 2 * n, 3 * n)

    def dx(self, k: int) -> np.ndarray:
        n = self.n
        return self._part(k, 3 * n, 4 * n)

    def q(self, k: int) -> np.ndarray:
        return self._part(k, 0, self.n)

    def tau(self, k: int) -> np.ndarray:
        """The held torque τ(t_k) of agent k; with ``trigger.hold = "model"`` the torque at the
        last step end, −Yθ̂(t_k) − κ r (what the simulator logs)."""
        if self.closed_form:
            tau = np.array([self._row(k, La.R_TAU + j) for j in range(self.n)])
            if self.ctl == CTL_HELD_MODEL:
                kap = self._row(k, La.R_GAIN + La.G_KAPPA)
                tau -= kap * np.array([self._row(k, La.R_CUR + La.C_R + j)
                                       for j in range(self.n)])
            return tau
        tau = self.st.ags.tau[k].copy()
        if self.ctl == CTL_HELD_MODEL:
            tau -= self.st.agp.kappa[k] * self.st.ags.r_end[k]
        return tau

    def set_trigger(self, agents, *, sigma: float | None = None, c: float | None = None) -> None:
        """Change trigger constants of the listed agents at run time (the console's sliders).

        ``sigma`` is σ_z of the control trigger ι_z (Algorithm 1), written into the arrays the
        compiled step-end kernel reads; ``c`` is c_m (agent 0) or c_s of the communication
        trigger ι′ (Algorithm 2). Each takes effect from the next step end. The certificate of
        the scenario's constants (Theorems 1–2) does not cover the new values; the run summary
        states the values the run ended with.
        """
        for name, v in (("sigma", sigma), ("c", c)):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"trigger.{name}: must be a finite number > 0 (got {v!r})")
        for k in agents:
            k = int(k)
            if sigma is not None:
                if self.closed_form:
                    self.st.ag[_flat(self.lg, k, La.R_GAIN + La.G_SIGMA)] = sigma
                else:
                    self.st.agp.sigma[k] = sigma
            if c is not None:
                self.c[k] = c
                if self.closed_form:
                    self.st.ag[_flat(self.lg, k, La.R_GAIN + La.G_C)] = c

    def sigma(self, k: int) -> float:
        """σ_k as the compiled kernels read it."""
        if self.closed_form:
            return self._row(k, La.R_GAIN + La.G_SIGMA)
        return float(self.st.agp.sigma[k])

    # ------------------------------------------------------------------ step
    def _target(self, k: int) -> np.ndarray:
        """Agent k's target from what it holds: the mean of the slaves' values (master), the
        master's value plus γ_k (slave k)."""
        if k == 0:
            return self._recv_mean.copy()
        return self._recv_master + self.sc.offsets[k]

    def sent_value(self, k: int) -> np.ndarray:
        """What agent k transmits: its virtual-system position x_k (the paper), or its
        position q_k under ``controller.kind = "pd"`` (the P+d baseline)."""
        return self.q(k) if self.ctl == CTL_PD else self.x(k)

    def initialize(self, agents) -> None:
        """t = 0: every listed agent computes its first torque (t_0 = 0)."""
        for k in agents:
            k = int(k)
            if self.closed_form:
                E._controller_update(self.st.ag, self.lg, k, self.st.fcfg[E.F_G], self.ctl)
                if self.ctl == CTL_PD:
                    tg = self._target(k)
                    E.pd_initial_torque(self.st.ag, self.lg, k, tg[0], tg[1],
                                        self.st.fcfg[E.F_G])
            else:
                m = self.st.model
                self._sense(k, 0)
                CE.step_end_outputs(m.chain, self.st.cst, self.st.agp, k, self.st.ags,
                                    self._target(k), self.st.work)
                CE.take_update(self.st.ags, k)

    def _sense(self, k: int, n_step: int) -> None:
        """With a sensor model (``plant.sensor``): the q agent k's controller reads at step
        ``n_step`` — the smms model's measurement, or an external plant's own reading."""
        pl = self.st.agp.plant
        if pl.sensing:
            if self.engine == "model":
                sense(pl, self.st.ags.S, k, n_step)
            else:
                pl.qm[k] = self.st.ags.S[k, :self.n]

    def set_received(self, mean_slaves: np.ndarray | None = None,
                     master: np.ndarray | None = None) -> None:
        """What the agents hold from the network over the next step: the mean of the slaves'
        held values (the master's target) and the master's broadcast (a slave adds γ_i)."""
        if mean_slaves is not None:
            self._recv_mean[:] = mean_slaves
        if master is not None:
            self._recv_master[:] = master

    def set_operator_target(self, target: np.ndarray | None, stiffness: float = 20.0,
                            damping: float = 2.0) -> None:
        """The operator as a virtual haptic device (the console's drag): while a target is set,
        the master's operator force is f_m = K (q* − q_m) − D q̇_m (joint space) in place of
        the scenario's ``[operator]`` force; ``None`` returns to the scenario's operator.

        The simulator's own operator term carries it (the lane/chain kernels evaluate
        ``on · (F + K (ref − q) − B q̇)`` for the master), so no force law is restated here.
        """
        if target is None:
            if self._operator is not None:  # back to the scenario's operator
                if self.closed_form:
                    self.st.stage[:] = 0.0  # recomputed every step when the scenario has forces
                else:
                    self.st.scr.stage[:] = 0.0
                    self.st.op.K[:] = self._op_saved[0]
                    self.st.op.B[:] = self._op_saved[1]
            self._operator = None
            return
        q = np.asarray(target, dtype=float)
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"operator target: must be {self.n} finite joint positions")
        if not (stiffness > 0 and damping >= 0):
            raise ValueError("operator target: stiffness must be > 0 and damping ≥ 0")
        self._operator = (q, float(stiffness), float(damping), np.zeros(self.n))

    def set_operator_force(self, force: np.ndarray | None) -> None:
        """The operator force f_m of eq. (1) given directly (a haptic device over ROS 2,
        :mod:`smms.live.ros2_link`): held constant over each step in place of the scenario's
        ``[operator]`` force; ``None`` returns to the scenario's operator. The same operator
        term as :meth:`set_operator_target` carries it, with K = D = 0."""
        if force is None:
            self.set_operator_target(None)
            return
        f = np.asarray(force, dtype=float)
        if f.shape != (self.n,) or not np.all(np.isfinite(f)):
            raise ValueError(f"operator force: must be {self.n} finite values")
        self._operator = (np.zeros(self.n), 0.0, 0.0, f.copy())

    def _apply_operator(self, stage: np.ndarray) -> tuple:
        """Overwrite the stage inputs' operator columns with the haptic target or force (module
        layouts: planar2 ``[env, F0, F1, ref0, ref1, on]``, chains ``[env, on, F, ref]``);
        returns planar2's (K0, K1, B0, B1)."""
        q, K, D, F = self._operator
        n = self.n
        if self.closed_form:
            stage[:, 1:3] = F
            stage[:, 3:5] = q
            stage[:, 5] = 1.0
            return (K, K, D, D)
        stage[:, 1] = 1.0
        stage[:, 2:2 + n] = F
        stage[:, 2 + n:2 + 2 * n] = q
        self.st.op.K[:] = K
        self.st.op.B[:] = D
        return ()

    def step(self, n_step: int, agents) -> None:
        """Advance the listed agents from step ``n_step`` to ``n_step + 1`` (RK4, held inputs)."""
        agents = np.asarray(agents, dtype=np.int64)
        t = n_step * self.dt
        st = self.st
        self._n_step = n_step + 1
        if self.closed_form:
            if st.icfg[E.I_FORCES]:
                E._stage_inputs(t, self.dt, st.op, st.icfg[E.I_OPKIND], st.fcfg, st.stage)
            opk = (st.op[E.OP_K0], st.op[E.OP_K1], st.op[E.OP_B0], st.op[E.OP_B1])
            if self._operator is not None:
                opk = self._apply_operator(st.stage)
            stage = [tuple(st.stage[j]) for j in range(3)]
            tgt = (self._recv_mean[0], self._recv_mean[1], self._recv_master[0],
                   self._recv_master[1])
            _step_planar2(st.ag, agents, self.lg, stage[0], stage[1], stage[2], opk, tgt,
                          self.dt, st.fcfg[E.F_G], self.continuous, self.ctl)
            return
        if st.cst.forces:
            CE.stage_inputs(st.cst, st.op, t, st.scr.stage)
        if self._operator is not None:
            self._apply_operator(st.scr.stage)
        for k in agents:
            if k == 0:
                self._targets[0] = self._recv_mean
            else:
                self._targets[k] = self._recv_master + st.agp.offsets[k]
        m = st.model
        if self.engine == "model":
            _step_chain(m.chain, st.cst, st.agp, st.op, st.ags, agents, self._targets,
                        st.scr.stage, self.ctl, st.work, st.scr)
            return
        for k in agents:
            self._step_measured(int(k))

    def _step_measured(self, k: int) -> None:
        """One period of agent k against its external plant (:mod:`smms.plants.interface`):
        hold the input, let the plant run, integrate the controller's states."""
        st = self.st
        ch = st.model.chain
        robot = self.plant(k)
        q, dq = robot.read()
        st.ags.S[k, :self.n] = q
        st.ags.S[k, self.n:2 * self.n] = dq
        _measured_input(ch, st.cst, st.agp, st.op, st.ags, k, self._targets[k], st.scr.stage,
                        self.ctl, st.work)
        robot.write(st.work.y)
        robot.advance(self.dt)
        q1, dq1 = robot.read()
        _controller_step(ch, st.cst, st.agp, st.ags, k, self._targets[k], q1, dq1,
                         self.ctl, st.work, st.scr)

    def warm(self, agents) -> None:
        """Call every kernel a node uses once, on this (throwaway) instance: loading or
        compiling the code (≈ 2 s) then happens before a clock starts, not in its first
        steps, and node processes never race to write Numba's cache."""
        agents = list(agents)
        self.initialize(agents)
        self.set_received(mean_slaves=np.zeros(self.n), master=np.zeros(self.n))
        self.step(0, agents)
        self.step_end(agents)
        for k in agents:
            self.comm_fires(k, np.zeros(self.n), self.dt, 0.0)
            self.control_event(k, self.dt)
            self.take_update(k)
            self.state(k)
            self.tau(k)
        self.close()

    def close(self) -> None:
        """Release the external plants."""
        for robot in self._plants.values():
            robot.close()
        self._plants.clear()

    def step_end(self, agents, logging: bool = True) -> str | None:
        """Step-end outputs of the listed agents (r, Yθ̂, the τ an update would apply, ι's
        state part) and the divergence screen; returns ``"agent k: quantity"`` if one
        diverged."""
        st = self.st
        divlim = self.sc.data["limits"]["divergence"]
        for k in agents:
            k = int(k)
            if not self.closed_form:
                m = st.model
                self._sense(k, self._n_step)
                if self.continuous and not logging:
                    CE.state_abs_sum(st.ags, k)
                else:
                    CE.step_end_outputs(m.chain, st.cst, st.agp, k, st.ags, self._targets[k],
                                        st.work)
            s = self.state(k)
            if not np.all(np.abs(s) < divlim):
                return f"agent {k}: state column {int(np.argmax(~(np.abs(s) < divlim)))}"
        return None

    def comm_fires(self, k: int, ref: np.ndarray, t: float, t_last: float) -> bool:
        """Agent k's communication trigger at a step end (Algorithm 2): ι′_k of its x against
        its last sent / sampled value ``ref``, through the scenario's trigger family
        (``trigger.comm_kind``; ``paper``: ι′_k ≥ 0). ``t_last`` is the time of the channel's
        last event (the master's last send; for a slave the last slave-side instant), which
        ``regularized`` needs; ``dynamic`` advances agent k's η, so call it once per step end
        for every slave (as the simulator does)."""
        d = self.x(k) - ref
        v = self.dx(k)
        sc = self.sc
        p = sc.forward.rate if k == 0 else sc.backward.rate
        tr = sc.data["trigger"]
        iota = comm_trigger(float(d @ d), float(self.c[k]), p, float(sc.beta[0]),
                            float(tr["epsilon_c"]), float(tr["nu_c"]), float(v @ v), t)
        ev, self.eta_comm[k] = family_event(self.ckind, iota, t, t_last, self.eta_comm[k],
                                            self.cpar, self.dt)
        return bool(ev)

    def control_event(self, k: int, t: float) -> bool:
        """Algorithm 1: if agent k's control trigger fires at this step end (ι_k ≥ 0 for the
        paper's family, else ``trigger.kind``'s rule on ι_k), hold the new torque; returns
        whether."""
        sc = self.sc
        dec = math.exp(-float(sc.nu[k]) * t)
        if self.closed_form:
            part = self._row(k, La.R_CUR + La.C_IOTA)
        else:
            part = float(self.st.ags.iota[k])
        iota = control_trigger(part, float(sc.epsilon[k]), dec)
        ev, self.eta_control[k] = family_event(self.tkind, iota, t, self.last_control[k],
                                               self.eta_control[k], self.tpar, self.dt)
        if ev:
            self.take_update(k)
            self.last_control[k] = t
            return True
        return False

    def hold(self, k: int, q_hold: np.ndarray) -> None:
        """Safe hold of agent k (a live node's watchdog or e-stop), at a step end: its virtual
        system pinned at rest at ``q_hold`` (x = q_hold, ẋ = 0) and a new torque from the
        paper's own controller on that reference,
        τ = −κ r − Y(q, q̇, λ q̇, λ e) θ̂ with e = q − q_hold, r = q̇ + λ e
        — damping κ q̇, a spring κ λ e to the hold position, and the estimated dynamics; at
        rest Y(q, 0, 0, 0) θ̂ = −Ĝ(q) (property P6), i.e. gravity compensation from θ̂.
        Call it after every step while holding (the torque is then updated every step).

        References
        ----------
        Paper eq. (tol_c) (the controller τ_z, with Y_z of eq. (Y_z1)) for x_z := q_hold,
        ẋ_z := 0; property P6 for Y θ = M a + C b − G.
        """
        k = int(k)
        n = self.n
        q = np.asarray(q_hold, dtype=float)
        if self.closed_form:
            at = self._state_at(k)
            self.st.ag[at[2 * n:3 * n]] = q
            self.st.ag[at[3 * n:4 * n]] = 0.0
        else:
            self.st.ags.S[k, 2 * n:3 * n] = q
            self.st.ags.S[k, 3 * n:4 * n] = 0.0
        self.initialize([k])  # the step-end outputs and the new torque, held

    def take_update(self, k: int) -> None:
        """Hold the step-end torque of agent k (a controller event; periodic: every step)."""
        if self.closed_form:
            E._take_update(self.st.ag, self.lg, int(k))
        else:
            CE.take_update(self.st.ags, int(k))

r"""A slave process that runs K > 1 slaves (``--slaves-per-process K``, or ``smms node slave
--slaves 1-K``) as one group: its agents stepped by the simulator's compiled kernels as arrays,
one batched report per step.

What changes against K single-slave processes (:class:`smms.live.robot_nodes.SlaveNode`) is
only how the per-step work is done, never what it computes:

* the RK4 step of every own slave is one call of the per-agent kernels (as before);
* the step end — the divergence screen over the group's (K, ·) state block and, under
  ``etc``, every slave's control trigger (Algorithm 1: ι_si ≥ 0 through the scenario's trigger
  family, :func:`smms.laws.triggers.control_trigger` / :func:`~smms.laws.triggers.family_event`,
  the new torque held on an event) — is one compiled call over the group (:func:`_events_lanes`
  for planar2's blocked array, :func:`_events_chain` for serial chains), not K Python calls;
* the reports x_si of the group's slaves at a step travel as **one** :attr:`Kind.SLAVES`
  message (:func:`smms.live.messages.batch_x`: the (K, n) values and K fired flags) on the key
  of the group's first slave, instead of K messages; the gateway takes the batch row by row
  (:meth:`smms.live.gateway.Gateway.update_rows`); the master's value is received once per
  process (it always was);
* the log rows are one (K, ·) array per log step, journaled in binary at each checkpoint
  (:func:`smms.live.journal.append_binary`); the per-slave lists of the report are made from
  them once, at the end; in real time the per-slave state records (MCAP, the ROS 2 bridge)
  are written from a writer thread every 50 ms, not from the loop.

Per slave as before: the state, torque, trigger state (η, last event), control times and
updates, and the recordings (``slave<i>.mcap``, one per slave, with its state and control
events; the group's batch messages (``tx``) and the messages it receives (``rx``) are
recorded once, in the recording of its first slave). The gateway still sees every
slave by its own index (absence, rejoin, picks). A group process that dies takes its K slaves
with it: its ``node_lost`` entry lists them (``slaves``).

With the communication-triggered scheme (``etcom``) the slaves' communication guards ι′_si are
still evaluated one by one (:meth:`smms.sim.agents.AgentKernels.comm_fires`); a chain with a
sensor model or an external plant (MuJoCo) takes the per-agent step-end path too.
"""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from typing import Any

import numpy as np
from numba import njit

from smms.laws.control import CTL_HELD_MODEL, CTL_PD
from smms.laws.triggers import control_trigger, family_event
from smms.live.messages import MAX_N, Kind, SessionKey, batch_x
from smms.live.node import Diverged, NodeSpec
from smms.live.robot_nodes import SlaveNode
from smms.live.transport import TransportConfig
from smms.sim import chain_engine as CE
from smms.sim import engine as E
from smms.sim import lanes as La
from smms.sim.lanes import index

SWITCH_S = 2e-4  #: s, the GIL switch interval of a group's process in real time


@contextmanager
def short_switch(interval: float = SWITCH_S):
    """The process's GIL switch interval set to ``interval`` for the block (default
    :data:`SWITCH_S`): the loop thread, woken for its step while another thread of the
    process runs Python (a checkpoint, a subscriber callback), waits up to this long for the
    GIL instead of CPython's default 5 ms."""
    import sys

    old = sys.getswitchinterval()
    sys.setswitchinterval(interval)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def check_group(sc, per_process: int) -> None:
    """Bad input before any work: a batch of K slaves carries K·(n + 1) values, at most
    :data:`smms.live.messages.MAX_N`."""
    k = min(int(per_process), int(sc.N))
    if k * (sc.n + 1) > MAX_N:
        raise ValueError(f"--slaves-per-process {per_process}: a batch of {k} slaves of "
                         f"dimension {sc.n} carries {k * (sc.n + 1)} values, more than the "
                         f"wire's {MAX_N}; use at most {MAX_N // (sc.n + 1)}")


# --------------------------------------------------------------------------- kernels
@njit(cache=True)
def _gather(ag, lg, agents, r0, ncols, out, c0):
    """out[a, c0 + c] = row r0 + c of agent agents[a] (planar2's blocked array)."""
    for a in range(agents.shape[0]):
        for c in range(ncols):
            out[a, c0 + c] = ag[index(lg, agents[a], r0 + c)]


@njit(cache=True)
def _screen(S, divlim):
    """The divergence screen over a (K, ·) state block: a·ncols + column of the first entry
    with |s| ≥ divlim (or NaN), in agent order; −1 if none."""
    for a in range(S.shape[0]):
        for c in range(S.shape[1]):
            if not abs(S[a, c]) < divlim:
                return a * S.shape[1] + c
    return -1


@njit(cache=True)
def _events_lanes(ag, lg, agents, t, nu, eps, tkind, tpar, last, eta, dt, fired):
    """Algorithm 1 at a step end for every agent of the group (planar2): ι_k =
    control_trigger(part_k, ε_k, e^{−ν_k t}) through the trigger family; on an event the new
    torque is held (the engine's ``_take_update``) and t recorded. As
    :meth:`smms.sim.agents.AgentKernels.control_event`, agent by agent.

    References
    ----------
    Paper Algorithm 1, eq. (eq:event_iota1) (ι_z) and (event1) (the held τ(t_k))."""
    ne = 0
    for a in range(agents.shape[0]):
        k = agents[a]
        part = ag[index(lg, k, La.R_CUR + La.C_IOTA)]
        iota = control_trigger(part, eps[k], math.exp(-nu[k] * t))
        ev, eta[k] = family_event(tkind, iota, t, last[k], eta[k], tpar, dt)
        fired[a] = ev
        if ev:
            E._take_update(ag, lg, k)
            last[k] = t
            ne += 1
    return ne


@njit(cache=True)
def _events_chain(ags, agents, t, nu, eps, tkind, tpar, last, eta, dt, fired):
    """:func:`_events_lanes` for serial chains (the robot-generic engine's agent state)."""
    ne = 0
    for a in range(agents.shape[0]):
        k = agents[a]
        iota = control_trigger(ags.iota[k], eps[k], math.exp(-nu[k] * t))
        ev, eta[k] = family_event(tkind, iota, t, last[k], eta[k], tpar, dt)
        fired[a] = ev
        if ev:
            CE.take_update(ags, k)
            last[k] = t
            ne += 1
    return ne


@njit(cache=True)
def _take_all_lanes(ag, lg, agents):
    for a in range(agents.shape[0]):
        E._take_update(ag, lg, agents[a])


@njit(cache=True)
def _take_all_chain(ags, agents):
    for a in range(agents.shape[0]):
        CE.take_update(ags, agents[a])


class GroupKernels:
    """The group's view of :class:`smms.sim.agents.AgentKernels`: (K, ·) gathers and the
    compiled step end over the agents ``agents`` (1-based slaves)."""

    def __init__(self, kern, agents) -> None:
        self.kern = kern
        self.agents = np.asarray(agents, dtype=np.int64)
        self.K = self.agents.size
        self.n = kern.n
        self.ns = La.NS if kern.closed_form else kern.st.ags.S.shape[1]
        sc = kern.sc
        self.nu = np.ascontiguousarray(sc.nu, dtype=float)
        self.eps = np.ascontiguousarray(sc.epsilon, dtype=float)
        self.divlim = float(sc.data["limits"]["divergence"])
        self.S = np.zeros((self.K, self.ns))  # the state block at the last screen
        self.fired = np.zeros(self.K, dtype=np.bool_)
        # the per-agent step-end path: a chain's controller outputs need its sensor / plant
        self.compiled = kern.closed_form or (kern.engine == "model" and
                                             not kern.st.agp.plant.sensing)

    def states(self) -> np.ndarray:
        """(K, ns): (q, q̇, x, ẋ, θ̂) of every agent (a new array)."""
        if self.kern.closed_form:
            out = np.empty((self.K, self.ns))
            _gather(self.kern.st.ag, self.kern.lg, self.agents, La.R_S, self.ns, out, 0)
            return out
        return self.kern.st.ags.S[self.agents]

    def rows(self) -> np.ndarray:
        """(K, ns + n): the state then the torque τ — a log row per agent (the order of
        :data:`smms.live.robot_nodes.STATE_FIELDS`; τ as
        :meth:`smms.sim.agents.AgentKernels.tau` gives it, agent by agent under
        ``trigger.hold = "model"``)."""
        k = self.kern
        if k.closed_form:
            out = np.empty((self.K, self.ns + self.n))
            _gather(k.st.ag, k.lg, self.agents, La.R_S, self.ns, out, 0)
            _gather(k.st.ag, k.lg, self.agents, La.R_TAU, self.n, out, self.ns)
        else:
            out = np.concatenate([k.st.ags.S[self.agents], k.st.ags.tau[self.agents]], axis=1)
        if k.ctl == CTL_HELD_MODEL:
            for a, i in enumerate(self.agents):
                out[a, self.ns:] = k.tau(int(i))
        return out

    def sent(self) -> np.ndarray:
        """(K, n): what the agents transmit (a new array) — the virtual systems x_si, or the
        positions q_si under ``controller.kind = "pd"``
        (:meth:`smms.sim.agents.AgentKernels.sent_value`)."""
        k, n = self.kern, self.n
        c0 = 0 if k.ctl == CTL_PD else 2 * n
        if k.closed_form:
            out = np.empty((self.K, n))
            _gather(k.st.ag, k.lg, self.agents, La.R_S + c0, n, out, 0)
            return out
        return k.st.ags.S[self.agents, c0:c0 + n]

    def step_end(self, logging: bool) -> str | None:
        """The step-end outputs and the divergence screen of every agent
        (:meth:`smms.sim.agents.AgentKernels.step_end`); ``"agent k: …"`` if one diverged."""
        if not self.kern.closed_form:  # a chain: its controller outputs, agent by agent
            return self.kern.step_end(self.agents, logging=logging)
        self.S = self.states()
        bad = int(_screen(self.S, self.divlim))
        if bad < 0:
            return None
        a, c = divmod(bad, self.ns)
        return f"agent {int(self.agents[a])}: state column {c}"

    def control_events(self, t: float) -> np.ndarray:
        """Algorithm 1 for every agent at step end t (``etc``); the (K,) bool events."""
        k = self.kern
        if not self.compiled:
            for a, i in enumerate(self.agents):
                self.fired[a] = k.control_event(int(i), t)
            return self.fired
        args = (t, self.nu, self.eps, k.tkind, k.tpar, k.last_control, k.eta_control, k.dt,
                self.fired)
        if k.closed_form:
            _events_lanes(k.st.ag, k.lg, self.agents, *args)
        else:
            _events_chain(k.st.ags, self.agents, *args)
        return self.fired

    def take_all(self) -> None:
        """Hold every agent's step-end torque (periodic: every step; etcom: at a log step)."""
        k = self.kern
        if k.closed_form:
            _take_all_lanes(k.st.ag, k.lg, self.agents)
        elif self.compiled:
            _take_all_chain(k.st.ags, self.agents)
        else:
            for i in self.agents:
                k.take_update(int(i))

    def warm(self) -> None:
        """Load (or compile) the group kernels on a throwaway copy's arrays."""
        self.states()
        self.rows()
        self.sent()
        self.step_end(True)
        self.control_events(self.kern.dt)
        self.take_all()


def warm_group(sc, agents) -> None:
    """Compile (or load) the group kernels in this process (the coordinator does it once
    before the nodes start, so no two processes write Numba's cache at once)."""
    from smms.sim.agents import AgentKernels

    Q = None if isinstance(sc.Q, str) else np.asarray(sc.Q, dtype=float)  # noqa: N806
    kern = AgentKernels(sc, Q=Q)
    kern.initialize(list(agents))
    GroupKernels(kern, agents).warm()
    kern.close()


# --------------------------------------------------------------------------- node
class SlaveGroupNode(SlaveNode):
    """A slave process with K > 1 slaves (module docstring): the same per-step contract as
    :class:`SlaveNode`, the group's work as arrays and one :attr:`Kind.SLAVES` report."""

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> None:
        super().__init__(spec, key, transport)
        check_group(self.sc, len(self.agents))
        self.group = GroupKernels(self.kern, self.agents)
        warm_group(self.sc, self.agents)
        self.first = self.agents[0]
        self.batch_key = self.keys.slave_x(self.first)
        self.gref = np.zeros((len(self.agents), self.sc.n))  # x̄_si per own slave
        self.ghist: dict[int, np.ndarray] = {}  # report step → (K, n) values sent
        self.glog: list[np.ndarray] = []  # one (K, ns + n) array per log step
        self._log_done = 0  # glog entries already turned into the report's lists
        self._bin_done = 0  # glog entries already in the binary journal
        self._pending_states: list[tuple[int, np.ndarray]] = []  # for the writer thread
        self._writer_stop = threading.Event()
        self._writer_thread: threading.Thread | None = None
        self._rec = self.agent_rec[self.first]

    def subscribe(self, key: str, handler, recs=()) -> None:
        """The group's received messages are recorded once, in its first slave's recording
        (not K times)."""
        super().subscribe(key, handler, recs=tuple(recs)[:1])

    def publisher(self, key: str, fanout: int):
        """Only the group's batch key (its first slave's) is published."""
        if key.startswith(f"{self.keys.root}/s/") and key != self.keys.slave_x(self.agents[0]):
            return
        super().publisher(key, fanout)

    def _run_realtime(self) -> None:
        """Real time with a short GIL switch interval (:func:`short_switch`) and the state
        records written by a writer thread (:meth:`_writer`)."""
        if self.ros_states is not None or any(r is not None for r in self.agent_rec.values()):
            self._writer_thread = threading.Thread(target=self._writer, name="state records",
                                                   daemon=True)
            self._writer_thread.start()
        with short_switch():
            super()._run_realtime()

    # ------------------------------------------------------------------ reports
    def _report_batch(self, step: int, fired: np.ndarray | None) -> int:
        xs = self.group.sent()
        self.ghist[step] = xs
        if len(self.ghist) > 4096:
            for s in sorted(self.ghist)[:2048]:
                del self.ghist[s]
        t = step * self.dt if self.spec.lockstep else self.now()
        flags = np.zeros(len(self.agents)) if fired is None else fired
        _, f = self.send(self.batch_key, Kind.SLAVES, batch_x(xs, flags), t_send=t, step=step,
                         slave=self.first - 1, count=len(self.agents), rec=(self._rec,))
        return f

    def _report_x(self, k: int, step: int, fired: bool) -> int:  # pragma: no cover - unused
        raise RuntimeError("a slave group reports in batches (_report_batch)")

    def init_phase(self) -> int:
        self.initialize()
        self.log(0)
        return self._report_batch(0, None)

    def join_phase(self, n: int) -> None:
        self.initialize()
        self._report_batch(n, None)

    # ------------------------------------------------------------------ step
    def advance(self, n: int) -> int:
        """RK4 step n → n + 1 of the group and the step-end screen (compiled over K)."""
        self.kern.step(n, self.agents)
        n1 = n + 1
        bad = self.group.step_end(logging=n1 % self.sc.log_every == 0)
        if bad:
            raise Diverged(f"diverged at t = {n1 * self.dt:g}: {bad}")
        return n1

    def control(self, n1: int) -> None:
        """Algorithm 1 (``etc``) or the periodic update of every own slave, in one call."""
        t1 = n1 * self.dt
        if self.sc.scheme == "etc":
            ev = self.group.control_events(t1)
            for a in np.flatnonzero(ev):
                k = self.agents[a]
                self.updates[k] += 1
                self.control_t[k].append(t1)
                r = self.agent_rec[k]
                if r is None:
                    continue
                if self._writer_thread is not None:  # recorded by the writer thread
                    self._pending_states.append((-1, (t1, k)))
                else:
                    r.event(t1, "control", agent=k)
        elif self.sc.scheme == "periodic":
            self.group.take_all()

    def log(self, step: int) -> None:
        """The group's log row block at a log step (every ``log_every`` steps, t = 0 too);
        its per-slave state records (MCAP, ROS 2 bridge) are written by :meth:`_write_states`
        — in real time from a writer thread, off the loop (:meth:`_writer`)."""
        if step % self.sc.log_every:
            return
        self.log_steps.append(step)
        if self.sc.scheme == "etcom" and step > 0:
            self.group.take_all()  # the logged torque is the applied (continuous) one
        rows = self.group.rows()
        self.glog.append(rows)
        if self.ros_states is None and all(r is None for r in self.agent_rec.values()):
            return
        if self._writer_thread is not None:
            self._pending_states.append((step, rows))  # list.append: atomic
        else:
            self._write_states(step, rows)

    def _write_states(self, step: int, rows: np.ndarray) -> None:
        n, p = self.n, self.sc.p
        cuts = np.cumsum([n, n, n, n, p])
        states = {}
        for a, k in enumerate(self.agents):
            q, dq, x, dx, th, tau = np.split(rows[a], cuts)
            d = states[k] = {"q": q, "dq": dq, "x": x, "dx": dx, "theta_hat": th, "tau": tau}
            r = self.agent_rec[k]
            if r is not None:
                r.state(step * self.dt, d)
        if self.ros_states is not None:
            self.ros_states.publish(step, states, None if self.spec.lockstep else self.t0)

    def _drain_states(self) -> None:
        m = len(self._pending_states)
        todo, self._pending_states[:m] = self._pending_states[:m], []
        for step, rows in todo:
            if step < 0:  # a control event (t, k)
                self.agent_rec[rows[1]].event(rows[0], "control", agent=rows[1])
            else:
                self._write_states(step, rows)

    def _writer(self) -> None:
        """Real time: the state records every 50 ms from this thread (50 slaves' records at
        every log step cost ≈ 1–2 ms of Python, which in the loop thread was a miss)."""
        while not self._writer_stop.wait(0.05):
            self._drain_states()

    def finish(self) -> None:
        """The writer thread stopped and drained, then the base's finish (recordings closed,
        the report written)."""
        if self._writer_thread is not None:
            self._writer_stop.set()
            self._writer_thread.join(5.0)
            self._drain_states()
        super().finish()

    def compute(self, n: int) -> int:
        self.check_watchdog()
        if self.hold_q is not None:
            n1 = self.safe_hold_step(n)
            return 0 if n1 is None else self._report_batch(n1, None)
        with self.lock:
            picks, self.picks_seen = self.picks_seen, []
        for m in picks:  # a slave-side instant: x̄_si := x_si at that instant (every slave)
            if m.kind == Kind.PICK and m.step > self.last_instant:
                self.last_instant = int(m.step)
                xs = self.ghist.get(self.last_instant)
                self.gref = xs if xs is not None else self.group.sent()
        self.take_master()
        n1 = self.advance(n)
        sent = 0
        etcom = self.sc.scheme == "etcom"
        if etcom:
            t1, tl = n1 * self.dt, max(self.last_instant, 0) * self.dt
            fired = np.array([self.kern.comm_fires(k, self.gref[a], t1, tl)
                              for a, k in enumerate(self.agents)])
            sent += self._report_batch(n1, fired)
        elif n1 % self.sc.h_steps == 0:
            sent += self._report_batch(n1, None)
        self.control(n1)
        self.log(n1)
        return sent

    # ------------------------------------------------------------------ report
    def journal_binary(self, rep: dict[str, Any]) -> None:
        """The log row blocks since the last checkpoint, appended in binary (the report's
        per-slave lists are made only at the end; :func:`smms.live.journal.replay_binary`)."""
        from smms.live.journal import append_binary

        m = len(self.glog)
        new = self.glog[self._bin_done:m]
        path = self.binary_path("log_rows")
        if new:
            append_binary(path, np.stack(new))
        self._bin_done = m
        rep["binary_journal"] = [{"field": "log_rows", "file": path.name, "layout": "per_key",
                                  "keys": [str(k) for k in self.agents],
                                  "width": self.group.ns + self.n, "steps_field": "log_steps"}]

    def report(self, checkpoint: bool = False) -> dict[str, Any]:
        if not checkpoint:  # the end: the per-slave lists from the blocks (never in the loop)
            for rows in self.glog[self._log_done:]:
                for k, row in zip(self.agents, rows.tolist(), strict=True):
                    self.log_rows[k].append(row)
            self._log_done = len(self.glog)
        rep = super().report(checkpoint)
        rep["group"] = {"slaves": len(self.agents), "batch_key": self.batch_key,
                        "compiled_step_end": self.group.compiled}
        return rep

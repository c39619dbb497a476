r"""The runtime's nodes: master, slave(s), gateway and netem as processes over Zenoh (issue 11).

Every robot node steps its own agents through :class:`smms.agents.AgentKernels` — the
simulator's compiled kernels on the simulator's arrays — and does per step exactly what
:func:`smms.agents.run_local` does for it; no equation of the paper is restated here.

=========  ==================================================================================
role       per base step n (t_n → t_{n+1})
=========  ==================================================================================
master     take the picks released to it (newest per slave by step; the held mean kept as
           ``recv_sum += v − old``, eq. (2)'s x̂ average), one RK4 step, divergence screen,
           the communication trigger ι′_m ≥ 0 (Algorithm 2; ``etc``/``periodic``: every h) →
           send x̄_m, the control trigger ι_m ≥ 0 (Algorithm 1) → hold the new torque
slave      take the master's value released to it (newest by step) and the slave-side
           instants (the gateway's picks: x̄_si := x_si at that instant), one RK4 step per own
           slave, divergence screen, ι′_si ≥ 0 → report x_si with flag, ι_si ≥ 0 → new torque
gateway    at instant n (heartbeat via :func:`smms.triggers.heartbeat_due`, or a slave's flag;
           ``etc``/``periodic``: every h): the protocol's pick i*_k among the present slaves
           (:class:`smms.live.gateway.Gateway` → :func:`smms.network.tod_pick`) and forward
           x_{si*} (Algorithm 2)
netem      the wide-area link both ways (:mod:`smms.live.netem`): the scenario's delay model
           and ``[network.faults]`` (forward seed ``seed``, backward ``seed + 1``)
=========  ==================================================================================

Lockstep (``--lockstep``) maps the run to 2 + 2·n_steps lockstep steps: step 0 is the
initial phase (t = 0: every agent's first torque, the master's first send, every slave's first
report); base step n has its delivery phase ``1 + 2n`` (the netem releases what is due at t_n;
the gateway performs instant n) and its compute phase ``2 + 2n``; the last step
``1 + 2·n_steps`` is the gateway's final instant. Every packet that reaches a node is counted
for the clock's balance, accepted or rejected.

Real time (default): every node waits for ``START`` (the run's wall-clock epoch t0), then runs
:class:`smms.live.clock.RealtimeLoop` at 1/dt (the netem is event-driven); times on the wire
are run time t = wall − t0 (one machine, or synchronised clocks).

Each node writes ``<node>.mcap`` (:mod:`smms.live.recording`) and ``<node>.json`` (its report:
final states, events, log rows, loop timing, channel counters) into its output directory;
:func:`smms.live.run.merge_reports` turns the reports into a :class:`smms.result.Result`.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smms.live.messages import (
    FLAG_FIRED,
    SENDER_GATEWAY,
    SENDER_NETEM,
    Kind,
    Message,
    Receiver,
    Reject,
    Sender,
    SessionKey,
)
from smms.live.transport import Keys, Transport, TransportConfig

ROLES = ("master", "slave", "gateway", "netem")
LINGER = 0.3  # s a real-time node stays subscribed after its last step


def lockstep_steps(n_steps: int) -> int:
    """Lockstep steps of a run of ``n_steps`` base steps (module docstring)."""
    return 2 + 2 * int(n_steps)


def node_name(role: str, slaves: Sequence[int] = ()) -> str:
    """``master``, ``gateway``, ``netem``, ``slave<i>`` (or ``slave<i>-<j>`` for a group)."""
    if role != "slave":
        return role
    s = sorted(slaves)
    return f"slave{s[0]}" if len(s) == 1 else f"slave{s[0]}-{s[-1]}"


def node_id(role: str, slaves: Sequence[int] = ()) -> int:
    """The sender id of a node: master 0, a slave process its first slave i, gateway and
    netem their service ids."""
    return {"master": 0, "gateway": SENDER_GATEWAY, "netem": SENDER_NETEM}.get(
        role, min(slaves) if slaves else -1)


@dataclass
class NodeSpec:
    """What one node process runs.

    Attributes
    ----------
    role : str
        ``master``, ``slave``, ``gateway`` or ``netem``.
    scenario : str
        Preset name or TOML path (every node loads the same scenario the same way).
    overrides : list of str
        ``--set KEY=VALUE`` overrides.
    run : str
        Run name (the key expressions' ``<run>``).
    out : Path
        Directory for this node's ``.mcap`` and ``.json``.
    slaves : tuple of int
        1-based slaves of a slave process.
    slave_processes : int
        Number of slave processes (the fanout of the keys slaves subscribe to, for lockstep).
    lockstep : bool
    t0 : float, optional
        Real-time epoch (wall clock) for a node that joins a running run (a restarted slave);
        otherwise the node waits for ``START``.
    absent_after : float
        Gateway: seconds without a report before a slave is absent (real time).
    max_age : float
        Real time: messages older than this (run time) are ``stale``.
    tag : str
        Suffix of the output files (a restarted incarnation: ``r1``).
    record : bool
        Write MCAP.
    timeout : float
        Seconds a node waits for the clock before it gives up.
    """

    role: str
    scenario: str
    overrides: list[str]
    run: str
    out: Path
    slaves: tuple[int, ...] = ()
    slave_processes: int = 1
    lockstep: bool = False
    t0: float | None = None
    absent_after: float = 0.1
    max_age: float = 2.0
    tag: str = ""
    record: bool = True
    timeout: float = 60.0

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"node role {self.role!r}: must be one of {', '.join(ROLES)}")
        if self.role == "slave" and not self.slaves:
            raise ValueError("--slaves: a slave node needs at least one slave index")
        self.out = Path(self.out)

    @property
    def name(self) -> str:
        return node_name(self.role, self.slaves)

    @property
    def file_stem(self) -> str:
        return self.name + (f".{self.tag}" if self.tag else "")


def load_spec_scenario(spec: NodeSpec):
    """The node's validated scenario (the same loader as ``smms run``)."""
    from smms.scenario import load_scenario

    return load_scenario(spec.scenario, list(spec.overrides))


def _quantiles(a: list[float]) -> dict[str, float | int | None]:
    if not a:
        return {"count": 0, "p50": None, "p99": None, "max": None}
    v = np.asarray(a)
    return {"count": int(v.size), "p50": float(np.percentile(v, 50)),
            "p99": float(np.percentile(v, 99)), "max": float(v.max())}


class Diverged(RuntimeError):
    """An agent's state left ``limits.divergence``."""


class _Channels:
    """Per key counters of one node: sent, accepted, rejected by reason, latency."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.data: dict[str, dict[str, Any]] = {}

    def _ch(self, key: str) -> dict[str, Any]:
        ch = self.data.get(key)
        if ch is None:
            ch = self.data[key] = {"sent": 0, "received": 0, "rejected": {}, "lat": []}
        return ch

    def sent(self, key: str) -> None:
        with self.lock:
            self._ch(key)["sent"] += 1

    def received(self, key: str, latency: float) -> None:
        with self.lock:
            ch = self._ch(key)
            ch["received"] += 1
            ch["lat"].append(latency)

    def arrived(self, key: str) -> None:
        """A packet reached a forwarding node (no latency: it is not the destination)."""
        with self.lock:
            self._ch(key)["received"] += 1

    def rejected(self, key: str, reason: str) -> None:
        with self.lock:
            r = self._ch(key)["rejected"]
            r[reason] = r.get(reason, 0) + 1

    def report(self) -> dict[str, Any]:
        with self.lock:
            return {k: {"sent": c["sent"], "received": c["received"],
                        "rejected": dict(c["rejected"]), "latency": _quantiles(c["lat"])}
                    for k, c in self.data.items()}


class Node:
    """Shared machinery of a node process: session, keys, clocks, recording, report.

    Subclasses implement :meth:`init_phase`, :meth:`delivery` and :meth:`compute`; each
    returns the deliveries it published (lockstep balance).
    """

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> None:
        self.spec = spec
        self.key = key
        self.sc = load_spec_scenario(spec)
        self.keys = Keys(spec.run)
        self.tr = Transport(transport)
        self.id = node_id(spec.role, spec.slaves)
        self.dt = self.sc.dt
        self.n_steps = self.sc.n_steps
        self.t0 = spec.t0
        self.stop_event = threading.Event()
        self.channels = _Channels()
        self.lockstep_node = None
        self.loop = None
        self.loop_stats: dict | None = None
        self.status = "ok"
        self.error: str | None = None
        self.steps_done = 0
        self.start_step = 0
        self.vtime = 0.0  # virtual time (lockstep)
        self.receiver = Receiver(key, max_age=None if spec.lockstep else spec.max_age,
                                 clock=self.now)
        self.sender = Sender(key, self.id, clock=self.now)
        self._pubs: dict[str, Any] = {}
        self._fanout: dict[str, int] = {}
        self.recorders: dict[str, Any] = {}
        spec.out.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ time and io
    def now(self) -> float:
        """Run time: virtual in lockstep, wall − t0 in real time (0 before the start)."""
        if self.spec.lockstep:
            return self.vtime
        return time.time() - self.t0 if self.t0 is not None else 0.0

    def recorder(self, name: str, state_fields: dict[str, int] | None = None):
        if not self.spec.record:
            return None
        from smms.live.recording import Recorder

        stem = name + (f".{self.spec.tag}" if self.spec.tag else "")
        rec = Recorder(self.spec.out / f"{stem}.mcap", name, state_fields=state_fields,
                       log_dt=None)
        self.recorders[name] = rec
        return rec

    def publisher(self, key: str, fanout: int):
        self._pubs[key] = self.tr.raw_publisher(key)
        self._fanout[key] = int(fanout)

    def send(self, key: str, kind: Kind, x=None, *, t_send: float, rec=(), **fields) -> tuple[
            Message, int]:
        """Encode, publish, count and record one message; returns it and its deliveries."""
        msg, data = self.sender.encode(kind, x, t_send=t_send, **fields)
        self._pubs[key].put(data)
        self.channels.sent(key)
        for r in rec:
            if r is not None:
                r.message("tx", self.now(), key, msg)
        return msg, self._fanout[key]

    def subscribe(self, key: str, handler, recs=()) -> None:
        """Data subscriber: accepted messages to ``handler(msg, key)``; every packet counted
        for the lockstep balance, rejected ones recorded as drops."""

        def on_msg(msg: Message, k: str) -> None:
            t = self.now()
            self.channels.received(k, t - msg.t_send)
            for r in recs:
                if r is not None:
                    r.message("rx", t, k, msg, latency=t - msg.t_send)
            handler(msg, k)
            if self.lockstep_node is not None:
                self.lockstep_node.note_received()

        def on_reject(reason: Reject, k: str) -> None:
            self.channels.rejected(k, reason.value)
            for r in recs:
                if r is not None:
                    r.drop(self.now(), k, reason.value)
            if self.lockstep_node is not None:
                self.lockstep_node.note_received()

        self.tr.subscriber(key, self.receiver, callback=on_msg, on_reject=on_reject)

    # ------------------------------------------------------------------ phases
    def init_phase(self) -> int:
        return 0

    def delivery(self, n: int) -> int:
        return 0

    def compute(self, n: int) -> int:
        return 0

    def on_lockstep(self, k: int) -> int:
        """One lockstep step (module docstring's phase map)."""
        if self.stop_event.is_set():
            return 0
        try:
            if k == 0:
                self.vtime = 0.0
                return self.init_phase()
            n, phase = divmod(k - 1, 2)
            if phase == 0:
                self.vtime = n * self.dt
                return self.delivery(n)
            self.vtime = (n + 1) * self.dt  # what the step computes is at its end
            out = self.compute(n)
            self.steps_done = n + 1
            return out
        except Diverged as exc:
            self.status, self.error = "diverged", str(exc)
            self.stop_event.set()
            return 0

    def realtime_step(self, k: int, _t: float) -> None:
        n = self.start_step + k
        try:
            self.delivery(n)
            if n < self.n_steps:
                self.compute(n)
                self.steps_done = n + 1
        except Diverged as exc:
            self.status, self.error = "diverged", str(exc)
            self.stop_event.set()
            if self.loop is not None:
                self.loop.stop()

    # ------------------------------------------------------------------ run
    def _watch_parent(self) -> None:
        ppid = os.getppid()
        while not self.stop_event.wait(0.5):
            if os.getppid() != ppid:  # the launcher died: never outlive it
                self.stop()
                return

    def stop(self) -> None:
        """Stop the run cleanly (signal handlers call this)."""
        self.stop_event.set()
        if self.loop is not None:
            self.loop.stop()
        if self.lockstep_node is not None:
            self.lockstep_node.stopped.set()

    def run(self) -> int:
        """Run the node to its end (or a stop); writes the report. Returns an exit code."""
        threading.Thread(target=self._watch_parent, daemon=True).start()
        try:
            # HELLO only once linked to every endpoint it connects to (a full mesh on one
            # machine; the router(s) across machines), so no first message is lost
            want = len(self.tr.config.connect)
            if not self.tr.wait_linked(want, self.spec.timeout):
                raise TimeoutError(f"--connect: linked to {self.tr.linked()} of {want} "
                                   f"endpoints after {self.spec.timeout} s")
            self.on_linked()
            if self.spec.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        except Exception as exc:  # noqa: BLE001 - reported, then re-raised as exit code
            self.status, self.error = "error", f"{type(exc).__name__}: {exc}"
        finally:
            self.finish()
        return 0 if self.status in ("ok", "interrupted") else 1

    def on_linked(self) -> None:
        """Hook: the node is linked to its peers (subscriptions to keys outside the data
        mesh, e.g. the console's commands, are declared here so that they propagate)."""

    def _run_lockstep(self) -> None:
        from smms.live.clock import LockstepNode

        self.lockstep_node = LockstepNode(self.tr, self.keys, self.key, self.id,
                                          self.on_lockstep)
        self.lockstep_node.start()
        last, last_t = -2, time.monotonic()
        while not self.lockstep_node.stopped.wait(0.2):
            if self.lockstep_node.error is not None:
                raise self.lockstep_node.error
            if self.lockstep_node.done_step != last:
                last, last_t = self.lockstep_node.done_step, time.monotonic()
            elif time.monotonic() - last_t > self.spec.timeout:
                raise TimeoutError(f"lockstep: no step for {self.spec.timeout} s "
                                   f"(last step {last}); is the coordinator running?")
        if self.stop_event.is_set() and self.status == "ok":
            self.status = "interrupted"
        self.lockstep_node.join(2.0)

    def _run_realtime(self) -> None:
        from smms.live.clock import await_start

        if self.t0 is None:
            t0 = await_start(self.tr, self.keys, self.key, self.id, timeout=self.spec.timeout,
                             stop=self.stop_event)
            if t0 is None:
                if self.stop_event.is_set():
                    self.status = "interrupted"
                    return
                raise TimeoutError(f"real time: no START within {self.spec.timeout} s")
            self.t0 = t0
        self.start_step = max(0, math.ceil((time.time() - self.t0) / self.dt - 1e-9))
        self.run_wall(self.start_step)

    def join_phase(self, n: int) -> None:
        """A node that joins a running run at step ``n`` (default: as at t = 0)."""
        self.init_phase()

    def run_wall(self, start: int) -> None:
        from smms.live.clock import RealtimeLoop

        due = self.t0 + start * self.dt
        while time.time() < due - 0.002 and not self.stop_event.is_set():
            time.sleep(min(0.05, max(due - time.time() - 0.002, 0.0)))
        if self.stop_event.is_set():
            self.status = "interrupted"
            return
        if start == 0:  # t = 0 happens at t0, not when START arrived
            self.init_phase()
        else:
            self.join_phase(start)
        self.loop = RealtimeLoop(self.dt, self.realtime_step)
        st = self.loop.run(self.n_steps + 1 - start)
        self.loop_stats = st.as_dict()
        self.stop_event.wait(LINGER)  # late packets of the others are still counted
        if self.stop_event.is_set() and self.status == "ok":
            self.status = "interrupted"

    # ------------------------------------------------------------------ report
    def report(self) -> dict[str, Any]:
        return {"role": self.spec.role, "name": self.spec.name, "tag": self.spec.tag,
                "pid": os.getpid(), "lockstep": self.spec.lockstep, "status": self.status,
                "error": self.error, "steps": self.steps_done, "start_step": self.start_step,
                "slaves": list(self.spec.slaves), "loop": self.loop_stats,
                "channels": self.channels.report(), "receiver": self.receiver.stats(),
                "key_fingerprint": self.key.fingerprint(),
                "mcap": {n: str(r.path) for n, r in self.recorders.items()}}

    def finish(self) -> None:
        """Close the recordings and write ``<node>.json`` (atomically); close the session."""
        for r in self.recorders.values():
            try:
                r.close()
            except Exception:  # noqa: BLE001 - a recording must not hide the report
                pass
        rep = self.report()
        for name, r in self.recorders.items():
            rep.setdefault("mcap_counts", {})[name] = dict(r.counts)
        path = self.spec.out / f"{self.spec.file_stem}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(_json_safe(rep), allow_nan=False))
        os.replace(tmp, path)
        try:
            self.tr.close()
        except Exception:  # noqa: BLE001
            pass


def _json_safe(obj):
    from smms.result import json_safe

    return json_safe(obj)


# --------------------------------------------------------------------------- robots
STATE_FIELDS = ("q", "dq", "x", "dx", "theta_hat", "tau")


def _warm_robot(kern, agents: list[int]) -> None:
    """Call every kernel a node uses once on a throwaway copy, so that loading the compiled
    code (≈ 2 s here) happens before the clock starts, not in the first steps."""
    kern.initialize(agents)
    kern.set_received(mean_slaves=np.zeros(kern.n), master=np.zeros(kern.n))
    kern.step(0, agents)
    kern.step_end(agents)
    for k in agents:
        kern.comm_fires(k, np.zeros(kern.n), kern.dt)
        kern.control_event(k, kern.dt)
        kern.take_update(k)
        kern.state(k)
        kern.tau(k)


class _RobotNode(Node):
    """A node that owns some agents (``agents``: 0 = master, i = slave i)."""

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig,
                 agents: Sequence[int]) -> None:
        from smms.agents import AgentKernels

        super().__init__(spec, key, transport)
        sc = self.sc
        trig = sc.data["trigger"]
        for k in ("kind", "comm_kind"):
            if trig.get(k, "paper") != "paper":
                raise ValueError(f"trigger.{k} = {trig[k]!r}: the live nodes run the paper's "
                                 "triggers only (AgentKernels.control_event/comm_fires)")
        self.agents = [int(a) for a in agents]
        bad = [a for a in self.agents if not 0 <= a <= sc.N]
        if bad:
            raise ValueError(f"--slaves {bad}: the scenario has slaves 1..{sc.N}")
        Q = None if isinstance(sc.Q, str) else np.asarray(sc.Q, dtype=float)
        self.kern = AgentKernels(sc, Q=Q)
        _warm_robot(AgentKernels(sc, Q=Q), self.agents)
        self.n = sc.n
        self.updates = {k: 1 for k in self.agents}  # t = 0 counts (as the engine)
        self.control_t: dict[int, list[float]] = {k: [0.0] for k in self.agents}
        self.log_rows: dict[int, list[list[float]]] = {k: [] for k in self.agents}
        self.log_steps: list[int] = []
        self.inbox: list[Message] = []
        self.lock = threading.Lock()
        sizes = {"q": self.n, "dq": self.n, "x": self.n, "dx": self.n, "theta_hat": sc.p,
                 "tau": self.n}
        self.agent_rec = {k: self.recorder("master" if k == 0 else f"slave{k}", sizes)
                          for k in self.agents}

    def _state_dict(self, k: int) -> dict[str, np.ndarray]:
        s = self.kern.state(k)
        n = self.n
        return {"q": s[:n], "dq": s[n:2 * n], "x": s[2 * n:3 * n], "dx": s[3 * n:4 * n],
                "theta_hat": s[4 * n:], "tau": self.kern.tau(k)}

    def log(self, step: int) -> None:
        """State of the own agents at a log step (every ``log_every`` steps, t = 0 too)."""
        if step % self.sc.log_every:
            return
        self.log_steps.append(step)
        t = step * self.dt
        for k in self.agents:
            if self.sc.scheme == "etcom" and step > 0:
                self.kern.take_update(k)  # the logged torque is the applied (continuous) one
            d = self._state_dict(k)
            self.log_rows[k].append(np.concatenate([d[f] for f in STATE_FIELDS]).tolist())
            r = self.agent_rec[k]
            if r is not None:
                r.state(t, d)

    def initialize(self) -> None:
        """t = 0: every own agent computes its first torque (a control event under ``etc``,
        recorded as the engine logs it)."""
        self.kern.initialize(self.agents)
        if self.sc.scheme == "etc":
            for k in self.agents:
                r = self.agent_rec[k]
                if r is not None:
                    r.event(0.0, "control", agent=k)

    def advance(self, n: int) -> int:
        """RK4 step n → n + 1 of the own agents and the step-end screen (run_local order)."""
        self.kern.step(n, self.agents)
        n1 = n + 1
        bad = self.kern.step_end(self.agents, logging=n1 % self.sc.log_every == 0)
        if bad:
            raise Diverged(f"diverged at t = {n1 * self.dt:g}: {bad}")
        return n1

    def control(self, n1: int) -> None:
        """Algorithm 1 at the step end (``etc``), or an update every step (``periodic``)."""
        t1 = n1 * self.dt
        for k in self.agents:
            if self.sc.scheme == "etc":
                if self.kern.control_event(k, t1):
                    self.updates[k] += 1
                    self.control_t[k].append(t1)
                    r = self.agent_rec[k]
                    if r is not None:
                        r.event(t1, "control", agent=k)
            elif self.sc.scheme == "periodic":
                self.kern.take_update(k)

    def take_inbox(self) -> list[Message]:
        with self.lock:
            out, self.inbox = self.inbox, []
        return out

    def _enqueue(self, msg: Message, _key: str) -> None:
        with self.lock:
            self.inbox.append(msg)

    def report(self) -> dict[str, Any]:
        rep = super().report()
        if self.sc.scheme != "etc":
            upd = {k: self.steps_done + 1 for k in self.agents}
        else:
            upd = self.updates
        rep.update({
            "agents": self.agents,
            "final_state": {str(k): self.kern.state(k).tolist() for k in self.agents},
            "control_updates": {str(k): int(upd[k]) for k in self.agents},
            "control_times": {str(k): self.control_t[k] for k in self.agents},
            "log_steps": self.log_steps,
            "log_rows": {str(k): self.log_rows[k] for k in self.agents},
        })
        return rep


class MasterNode(_RobotNode):
    """The master station (agent 0): plant, virtual system, controller, adaptation, control
    trigger and the master's communication trigger (Algorithms 1–2); receives the picks."""

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> None:
        super().__init__(spec, key, transport, [0])
        sc = self.sc
        N, n = sc.N, sc.n
        init = sc.data["network"]["hold_init"] == "initial"
        self.recv_hat = sc.q0[1:].copy() if init else np.zeros((N, n))
        self.recv_sum = self.recv_hat.sum(axis=0)
        self.held_step = np.full(N, -1, dtype=np.int64)
        self.xbar_m = np.zeros(n)
        self.forward_t: list[float] = []
        self.stale_picks = 0
        self.rec = self.agent_rec[0]
        self.publisher(self.keys.master_x, 1)
        self.subscribe(self.keys.gw_pick_net, self._enqueue, recs=(self.rec,))
        # the operator console's virtual haptic device (docs/console.md: command `target`)
        from smms.console.commands import CommandReceiver, command_key

        self.commands = CommandReceiver(key, n=n, N=N)
        self._target_cmd: dict | None = None
        self.targets_applied = 0
        self._target_key = command_key(spec.run, "target")

    def on_linked(self) -> None:
        self.tr.subscribe_raw(self._target_key, self._on_target)

    def _on_target(self, data: bytes) -> None:
        """A console ``target`` command (authenticated, validated, newest wins); applied at
        the next step start."""
        cmd = self.commands.accept(data)
        if isinstance(cmd, dict):
            with self.lock:
                self._target_cmd = cmd

    def _send(self, step: int) -> int:
        self.xbar_m = self.kern.x(0)
        t = step * self.dt if self.spec.lockstep else self.now()
        _, f = self.send(self.keys.master_x, Kind.MASTER, self.xbar_m, t_send=t, step=step,
                         rec=(self.rec,))
        self.forward_t.append(step * self.dt)
        if self.rec is not None:
            self.rec.event(step * self.dt, "forward", agent=0)
        return f

    def init_phase(self) -> int:
        self.initialize()
        self.log(0)
        return self._send(0)

    def compute(self, n: int) -> int:
        N = self.sc.N
        for m in self.take_inbox():
            i = int(m.slave)
            if m.kind != Kind.PICK or not 0 <= i < N or m.x.shape != (self.n,):
                continue
            if m.step < self.held_step[i]:  # a reordered, older value: keep the newer
                self.stale_picks += 1
                continue
            self.held_step[i] = m.step
            self.recv_sum += m.x - self.recv_hat[i]
            self.recv_hat[i] = m.x
        self.kern.set_received(mean_slaves=self.recv_sum / N)
        with self.lock:
            cmd, self._target_cmd = self._target_cmd, None
        if cmd is not None:  # f_m = K (q* − q_m) − D q̇_m while active (AgentKernels)
            self.kern.set_operator_target(cmd["q"] if cmd["active"] else None,
                                          cmd["stiffness"], cmd["damping"])
            self.targets_applied += 1
            if self.rec is not None:
                self.rec.event(n * self.dt, "operator_target", agent=0)
        n1 = self.advance(n)
        sent = 0
        if self.sc.scheme == "etcom":
            if self.kern.comm_fires(0, self.xbar_m, n1 * self.dt):
                sent += self._send(n1)
        elif n1 % self.sc.h_steps == 0:
            sent += self._send(n1)
        self.control(n1)
        self.log(n1)
        return sent

    def report(self) -> dict[str, Any]:
        rep = super().report()
        rep.update({"forward_times": self.forward_t, "stale_picks": self.stale_picks,
                    "operator_targets": {"applied": self.targets_applied,
                                         "rejected": dict(self.commands.rejected)}})
        return rep


class SlaveNode(_RobotNode):
    """One or more slave robots (agents i ∈ ``--slaves``), each with its plant, virtual
    system, controller, adaptation and triggers; reports x_si to the gateway."""

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> None:
        super().__init__(spec, key, transport, list(spec.slaves))
        sc = self.sc
        init = sc.data["network"]["hold_init"] == "initial"
        self.recv_m = sc.q0[0].copy() if init else np.zeros(sc.n)
        self.held_m = -1
        self.ref = {k: np.zeros(sc.n) for k in self.agents}  # x̄_si: x_si at the last instant
        self.last_instant = -1
        self.hist: dict[int, dict[int, np.ndarray]] = {k: {} for k in self.agents}
        self.picks_seen: list[Message] = []
        recs = tuple(self.agent_rec.values())
        for k in self.agents:
            self.publisher(self.keys.slave_x(k), 1)
        self.subscribe(self.keys.master_x_net, self._enqueue, recs=recs)
        self.subscribe(self.keys.gw_pick, self._on_pick, recs=recs)

    def _on_pick(self, msg: Message, _key: str) -> None:
        with self.lock:
            self.picks_seen.append(msg)

    def _report_x(self, k: int, step: int, fired: bool) -> int:
        x = self.kern.x(k)
        self.hist[k][step] = x
        if len(self.hist[k]) > 4096:
            for s in sorted(self.hist[k])[:2048]:
                del self.hist[k][s]
        t = step * self.dt if self.spec.lockstep else self.now()
        _, f = self.send(self.keys.slave_x(k), Kind.SLAVE, x, t_send=t, step=step,
                         slave=k - 1, flags=FLAG_FIRED if fired else 0,
                         rec=(self.agent_rec[k],))
        return f

    def init_phase(self) -> int:
        self.initialize()
        self.log(0)
        return sum(self._report_x(k, 0, False) for k in self.agents)

    def join_phase(self, n: int) -> None:
        """A restarted slave joins at step n: a fresh robot at its initial state (the same
        kernels), reporting from step n on."""
        self.initialize()
        for k in self.agents:
            self._report_x(k, n, False)

    def compute(self, n: int) -> int:
        with self.lock:
            picks, self.picks_seen = self.picks_seen, []
        for m in picks:  # a slave-side instant: x̄_si := x_si at that instant (every slave)
            if m.kind == Kind.PICK and m.step > self.last_instant:
                self.last_instant = int(m.step)
                for k in self.agents:
                    x = self.hist[k].get(self.last_instant)
                    self.ref[k] = x if x is not None else self.kern.x(k)
        for m in self.take_inbox():
            if m.kind == Kind.MASTER and m.step >= self.held_m and m.x.shape == (self.n,):
                self.held_m = int(m.step)
                self.recv_m = m.x
        self.kern.set_received(master=self.recv_m)
        n1 = self.advance(n)
        t1 = n1 * self.dt
        sent = 0
        etcom = self.sc.scheme == "etcom"
        if etcom or n1 % self.sc.h_steps == 0:
            for k in self.agents:
                fired = etcom and self.kern.comm_fires(k, self.ref[k], t1)
                sent += self._report_x(k, n1, fired)
        self.control(n1)
        self.log(n1)
        return sent


# --------------------------------------------------------------------------- gateway
class GatewayNode(Node):
    """The slave side's shared medium: at each slave-side instant, the protocol's pick i*_k
    among the present slaves and the forward of x_{si*} (Algorithm 2; the heartbeat keeps
    Assumption 2). Picks are :class:`smms.live.gateway.Gateway`'s, i.e. the simulator's."""

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> None:
        from smms.live.gateway import Gateway

        super().__init__(spec, key, transport)
        sc = self.sc
        Q = sc.Q
        self.certificate = None
        if isinstance(Q, str):
            from smms.certificates import certificate_weights

            Q, self.certificate = certificate_weights(sc)
        init = sc.data["network"]["hold_init"] == "initial"
        rng = (sc.seed * 0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D) % (2**63 - 1) or 1
        self.gw = Gateway(sc.N, sc.n, sc.protocol, Q=np.asarray(Q, dtype=float), rng_state=rng,
                          absent_after=math.inf if spec.lockstep else spec.absent_after,
                          hold_init=sc.q0[1:].copy() if init else None)
        self.Q = np.asarray(Q, dtype=float)
        warm = Gateway(sc.N, sc.n, sc.protocol, Q=self.Q, rng_state=rng)
        for i in range(sc.N):  # load the compiled picks before the clock starts
            warm.update(i, np.zeros(sc.n), 0.0)
        warm.instant(0.0)
        self.pending: dict[int, Message] = {}
        self.fired = False
        self.lock = threading.Lock()
        self.instants: list[tuple[float, int, list[int]]] = []  # (t, step, picked slaves)
        self.xhat_log: list[tuple[int, list[float]]] = []
        self.rec = self.recorder("gateway")
        self._seen = np.zeros(sc.N, dtype=bool)
        self.publisher(self.keys.gw_pick, 1 + spec.slave_processes)
        self.subscribe(self.keys.slaves_x, self._on_report, recs=(self.rec,))

    def _on_report(self, msg: Message, _key: str) -> None:
        i = int(msg.slave)
        if msg.kind != Kind.SLAVE or not 0 <= i < self.sc.N or msg.x.shape != (self.sc.n,):
            return
        with self.lock:
            old = self.pending.get(i)
            if old is not None and msg.step < old.step:  # keep the newest report
                return
            self.pending[i] = msg
            if msg.flags & FLAG_FIRED:
                self.fired = True
            self.gw.update(i, msg.x, self.now())
            self._events_to_rec()

    def _events_to_rec(self) -> None:
        while self.rec is not None and self._ev_done < len(self.gw.events):
            t, i, kind = self.gw.events[self._ev_done]
            self.rec.event(t, kind, slave=i)
            self._ev_done += 1

    _ev_done = 0

    def _due(self, n: int) -> bool:
        sc = self.sc
        if n == 0:
            return True
        if sc.scheme != "etcom":
            return n % sc.h_steps == 0
        hb = bool(sc.data["network"]["heartbeat"]) and self.gw.heartbeat_due(n, sc.h_steps)
        return hb or self.fired

    def delivery(self, n: int) -> int:
        sent = self._instant(n)
        if n % self.sc.log_every == 0:  # x̂ after the step's instant (the network error)
            with self.lock:
                self.xhat_log.append((n, self.gw.xhat.reshape(-1).tolist()))
        return sent

    def _instant(self, n: int) -> int:
        with self.lock:
            if not self._due(n):
                return 0
            self.fired = False
            t = n * self.dt
            fwd = self.gw.instant(self.now() if not self.spec.lockstep else t, step=n)
            self._events_to_rec()
        sent = 0
        picked = []
        for f in fwd:
            _, c = self.send(self.keys.gw_pick, Kind.PICK, f.x, t_send=t if self.spec.lockstep
                             else self.now(), step=n, slave=f.slave, instant=f.instant,
                             rec=(self.rec,))
            sent += c
            picked.append(f.slave)
        if fwd:
            self.instants.append((t, n, picked))
            if self.rec is not None:
                self.rec.event(t, "backward", slave=picked[0] if len(picked) == 1 else -2)
        self.steps_done = n
        return sent

    def realtime_step(self, k: int, _t: float) -> None:
        self.delivery(self.start_step + k)

    def report(self) -> dict[str, Any]:
        rep = super().report()
        rep.update({"instants": self.instants, "picks": self.gw.picks.tolist(),
                    "xhat_log": self.xhat_log,
                    "skipped": self.gw.skipped, "events": self.gw.events,
                    "Q": self.Q.tolist(), "certificate": self.certificate})
        return rep


# --------------------------------------------------------------------------- netem
class NetemNode(Node):
    """The wide-area link in both directions: master → slaves (``m/x`` → ``net/m/x``) and
    gateway → master (``gw/pick`` → ``net/gw/pick``), each with its delay model T(t) and the
    scenario's ``[network.faults]`` (:class:`smms.live.netem.Link`)."""

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> None:
        from smms.live.netem import Faults, Link, Route

        super().__init__(spec, key, transport)
        sc = self.sc
        self.faults = Faults.from_mapping(sc.data["network"].get("faults"))
        tol = 1e-9 * sc.dt if spec.lockstep else 1e-12
        self.links = {"forward": Link(sc.forward, self.faults, seed=sc.seed, tol=tol),
                      "backward": Link(sc.backward, self.faults, seed=sc.seed + 1, tol=tol)}
        k = self.keys
        self.routes = [Route(k.master_x, k.master_x_net, self.links["forward"],
                             spec.slave_processes),
                       Route(k.gw_pick, k.gw_pick_net, self.links["backward"], 1)]
        self.rec = self.recorder("netem")
        self.fwd = None
        self.forwarders: list = []

    def _on_packet(self, route, t: float, data: bytes, copies: int) -> None:
        if copies == 0 and self.rec is not None:
            self.rec.drop(t, route.src, "loss", len(data))
        self.channels.arrived(route.src)

    def _on_forward(self, route, t: float, data: bytes) -> None:
        self.channels.sent(route.dst)
        if self.rec is not None:
            from smms.live.messages import peek

            h = peek(data)
            self.rec.event(t, "release", info=f"{route.dst} seq={h.seq if h else -1} "
                           f"t_send={h.t_send if h else float('nan'):.6f}")

    def _run_lockstep(self) -> None:
        from smms.live.netem import LockstepForwarder

        self.fwd = LockstepForwarder(self.tr, self.keys, self.key, self.id, self.routes,
                                     self.dt, first_delivery=1, on_packet=self._on_packet,
                                     on_forward=self._on_forward)
        self.lockstep_node = self.fwd.node
        self.fwd.start()
        last, last_t = -2, time.monotonic()
        while not self.fwd.node.stopped.wait(0.2):
            if self.fwd.node.error is not None:
                raise self.fwd.node.error
            if self.fwd.node.done_step != last:
                last, last_t = self.fwd.node.done_step, time.monotonic()
            elif time.monotonic() - last_t > self.spec.timeout:
                raise TimeoutError(f"lockstep: no step for {self.spec.timeout} s")
        if self.stop_event.is_set():
            self.status = "interrupted"
        self.steps_done = max(0, (self.fwd.node.done_step - 1) // 2)

    def _run_realtime(self) -> None:
        from smms.live.clock import await_start
        from smms.live.netem import Forwarder

        if self.t0 is None:
            t0 = await_start(self.tr, self.keys, self.key, self.id, timeout=self.spec.timeout,
                             stop=self.stop_event)
            if t0 is None:
                self.status = "interrupted" if self.stop_event.is_set() else "error"
                return
            self.t0 = t0
        for r in self.routes:
            self.forwarders.append(Forwarder(
                self.tr, r.src, r.dst, r.link, clock=time.time, t0=self.t0,
                on_forward=lambda t, d, r=r: self._on_forward(r, t, d)))
        end = self.t0 + (self.n_steps + 1) * self.dt + LINGER
        while time.time() < end and not self.stop_event.wait(0.05):
            pass
        for f in self.forwarders:
            f.close()
        if self.stop_event.is_set():
            self.status = "interrupted"
        self.steps_done = self.n_steps

    def report(self) -> dict[str, Any]:
        rep = super().report()
        rep["links"] = {d: lk.stats.as_dict() for d, lk in self.links.items()}
        rep["faults"] = self.faults.__dict__
        return rep


NODE_CLASSES = {"master": MasterNode, "slave": SlaveNode, "gateway": GatewayNode,
                "netem": NetemNode}


def run_node(spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> int:
    """Build and run one node in this process (SIGINT/SIGTERM stop it cleanly); returns the
    exit code (0 ok or interrupted, 1 error or divergence)."""
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)  # stack dump for a stuck node
    node = NODE_CLASSES[spec.role](spec, key, transport)

    def handler(signum, frame) -> None:
        node.stop()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
    return node.run()


@dataclass
class NodeReport:
    """A node's report read back (:func:`read_reports`)."""

    name: str
    data: dict[str, Any] = field(default_factory=dict)


def read_reports(directory: str | Path) -> dict[str, dict[str, Any]]:
    """``{node name: report}`` of the ``<node>[.<tag>].json`` files in ``directory``; of
    several incarnations of one node the last tag (``r1`` < ``r2``) wins, the others are kept
    under ``"incarnations"``."""
    out: dict[str, dict[str, Any]] = {}
    for p in sorted(Path(directory).glob("*.json")):
        rep = json.loads(p.read_text())
        name = rep["name"]
        prev = out.get(name)
        if prev is None or (rep.get("tag") or "") > (prev.get("tag") or ""):
            if prev is not None:
                rep.setdefault("incarnations", []).append(prev)
            out[name] = rep
        else:
            prev.setdefault("incarnations", []).append(rep)
    return out

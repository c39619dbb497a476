r"""The robot nodes: the master station and the slave robots, each stepping its own agents
through :class:`smms.sim.agents.AgentKernels` (the role table is in :mod:`smms.live.nodes`).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from smms.live.messages import FLAG_FIRED, Kind, Message, SessionKey
from smms.live.node import Diverged, Node, NodeSpec
from smms.live.transport import TransportConfig

STATE_FIELDS = ("q", "dq", "x", "dx", "theta_hat", "tau")
WATCHDOG_MIN = 0.5  #: s, the shortest default watchdog bound


def watchdog_bound(sc) -> float:
    """The default watchdog bound W = max(0.5 s, 5 h + d̄), d̄ the larger delay bound of the
    two links: a robot node's input stream (the master's values for a slave, the picks for
    the master) has a gap of at most h + d̄ between two arrivals when nothing is lost (a
    value is sent at least every h — Assumption 2 — and arrives within d̄); 5 h covers four
    values lost in a row and the scheduling jitter of a loaded machine."""
    d = max(float(sc.forward.bound), float(sc.backward.bound))
    return max(WATCHDOG_MIN, 5.0 * float(sc.h) + d)


class _RobotNode(Node):
    """A node that owns some agents (``agents``: 0 = master, i = slave i)."""

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig,
                 agents: Sequence[int]) -> None:
        from smms.sim.agents import AgentKernels

        super().__init__(spec, key, transport)
        sc = self.sc
        self.agents = [int(a) for a in agents]
        bad = [a for a in self.agents if not 0 <= a <= sc.N]
        if bad:
            raise ValueError(f"--slaves {bad}: the scenario has slaves 1..{sc.N}")
        Q = None if isinstance(sc.Q, str) else np.asarray(sc.Q, dtype=float)
        self.kern = AgentKernels(sc, Q=Q)
        AgentKernels(sc, Q=Q).warm(self.agents)  # a throwaway copy
        self.n = sc.n
        self.updates = {k: 1 for k in self.agents}  # t = 0 counts (as the engine)
        self.control_t: dict[int, list[float]] = {k: [0.0] for k in self.agents}
        self.log_rows: dict[int, list[list[float]]] = {k: [] for k in self.agents}
        self.log_steps: list[int] = []
        self.inbox: list[Message] = []
        self.lock = threading.Lock()
        sizes = {"q": self.n, "dq": self.n, "x": self.n, "dx": self.n, "theta_hat": sc.p,
                 "tau": self.n}
        self.trigger_changes: list[dict[str, Any]] = []
        self.agent_rec = {k: self.recorder("master" if k == 0 else f"slave{k}", sizes)
                          for k in self.agents}
        self.ros_states = None
        if spec.ros2:  # the joint states for a ROS 2 bridge (smms.live.ros2_link)
            from smms.live.ros2_link import StatePublisher

            self.ros_states = StatePublisher(self.tr, spec.run, spec.file_stem, key, self.dt)
        w = spec.watchdog
        self.watchdog = watchdog_bound(sc) if w is None else float(w)  # 0: off
        self.hold_q: dict[int, np.ndarray] | None = None  # safe hold: the positions held
        self.holds: list[dict[str, Any]] = []
        self.last_input: float | None = None  # run time of the last accepted input

    # ------------------------------------------------------------------ safety
    def check_watchdog(self) -> None:
        """Real time: silent inputs for longer than the watchdog bound → safe hold."""
        if self.spec.lockstep or not self.watchdog or self.hold_q is not None:
            return
        now = self.now()
        if self.last_input is None:  # the first step (at t = 0, or a restarted node's join)
            self.last_input = now
        last = self.last_input
        if now - last > self.watchdog:
            what = "picks" if self.agents == [0] else "master values"
            self.enter_hold("watchdog", f"no {what} for {now - last:.3f} s (watchdog bound "
                            f"{self.watchdog:g} s)")

    def enter_hold(self, cause: str, detail: str, **extra: Any) -> None:
        """Safe hold from the next step on (:meth:`smms.sim.agents.AgentKernels.hold`: the arm
        held where it is, with damping and gravity compensation from θ̂); left only by an
        explicit resume (the ``estop`` command with ``engaged = false``)."""
        self.hold_q = {k: self.kern.q(k) for k in self.agents}
        t = self.now()
        self.holds.append({"t": t, "cause": cause, "step": self.steps_done, **extra})
        self.note_health("safe_hold", f"{cause}: {detail}; holding position with damping and "
                         f"gravity compensation until an explicit resume", cause=cause, **extra)
        for r in self.agent_rec.values():
            if r is not None:
                r.event(t, "safe_hold", info=f"{cause}: {detail}")
        import sys

        sys.stderr.write(f"smms node {self.spec.name}: safe hold at t = {t:.3f} s ({cause}: "
                         f"{detail})\n")

    def on_resume(self, duration: float) -> None:
        """After the console's pause the inputs restart: the watchdog counts from now."""
        super().on_resume(duration)
        self.last_input = self.now()

    def hold_step(self, n: int) -> int:
        """One step in safe hold: the RK4 step, then the hold torque (every step)."""
        n1 = self.advance(n)
        for k in self.agents:
            self.kern.hold(k, self.hold_q[k])
        return n1

    def _cmd_estop(self, c: dict[str, Any]) -> str | None:
        """``estop``: engaged → safe hold at this step boundary (its latency from the
        command's time ``t``, on the coordinator's clock); false → resume."""
        from smms.live.operator import IGNORED

        if c["engaged"]:
            if self.hold_q is not None:
                return IGNORED
            lat = self.wall() - float(c["t"]) if "t" in c else None
            self.enter_hold("estop", "e-stop command" + (f" ({lat * 1e3:.1f} ms after it was "
                                                        f"sent)" if lat is not None else ""),
                            latency=lat)
            return None
        if self.hold_q is None:
            return IGNORED
        self.hold_q = None
        self.last_input = self.now()  # the watchdog counts from the resume
        self.holds.append({"t": self.now(), "cause": "resume", "step": self.steps_done})
        self.note_health("resumed", "safe hold left by an explicit resume", "info")
        return None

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
        states = {}
        for k in self.agents:
            if self.sc.scheme == "etcom" and step > 0:
                self.kern.take_update(k)  # the logged torque is the applied (continuous) one
            d = states[k] = self._state_dict(k)
            self.log_rows[k].append(np.concatenate([d[f] for f in STATE_FIELDS]).tolist())
            r = self.agent_rec[k]
            if r is not None:
                r.state(t, d)
        if self.ros_states is not None:
            self.ros_states.publish(step, states, None if self.spec.lockstep else self.t0)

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

    def skip_steps(self, first: int, stop: int) -> None:
        """The steps a stalled loop skipped, integrated silently: one RK4 step each of the
        own plants with the held inputs, the controller's own updates (Algorithm 1; in safe
        hold the hold torque), logged as usual — but no message and no communication
        trigger, so nothing leaves the node in a burst. (Holding the last torque over a
        stall of a second or more was tried and diverged the planar arms; the controller
        runs in the same process as the plant model, so it is integrated with it.)"""
        for n in range(first, min(stop, self.n_steps)):
            if self.hold_q is not None:
                n1 = self.hold_step(n)
            else:
                n1 = self.advance(n)
                self.control(n1)
            self.log(n1)
            self.steps_done = n1

    # ------------------------------------------------------------------ console commands
    def command_handlers(self) -> dict[str, Any]:
        h = super().command_handlers()
        h["trigger"] = self._cmd_trigger
        h["estop"] = self._cmd_estop
        return h

    def _cmd_trigger(self, c: dict[str, Any]) -> str | None:
        """σ (every own agent) and c_m (master) / c_s (slaves) of the console's ``trigger``
        command through :meth:`AgentKernels.set_trigger`; σ ≥ κ is refused (Algorithm 1
        needs κ > σ), the whole command with it."""
        from smms.live.operator import IGNORED

        sigma = c.get("sigma")
        c_own = c.get("c_m") if self.agents == [0] else c.get("c_s")
        if sigma is not None:
            kappa = min(float(self.sc.kappa[k]) for k in self.agents)
            if sigma >= kappa:
                return "sigma_ge_kappa"
        if sigma is None and c_own is None:
            return IGNORED
        self.kern.set_trigger(self.agents, sigma=sigma, c=c_own)
        self.trigger_changes.append({"step": self.steps_done, "sigma": sigma, "c": c_own})
        return None

    def take_inbox(self) -> list[Message]:
        with self.lock:
            out, self.inbox = self.inbox, []
        return out

    def _enqueue(self, msg: Message, _key: str) -> None:
        with self.lock:
            self.inbox.append(msg)
        self.last_input = self.now()  # the watchdog's input (picks; the master's values)

    def report(self, checkpoint: bool = False) -> dict[str, Any]:
        rep = super().report(checkpoint)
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
            "trigger": {"changes": self.trigger_changes,
                        "final": {str(k): {"sigma": self.kern.sigma(k),
                                           "c": float(self.kern.c[k])} for k in self.agents}},
            "plant_engine": self.kern.engine,
            "safety": {"watchdog_s": self.watchdog, "holds": self.holds,
                       "holding": self.hold_q is not None},
        })
        return rep

    def finish(self) -> None:
        """Release the agents' external plants (a real arm: stop), then the base's finish."""
        try:
            self.kern.close()
        finally:
            super().finish()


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
        self.targets_applied = 0
        self.op_input = None
        if spec.ros2:  # the operator force f_m from a ROS 2 bridge (smms.live.ros2_link)
            from smms.live.ros2_link import OperatorInput, operator_key

            self.op_input = OperatorInput(key, self.n, max_force=spec.ros2_max_force,
                                          watchdog=spec.ros2_watchdog,
                                          max_age=None if spec.lockstep else spec.max_age)
            self.tr.subscribe_raw(operator_key(spec.run), self.op_input.on_packet)

    def _operator_force(self) -> None:
        """At the step boundary: a new (clipped) ROS 2 operator force, or zero after the
        watchdog (:class:`smms.live.ros2_link.OperatorInput`)."""
        f = self.op_input.poll()
        if f is None:
            return
        self.kern.set_operator_force(f)
        if self.rec is not None and not self.op_input.active:
            self.rec.event(self.steps_done * self.dt, "operator_watchdog", agent=0)

    def command_handlers(self) -> dict[str, Any]:
        h = super().command_handlers()
        h["target"] = self._cmd_target  # the console's virtual haptic device
        return h

    def _cmd_target(self, c: dict[str, Any]) -> None:
        """f_m = K (q* − q_m) − D q̇_m while active (:meth:`AgentKernels.set_operator_target`);
        applied at the step boundary, the newest of a step's targets wins."""
        self.kern.set_operator_target(c["q"] if c["active"] else None, c["stiffness"],
                                      c["damping"])
        self.targets_applied += 1
        if self.rec is not None:
            self.rec.event(self.steps_done * self.dt, "operator_target", agent=0)

    def _send(self, step: int) -> int:
        self.xbar_m = self.kern.sent_value(0)  # x_m (q_m under controller.kind = "pd")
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
        self.check_watchdog()
        if self.hold_q is not None:  # safe hold: inputs ignored, x̄_m = q_hold every h
            self.take_inbox()
            n1 = self.hold_step(n)
            self.log(n1)
            return self._send(n1) if n1 % self.sc.h_steps == 0 else 0
        N = self.sc.N
        if self.op_input is not None:
            self._operator_force()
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
        n1 = self.advance(n)
        sent = 0
        if self.sc.scheme == "etcom":
            if self.kern.comm_fires(0, self.xbar_m, n1 * self.dt, self.forward_t[-1]):
                sent += self._send(n1)
        elif n1 % self.sc.h_steps == 0:
            sent += self._send(n1)
        self.control(n1)
        self.log(n1)
        return sent

    def report(self, checkpoint: bool = False) -> dict[str, Any]:
        rep = super().report(checkpoint)
        rep.update({"forward_times": self.forward_t, "stale_picks": self.stale_picks,
                    "operator_targets": {
                        "applied": self.targets_applied,
                        "rejected": dict(self.ops.receivers["target"].rejected)
                        if self.ops is not None else {}}})
        if self.op_input is not None:
            rep["operator_force"] = self.op_input.report()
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
        x = self.kern.sent_value(k)  # x_k (q_k under controller.kind = "pd")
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

    def safe_hold_step(self, n: int) -> int | None:
        """One step in safe hold: inputs and picks dropped, the hold step logged. Returns the
        new step when x_si = q_hold is due to be reported (every step under etcom, else at
        the send instants), else ``None``."""
        self.take_inbox()
        with self.lock:
            self.picks_seen = []
        n1 = self.hold_step(n)
        self.log(n1)
        if self.sc.scheme != "etcom" and n1 % self.sc.h_steps:
            return None
        return n1

    def take_master(self) -> None:
        """Hold the newest master value received (a stale or malformed one is ignored) and
        hand it to the kernels."""
        for m in self.take_inbox():
            if m.kind == Kind.MASTER and m.step >= self.held_m and m.x.shape == (self.n,):
                self.held_m = int(m.step)
                self.recv_m = m.x
        self.kern.set_received(master=self.recv_m)

    def compute(self, n: int) -> int:
        self.check_watchdog()
        if self.hold_q is not None:
            n1 = self.safe_hold_step(n)
            return 0 if n1 is None else sum(self._report_x(k, n1, False) for k in self.agents)
        with self.lock:
            picks, self.picks_seen = self.picks_seen, []
        for m in picks:  # a slave-side instant: x̄_si := x_si at that instant (every slave)
            if m.kind == Kind.PICK and m.step > self.last_instant:
                self.last_instant = int(m.step)
                for k in self.agents:
                    x = self.hist[k].get(self.last_instant)
                    self.ref[k] = x if x is not None else self.kern.x(k)
        self.take_master()
        n1 = self.advance(n)
        t1 = n1 * self.dt
        sent = 0
        etcom = self.sc.scheme == "etcom"
        if etcom or n1 % self.sc.h_steps == 0:
            for k in self.agents:
                fired = etcom and self.kern.comm_fires(
                    k, self.ref[k], t1, max(self.last_instant, 0) * self.dt)
                sent += self._report_x(k, n1, fired)
        self.control(n1)
        self.log(n1)
        return sent

r"""Every agent of a scenario in one process through :class:`smms.sim.agents.AgentKernels`,
with the simulator's network bookkeeping (DESIGN §1) in plain Python: :func:`run_local`.

It reproduces :func:`smms.simulate` exactly (tested), which is what a lockstep live run over a
real transport must also do; experiment E13 and the tests use it as that reference.
"""

from __future__ import annotations

import math

import numpy as np

from smms.scenario import Scenario
from smms.sim.agents import AgentKernels


class _LocalNetwork:
    """The simulator's network contract in plain Python for :func:`run_local` (DESIGN §1):
    the master's sends and the slave-side instants (TOD/RR picks into x̂), both channels'
    delayed zero-order holds, and what each side last sent (x̄_m, x̄_s)."""

    def __init__(self, sc: Scenario, kern: AgentKernels) -> None:
        from smms.laws.network import rr_pick, tod_pick

        self.sc, self.kern = sc, kern
        N, n = sc.N, sc.n  # noqa: N806
        init = sc.data["network"]["hold_init"] == "initial"
        self.xhat = sc.q0[1:].copy() if init else np.zeros((N, n))
        self.recv_hat = self.xhat.copy()
        self.recv_sum = self.xhat.sum(axis=0)  # kept incrementally, as the engine does
        self.recv_m = sc.q0[0].copy() if init else np.zeros(n)
        self.fwd: list[tuple[int, np.ndarray]] = []
        self.bwd: list[tuple[int, int, np.ndarray]] = []
        self.sent = {"forward": 0, "backward": 0}
        self.k = self.last = 0  # instants so far; step of the last one
        self.t_fwd = self.t_bwd = 0.0  # times of the last send / instant
        self.picks = np.zeros(N, dtype=int)
        self.xbar_m, self.xbar_s = np.zeros(n), np.zeros((N, n))
        Q = np.asarray(sc.Q, dtype=float)  # noqa: N806
        self._pick = (lambda eta, k: tod_pick(eta, Q)) if sc.protocol == "tod" else \
            (lambda eta, k: rr_pick(k, N))

    def master_send(self, step: int) -> None:
        self.xbar_m = self.kern.sent_value(0)
        self.fwd.append((step, self.xbar_m.copy()))
        self.sent["forward"] += 1
        self.t_fwd = step * self.sc.dt

    def slave_instant(self, step: int) -> None:
        xs = np.array([self.kern.sent_value(i + 1) for i in range(self.sc.N)])
        i = self._pick(self.xhat - xs, self.k)
        self.xhat[i] = xs[i]
        self.xbar_s = xs
        self.bwd.append((step, i, xs[i].copy()))
        self.picks[i] += 1
        self.sent["backward"] += 1
        self.k += 1
        self.last = step
        self.t_bwd = step * self.sc.dt

    def deliver(self, step: int) -> None:
        """Release what the delays let through by step n into the agents' held inputs."""
        sc, dt, t = self.sc, self.sc.dt, step * self.sc.dt
        cut_f = math.floor(step - sc.forward(t) / dt + 1e-9)
        cut_b = math.floor(step - sc.backward(t) / dt + 1e-9)
        while self.fwd and self.fwd[0][0] <= cut_f:
            self.recv_m = self.fwd.pop(0)[1]
        while self.bwd and self.bwd[0][0] <= cut_b:
            _, i, v = self.bwd.pop(0)
            for j in range(sc.n):
                self.recv_sum[j] += v[j] - self.recv_hat[i, j]
                self.recv_hat[i, j] = v[j]
        self.kern.set_received(mean_slaves=self.recv_sum / sc.N, master=self.recv_m)

    def step_end(self, n1: int) -> None:
        """The transmissions at step end n1: Algorithm 2's triggers and heartbeat (etcom),
        else every h."""
        sc, kern, t1 = self.sc, self.kern, n1 * self.sc.dt
        if sc.scheme != "etcom":
            if n1 % sc.h_steps == 0:
                self.master_send(n1)
                self.slave_instant(n1)
            return
        if kern.comm_fires(0, self.xbar_m, t1, self.t_fwd):
            self.master_send(n1)
        fire = bool(sc.data["network"]["heartbeat"]) and n1 - self.last >= sc.h_steps
        each = (kern.comm_fires(i + 1, self.xbar_s[i], t1, self.t_bwd) for i in range(sc.N))
        if kern.dynamic_comm:  # every slave's η advances every step, heartbeat or not
            fire = any([*each]) or fire
        elif not fire:  # the other families are stateless: the first event decides
            fire = any(each)
        if fire:
            self.slave_instant(n1)


def run_local(sc: Scenario, operator_target: tuple | None = None,
              trigger: dict[str, float] | None = None, trace: bool = False) -> dict:
    """Every agent through :class:`AgentKernels` in one process, the network as plain Python
    with the same contract: ``final_state`` (A, ·), ``control_updates``, ``transmissions``,
    ``tod_picks``. Equal to :func:`smms.simulate.simulate` (tested). ``operator_target`` =
    (q*, K, D) holds the master at a haptic target (:meth:`AgentKernels.set_operator_target`)
    for the whole run; ``trigger`` = {"sigma", "c_m", "c_s"} sets those constants at t = 0
    (:meth:`AgentKernels.set_trigger`); ``trace`` adds ``states`` (n_steps + 1, A, ·), every
    agent's state at every step. ``plant.engine = "mujoco"`` runs the arms in MuJoCo."""
    if sc.protocol not in ("tod", "rr"):
        raise NotImplementedError("run_local: protocols tod and rr")
    kern = AgentKernels(sc)
    A, dt = sc.N + 1, sc.dt
    every = range(A)
    updates = np.ones(A, dtype=int)
    if trigger:
        kern.set_trigger(every, sigma=trigger.get("sigma"))
        kern.set_trigger([0], c=trigger.get("c_m"))
        kern.set_trigger(range(1, A), c=trigger.get("c_s"))
    kern.initialize(every)
    if operator_target is not None:
        kern.set_operator_target(*operator_target)
    net = _LocalNetwork(sc, kern)
    net.master_send(0)
    net.slave_instant(0)
    states = [np.array([kern.state(k) for k in every])] if trace else None
    for step in range(sc.n_steps):
        net.deliver(step)
        kern.step(step, every)
        n1 = step + 1
        t1 = n1 * dt
        bad = kern.step_end(every, logging=n1 % sc.log_every == 0)
        if bad:
            raise RuntimeError(f"diverged at t = {t1:g}: {bad}")
        if trace:
            states.append(np.array([kern.state(k) for k in every]))
        net.step_end(n1)
        if sc.scheme == "etc":
            for k in every:
                updates[k] += kern.control_event(k, t1)
        elif sc.scheme == "periodic":
            for k in every:
                kern.take_update(k)
    if sc.scheme != "etc":
        updates[:] = sc.n_steps + 1
    out = {"final_state": np.array([kern.state(k) for k in every]),
           "control_updates": updates.tolist(), "transmissions": dict(net.sent),
           "tod_picks": net.picks.tolist()}
    if trace:
        out["states"] = np.array(states)
    kern.close()
    return out

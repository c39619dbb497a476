r"""The medium nodes: the gateway (the slave side's shared medium, Algorithm 2's picks) and
the netem (the wide-area link both ways); the role table is in :mod:`smms.live.nodes`.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any

import numpy as np

from smms.live.messages import FLAG_FIRED, Kind, Message, SessionKey, batch_rows
from smms.live.node import LINGER, Node, NodeSpec
from smms.live.transport import TransportConfig

LAG_BOUND = 0.05  #: s of netem release lag (beyond the reorder delay) counted as late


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
            from smms.certify.certificates import certificate_weights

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
        self.newest = np.full(sc.N, -1, dtype=np.int64)  # step of each slave's newest report
        self.malformed_batches = 0  # authentic SLAVES batches that did not fit the run
        self.fired = False
        self.lock = threading.Lock()
        self.instants: list[tuple[float, int, list[int]]] = []  # (t, step, picked slaves)
        self.xhat_rows: list[np.ndarray] = []  # per log step: (step, x̂ row-major)
        self._xhat_done = 0  # rows already in the binary journal
        self.rec = self.recorder("gateway")
        self.protocol_changes: list[dict[str, Any]] = []
        self._seen = np.zeros(sc.N, dtype=bool)
        self.publisher(self.keys.gw_pick, 1 + spec.slave_processes)
        self.subscribe(self.keys.slaves_x, self._on_report, recs=(self.rec,))

    def _on_report(self, msg: Message, _key: str) -> None:
        """A slave's report (SLAVE) or a slave group's batch (SLAVES, one per group and step:
        taken row by row, each slave's newest report kept, as K single reports would be)."""
        if msg.kind == Kind.SLAVES:
            self._on_batch(msg)
            return
        i = int(msg.slave)
        if msg.kind != Kind.SLAVE or not 0 <= i < self.sc.N or msg.x.shape != (self.sc.n,):
            return
        with self.lock:
            if msg.step < self.newest[i]:  # keep the newest report
                return
            self.newest[i] = msg.step
            if msg.flags & FLAG_FIRED:
                self.fired = True
            self.gw.update(i, msg.x, self.now())
            self._events_to_rec()

    def _on_batch(self, msg: Message) -> None:
        rows = batch_rows(msg, self.sc.n)
        i0 = int(msg.slave)
        if rows is None or not (0 <= i0 and i0 + int(msg.count) <= self.sc.N):
            self.malformed_batches += 1
            return
        xs, fired = rows
        sl = slice(i0, i0 + xs.shape[0])
        with self.lock:
            newer = msg.step >= self.newest[sl]
            if not newer.any():
                return
            self.newest[sl][newer] = msg.step
            if (fired & newer).any():
                self.fired = True
            self.gw.update_rows(i0, xs, self.now(), newer)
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

    # ------------------------------------------------------------------ console commands
    def command_handlers(self) -> dict[str, Any]:
        h = super().command_handlers()
        h["protocol"] = self._cmd_protocol
        return h

    def _cmd_protocol(self, c: dict[str, Any]) -> str | None:
        """Switch the slave-side protocol (tod | rr) at the next instant."""
        from smms.live.operator import IGNORED

        with self.lock:
            if self.gw.protocol == c["protocol"]:
                return IGNORED
            self.gw.set_protocol(c["protocol"])
            self.protocol_changes.append({"step": self.steps_done, "instant": self.gw.k,
                                          "protocol": c["protocol"]})
        return None

    def on_resume(self, duration: float) -> None:
        if self.spec.lockstep:  # no absence in lockstep
            return
        with self.lock:  # the pause is no absence
            self.gw.shift_clock(duration)

    def delivery(self, n: int) -> int:
        sent = self._instant(n)
        if n % self.sc.log_every == 0:  # x̂ after the step's instant (the network error)
            with self.lock:
                self.xhat_rows.append(np.concatenate([[float(n)], self.gw.xhat.reshape(-1)]))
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

    def realtime_step(self, n: int) -> None:
        self.delivery(n)

    def _run_realtime(self) -> None:
        """Real time with the slave groups' short GIL switch interval
        (:func:`smms.live.slave_group.short_switch`): the reports' callbacks and the
        checkpoint are Python in other threads of the gateway's process."""
        from smms.live.slave_group import short_switch

        with short_switch():
            super()._run_realtime()

    def journal_binary(self, rep: dict[str, Any]) -> None:
        """x̂ after each logged instant, in binary (:func:`smms.live.journal.replay_binary`,
        layout ``stepped``): N·n floats a log step were ≈ 13 ms of JSON a second at N = 100."""
        from smms.live.journal import append_binary

        m = len(self.xhat_rows)
        new = self.xhat_rows[self._xhat_done:m]
        path = self.binary_path("xhat_log")
        if new:
            append_binary(path, np.stack(new))
        self._xhat_done = m
        rep["binary_journal"] = [{"field": "xhat_log", "file": path.name, "layout": "stepped",
                                  "width": self.sc.N * self.sc.n}]

    def report(self, checkpoint: bool = False) -> dict[str, Any]:
        rep = super().report(checkpoint)
        rep.update({"instants": self.instants, "picks": self.gw.picks.tolist(),
                    "malformed_batches": self.malformed_batches,
                    "xhat_log": [] if checkpoint else [(int(r[0]), r[1:].tolist())
                                                        for r in self.xhat_rows],
                    "skipped": self.gw.skipped, "events": self.gw.events,
                    "Q": self.Q.tolist(), "certificate": self.certificate,
                    "protocol": {"initial": self.sc.protocol, "final": self.gw.protocol,
                                 "changes": self.protocol_changes}})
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
                             spec.slave_processes, self._resigner(k.master_x, k.master_x_net)),
                       Route(k.gw_pick, k.gw_pick_net, self.links["backward"], 1,
                             self._resigner(k.gw_pick, k.gw_pick_net))]
        self.rec = self.recorder("netem")
        self.fwd = None
        self.forwarders: dict[str, Any] = {}  # real time: direction → Forwarder
        self.network_changes: list[dict[str, Any]] = []
        self.lag: dict[str, dict[str, Any]] = {}  # release lag per direction (real time)

    def _resigner(self, src: str, dst: str):
        """The route's ``resign`` hook (:func:`smms.live.netem.resigner`) with the node's
        receiver and sender; a refused packet is counted on ``src`` by reason (and
        recorded as a drop)."""
        from smms.live.netem import resigner

        def on_reject(reason: str, data: bytes) -> None:
            self.channels.rejected(src, reason)
            if self.rec is not None:
                self.rec.drop(self.now(), src, reason, len(data))
        return resigner(self.receiver, self.sender, src, dst, on_reject)

    # ------------------------------------------------------------------ console commands
    def command_handlers(self) -> dict[str, Any]:
        h = super().command_handlers()  # record; pause in real time (the run's end moves)
        h["network"] = self._cmd_network
        return h

    def _cmd_network(self, c: dict[str, Any]) -> str | None:
        """New delay bound (:func:`smms.live.netem.rescale_delay`) and/or loss rate of the
        channel(s); every new model is built first, so a refused value changes nothing."""
        from smms.live.netem import rescale_delay

        dirs = ("forward", "backward") if c["channel"] == "both" else (c["channel"],)
        new = {}
        for d in dirs:
            lk = self.links[d]
            delay = rescale_delay(lk.delay, c["delay_bound"]) if "delay_bound" in c else None
            faults = dataclasses.replace(lk.faults, loss=c["loss"]) if "loss" in c else None
            new[d] = (delay, faults)
        for d, (delay, faults) in new.items():
            fw = self.forwarders.get(d)
            if fw is not None:  # real time: under the forwarder's lock
                fw.reconfigure(delay, faults)
            else:  # lockstep: LockstepForwarder's step hook holds its lock
                if delay is not None:
                    self.links[d].delay = delay
                if faults is not None:
                    self.links[d].faults = faults
        self.network_changes.append({"t": self.now(), **{k: v for k, v in c.items()
                                                          if k not in ("cmd", "seq", "t")}})
        return None

    def _note_lag(self, route, t: float, data: bytes) -> None:
        """Release lag: the release time minus the delay model's delivery time of the
        packet's send time (its header's ``t_send``: the hop to the netem, ≈ 1 ms, is
        counted in it). A starved netem shows here first (issue 18: 0.46 → 4.5 s)."""
        from smms.live.messages import peek

        h = peek(data)
        if h is None:
            return
        lag = t - route.link.delivery_time(float(h.t_send))
        d = "forward" if route is self.routes[0] else "backward"
        st = self.lag.setdefault(d, {"count": 0, "over": 0, "max": 0.0, "sum": 0.0})
        st["count"] += 1
        st["sum"] += lag
        st["max"] = max(st["max"], lag)
        if lag > LAG_BOUND + self.links[d].faults.reorder_delay:
            st["over"] += 1

    def _link_state(self) -> dict[str, Any]:
        return {d: {"delay": {"kind": lk.delay.kind, "bound": lk.delay.bound,
                              "rate": lk.delay.rate},
                    "faults": dataclasses.asdict(lk.faults)} for d, lk in self.links.items()}

    def _on_packet(self, route, t: float, data: bytes, copies: int) -> None:
        if copies == 0 and self.rec is not None:
            self.rec.drop(t, route.src, "loss", len(data))
        self.channels.arrived(route.src)

    def _on_forward(self, route, t: float, data: bytes) -> None:
        self.channels.sent(route.dst)
        if not self.spec.lockstep:
            self._note_lag(route, t, data)
        if self.rec is not None:
            from smms.live.messages import peek

            h = peek(data)
            self.rec.event(t, "release", info=f"{route.dst} seq={h.seq if h else -1} "
                           f"t_send={h.t_send if h else float('nan'):.6f}")

    def _run_lockstep(self) -> None:
        from smms.live.netem import LockstepForwarder

        self.fwd = LockstepForwarder(self.tr, self.keys, self.key, self.id, self.routes,
                                     self.dt, first_delivery=1, on_packet=self._on_packet,
                                     on_forward=self._on_forward,
                                     on_step=lambda _k: self.apply_commands(),
                                     fingerprint=self.fingerprint)
        self.lockstep_node = self.fwd.node
        self.fwd.start()
        self.watch_lockstep(self.fwd.node)
        if self.stop_event.is_set():
            self.status = "interrupted"
        self.steps_done = max(0, (self.fwd.node.done_step - 1) // 2)

    def _run_realtime(self) -> None:
        from smms.live.coordinator import await_start
        from smms.live.netem import Forwarder

        self.sync_clock()
        if self.t0 is None:
            t0 = await_start(self.tr, self.keys, self.key, self.id, timeout=self.spec.timeout,
                             stop=self.stop_event, fingerprint=self.fingerprint)
            if t0 is None:
                self.status = "interrupted" if self.stop_event.is_set() else "error"
                return
            self.t0 = t0
        for d, r in zip(("forward", "backward"), self.routes, strict=True):
            self.forwarders[d] = Forwarder(
                self.tr, r.src, r.dst, r.link, clock=self.wall, t0=self.t0,
                on_forward=lambda t, data, r=r: self._on_forward(r, t, data), resign=r.resign)
        from smms.live.clock import fifo_process, revert

        # the robots' scheduling for the forwarders and Zenoh's threads (--rt-priority)
        self.sched, undo = fifo_process(self.spec.rt_priority)
        end = self.t0 + (self.n_steps + 1) * self.dt + LINGER
        try:  # the console's commands every 20 ms; a pause moves the end of the run
            while not self.stop_event.wait(0.02):
                self.apply_commands()
                if not self.paused and self.wall() >= end + self.paused_total():
                    break
        finally:
            revert(undo)
        for f in self.forwarders.values():
            f.close()
        if self.stop_event.is_set():
            self.status = "interrupted"
        self.steps_done = self.n_steps

    def report(self, checkpoint: bool = False) -> dict[str, Any]:
        rep = super().report(checkpoint)
        rep["links"] = {d: lk.stats.as_dict() for d, lk in self.links.items()}
        rep["sched"] = getattr(self, "sched", None)
        rep["release_lag"] = {d: {"count": v["count"], "over": v["over"], "max": v["max"],
                                  "mean": v["sum"] / v["count"] if v["count"] else None,
                                  "bound": LAG_BOUND} for d, v in self.lag.items()}
        rep["faults"] = self.faults.__dict__
        rep["links_final"] = self._link_state()
        rep["network_changes"] = self.network_changes
        return rep


r"""The console's feed from a running ``smms live``: subscribes to the run's value keys
(docs/live.md) and keeps the latest state for the page.

=========================  ============================  =======================================
key                        message                       the console keeps
=========================  ============================  =======================================
``smms/<run>/m/x``         MASTER x̄_m (sent)             master figure, forward sends, t
``smms/<run>/net/m/x``     the same after the link       forward deliveries, one-way latency
``smms/<run>/s/*/x``       SLAVE x_si                    slave figures, reports per slave
``smms/<run>/gw/pick``     PICK x_{si*} (gateway)        backward sends, TOD/RR picks
``smms/<run>/net/gw/pick`` the same after the link       ghosts x̂_si (what the master holds),
                                                         backward deliveries and latency
=========================  ============================  =======================================

Only the virtual systems' states x travel on the wire, so the live figures are x_m and x_si
(not the plants' q), the live sync error is |x_m − (x_si − γ_i)|, and a ghost is the latest
pick of slave i released to the master. The one-way latency of a link is the console's
arrival time on the ``net/`` key minus its arrival time on the source key for the same
(sender, seq), both on this process's clock. Drops by kind are the console's own receivers'
rejections per key plus ``lost`` = sent − delivered on each link.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from smms.console import geometry
from smms.console.feeds import MAX_SLAVES_SHOWN, Feed, scenario_meta
from smms.result import json_safe

RATE_WINDOW = 1.0  # s, sliding window of the live rates


def periodic_count(sc: Any, t: float) -> int:
    """Packets a periodic scheme would have sent per channel by run time t: one at t = 0 and
    one every h (the saving of Algorithm 2 is measured against it)."""
    h = sc.h_steps * sc.dt
    return int(math.floor(t / h + 1e-9)) + 1 if t >= 0 else 0


class LiveFeed(Feed):
    """Latest state of a live run over Zenoh (module table).

    Parameters
    ----------
    sc : Scenario
        The run's scenario (same as the nodes').
    run : str
        The run name.
    key : SessionKey
        The run's session key.
    transport : smms.live.transport.Transport
        An open session linked to the nodes (the caller owns it).
    max_slaves : int
        Slave figures kept at most.
    clock : callable
        Arrival clock (default :func:`time.monotonic`).
    recording : bool, optional
        Whether the nodes record MCAP (``meta()["recording"]``: the page's record button
        starts as "stop recording" when true); None when unknown.
    """

    mode = "live"

    def __init__(self, sc: Any, run: str, key: Any, transport: Any, *,
                 max_slaves: int = MAX_SLAVES_SHOWN, clock=time.monotonic,
                 recording: bool | None = None) -> None:
        from smms.live.messages import Receiver
        from smms.live.transport import Keys

        self.sc = sc
        self.run = run
        self.recording = recording  # whether the nodes record (the page's record button)
        self.keys = Keys(run)
        self.clock = clock
        self.slaves = list(range(1, min(sc.N, int(max_slaves)) + 1))
        self.agents = [0] + self.slaves
        self._lock = threading.Lock()
        n = sc.n
        self.x_m = np.array(sc.q0[0], dtype=float)
        self.x_s = {i: np.array(sc.q0[i], dtype=float) for i in self.slaves}
        zero = str(sc.data["network"]["hold_init"]) == "zero"
        self.ghost = {i: (np.zeros(n) if zero else np.array(sc.q0[i], dtype=float))
                      for i in self.slaves}
        self.ghost_step = {i: -1 for i in self.slaves}
        self.t = 0.0
        self.counts = {"forward_sent": 0, "forward_delivered": 0, "backward_sent": 0,
                       "backward_delivered": 0, "reports": 0}
        self.picks = [0] * sc.N
        self._times: dict[str, deque] = {k: deque() for k in ("forward", "backward", "reports")}
        self._first: dict[tuple[str, int, int], float] = {}
        self._lat: dict[str, deque] = {"forward": deque(maxlen=500),
                                       "backward": deque(maxlen=500)}
        self._recent_picks: deque = deque(maxlen=200)
        self.receivers: dict[str, Any] = {}
        k = self.keys
        for name, key_expr, handler in (
                ("m/x", k.master_x, self._on_master),
                ("net/m/x", k.master_x_net, self._on_master_net),
                ("s/*/x", k.slaves_x, self._on_slave),
                ("gw/pick", k.gw_pick, self._on_pick),
                ("net/gw/pick", k.gw_pick_net, self._on_pick_net)):
            rx = Receiver(key, max_age=None)
            self.receivers[name] = rx
            transport.subscriber(key_expr, rx, callback=handler)
        from smms.live.status import StatusReceiver, status_key

        self.status = StatusReceiver(key)  # the nodes' loop status (deadline misses)
        transport.subscribe_raw(status_key(run), self.status.accept)

    # ------------------------------------------------------------------ handlers
    def _mark(self, what: str, now: float) -> None:
        d = self._times[what]
        d.append(now)
        while d and d[0] < now - RATE_WINDOW:
            d.popleft()

    def _latency(self, link: str, msg: Any, now: float, first: bool) -> None:
        # the netem re-signs what it forwards (its own sender id and seq): match the copy by
        # what it carries, which a forward keeps
        k = (link, int(msg.step), int(msg.slave), int(msg.instant), float(msg.t_send))
        if first:
            self._first[k] = now
            if len(self._first) > 10000:
                self._first.pop(next(iter(self._first)))
        else:
            t0 = self._first.pop(k, None)
            if t0 is not None:
                self._lat[link].append(now - t0)

    def _on_master(self, msg: Any, _key: str) -> None:
        now = self.clock()
        with self._lock:
            if msg.x.size == self.sc.n:
                self.x_m = msg.x.copy()
            self.t = max(self.t, float(msg.t_send))
            self.counts["forward_sent"] += 1
            self._mark("forward", now)
            self._latency("forward", msg, now, True)

    def _on_master_net(self, msg: Any, _key: str) -> None:
        now = self.clock()
        with self._lock:
            self.counts["forward_delivered"] += 1
            self._latency("forward", msg, now, False)

    def _on_slave(self, msg: Any, _key: str) -> None:
        from smms.live.messages import Kind, batch_rows

        now = self.clock()
        with self._lock:
            i = int(msg.slave) + 1  # SLAVE carries the 0-based slave index
            if msg.kind == Kind.SLAVES:  # a slave group's batch: its rows, slave i on
                rows = batch_rows(msg, self.sc.n)
                for a, x in enumerate(rows[0] if rows is not None else ()):
                    if i + a in self.x_s:
                        self.x_s[i + a] = x.copy()
            elif i in self.x_s and msg.x.size == self.sc.n:
                self.x_s[i] = msg.x.copy()
            self.t = max(self.t, float(msg.t_send))
            self.counts["reports"] += 1
            self._mark("reports", now)

    def _on_pick(self, msg: Any, _key: str) -> None:
        now = self.clock()
        with self._lock:
            i = int(msg.slave) + 1  # PICK carries the 0-based i*
            if 1 <= i <= self.sc.N:
                self.picks[i - 1] += 1
                self._recent_picks.append((float(msg.t_send), i))
            self.counts["backward_sent"] += 1
            self._mark("backward", now)
            self._latency("backward", msg, now, True)

    def _on_pick_net(self, msg: Any, _key: str) -> None:
        now = self.clock()
        with self._lock:
            i = int(msg.slave) + 1
            if i in self.ghost and msg.x.size == self.sc.n and msg.step >= self.ghost_step[i]:
                self.ghost[i] = msg.x.copy()  # keep the newest by step (reordering)
                self.ghost_step[i] = int(msg.step)
            self.counts["backward_delivered"] += 1
            self._latency("backward", msg, now, False)

    # ------------------------------------------------------------------ Feed
    def meta(self) -> dict[str, Any]:
        m = scenario_meta(self.sc, self.agents, "live")
        m.update(run=self.run, recording=self.recording, notes=[
            "live figures are the virtual systems x (only x travels on the wire)",
            "sync error |x_m − (x_si − γ_i)|; ghost: the latest pick released to the master"])
        return json_safe(m)

    def snapshot(self) -> dict[str, Any]:
        sc = self.sc
        now = self.clock()
        with self._lock:
            xm = self.x_m.copy()
            xs = np.array([self.x_s[i] for i in self.slaves]).reshape(-1, sc.n)
            gh = np.array([self.ghost[i] for i in self.slaves]).reshape(-1, sc.n)
            counts = dict(self.counts)
            picks = list(self.picks)
            recent = list(self._recent_picks)[-50:]
            rates = {}
            for k, d in self._times.items():
                while d and d[0] < now - RATE_WINDOW:
                    d.popleft()
                rates[k] = len(d) / RATE_WINDOW
            lat = {k: (float(np.median(v)) if v else None) for k, v in self._lat.items()}
            t = self.t
        ag = np.array(self.agents)
        off = np.asarray(sc.offsets)[ag]
        x = np.vstack([xm[None], xs])
        ghost = np.vstack([xm[None], gh])
        pose = {"x": geometry.points(sc, ag, x[None])[0],
                "ghost": geometry.points(sc, ag, ghost[None])[0],
                "aligned": geometry.points(sc, ag, (x - off)[None])[0],
                "ghost_aligned": geometry.points(sc, ag, (ghost - off)[None])[0]}
        pose["q"] = pose["x"]
        sync = np.linalg.norm(xm[None] - (xs - off[1:]), axis=1) if len(self.slaves) else []
        drops = {name: {r: c for r, c in rx.rejected.items() if c}
                 for name, rx in self.receivers.items()}
        drops["lost_forward"] = counts["forward_sent"] - counts["forward_delivered"]
        drops["lost_backward"] = counts["backward_sent"] - counts["backward_delivered"]
        if any(self.status.rejected.values()):
            drops["status"] = dict(self.status.rejected)
        loops = {name: {f: st[f] for f in ("steps", "misses", "skipped", "paused")}
                 for name, st in sorted(self.status.snapshot().items())}
        return json_safe({"t": t, "pose": {k: np.round(v, 6) for k, v in pose.items()},
                          "sync": sync, "counts": counts, "picks": picks,
                          "recent_picks": recent, "rates": rates, "latency": lat,
                          "drops": drops, "loops": loops,
                          "periodic": periodic_count(sc, t)})

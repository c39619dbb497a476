r"""The Zenoh side of the ROS 2 bridge: the robot nodes' joint states to the bridge, and the
operator force f_m from the bridge to the master, with the master's safety rules.

Two keys, both in the console's signed-JSON packet format (``body ‖ HMAC-SHA256(body)`` under
the run's session key, :func:`smms.live.messages.encode_signed_json`; ``v = 1``, ``seq``
strictly increasing per sender, ``t`` the sender's wall clock in epoch seconds):

==============================  ==================  =========================================
key                             publisher → sub.    body (besides v, seq, t)
==============================  ==================  =========================================
``smms/<run>/ros/state/<node>`` robot node → bridge ``node``; ``step`` n; ``time`` = n·dt (run
                                                    time); ``t0`` the real-time epoch (null in
                                                    lockstep); ``agents``: ``{k: {q, dq, x, tau}}``
                                                    of the node's agents at log step n
``smms/<run>/ros/operator``     bridge → master     ``f``: the operator force f_m (n floats,
                                                    N·m or N per joint); ``stamp`` (the ROS
                                                    message's header stamp, s)
==============================  ==================  =========================================

A robot node started with ``--ros2`` publishes one state packet per log step (``log_dt``),
its agents' values exactly as it logs them (JSON numbers round-trip float64 exactly). The
values are those of the paper's agents: q, q̇ the joints, x the virtual system (eq. (4)),
τ the held torque (eq. (8)).

**The master's safety rules** (:class:`OperatorInput`): a packet is refused when its MAC
fails (``forged``), it is not a valid body (``malformed``: ``f`` not n finite numbers), its
``seq`` is not above the last accepted (``replayed``) or its ``t`` is older than ``max_age``
(``stale``, real time only). An accepted force is **clipped** component-wise to
[−f_max, f_max] (``--ros2-max-force``, default :data:`DEFAULT_MAX_FORCE`). A **watchdog**
zeroes the force when no accepted packet arrived for ``--ros2-watchdog`` seconds (default
:data:`DEFAULT_WATCHDOG`) on the master's monotonic clock: a dead bridge or a dead haptic
device leaves the master with f_m = 0, never with the last force. Both are counted in the
master's report (``operator_force``). The force is applied at the step boundary as the
master's operator input f_m of eq. (1) (:meth:`smms.sim.agents.AgentKernels.set_operator_force`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from smms.live.messages import decode_signed_json, encode_signed_json

VERSION = 1
MAX_PACKET = 1 << 20
DEFAULT_MAX_FORCE = 10.0  #: N·m (N) per joint: the clip of an operator force
DEFAULT_WATCHDOG = 0.1  #: s without an operator packet before the force is zeroed


def state_key(run: str, node: str | None = None) -> str:
    """``smms/<run>/ros/state/<node>`` (``None``: the wildcard of every node)."""
    return f"smms/{run}/ros/state/{node if node is not None else '*'}"


def operator_key(run: str) -> str:
    """``smms/<run>/ros/operator``."""
    return f"smms/{run}/ros/operator"


class _SeqSender:
    def __init__(self, transport: Any, key_expr: str, key: Any) -> None:
        self._pub = transport.raw_publisher(key_expr)
        self.key = key
        self.seq = time.time_ns() // 1000  # above a previous incarnation's numbers
        self.sent = 0
        self._lock = threading.Lock()

    def put(self, body: dict[str, Any]) -> None:
        with self._lock:
            self.seq += 1
            body = {"v": VERSION, "seq": self.seq, "t": time.time(), **body}
            self._pub.put(encode_signed_json(body, self.key))
            self.sent += 1


class StatePublisher(_SeqSender):
    """A robot node's joint states for the bridge (one packet per log step)."""

    def __init__(self, transport: Any, run: str, node: str, key: Any, dt: float) -> None:
        super().__init__(transport, state_key(run, node), key)
        self.node, self.dt = node, float(dt)

    def publish(self, step: int, agents: dict[int, dict[str, np.ndarray]],
                t0: float | None = None) -> None:
        """The states ``{k: {"q", "dq", "x", "tau"}}`` of log step ``step``; ``t0`` the
        run's real-time epoch (``None`` in lockstep)."""
        self.put({"node": self.node, "step": int(step), "time": int(step) * self.dt,
                  "t0": None if t0 is None else float(t0),
                  "agents": {str(k): {f: np.asarray(d[f], dtype=float).tolist()
                                      for f in ("q", "dq", "x", "tau")}
                             for k, d in agents.items()}})


class OperatorPublisher(_SeqSender):
    """The bridge's side of ``ros/operator``."""

    def __init__(self, transport: Any, run: str, key: Any) -> None:
        super().__init__(transport, operator_key(run), key)

    def publish(self, f, stamp: float) -> None:
        self.put({"f": [float(v) for v in f], "stamp": float(stamp)})


def check_state(obj: dict[str, Any], n: int, agents: int) -> dict[str, Any] | None:
    """A state body with every field of the right shape and finite, else ``None``."""
    try:
        if obj.get("v") != VERSION or not isinstance(obj["seq"], int):
            return None
        step = obj["step"]
        if isinstance(step, bool) or not isinstance(step, int) or step < 0:
            return None
        out = {}
        for ks, d in obj["agents"].items():
            k = int(ks)
            if not 0 <= k < agents:
                return None
            vals = {f: np.asarray(d[f], dtype=float) for f in ("q", "dq", "x", "tau")}
            if any(v.shape != (n,) or not np.all(np.isfinite(v)) for v in vals.values()):
                return None
            out[k] = vals
        return {"node": str(obj["node"]), "step": step, "time": float(obj["time"]),
                "t": float(obj["t"]), "seq": obj["seq"], "agents": out}
    except (KeyError, TypeError, ValueError, AttributeError):
        return None


class OperatorInput:
    """The master's operator-force input from ``ros/operator`` (module notes: authentication,
    validation, replay and staleness, clip to ±``max_force``, watchdog).

    Parameters
    ----------
    key : SessionKey
    n : int
        Joints of the master.
    max_force : float
        Clip bound f_max > 0 per component.
    watchdog : float
        Seconds (monotonic) without an accepted packet before the force is zeroed.
    max_age : float, optional
        Refuse packets whose ``t`` is older than this (real time; ``None`` in lockstep).
    clock : callable
        Monotonic clock of the watchdog (default :func:`time.monotonic`).
    """

    def __init__(self, key: Any, n: int, *, max_force: float = DEFAULT_MAX_FORCE,
                 watchdog: float = DEFAULT_WATCHDOG, max_age: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        for name, v in (("--ros2-max-force", max_force), ("--ros2-watchdog", watchdog)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} {v!r}: must be a finite number > 0")
        self.key, self.n = key, int(n)
        self.max_force, self.watchdog, self.max_age = float(max_force), float(watchdog), max_age
        self.clock = clock
        self._lock = threading.Lock()
        self._last_seq: int | None = None
        self._pending: np.ndarray | None = None
        self._arrival = -math.inf
        self.active = False  # a force is applied (not yet zeroed by the watchdog)
        self.counts = {"received": 0, "applied": 0, "clipped": 0, "watchdog": 0}
        self.rejected = {r: 0 for r in ("truncated", "forged", "malformed", "replayed",
                                         "stale")}
        self.last_force: list[float] = [0.0] * self.n

    def on_packet(self, data: bytes) -> None:
        """A packet on ``ros/operator`` (Zenoh's thread): check it and hold the force."""
        why = self._check(data)
        with self._lock:
            if isinstance(why, str):
                self.rejected[why] += 1
                return
            self.counts["received"] += 1
            self._pending = why
            self._arrival = self.clock()

    def _check(self, data: bytes) -> np.ndarray | str:
        obj = decode_signed_json(data, self.key, MAX_PACKET)
        if isinstance(obj, str):
            return obj
        try:
            seq, t = obj["seq"], float(obj["t"])
            f = np.asarray(obj["f"], dtype=float)
            if obj.get("v") != VERSION or not isinstance(seq, int) or f.shape != (self.n,) \
                    or not np.all(np.isfinite(f)):
                return "malformed"
        except (KeyError, TypeError, ValueError):
            return "malformed"
        with self._lock:
            if self._last_seq is not None and seq <= self._last_seq:
                return "replayed"
            if self.max_age is not None and t < time.time() - self.max_age:
                return "stale"
            self._last_seq = seq
        return f

    def poll(self) -> np.ndarray | None:
        """At a step boundary: the force to apply now if it changed (clipped; zeros when
        the watchdog fired), else ``None`` (keep what is applied)."""
        with self._lock:
            f, self._pending = self._pending, None
            stale = self.clock() - self._arrival > self.watchdog
        if f is not None and not stale:
            g = np.clip(f, -self.max_force, self.max_force)
            if np.any(g != f):
                self.counts["clipped"] += 1
            self.counts["applied"] += 1
            self.active = True
            self.last_force = g.tolist()
            return g
        if self.active and stale:
            self.active = False
            self.counts["watchdog"] += 1
            self.last_force = [0.0] * self.n
            return np.zeros(self.n)
        return None

    def report(self) -> dict[str, Any]:
        with self._lock:
            return {**self.counts, "rejected": dict(self.rejected),
                    "max_force": self.max_force, "watchdog_s": self.watchdog,
                    "active": self.active, "last": list(self.last_force)}

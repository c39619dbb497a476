r"""The wide-area link, emulated at application level (these machines have no ``tc netem``).

==============  ===================  ======================================================
paper           code                 meaning
==============  ===================  ======================================================
T(t)            ``delay``            the channel's :class:`smms.laws.network.DelayModel`
s               ``t_send``           a packet's send time
t − T(t) ≥ s    :meth:`Link.due`     a packet sent at s is delivered at the first t with
                                     t − T(t) ≥ s (the delayed hold of DESIGN §1)
==============  ===================  ======================================================

Delivery follows the simulator's receiver-side semantics: at time t the receiver holds the
latest value sent at or before t − T(t). Since Ṫ ≤ p < 1, t − T(t) is strictly increasing, so
each packet has one delivery time t*, the fixed point of t = s + T(t) (a contraction with rate
p; :meth:`Link.delivery_time`). For a constant delay t* = s + T.

Faults (``[network.faults]``; every rate a probability in [0, 1], drawn per packet from one
seeded generator, four uniforms per packet in a fixed order so a run is reproducible):

* ``loss`` — the packet is dropped;
* ``duplicate`` — a second identical copy is delivered right after the first;
* ``reorder`` — the packet is held ``reorder_delay`` seconds longer (its effective send time is
  s + reorder_delay), so packets sent after it can overtake it;
* ``corrupt`` — one uniformly chosen bit of the packet is flipped (the receiver's MAC check
  rejects it as ``forged``).

The netem is a hop of the signed route (:mod:`smms.live.messages`): a :class:`Route` (and a
:class:`Forwarder`) with a ``resign`` hook verifies each packet for its source key and forwards
it re-signed as the netem for the destination key, so nothing reaches ``net/…`` that did not
pass the emulated link; faults apply to the re-signed bytes.

:class:`Link` is pure logic (no threads, no clock) and is what the tests drive;
:class:`Forwarder` wraps it in a thread that forwards raw bytes between two Zenoh keys.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

import numpy as np

from smms.laws.network import DelayModel


@dataclass(frozen=True)
class Faults:
    """Fault rates of one link direction (``[network.faults]``).

    Attributes
    ----------
    loss, duplicate, reorder, corrupt : float
        Per-packet probabilities in [0, 1].
    reorder_delay : float
        Extra hold of a reordered packet, seconds (> 0).
    """

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    reorder_delay: float = 0.005

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"network.faults.{name} = {v!r}: must be a probability in [0, 1]")
        if not (math.isfinite(self.reorder_delay) and self.reorder_delay > 0):
            raise ValueError(f"network.faults.reorder_delay = {self.reorder_delay!r}: "
                             "must be > 0 s")

    @classmethod
    def from_mapping(cls, data: Mapping[str, float] | None) -> Faults:
        """From a ``[network.faults]`` table; unknown keys are errors naming the key."""
        data = dict(data or {})
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"network.faults.{unknown[0]}: unknown key "
                             f"(allowed: {', '.join(sorted(allowed))})")
        return cls(**{k: float(v) for k, v in data.items()})


@dataclass
class LinkStats:
    """Counters of one link."""

    sent: int = 0  # packets offered to the link
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    delivered: int = 0  # copies released (duplicates count twice)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def rescale_delay(model: DelayModel, bound: float) -> DelayModel:
    """A new delay model of the same kind with delay bound d = ``bound`` (the console's
    ``network.delay_bound``; the model given is not changed).

    ``none`` and ``constant`` become ``constant`` with value = bound = d; ``sine`` keeps its
    period and phase (T = d/2 · (1 + sin …), rate π·d/period); ``random`` and ``trace``
    scale their knots and rate bound by d/d_old.

    Raises
    ------
    ValueError
        If the new rate bound is ≥ 1 (Assumption 3), or a ``random``/``trace`` delay with
        bound 0 cannot be rescaled (the message names ``network.delay_bound``).
    """
    d = float(bound)
    if not (math.isfinite(d) and d >= 0):
        raise ValueError(f"network.delay_bound = {bound!r}: must be a finite number ≥ 0 s")
    kind = model.kind
    if kind in ("none", "constant"):
        return DelayModel("constant", d, 0.0, value=d)
    if kind == "sine":
        rate = math.pi * d / model.period
        if rate >= 1.0:
            raise ValueError(f"network.delay_bound = {d:g}: the sine's rate bound π·d/period "
                             f"= {rate:.3g} must be < 1 (period {model.period:g} s)")
        return dataclasses.replace(model, bound=d, rate=rate)
    if model.bound <= 0:
        raise ValueError(f"network.delay_bound: the {kind} delay has bound 0, it cannot be "
                         "rescaled")
    r = d / model.bound
    if model.rate * r >= 1.0:
        raise ValueError(f"network.delay_bound = {d:g}: the {kind} delay's rate bound "
                         f"{model.rate:g}·{r:.3g} would be ≥ 1")
    return dataclasses.replace(model, bound=d, rate=model.rate * r,
                               knots_v=np.asarray(model.knots_v, dtype=float) * r)


class Link:
    """One direction of the emulated wide-area link (pure logic, deterministic for a seed).

    Parameters
    ----------
    delay : DelayModel
        T(t) of the channel (``smms.laws.network``; evaluated through its ``__call__``).
    faults : Faults, optional
    seed : int
        Seed of the fault generator.
    tol : float
        Slack of the delivery test t − T(t) ≥ s − tol, seconds. Lockstep runs use 1e-9·dt,
        the engine's tolerance in steps.
    """

    def __init__(self, delay: DelayModel | None = None, faults: Faults | None = None,
                 seed: int = 0, *, tol: float = 1e-12) -> None:
        self.delay = delay if delay is not None else DelayModel()
        self.faults = faults if faults is not None else Faults()
        self.rng = np.random.default_rng(seed)
        self.tol = float(tol)
        self.stats = LinkStats()
        self._heap: list[tuple[float, int, bytes, float]] = []
        self._count = 0

    def _T(self, t: float) -> float:  # noqa: N802
        return float(self.delay(t))

    def delivery_time(self, s: float) -> float:
        """The delivery time t* of a packet with (effective) send time ``s``: the fixed point
        of t = s + T(t), found by iterating that contraction (|Ṫ| ≤ p < 1)."""
        t = s + self._T(s)
        for _ in range(200):
            t_new = s + self._T(t)
            if abs(t_new - t) <= 1e-13 * max(1.0, abs(t)):
                return t_new
            t = t_new
        return t

    def send(self, t_send: float, data: bytes) -> int:
        """Offer a packet sent at ``t_send``; returns how many copies will be delivered
        (0 lost, 1, or 2 duplicated)."""
        f = self.faults
        u = self.rng.random(4)  # loss, duplicate, reorder, corrupt — always four draws
        self.stats.sent += 1
        if u[0] < f.loss:
            self.stats.lost += 1
            return 0
        s = float(t_send)
        if u[2] < f.reorder:
            s += f.reorder_delay
            self.stats.reordered += 1
        if u[3] < f.corrupt and len(data) > 0:
            bit = int(self.rng.integers(0, 8 * len(data)))
            b = bytearray(data)
            b[bit // 8] ^= 1 << (bit % 8)
            data = bytes(b)
            self.stats.corrupted += 1
        copies = 2 if u[1] < f.duplicate else 1
        if copies == 2:
            self.stats.duplicated += 1
        for _ in range(copies):
            heapq.heappush(self._heap, (s, self._count, data, float(t_send)))
            self._count += 1
        return copies

    def due(self, t: float) -> list[bytes]:
        """Release, in delivery order, every packet whose delivery condition
        t − T(t) ≥ s − tol holds at time ``t``."""
        cut = t - self._T(t) + self.tol
        out = []
        while self._heap and self._heap[0][0] <= cut:
            out.append(heapq.heappop(self._heap)[2])
        self.stats.delivered += len(out)
        return out

    def due_with_times(self, t: float) -> list[tuple[float, bytes]]:
        """Like :meth:`due`, with each packet's original send time."""
        cut = t - self._T(t) + self.tol
        out = []
        while self._heap and self._heap[0][0] <= cut:
            s, _, data, t_send = heapq.heappop(self._heap)
            out.append((t_send, data))
        self.stats.delivered += len(out)
        return out

    def next_delivery(self) -> float | None:
        """The earliest pending delivery time, or None if nothing is pending."""
        if not self._heap:
            return None
        return self.delivery_time(self._heap[0][0])

    @property
    def pending(self) -> int:
        """Copies waiting for delivery."""
        return len(self._heap)


class Forwarder:
    """A thread that forwards raw packets from one Zenoh key to another through a :class:`Link`.

    Times are run time: ``clock() − t0`` with ``clock`` :func:`time.monotonic` by default,
    so the delay model's t is seconds since the forwarder started (or since ``t0``).

    Parameters
    ----------
    transport : smms.live.transport.Transport
    src, dst : str
        Key expressions to read from and publish to.
    link : Link
    clock : callable, optional
    t0 : float, optional
        Run start on ``clock``'s scale (default: now).
    on_forward : callable, optional
        Called as ``on_forward(t, data)`` after each release (for recording).
    resign : callable, optional
        ``resign(data) -> bytes | str``: the packet verified and re-signed for ``dst``, or the
        reason it is dropped (:class:`Route`).
    """

    def __init__(self, transport, src: str, dst: str, link: Link, *,
                 clock: Callable[[], float] = time.monotonic, t0: float | None = None,
                 on_forward: Callable[[float, bytes], None] | None = None,
                 resign: Callable[[bytes], bytes | str] | None = None) -> None:
        self.transport = transport
        self.src, self.dst = src, dst
        self.link = link
        self.clock = clock
        self.t0 = clock() if t0 is None else t0
        self.on_forward = on_forward
        self.resign = resign
        self._cv = threading.Condition()
        self._stop = False
        self._pub = transport.raw_publisher(dst)
        self._sub = transport.subscribe_raw(src, self._on_packet)
        self._thread = threading.Thread(target=self._run, name=f"netem {src}", daemon=True)
        self._thread.start()

    def now(self) -> float:
        """Run time of the link, seconds."""
        return self.clock() - self.t0

    def _on_packet(self, data: bytes) -> None:
        if self.resign is not None:
            data = self.resign(data)
            if not isinstance(data, bytes):
                return
        with self._cv:
            self.link.send(self.now(), data)
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                if self._stop:
                    return
                out = self.link.due(self.now())
                nxt = self.link.next_delivery()
                if not out:
                    wait = 0.05 if nxt is None else min(max(nxt - self.now(), 0.0), 0.05)
                    self._cv.wait(wait)
                    continue
            for data in out:
                self._pub.put(data)
                if self.on_forward is not None:
                    self.on_forward(self.now(), data)

    def reconfigure(self, delay: DelayModel | None = None,
                    faults: Faults | None = None) -> None:
        """Give the link a new delay model and/or faults (between two of its operations;
        the pending packets are released under the new T(t))."""
        with self._cv:
            if delay is not None:
                self.link.delay = delay
            if faults is not None:
                self.link.faults = faults
            self._cv.notify()

    def close(self, timeout: float = 2.0) -> None:
        """Stop the thread (bounded wait) and undeclare the subscriber and publisher."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout)
        self._sub.undeclare()
        self._pub.undeclare()


def resigner(receiver, sender, src: str, dst: str,
             on_reject: Callable[[str, bytes], None] | None = None
             ) -> Callable[[bytes], bytes | str]:
    """The ``resign`` hook of a netem route: a packet on ``src`` verified by ``receiver``
    (:class:`smms.live.messages.Receiver`: MAC, route, staleness, replay) as what ``src``
    carries, then re-signed by ``sender`` (the netem's :class:`~smms.live.messages.Sender`)
    for ``dst``; a refused one is passed to ``on_reject(reason, data)`` and its reason
    returned."""
    from smms.live.messages import Message
    from smms.live.transport import expect_for

    expect = expect_for(src)

    def resign(data: bytes) -> bytes | str:
        res = receiver.accept(data, expect)
        if isinstance(res, Message):
            return sender.forward(res, dst)
        if on_reject is not None:
            on_reject(res.value, data)
        return res.value
    return resign


@dataclass(frozen=True)
class Route:
    """One link direction of a :class:`LockstepForwarder`: packets on ``src`` go through
    ``link`` to ``dst``, which ``fanout`` nodes subscribe to (the lockstep delivery count).
    ``resign(data)`` returns the packet verified and re-signed for ``dst``, or the reason
    (a :class:`smms.live.messages.Reject` value) it is dropped; None forwards bytes as they
    are."""

    src: str
    dst: str
    link: Link
    fanout: int = 1
    resign: Callable[[bytes], bytes | str] | None = None


class LockstepForwarder:
    """The netem as a lockstep node: releases packets on the virtual timeline.

    Convention (documented in docs/live.md): base step n of length ``dt`` maps to two lockstep
    steps — ``first_delivery + 2n``, the delivery phase, in which this node releases every
    packet due at t_n = n·dt, and ``first_delivery + 2n + 1``, the compute phase, in which the
    robot nodes step from t_n to t_{n+1} and send with ``t_send`` = t_{n+1} (an instant is the
    step-end time). Lockstep steps before ``first_delivery`` release nothing. A packet is
    placed on the timeline at its header's ``t_send`` (:func:`smms.live.messages.peek`; a
    packet without a readable header is placed at the current time, and still forwarded, so
    the receiver rejects it). A packet that arrives *during* a delivery phase, after this
    node's release, and is already due (the gateway's pick of instant n on a link whose delay
    T(t_n) is 0) is forwarded at once and its deliveries are reported with the arrival
    (:meth:`smms.live.coordinator.LockstepNode.note_received`), so zero delays keep the engine's
    step. Links should use ``tol = 1e-9·dt`` to reproduce the engine's step cutoff.

    Parameters
    ----------
    transport, keys, key
        As for :class:`smms.live.coordinator.LockstepNode`.
    node_id : int
        Its sender id on the control keys (e.g. ``SENDER_NETEM``).
    routes : sequence of Route
    dt : float
        Base step in seconds.
    first_delivery : int
        Lockstep step of base step 0's delivery phase.
    on_packet, on_forward : callable, optional
        ``on_packet(route, t, data, copies)`` after a packet entered a link (``copies`` = 0
        when it was lost) and ``on_forward(route, t, data)`` after each release, for
        recording.
    on_step : callable, optional
        ``on_step(k)`` at the start of every lockstep step, before any release, with the
        links locked (a step boundary: the console's ``network`` command changes the links
        here).
    """

    def __init__(self, transport, keys, key, node_id: int, routes, dt: float, *,
                 first_delivery: int = 0,
                 on_packet: Callable[[Route, float, bytes, int], None] | None = None,
                 on_forward: Callable[[Route, float, bytes], None] | None = None,
                 on_step: Callable[[int], None] | None = None, fingerprint: int = 0) -> None:
        from smms.live.coordinator import LockstepNode

        if not dt > 0:
            raise ValueError(f"dt = {dt}: must be > 0")
        self.routes = list(routes)
        self.dt = float(dt)
        self.first_delivery = int(first_delivery)
        self.on_packet, self.on_forward, self.on_step = on_packet, on_forward, on_step
        self._lock = threading.Lock()
        self._now = 0.0
        self._in_delivery = False
        self._pubs = {id(r): transport.raw_publisher(r.dst) for r in self.routes}
        self.node = LockstepNode(transport, keys, key, node_id, self._on_step,
                                 fingerprint=fingerprint)
        for r in self.routes:
            transport.subscribe_raw(r.src, lambda data, r=r: self._on_packet(r, data))

    def _on_packet(self, route: Route, data: bytes) -> None:
        from smms.live.messages import Reject, peek

        if route.resign is not None:
            data = route.resign(data)
            if not isinstance(data, bytes):  # dropped: counted for the balance unless it
                if data != Reject.MISROUTED:  # cannot be one of the run's packets
                    self.node.note_received(1)
                return
        h = peek(data)
        with self._lock:
            t = h.t_send if h is not None and math.isfinite(h.t_send) else self._now
            copies = route.link.send(t, data)
            out = route.link.due(self._now) if self._in_delivery else []
            now = self._now
            pub = self._pubs[id(route)]
            for d in out:
                pub.put(d)
        if self.on_packet is not None:
            self.on_packet(route, now, data, copies)
        if self.on_forward is not None:
            for d in out:
                self.on_forward(route, now, d)
        self.node.note_received(1, sent=len(out) * route.fanout)

    def _on_step(self, k: int) -> int:
        if self.on_step is not None:
            with self._lock:
                self.on_step(k)
        j = k - self.first_delivery
        if j < 0 or j % 2:
            with self._lock:
                self._in_delivery = False
            return 0
        t = (j // 2) * self.dt
        sent = 0
        released = []
        with self._lock:
            self._now = t
            for r in self.routes:
                out = r.link.due(t)
                pub = self._pubs[id(r)]
                for data in out:
                    pub.put(data)
                released.append((r, out))
                sent += len(out) * r.fanout
            self._in_delivery = True
        if self.on_forward is not None:
            for r, out in released:
                for d in out:
                    self.on_forward(r, t, d)
        return sent

    def start(self) -> LockstepForwarder:
        """Start the lockstep node thread."""
        self.node.start()
        return self

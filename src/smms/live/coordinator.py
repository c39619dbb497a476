r"""The coordinator's protocols: the lockstep virtual clock and the real-time start.

Lockstep protocol (``smms/<run>/ctl/step`` down, ``smms/<run>/ctl/done`` up, Kind.CONTROL):

1. every node declares its data subscribers, then sends ``HELLO`` (repeated every
   ``hello_every`` s until it sees a ``STEP``);
2. when all nodes said hello (and ``settle`` s passed, so subscriptions have propagated) the
   coordinator publishes ``STEP k`` (re-published every ``resend`` s while it waits);
3. a node runs its step k once (a repeated ``STEP k`` only repeats its report), counts the
   deliveries it published (``sent``: a message to m subscribers counts m) and reports
   ``DONE k`` with its cumulative ``sent`` and ``received`` counts; a data message that
   arrives after its DONE triggers a ``RECEIVED`` report with the new cumulative count;
4. the coordinator advances to k + 1 when every node reported ``DONE k`` and the totals
   balance: Σ received = Σ sent. Nothing of step k + 1 is sent before ``STEP k + 1``, so the
   balance means every message of steps ≤ k has been delivered;
5. after the last step: ``STOP``.

A node that never answers makes :meth:`LockstepCoordinator.run` raise
:class:`LockstepTimeout` naming it, after ``timeout`` s without progress.

Real time: the coordinator announces the run's wall-clock epoch t0 (``START``,
:func:`announce_start`) and every node waits for it (:func:`await_start`) before its
:class:`smms.live.clock.RealtimeLoop` starts.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from smms.live.messages import (
    SENDER_COORDINATOR,
    Command,
    Kind,
    Message,
    Receiver,
    Sender,
    SessionKey,
    sender_name,
)


class LockstepTimeout(RuntimeError):
    """The lockstep coordinator made no progress for its timeout."""


class Refused(RuntimeError):
    """A node's HELLO carried another run fingerprint (scenario or smms version) than the
    coordinator's (:func:`smms.live.clocksync.run_fingerprint`); the message names it."""


def refusal(node: str, theirs: int, ours: int) -> str:
    """The one line of a refused node."""
    return (f"node {node} refused: its scenario/smms-version fingerprint {theirs:016x} "
            f"differs from the coordinator's {ours:016x} (every machine needs the same "
            f"scenario, --set overrides, duration and smms version)")


def _check_hello(msg: Message, fingerprint: int, names: dict[int, str] | None) -> None:
    """Raise :class:`Refused` if a HELLO's fingerprint (its ``sent``) differs (0: none)."""
    if fingerprint and int(msg.sent) and int(msg.sent) != int(fingerprint):
        name = (names or {}).get(int(msg.sender), f"id {int(msg.sender)}")
        raise Refused(refusal(name, int(msg.sent), int(fingerprint)))


# --------------------------------------------------------------------------- lockstep
@dataclass
class _NodeState:
    hello: bool = False
    done_step: int = -1
    sent: int = 0
    received: int = 0


@dataclass(frozen=True)
class LockstepStats:
    """Outcome of a lockstep run."""

    steps: int
    wall_time_s: float
    resends: int
    control_rejected: int


class LockstepCoordinator:
    """Advances the virtual clock of a set of nodes (see the module protocol).

    Parameters
    ----------
    transport : smms.live.transport.Transport
    keys : smms.live.transport.Keys
    key : SessionKey
    nodes : sequence of int
        Sender ids of the nodes that take part.
    timeout : float
        Seconds without progress before :class:`LockstepTimeout`.
    resend : float
        Re-publish the current STEP after this many seconds without progress.
    settle : float
        Seconds to wait after the last HELLO before step 0.
    gate : threading.Event, optional
        While clear, no further STEP is issued (a pause between two steps; the timeout of the
        next step's wait starts after the resume, so a pause is not a stall).
    check : callable, optional
        Called while waiting (at least every ``resend`` s); raises to end the wait at once
        (``LiveRun``: a node process that exited), instead of after ``timeout``.
    """

    def __init__(self, transport, keys, key: SessionKey, nodes: Sequence[int], *,
                 timeout: float = 10.0, resend: float = 0.5, settle: float = 0.2,
                 gate: threading.Event | None = None,
                 check: Callable[[], None] | None = None, fingerprint: int = 0,
                 names: dict[int, str] | None = None) -> None:
        if not nodes:
            raise ValueError("lockstep: no nodes")
        self.fingerprint, self.names = int(fingerprint), names
        self.refused: Refused | None = None
        self.gate = gate  # clear: no STEP is issued (the console's pause)
        self.check = check  # raises when the run cannot go on (a node process died)
        self.nodes = {int(i): _NodeState() for i in nodes}
        self.timeout, self.resend, self.settle = float(timeout), float(resend), float(settle)
        self._cv = threading.Condition()
        self.receiver = Receiver(key)
        self._pub = transport.publisher(keys.ctl("step"),
                                        Sender(key, SENDER_COORDINATOR, clock=time.monotonic))
        self._sub = transport.subscriber(keys.ctl("done"), self.receiver, callback=self._on_ctl)

    def _on_ctl(self, msg: Message, key: str) -> None:
        if msg.kind != Kind.CONTROL:
            return
        with self._cv:
            st = self.nodes.get(msg.sender)
            if st is None:
                return
            if msg.command == Command.HELLO:
                try:
                    _check_hello(msg, self.fingerprint, self.names)
                except Refused as exc:
                    self.refused = self.refused or exc
                    self._cv.notify_all()
                    return
                st.hello = True
            elif msg.command == Command.DONE:
                st.done_step = max(st.done_step, msg.step)
                st.sent = max(st.sent, msg.sent)
                st.received = max(st.received, msg.received)
            elif msg.command == Command.RECEIVED:
                st.received = max(st.received, msg.received)
                st.sent = max(st.sent, msg.sent)
            self._cv.notify_all()

    def _wait(self, cond: Callable[[], bool], what: Callable[[], str],
              on_resend: Callable[[], None] | None = None) -> int:
        """Wait for ``cond`` (under the lock); returns the number of resends."""
        resends = 0
        now = time.monotonic()
        deadline, next_resend = now + self.timeout, now + self.resend
        while not cond():
            if self.refused is not None:
                raise self.refused
            if self.check is not None:
                self.check()
            now = time.monotonic()
            if now >= deadline:
                raise LockstepTimeout(f"lockstep: no progress for {self.timeout} s: {what()}")
            if on_resend is not None and now >= next_resend:
                on_resend()
                resends += 1
                next_resend = now + self.resend
            self._cv.wait(max(min(deadline, next_resend) - now, 0.0))
        return resends

    def _balanced(self, k: int) -> bool:
        sts = self.nodes.values()
        return all(s.done_step >= k for s in sts) and \
            sum(s.received for s in sts) == sum(s.sent for s in sts)

    def _pending(self, k: int) -> str:
        late = [sender_name(i) for i in sorted(i for i, s in self.nodes.items()
                                              if s.done_step < k)]
        sent = sum(s.sent for s in self.nodes.values())
        recv = sum(s.received for s in self.nodes.values())
        return f"step {k}: waiting for nodes [{', '.join(late)}], deliveries {recv}/{sent}"

    def run(self, n_steps: int) -> LockstepStats:
        """Run steps 0..n_steps − 1, then send STOP; returns timing and counters."""
        t_start = time.monotonic()
        resends = 0
        with self._cv:
            self._wait(lambda: all(s.hello for s in self.nodes.values()),
                       lambda: "no HELLO from nodes " + ", ".join(
                           sender_name(i) for i in sorted(self.nodes)
                           if not self.nodes[i].hello))
        time.sleep(self.settle)
        for k in range(int(n_steps)):
            while self.gate is not None and not self.gate.wait(0.1):
                pass  # paused between two steps; each wait's timeout starts after the resume

            def publish(k=k):
                self._pub.send(Kind.CONTROL, command=int(Command.STEP), step=k)
            publish()
            with self._cv:
                resends += self._wait(lambda k=k: self._balanced(k),
                                      lambda k=k: self._pending(k), on_resend=publish)
        self._pub.send(Kind.CONTROL, command=int(Command.STOP), step=int(n_steps))
        return LockstepStats(int(n_steps), time.monotonic() - t_start, resends,
                             self.receiver.total_rejected)


class LockstepNode:
    """The node side of the lockstep protocol.

    ``on_step(k)`` runs on the node's own thread, once per step, and returns the number of
    deliveries it published (a message to m subscribers counts m). The node's data
    subscribers call :meth:`note_received` for each accepted data message.

    Parameters
    ----------
    transport, keys, key
        As for :class:`LockstepCoordinator`.
    node_id : int
        This node's sender id.
    on_step : callable
        ``on_step(k) -> int``.
    hello_every : float
        HELLO period until the first STEP.
    """

    def __init__(self, transport, keys, key: SessionKey, node_id: int,
                 on_step: Callable[[int], int], *, hello_every: float = 0.1,
                 fingerprint: int = 0) -> None:
        self.node_id = int(node_id)
        self.fingerprint = int(fingerprint)
        self.on_step = on_step
        self.hello_every = float(hello_every)
        self.receiver = Receiver(key)
        self.sent = 0
        self.received = 0
        self.done_step = -1
        self.stopped = threading.Event()
        self.error: BaseException | None = None
        self._cv = threading.Condition()
        self._requested = -1
        self._step_msgs = 0
        self._pub = transport.publisher(keys.ctl("done"),
                                        Sender(key, self.node_id, clock=time.monotonic))
        self._sub = transport.subscriber(keys.ctl("step"), self.receiver, callback=self._on_ctl)
        self._thread = threading.Thread(target=self._run, name=f"lockstep node {node_id}",
                                        daemon=True)

    def start(self) -> LockstepNode:
        """Start the node's thread (after its data subscribers are declared)."""
        self._thread.start()
        return self

    def note_received(self, count: int = 1, sent: int = 0) -> None:
        """Count data packets that reached this node (thread-safe); reports late arrivals.

        ``sent`` counts deliveries this node published in reaction, outside its step (the
        netem forwarding a packet that is due in the phase it arrived in); both counters go
        up in one report, so the coordinator never sees a false balance."""
        with self._cv:
            self.received += count
            self.sent += sent
            late = self.done_step >= 0 and self.done_step >= self._requested
            rec, snt = self.received, self.sent
        if late:
            self._pub.send(Kind.CONTROL, command=int(Command.RECEIVED), step=self.done_step,
                           received=rec, sent=snt)

    def _on_ctl(self, msg: Message, key: str) -> None:
        if msg.kind != Kind.CONTROL:
            return
        with self._cv:
            if msg.command == Command.STEP:
                self._requested = max(self._requested, msg.step)
                self._step_msgs += 1
            elif msg.command == Command.STOP:
                self.stopped.set()
            self._cv.notify_all()

    def _report(self) -> None:
        with self._cv:
            step, sent, rec = self.done_step, self.sent, self.received
        self._pub.send(Kind.CONTROL, command=int(Command.DONE), step=step, sent=sent,
                       received=rec)

    def _run(self) -> None:
        seen = 0  # STEP messages handled so far (a re-published STEP repeats the report)
        try:
            while not self.stopped.is_set():
                with self._cv:
                    if self._requested < 0:
                        self._cv.wait(self.hello_every)
                        hello = self._requested < 0 and not self.stopped.is_set()
                    else:
                        self._cv.wait_for(lambda: self._requested > self.done_step
                                          or self._step_msgs != seen  # noqa: B023
                                          or self.stopped.is_set(), 0.5)
                        hello = False
                    todo, repeat = self._requested, self._step_msgs != seen
                    seen = self._step_msgs
                if self.stopped.is_set():
                    return
                if hello:
                    self._pub.send(Kind.CONTROL, command=int(Command.HELLO),
                                   sent=self.fingerprint)
                elif todo > self.done_step:
                    for k in range(self.done_step + 1, todo + 1):
                        n = int(self.on_step(k))
                        with self._cv:
                            self.sent += n
                            self.done_step = k
                    self._report()
                elif repeat and todo >= 0:
                    self._report()
        except BaseException as exc:  # noqa: BLE001 - surfaced through .error
            self.error = exc

    def join(self, timeout: float) -> bool:
        """Wait for the node's thread to end; True if it did."""
        self._thread.join(timeout)
        return not self._thread.is_alive()


# --------------------------------------------------------------------------- real-time start
def announce_start(transport, keys, key: SessionKey, nodes: Sequence[int], *,
                   timeout: float = 60.0, lead: float = 0.5, settle: float = 0.3,
                   check: Callable[[], None] | None = None, fingerprint: int = 0,
                   names: dict[int, str] | None = None) -> float:
    """Coordinator side of a real-time start: wait for ``HELLO`` from every node in
    ``nodes`` (at most ``timeout`` s; :class:`LockstepTimeout` names the silent ones), then
    publish ``START`` with the run's epoch t0 = now + ``lead`` (wall clock, seconds) as the
    message's ``t_send``, three times. Returns t0. ``check`` is called every 0.2 s while
    waiting and raises to give up at once (a node process that exited). A HELLO with another
    ``fingerprint`` raises :class:`Refused` naming the node (``names``: id → name); START
    carries the coordinator's."""
    seen: set[int] = set()
    refused: list[Refused] = []
    cv = threading.Condition()
    want = {int(i) for i in nodes}

    def on_ctl(msg: Message, _key: str) -> None:
        if msg.kind == Kind.CONTROL and msg.command == Command.HELLO:
            with cv:
                try:
                    _check_hello(msg, fingerprint, names)
                    seen.add(int(msg.sender))
                except Refused as exc:
                    refused.append(exc)
                cv.notify_all()

    rx = Receiver(key)
    sub = transport.subscriber(keys.ctl("done"), rx, callback=on_ctl)
    pub = transport.publisher(keys.ctl("step"), Sender(key, SENDER_COORDINATOR))
    try:
        deadline = time.monotonic() + timeout
        with cv:
            while not want <= seen:
                if refused:
                    raise refused[0]
                if check is not None:
                    check()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LockstepTimeout(f"real-time start: no HELLO within {timeout} s "
                                          "from nodes " + ", ".join(
                                              sender_name(i) for i in sorted(want - seen)))
                cv.wait(min(left, 0.2))
        time.sleep(settle)
        t0 = time.time() + lead
        for _ in range(3):
            pub.send(Kind.CONTROL, command=int(Command.START), t_send=t0, sent=int(fingerprint))
            time.sleep(0.02)
        return t0
    finally:
        sub.undeclare()


def await_start(transport, keys, key: SessionKey, node_id: int, *, timeout: float = 60.0,
                hello_every: float = 0.1, stop: threading.Event | None = None,
                fingerprint: int = 0) -> float | None:
    """Node side of a real-time start: send ``HELLO`` (with the node's run ``fingerprint``)
    every ``hello_every`` s until a ``START`` arrives; returns its epoch t0, or None on
    ``timeout`` or ``stop``. A START with another fingerprint raises :class:`Refused`."""
    got: list[float] = []
    bad: list[int] = []
    ev = threading.Event()

    def on_ctl(msg: Message, _key: str) -> None:
        if msg.kind == Kind.CONTROL and msg.command == Command.START:
            if fingerprint and int(msg.sent) and int(msg.sent) != int(fingerprint):
                bad.append(int(msg.sent))
            else:
                got.append(float(msg.t_send))
            ev.set()

    rx = Receiver(key)
    sub = transport.subscriber(keys.ctl("step"), rx, callback=on_ctl)
    pub = transport.publisher(keys.ctl("done"), Sender(key, int(node_id)))
    deadline = time.monotonic() + timeout
    try:
        while not ev.is_set():
            if time.monotonic() > deadline or (stop is not None and stop.is_set()):
                return None
            pub.send(Kind.CONTROL, command=int(Command.HELLO), sent=int(fingerprint))
            ev.wait(hello_every)
        if not got:
            raise Refused(f"START refused: the coordinator's scenario/smms-version fingerprint "
                          f"{bad[0]:016x} differs from this node's {int(fingerprint):016x} "
                          f"(every machine needs the same scenario, --set overrides, "
                          f"duration and smms version)")
        return got[0]
    finally:
        sub.undeclare()


__all__ = ["LockstepCoordinator", "LockstepNode", "LockstepStats", "LockstepTimeout", "Refused",
           "announce_start", "await_start"]

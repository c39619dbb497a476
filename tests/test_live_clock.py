"""The runtime's clocks (smms.live.clock): the lockstep protocol with dummy nodes exchanging
counters over real Zenoh, and the real-time loop's timing statistics."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")

from smms.live.clock import (  # noqa: E402
    LockstepCoordinator,
    LockstepNode,
    LockstepTimeout,
    RealtimeLoop,
)
from smms.live.messages import (  # noqa: E402
    SENDER_COORDINATOR,
    SENDER_NETEM,
    Kind,
    Receiver,
    Sender,
    SessionKey,
)
from smms.live.netem import Faults, Link, LockstepForwarder, Route  # noqa: E402
from smms.live.transport import Keys, Transport, free_port, mesh_configs  # noqa: E402
from smms.network import DelayModel  # noqa: E402

KEY = SessionKey(b"c" * 32)
MOD = 1_000_003


def _reference(n_nodes: int, n_steps: int) -> list[int]:
    c = [i + 1 for i in range(n_nodes)]
    for k in range(n_steps):
        if k == 0:
            continue
        c = [(c[i] + (i + 1) * sum(c[j] for j in range(n_nodes) if j != i) + k) % MOD
             for i in range(n_nodes)]
    return c


class CounterNode:
    """A dummy node: at step k it needs every other node's counter of step k − 1 (which the
    lockstep clock guarantees has arrived), updates its own, and publishes it."""

    def __init__(self, tr: Transport, keys: Keys, i: int, n_nodes: int) -> None:
        self.i, self.n = i, n_nodes
        self.c = i + 1
        self.inbox: dict[tuple[int, int], int] = {}
        self.missing: list[tuple[int, int]] = []
        self.lock = threading.Lock()
        self.rx = Receiver(KEY)
        self.node = LockstepNode(tr, keys, KEY, i + 1, self.on_step)
        for j in range(n_nodes):
            if j != i:
                tr.subscriber(keys.slave_x(j + 1), self.rx, callback=self.on_data)
        self.pub = tr.publisher(keys.slave_x(i + 1), Sender(KEY, i + 1))

    def on_data(self, msg, key) -> None:
        with self.lock:
            self.inbox[(msg.slave, msg.step)] = int(msg.x[0])
        self.node.note_received()

    def on_step(self, k: int) -> int:
        if k > 0:
            with self.lock:
                others = []
                for j in range(self.n):
                    if j == self.i:
                        continue
                    v = self.inbox.pop((j, k - 1), None)
                    if v is None:
                        self.missing.append((j, k - 1))
                        v = 0
                    others.append(v)
            self.c = (self.c + (self.i + 1) * sum(others) + k) % MOD
        self.pub.send(Kind.SLAVE, np.array([float(self.c)]), step=k, slave=self.i)
        return self.n - 1  # two subscribers receive it


def test_lockstep_three_dummy_nodes_200_steps():
    keys = Keys("t-lockstep")
    n_nodes, n_steps = 3, 200
    cfgs = mesh_configs([free_port() for _ in range(n_nodes + 1)])
    trs = [Transport(c) for c in cfgs]
    try:
        coord = LockstepCoordinator(trs[0], keys, KEY, [i + 1 for i in range(n_nodes)],
                                    timeout=20.0, settle=0.3)
        nodes = [CounterNode(trs[i + 1], keys, i, n_nodes) for i in range(n_nodes)]
        for nd in nodes:
            nd.node.start()
        stats = coord.run(n_steps)
        assert all(nd.node.stopped.wait(5.0) for nd in nodes)
        assert all(nd.node.join(5.0) for nd in nodes)
    finally:
        for tr in trs:
            tr.close()
    assert stats.steps == n_steps
    assert all(nd.node.error is None for nd in nodes)
    assert [nd.missing for nd in nodes] == [[], [], []]
    assert [nd.c for nd in nodes] == _reference(n_nodes, n_steps)
    assert all(nd.node.done_step == n_steps - 1 for nd in nodes)
    assert all(nd.node.sent == nd.node.received == 2 * n_steps for nd in nodes)
    assert stats.control_rejected == 0


def test_lockstep_names_a_missing_node():
    keys = Keys("t-lockstep-missing")
    cfgs = mesh_configs([free_port(), free_port()])
    with Transport(cfgs[0]) as a, Transport(cfgs[1]) as b:
        coord = LockstepCoordinator(a, keys, KEY, [1, 2], timeout=1.0, settle=0.0)
        node = LockstepNode(b, keys, KEY, 1, lambda k: 0).start()
        t0 = time.monotonic()
        with pytest.raises(LockstepTimeout, match=r"no HELLO from nodes \[2\]"):
            coord.run(5)
        assert time.monotonic() - t0 < 5.0
        node._on_ctl(Sender(KEY, SENDER_COORDINATOR).message(Kind.CONTROL, command=5), "")
        assert node.join(3.0)


def test_lockstep_waits_for_undelivered_messages():
    """A node that claims a delivery nobody receives stalls the clock (bounded by timeout)."""
    keys = Keys("t-lockstep-undelivered")
    cfgs = mesh_configs([free_port(), free_port()])
    with Transport(cfgs[0]) as a, Transport(cfgs[1]) as b:
        coord = LockstepCoordinator(a, keys, KEY, [1], timeout=1.0, settle=0.0, resend=0.2)
        node = LockstepNode(b, keys, KEY, 1, lambda k: 1).start()
        with pytest.raises(LockstepTimeout, match=r"step 0: waiting for nodes \[\], "
                                                  r"deliveries 0/1"):
            coord.run(3)
        assert node.done_step == 0  # repeated STEPs did not re-run the step
        node.stopped.set()
        assert node.join(3.0)


def test_realtime_loop_timing_and_misses():
    dt = 1e-3
    ran = []

    def step(k: int, t: float) -> None:
        ran.append((k, t))
        if k in (50, 120):
            time.sleep(3 * dt)  # overruns its period

    t0 = time.perf_counter()
    st = RealtimeLoop(dt, step).run(300)
    wall = time.perf_counter() - t0
    assert st.steps == 300 and [k for k, _ in ran] == list(range(300))
    assert ran[7][1] == pytest.approx(7 * dt)
    assert wall >= 299 * dt
    assert st.deadline_misses >= 2
    assert st.work_max >= 3 * dt
    assert 0 <= st.work_p50 <= st.work_p99 <= st.work_max
    assert 0 <= st.late_p50 <= st.late_p99 <= st.late_max
    assert st.late_max >= 1.5 * dt  # the steps after an overrun start late
    d = st.as_dict()
    assert d["miss_fraction"] == st.deadline_misses / 300


def test_realtime_loop_stop_and_validation():
    loop = RealtimeLoop(1e-3, lambda k, t: loop.stop() if k == 9 else None)
    assert loop.run(10_000).steps == 10
    with pytest.raises(ValueError, match="dt"):
        RealtimeLoop(0.0, lambda k, t: None)


@pytest.mark.parametrize("delay,faults", [
    (DelayModel("constant", 0.03, 0.0, value=0.03), Faults()),
    (DelayModel("sine", 0.05, math.pi * 0.05 / 0.5, period=0.5), Faults(loss=0.2, corrupt=0.2)),
], ids=["constant", "sine-lossy"])
def test_lockstep_netem_delivers_at_the_engine_step(delay, faults):
    """Sender → netem (LockstepForwarder) → receiver on the lockstep clock: a value sent at
    step j is first seen in the compute phase of base step n = min{n : j ≤ floor(n −
    T(n·dt)/dt + 1e-9)} (the engine's cutoff, DESIGN §1); lost and corrupted packets do not
    stall the clock."""
    keys = Keys("t-lockstep-netem")
    dt, n_base = 0.01, 40
    cfgs = mesh_configs([free_port() for _ in range(4)])
    trs = [Transport(c) for c in cfgs]
    first_seen: dict[int, int] = {}
    inbox: list[int] = []
    lock = threading.Lock()
    try:
        coord = LockstepCoordinator(trs[0], keys, KEY, [1, 2, SENDER_NETEM], timeout=20.0,
                                    settle=0.3)
        link = Link(delay, faults, seed=7, tol=1e-9 * dt)
        fwd = LockstepForwarder(trs[1], keys, KEY, SENDER_NETEM,
                                [Route(keys.master_x, keys.master_x_net, link)], dt)
        spub = trs[2].publisher(keys.master_x, Sender(KEY, 0))

        def send_step(k: int) -> int:
            if k % 2 == 0:
                return 0
            j = k // 2 + 1  # compute phase of base step n sends at t_{n+1}
            spub.send(Kind.MASTER, np.array([float(j)]), t_send=j * dt, step=j)
            return 1

        sender = LockstepNode(trs[2], keys, KEY, 1, send_step)

        def recv_step(k: int) -> int:
            if k % 2:
                with lock:
                    for j in inbox:
                        first_seen.setdefault(j, k // 2)
                    inbox.clear()
            return 0

        receiver = LockstepNode(trs[3], keys, KEY, 2, recv_step)

        def on_msg(m, key):
            with lock:
                inbox.append(m.step)
            receiver.note_received()

        trs[3].subscriber(keys.master_x_net, Receiver(KEY), callback=on_msg,
                          on_reject=lambda r, key: receiver.note_received())
        for nd in (fwd, sender, receiver):
            nd.start()
        coord.run(2 * n_base)
    finally:
        for tr in trs:
            tr.close()
    assert sender.error is None and receiver.error is None and fwd.node.error is None
    expect = {}
    for j in range(1, n_base):
        n = next((n for n in range(n_base)
                  if j <= math.floor(n - float(delay(n * dt)) / dt + 1e-9)), None)
        if n is not None:
            expect[j] = n
    if faults == Faults():
        assert first_seen == expect
    else:
        assert link.stats.lost > 0 and link.stats.corrupted > 0
        assert first_seen and all(first_seen[j] == expect[j] for j in first_seen)
        assert len(first_seen) < len(expect)

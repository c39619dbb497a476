"""The runtime's clocks (smms.live.coordinator, smms.live.clock): the lockstep protocol with
dummy nodes exchanging counters over real Zenoh, and the real-time loop's timing statistics."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")

from smms.laws.network import DelayModel  # noqa: E402
from smms.live.clock import RealtimeLoop  # noqa: E402
from smms.live.coordinator import (  # noqa: E402
    LockstepCoordinator,
    LockstepNode,
    LockstepTimeout,
)
from smms.live.messages import (  # noqa: E402
    SENDER_COORDINATOR,
    SENDER_NETEM,
    Kind,
    Receiver,
    Sender,
    SessionKey,
)
from smms.live.netem import Faults, Link, LockstepForwarder, Route, resigner  # noqa: E402
from smms.live.transport import Keys, Transport, free_port, mesh_configs  # noqa: E402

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
    cfgs = mesh_configs([free_port() for _ in range(n_nodes + 1)], data_qos="reliable")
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
    cfgs = mesh_configs([free_port(), free_port()], data_qos="reliable")
    with Transport(cfgs[0]) as a, Transport(cfgs[1]) as b:
        coord = LockstepCoordinator(a, keys, KEY, [1, 2], timeout=1.0, settle=0.0)
        node = LockstepNode(b, keys, KEY, 1, lambda k: 0).start()
        t0 = time.monotonic()
        with pytest.raises(LockstepTimeout, match=r"no HELLO from nodes slave2"):
            coord.run(5)
        assert time.monotonic() - t0 < 5.0
        node._on_ctl(Sender(KEY, SENDER_COORDINATOR).message(Kind.CONTROL, command=5), "")
        assert node.join(3.0)


def test_lockstep_waits_for_undelivered_messages():
    """A node that claims a delivery nobody receives stalls the clock (bounded by timeout)."""
    keys = Keys("t-lockstep-undelivered")
    cfgs = mesh_configs([free_port(), free_port()], data_qos="reliable")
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
    cfgs = mesh_configs([free_port() for _ in range(4)], data_qos="reliable")
    trs = [Transport(c) for c in cfgs]
    first_seen: dict[int, int] = {}
    inbox: list[int] = []
    lock = threading.Lock()
    try:
        coord = LockstepCoordinator(trs[0], keys, KEY, [1, 2, SENDER_NETEM], timeout=20.0,
                                    settle=0.3)
        link = Link(delay, faults, seed=7, tol=1e-9 * dt)
        hop = resigner(Receiver(KEY), Sender(KEY, SENDER_NETEM), keys.master_x,
                       keys.master_x_net)  # the netem's hop: verify, re-sign for net/m/x
        fwd = LockstepForwarder(trs[1], keys, KEY, SENDER_NETEM,
                                [Route(keys.master_x, keys.master_x_net, link, 1, hop)], dt)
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


# --------------------------------------------------------------------------- real-time loop
def _run_in_thread(loop: RealtimeLoop, n: int) -> tuple[threading.Thread, dict]:
    out: dict = {}

    def target() -> None:
        try:
            out["stats"] = loop.run(n)
        except BaseException as exc:  # noqa: BLE001 - re-raised by the test
            out["error"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th, out


def _wait_for(cond, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.002)
    return True


@pytest.mark.parametrize("catch_up", ["burst", "skip"])
def test_realtime_loop_pause_resume_from_another_thread(catch_up):
    """No step while paused, the index continues, no burst after the resume and the paused
    time is neither a miss nor a skip (it would be ≈ 400 of them)."""
    dt, n, pause_s = 1e-3, 120, 0.4
    calls: list[tuple[int, float, int]] = []
    loop = RealtimeLoop(dt, lambda k, t: calls.append((k, t, time.perf_counter_ns())),
                        catch_up=catch_up)
    th, out = _run_in_thread(loop, n)
    assert _wait_for(lambda: len(calls) >= 30)
    loop.pause()
    assert loop.paused
    frozen = len(calls)
    time.sleep(pause_s)
    assert len(calls) == frozen  # nothing was called while paused
    t_resume = time.perf_counter_ns()
    loop.resume()
    th.join(30.0)
    assert not th.is_alive() and "error" not in out
    st = out["stats"]
    ks = [k for k, _, _ in calls]
    assert ks == sorted(set(ks)) and len(ks) > frozen
    last, first = ks[frozen - 1], ks[frozen]  # the last step before the pause, first after
    if catch_up == "burst":
        assert ks == list(range(n))  # the index continues where it stopped
    else:  # "skip" may leave out a step of a stall under load, never the paused time
        assert last + 1 <= first < last + 1 + 0.1 * pause_s / dt
    assert all(t == pytest.approx(k * dt) for k, t, _ in calls)
    # the schedule restarted at the resume: step first + m is not due before m·dt after it
    assert all(ns >= t_resume + (k - first) * dt * 1e9 - 1e5 for k, _, ns in calls[frozen:])
    assert st.pauses == 1 and st.paused_s >= pause_s * 0.9
    assert st.wall_s >= st.paused_s
    assert st.late_max < pause_s  # the pause is not lateness
    assert st.steps + st.skipped == n and st.skipped < 0.5 * pause_s / dt
    assert st.deadline_misses <= st.steps
    if catch_up == "burst":
        assert st.skipped == 0


def test_realtime_loop_pause_from_the_step_and_before_run():
    dt = 1e-3
    calls: list[int] = []
    loop = RealtimeLoop(dt, lambda k, t: (calls.append(k), k == 9 and loop.pause()))
    loop.pause()  # paused before run: waits for resume before step 0
    th, out = _run_in_thread(loop, 20)
    time.sleep(0.1)
    assert calls == [] and loop.paused
    loop.resume()
    assert _wait_for(lambda: loop.paused)  # paused itself in step 9
    time.sleep(0.1)
    assert calls == list(range(10))
    loop.resume()
    th.join(20.0)
    assert not th.is_alive()
    st = out["stats"]
    assert calls == list(range(20)) and st.steps == 20 and st.pauses == 2


def test_realtime_loop_stop_ends_a_paused_loop():
    loop = RealtimeLoop(1e-3, lambda k, t: None)
    loop.pause()
    th, out = _run_in_thread(loop, 1000)
    time.sleep(0.05)
    t = time.monotonic()
    loop.stop()
    th.join(5.0)
    assert not th.is_alive() and out["stats"].steps == 0
    assert time.monotonic() - t < 2.0
    loop.resume()  # harmless after the end


@pytest.mark.parametrize("spin", [0.0, 200e-6, 1e-3])
def test_realtime_loop_period_sleep_or_spin(spin):
    """Never early (step k starts ≥ k·dt after run() was called), every step once, in order,
    in bounded time; spinning through the whole period costs more CPU than sleeping."""
    dt, n = 1e-3, 200
    starts: list[int] = []
    loop = RealtimeLoop(dt, lambda k, t: starts.append(time.perf_counter_ns()), spin=spin)
    t_call = time.perf_counter_ns()
    st = loop.run(n)
    assert st.steps == n == len(starts) and st.skipped == 0
    assert all(s >= t_call + k * dt * 1e9 for k, s in enumerate(starts))
    assert starts == sorted(starts)
    assert (n - 1) * dt <= st.wall_s < n * dt + 10.0
    assert st.late_p50 >= 0 and st.measures["spin_us"] == pytest.approx(spin * 1e6)
    assert 0 < st.cpu_s <= st.wall_s * 1.05
    if spin >= dt:  # busy all along: CPU time well above a sleeping loop's few µs per step
        assert st.cpu_s > n * 20e-6


def test_realtime_loop_spin_costs_cpu():
    dt, n = 1e-3, 200
    sleep = RealtimeLoop(dt, lambda k, t: None, spin=0.0).run(n)
    spin = RealtimeLoop(dt, lambda k, t: None, spin=dt).run(n)
    assert spin.cpu_s > sleep.cpu_s


@pytest.mark.parametrize("policy", ["keep", "freeze", "off"])
def test_realtime_loop_gc_policy_restored(policy):
    import gc

    seen: list[tuple[bool, int]] = []
    assert gc.isenabled() and gc.get_freeze_count() == 0
    st = RealtimeLoop(1e-3, lambda k, t: seen.append((gc.isenabled(), gc.get_freeze_count())),
                      gc_policy=policy).run(5)
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert st.measures["gc"] == policy
    assert all(on == (policy != "off") for on, _ in seen)
    assert all((frozen > 0) == (policy != "keep") for _, frozen in seen)
    gc.disable()  # a GC disabled before stays disabled
    try:
        RealtimeLoop(1e-3, lambda k, t: None, gc_policy="off").run(3)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_realtime_loop_gc_restored_when_the_step_raises():
    import gc

    def step(k: int, t: float) -> None:
        if k == 3:
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        RealtimeLoop(1e-3, step, gc_policy="off").run(10)
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_realtime_loop_catch_up_burst_and_skip():
    """A 30 ms stall at step 10 (or, under "skip", at the first step ≥ 10 that runs: a loaded
    machine may already have skipped step 10 itself): "burst" runs every step, late; "skip"
    leaves out those whose deadline passed (at least 28 of them: the stall lasts 30
    periods)."""
    dt, n = 1e-3, 80

    def make(calls: list[int], stalled: list[int]):
        def step(k: int, t: float) -> None:
            calls.append(k)
            if k >= 10 and not stalled:
                stalled.append(k)
                time.sleep(30 * dt)
        return step

    burst_calls: list[int] = []
    burst = RealtimeLoop(dt, make(burst_calls, []), catch_up="burst").run(n)
    assert burst_calls == list(range(n)) and burst.skipped == 0
    assert burst.deadline_misses >= 2 and burst.late_max >= 25 * dt
    skip_calls: list[int] = []
    stall: list[int] = []
    skip = RealtimeLoop(dt, make(skip_calls, stall), catch_up="skip").run(n)
    assert stall and stall[0] in skip_calls and skip_calls == sorted(set(skip_calls))
    assert skip.skipped >= 28 and skip.steps + skip.skipped == n == len(skip_calls) + skip.skipped
    assert skip_calls[skip_calls.index(stall[0]) + 1] >= stall[0] + 29  # the stall: left out
    assert skip.miss_fraction == pytest.approx((skip.deadline_misses + skip.skipped) / n)
    assert skip.deadline_misses >= 1  # step 10 itself ended after its deadline


def test_realtime_loop_report_fields_and_measures():
    """The report says which measures were in effect: those granted are in effect inside the
    step and undone after it; a refused one (an impossible CPU) is reported, the run goes on."""
    import json
    import os

    seen: list = []
    tid_before = (os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0))

    def step(k: int, t: float) -> None:
        seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                     os.getpriority(os.PRIO_PROCESS, 0)))

    st = RealtimeLoop(1e-3, step, priority=1, nice=3, cpus=[4096], gc_policy="freeze").run(5)
    m = st.measures
    assert set(m) >= {"spin_us", "catch_up", "gc", "sched", "priority", "cpus", "nice",
                      "refused"}
    assert any(r.startswith("affinity [4096]") for r in m["refused"])
    assert m["cpus"] == sorted(os.sched_getaffinity(0))
    fifo_refused = any(r.startswith("SCHED_FIFO") for r in m["refused"])
    assert (m["sched"] == "fifo") == (not fifo_refused)
    assert all((pol == os.SCHED_FIFO) == (m["sched"] == "fifo") for pol, _, _ in seen)
    if not fifo_refused:
        assert m["priority"] == 1 and all(p == 1 for _, p, _ in seen)
    if not any(r.startswith("nice") for r in m["refused"]):
        assert m["nice"] == 3 and all(nv == 3 for _, _, nv in seen)
    assert (os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)) == tid_before
    d = st.as_dict()
    assert {"steps", "dt", "work_p50", "work_p99", "work_max", "late_p50", "late_p99",
            "late_max", "deadline_misses", "skipped", "pauses", "paused_s", "wall_s", "cpu_s",
            "measures", "miss_fraction"} == set(d)
    json.dumps(d)  # a node writes it into its JSON report
    assert d["steps"] == 5 and d["skipped"] == 0 and d["pauses"] == 0


def test_realtime_loop_option_validation():
    for kw, match in [({"catch_up": "later"}, "catch_up"), ({"gc_policy": "x"}, "gc_policy"),
                      ({"priority": 0}, "priority"), ({"cpus": []}, "cpus"),
                      ({"spin": -1.0}, "spin")]:
        with pytest.raises(ValueError, match=match):
            RealtimeLoop(1e-3, lambda k, t: None, **kw)


def test_realtime_loop_others_priority():
    """``others_priority`` puts the process's other threads under SCHED_FIFO for the run only
    (or reports the refusal); the loop's own thread gets ``priority``."""
    import os

    ready, done = threading.Event(), threading.Event()
    ids: list[int] = []

    def helper() -> None:
        ids.append(threading.get_native_id())
        ready.set()
        done.wait(30.0)

    th = threading.Thread(target=helper, daemon=True)
    th.start()
    assert ready.wait(5.0)
    before = os.sched_getscheduler(ids[0])
    seen: list[int] = []
    try:
        st = RealtimeLoop(1e-3, lambda k, t: seen.append(os.sched_getscheduler(ids[0])),
                          priority=3, others_priority=2).run(5)
        after = os.sched_getscheduler(ids[0])
    finally:
        done.set()
        th.join(5.0)
    m = st.measures
    if any("other threads" in r for r in m["refused"]):
        assert m["others_threads"] == 0 and m["others_priority"] is None
        assert set(seen) == {before}
    else:
        assert m["others_threads"] >= 1 and m["others_priority"] == 2
        assert set(seen) == {os.SCHED_FIFO}
    assert after == before
    with pytest.raises(ValueError, match="others_priority"):
        RealtimeLoop(1e-3, lambda k, t: None, others_priority=100)

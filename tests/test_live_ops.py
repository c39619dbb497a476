"""The console's commands consumed by a live run (docs/console.md, "Command protocol (for the
nodes)"): every process of `smms live paper-etc` is a real process on Zenoh loopback and the
commands are published by `smms.console.commands.Commands` on the coordinator's session, as
the page does.

* lockstep: `pause` holds the clock (no step while paused), and while paused the netem's
  forward loss goes to 1 (every later forward packet lost), the backward delay bound changes,
  the gateway switches to RR (the later picks are k mod N), σ ≥ κ is refused by the robot
  nodes and a valid σ, c_m, c_s applied, recording stops and (after a second pause) starts
  again, and kill/restart are refused (lockstep);
* real time: a new forward delay bound measured on the slaves' receptions, a pause during
  which no node advances its step, the run's end moved by the pause;
* real time: kill and restart of a slave by command.

Every test starts and stops its own processes and bounds every wait."""

from __future__ import annotations

import statistics
import threading
import time
from collections.abc import Callable

import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
pytest.importorskip("mcap", reason="mcap is not installed (the 'live' extra)")

from smms.console.commands import Commands  # noqa: E402
from smms.live.nodes import read_reports  # noqa: E402
from smms.live.recording import iter_records  # noqa: E402
from smms.live.run import LiveRun  # noqa: E402

TIMEOUT = 120.0


def _wait(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


def _progress(live: LiveRun) -> int:
    """The lockstep step every node has done (-1 before the clock starts)."""
    c = live.coordinator
    if c is None:
        return -1
    with c._cv:
        return min(s.done_step for s in c.nodes.values())


def _settled(live: LiveRun, timeout: float = 20.0) -> int:
    """The lockstep step once it stayed the same for 0.5 s (the step in progress when the
    pause came completes first)."""
    deadline = time.monotonic() + timeout
    k = _progress(live)
    while time.monotonic() < deadline:
        time.sleep(0.5)
        k2 = _progress(live)
        if k2 == k:
            return k
        k = k2
    raise AssertionError(f"the lockstep clock did not stop within {timeout} s")


def _pause(live: LiveRun, cmds: Commands, paused: bool) -> None:
    cmds.send({"cmd": "pause", "paused": paused})
    _wait(lambda: live.resumed.is_set() != paused, 10.0, f"the coordinator paused={paused}")


def _state_times(path) -> list[float]:
    return [r["t"] for topic, _, r in iter_records(path) if topic.endswith("/state")]


def test_lockstep_run_consumes_every_command(tmp_path):
    live = LiveRun("paper-etc", ["duration=0.6"], lockstep=True, nodes_dir=tmp_path / "nodes",
                   timeout=TIMEOUT)
    sc = live.sc
    dt = sc.dt
    with live:
        live.start()
        cmds = Commands(live.tr, live.run_name, live.key, n=sc.n, N=sc.N)
        clock = threading.Thread(target=live.run_clock, daemon=True)
        clock.start()
        _wait(lambda: _progress(live) > 200, TIMEOUT, "lockstep step 200")
        _pause(live, cmds, True)
        k1 = _settled(live)
        time.sleep(1.0)
        assert _progress(live) == k1, "the clock advanced while paused"
        cmds.network(channel="forward", loss=1.0)
        cmds.network(channel="backward", delay_bound=0.02)
        cmds.send({"cmd": "protocol", "protocol": "rr"})
        cmds.send({"cmd": "trigger", "sigma": 6.0})  # κ = 5: refused
        cmds.send({"cmd": "trigger", "sigma": 0.5, "c_m": 0.2, "c_s": 0.25})
        cmds.send({"cmd": "record", "recording": False})
        cmds.send({"cmd": "slave", "slave": 2, "action": "kill"})
        cmds.send({"cmd": "slave", "slave": 2, "action": "restart"})
        _wait(lambda: live.ops.report()["refused"].get("slave", {}).get("lockstep") == 2,
              10.0, "the coordinator's refusals")
        time.sleep(0.3)  # the nodes' packets travel as the coordinator's did
        _pause(live, cmds, False)
        _wait(lambda: _progress(live) > k1 + 300, TIMEOUT, "300 steps after the resume")
        _pause(live, cmds, True)
        k2 = _settled(live)
        cmds.send({"cmd": "record", "recording": True})
        time.sleep(0.3)
        _pause(live, cmds, False)
        clock.join(TIMEOUT)
        assert not clock.is_alive()
        live.wait(TIMEOUT)
        res = live.result()
    s = res.summary
    assert s["status"] == "ok" and s["steps"] == sc.n_steps
    lv = s["live"]
    coord = lv["commands"]["coordinator"]
    assert coord["applied"] == {"pause": 4} and coord["refused"] == {"slave": {"lockstep": 2}}
    reps = read_reports(tmp_path / "nodes")
    n_p = (k1 - 1) // 2  # the base step the pause held (its delivery phase 1 + 2n)

    # netem: forward loss 1 from the resume on, the backward bound rescaled (sine kept)
    net = reps["netem"]
    assert net["links_final"]["forward"]["faults"]["loss"] == 1.0
    assert net["links_final"]["backward"]["delay"] == {
        **net["links_final"]["backward"]["delay"], "kind": "sine", "bound": 0.02}
    after = sum(1 for t in reps["master"]["forward_times"] if t > (n_p + 1) * dt + 1e-9)
    lost = net["links"]["forward"]["lost"]
    assert after > 10 and abs(lost - after) <= 2, (lost, after)
    assert net["commands"]["applied"] == {"network": 2, "record": 2, "pause": 4}
    assert net["pauses"] == 2 and reps["master"]["pauses"] == 2  # counted, no timeout

    # gateway: RR from the switch on (instant k picks slave k mod N)
    gw = reps["gateway"]
    assert gw["protocol"]["final"] == "rr" and len(gw["protocol"]["changes"]) == 1
    k_c = gw["protocol"]["changes"][0]["instant"]
    later = [picked for _, _, picked in gw["instants"]][k_c:]
    assert len(later) > 10
    assert all(p == [(k_c + j) % sc.N] for j, p in enumerate(later)), later[:12]

    # trigger: σ ≥ κ refused by every robot node, σ, c_m, c_s applied
    for name in ("master", "slave1", "slave2", "slave3"):
        r = reps[name]
        assert r["commands"]["refused"]["trigger"] == {"sigma_ge_kappa": 1}, name
        assert r["commands"]["applied"]["trigger"] == 1, name
        (k, fin), = r["trigger"]["final"].items()
        assert fin["sigma"] == pytest.approx(0.5)
        assert fin["c"] == pytest.approx(0.2 if name == "master" else 0.25)
    assert lv["commands"]["total"]["refused"]["trigger"] == {"sigma_ge_kappa": 4}

    # recording: nothing between the record off (at the first resume) and on (second)
    ts = _state_times(tmp_path / "nodes" / "master.mcap")
    t_off, t_on = (n_p + 1) * dt, ((k2 - 1) // 2) * dt
    assert any(t < t_off for t in ts) and any(t > t_on for t in ts)
    assert not [t for t in ts if t_off + 2 * sc.log_every * dt < t < t_on - 1e-9]


def _rx_latencies(path, key_tail: str) -> list[tuple[float, float]]:
    return [(r["t"], r["latency"]) for topic, _, r in iter_records(path)
            if topic.endswith("/rx") and r["key"].endswith(key_tail)]


def test_realtime_delay_change_and_pause(tmp_path):
    """paper-etc with a constant 10 ms forward delay; at t ≈ 0.4 s the console sets the
    forward bound to 50 ms (constant: T = 50 ms), at t ≈ 1 s it pauses for ≈ 1 s."""
    over = ["duration=2.5", "network.forward={kind='constant', value=0.01, bound=0.01}"]
    live = LiveRun("paper-etc", over, nodes_dir=tmp_path / "nodes", timeout=TIMEOUT)
    sc = live.sc
    with live:
        live.start()
        cmds = Commands(live.tr, live.run_name, live.key, n=sc.n, N=sc.N)
        t0 = live.start_realtime()
        _wait(lambda: time.time() > t0 + 0.4, 10.0, "t = 0.4 s")
        cmds.network(channel="forward", delay_bound=0.05)
        _wait(lambda: time.time() > t0 + 1.0, 10.0, "t = 1 s")
        _pause(live, cmds, True)
        time.sleep(1.0)
        _pause(live, cmds, False)
        live.finish_realtime()
        live.wait(TIMEOUT)
        res = live.result()
    s = res.summary
    # a loaded machine may miss > 1 % of a loop's deadlines or starve the netem: degraded,
    # saying so (docs/live.md, Faults and safety); nothing else may degrade it
    assert {h["kind"] for h in s["health"]} <= {"deadline_misses", "netem_lag",
                                                 "slave_absent"}, s["health"]
    assert s["status"] == ("degraded" if s["health"] else "ok") and s["steps"] == sc.n_steps
    assert s["live"]["paused"]["pauses"] == 1 and s["live"]["paused"]["seconds"] >= 0.9
    reps = read_reports(tmp_path / "nodes")
    net = reps["netem"]
    (chg,) = net["network_changes"]
    assert net["links_final"]["forward"]["delay"]["bound"] == 0.05
    # the delay measured on slave 1's receptions of the master's value: 10 ms, then 50 ms
    lat = _rx_latencies(tmp_path / "nodes" / "slave1.mcap", "net/m/x")
    before = [d for t, d in lat if t < chg["t"] - 0.02]
    after = [d for t, d in lat if t > chg["t"] + 0.1]
    assert len(before) >= 5 and len(after) >= 20
    m0, m1 = statistics.median(before), statistics.median(after)
    assert 0.0099 <= min(before) and m0 < 0.04, m0  # the delay plus the machine's lateness
    assert 0.0499 <= min(after) and m1 < 0.1 and m1 - m0 > 0.03, (m0, m1)
    for name in ("master", "slave1", "slave2", "slave3", "gateway"):
        r = reps[name]
        assert r["status"] == "ok" and r["steps"] >= sc.n_steps - 1, name
        assert r["pauses"] == 1 and r["paused_s"] >= 0.9, name
        assert r["commands"]["applied"]["pause"] == 2, name
        assert r["loop"]["pauses"] == 1 and r["loop"]["paused_s"] >= 0.9, name
    # while paused no step advanced: the master's sends keep their h-spacing in steps
    # across a gap of ≈ 1 s of run time (its tx times are wall − t0)
    tx = [(r["t"], r["step"]) for topic, _, r in iter_records(tmp_path / "nodes" /
                                                             "master.mcap")
          if topic.endswith("/tx")]
    gaps = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(tx, tx[1:], strict=False)]
    big = max(gaps)
    # the pause advanced no step: the gap is one h (two, when the stalled master skipped a
    # send instant it came to late: it counts that step as skipped)
    assert big[0] >= 0.9 and big[1] in (sc.h_steps, 2 * sc.h_steps), big
    if big[1] != sc.h_steps:
        assert reps["master"]["loop"]["skipped"] > 0, reps["master"]["loop"]
    assert not any(g[0] > 0.5 for g in gaps if g is not big)
    # the gateway counts no absence for the pause alone (without Gateway.shift_clock every
    # slave would be absent at the resume; a stalled process on a loaded machine may be one)
    absent = [e for e in reps["gateway"]["events"] if e[2] == "absent" and 1.0 < e[0] < 2.3]
    assert len({e[1] for e in absent}) < sc.N, absent


def test_realtime_kill_and_restart_by_command(tmp_path):
    """Kill slave 2 at t ≈ 0.8 s by command; a restart while paused is refused; after a
    ≈ 1 s pause the restart joins where the others are (step (wall − t0 − paused)/dt). 5 s
    with forked nodes (the default; a forked restart linked within 0.51 s here, also beside
    four busy processes), 12 s as fresh interpreters (a restart at ≈ 2 s took up to 7.6 s)."""
    from smms.live.launch import default_node_start

    duration = 5.0 if default_node_start() == "fork" else 12.0
    live = LiveRun("paper-etc", [f"duration={duration}"], nodes_dir=tmp_path / "nodes",
                   record=False, timeout=TIMEOUT)
    sc = live.sc
    with live:
        live.start()
        cmds = Commands(live.tr, live.run_name, live.key, n=sc.n, N=sc.N)
        t0 = live.start_realtime()
        _wait(lambda: time.time() > t0 + 0.8, 10.0, "t = 0.8 s")
        cmds.send({"cmd": "slave", "slave": 2, "action": "restart"})  # running: refused
        cmds.send({"cmd": "slave", "slave": 2, "action": "kill"})
        _wait(lambda: live.procs["slave2"].poll() is not None, 10.0, "slave 2 killed")
        cmds.send({"cmd": "slave", "slave": 2, "action": "kill"})  # not running: refused
        _pause(live, cmds, True)
        cmds.send({"cmd": "slave", "slave": 2, "action": "restart"})  # paused: refused
        _wait(lambda: live.ops.report()["refused"].get("slave", {}).get("paused") == 1,
              10.0, "the refusal while paused")
        time.sleep(1.0)
        _pause(live, cmds, False)
        cmds.send({"cmd": "slave", "slave": 2, "action": "restart"})
        _wait(lambda: live.tags.get("slave2") == 1, 10.0, "slave 2 restarted")
        live.finish_realtime()
        live.wait(TIMEOUT)
        res = live.result()
    coord = res.summary["live"]["commands"]["coordinator"]
    assert coord["applied"] == {"slave": 2, "pause": 2}
    assert coord["refused"] == {"slave": {"running": 1, "not_running": 1, "paused": 1}}
    paused = res.summary["live"]["paused"]["seconds"]
    assert paused >= 0.9
    reps = read_reports(tmp_path / "nodes")
    assert reps["slave2"]["tag"] == "r1" and reps["slave2"]["status"] == "ok"
    ev = [(t, kind) for t, i, kind in reps["gateway"]["events"] if i == 1 and t > 0.75]
    assert [k for _, k in ev[:2]] == ["absent", "rejoin"], reps["gateway"]["events"]
    # the new incarnation's first step is the others' step when it rejoined (± 0.15 s;
    # without the pause's correction it would be ≥ 0.9 s ahead)
    t_rejoin = ev[1][0]
    start = reps["slave2"]["start_step"] * sc.dt
    assert abs(start - (t_rejoin - paused)) < 0.15, (start, t_rejoin, paused)


def test_multi_machine_coordinator_holds_the_clock_while_paused(tmp_path):
    """`smms node coordinator` (the multi-machine clock, here in-process with the six node
    processes of a LiveRun's mesh): no new STEP while the console paused the run; the run
    then ends ok."""
    from argparse import Namespace

    from smms.live.cli import _coordinate
    from smms.live.messages import Command, Kind, Receiver
    from smms.live.run import warm_kernels
    from smms.live.transport import Transport

    live = LiveRun("paper-etc", ["duration=0.3"], lockstep=True, nodes_dir=tmp_path / "nodes",
                   record=False, timeout=TIMEOUT, extra_sessions=["console"])
    sc = live.sc
    steps: list[tuple[float, int]] = []

    def on_step(m, _k) -> None:
        if m.kind == Kind.CONTROL and m.command == Command.STEP:
            steps.append((time.monotonic(), int(m.step)))

    def newest() -> int:
        return max((k for _, k in list(steps)), default=-1)

    rc: list[int] = []
    with live:
        live.nodes_dir.mkdir(parents=True, exist_ok=True)
        warm_kernels(sc)
        with Transport(live.transport_config("console")) as tr:
            tr.subscriber(live.keys.ctl("step"), Receiver(live.key), callback=on_step)
            for name in live.specs:
                live._spawn(name)
            args = Namespace(scenario="paper-etc", set=["duration=0.3"], slaves_per_process=1,
                             run=live.run_name, lockstep=True, timeout=TIMEOUT)
            coord = threading.Thread(target=lambda: rc.append(_coordinate(
                args, live.key, live.transport_config("coordinator"))), daemon=True)
            coord.start()
            cmds = Commands(tr, live.run_name, live.key, n=sc.n, N=sc.N)
            _wait(lambda: newest() > 100, TIMEOUT, "lockstep step 100")
            cmds.send({"cmd": "pause", "paused": True})
            time.sleep(0.5)  # applied within 20 ms; the step in progress completes
            k1, t1 = newest(), time.monotonic()
            time.sleep(1.0)
            assert [k for t, k in list(steps) if t > t1 and k > k1] == [], "STEP while paused"
            cmds.send({"cmd": "slave", "slave": 1, "action": "kill"})  # refused: remote
            cmds.send({"cmd": "pause", "paused": False})
            coord.join(TIMEOUT)
            assert not coord.is_alive() and rc == [0]
            assert newest() == 2 * sc.n_steps + 1  # every lockstep step after the resume
        live.wait(TIMEOUT)
    reps = read_reports(tmp_path / "nodes")
    for name, r in reps.items():
        assert r["status"] == "ok", (name, r["error"])
        assert r["pauses"] == 1 and r["paused_s"] >= 1.0, name
    assert reps["master"]["steps"] == sc.n_steps

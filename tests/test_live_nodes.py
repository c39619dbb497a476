"""The live nodes as processes over Zenoh (smms.live.nodes / run / cli): lockstep equals
``smms run`` bit for bit (etc, etcom, with attack traffic on every key), a real-time lossy run
whose sync error falls, a slave killed and restarted, Ctrl-C, and the MCAP files read back.

Every test starts and stops its own processes (LiveRun.close in a finally), bounds every wait,
and listens on 127.0.0.1 only. Durations are short: this machine has 2 shared cores."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
pytest.importorskip("mcap", reason="mcap is not installed (the 'live' extra)")

from smms.live.coordinator import LockstepNode  # noqa: E402
from smms.live.launch import default_node_start  # noqa: E402
from smms.live.messages import (  # noqa: E402
    Kind,
    Message,
    Sender,
    SessionKey,
    decode,
    encode,
)
from smms.live.nodes import read_reports  # noqa: E402
from smms.live.recording import iter_records, read_counts, write_result_mcap  # noqa: E402
from smms.live.run import LiveRun, child_env  # noqa: E402

#: a real-time run that restarts a node: long enough for the new incarnation to link under
#: load (test_kill_and_restart_a_slave says what was measured)
RESTART_RUN_S = 5.0 if default_node_start() == "fork" else 14.0
from smms.live.transport import Transport, expect_for  # noqa: E402
from smms.scenario import load_scenario  # noqa: E402
from smms.simulate import simulate  # noqa: E402

TIMEOUT = 90.0  # node start-up takes 20–40 s at load 20 on this 2-core machine


def _same_as_run(res, preset: str, over: dict, allow: tuple[str, ...] = ()) -> None:
    """The live result equals smms run's: events, transmissions, picks, every state bit;
    status ok (or degraded by health entries of the ``allow`` kinds only)."""
    e = simulate(load_scenario(preset, over))
    s = res.summary
    assert [h["kind"] for h in s["health"] if h["kind"] not in allow] == [], s["health"]
    assert s["status"] == ("degraded" if s["health"] else "ok")
    for f in ("control_updates", "transmissions", "tod_picks", "final_sync_error",
              "sync_error_rms", "min_inter_event", "theta_error_final", "steps"):
        assert s[f] == e.summary[f], f
    assert np.array_equal(res.final_state, e.final_state)
    assert np.array_equal(res.q, e.q) and np.array_equal(res.sync_max, e.sync_max)
    for f in ("t", "agent", "kind", "slave"):  # the event log, row by row in the engine's order
        assert np.array_equal(res.events[f], e.events[f]), f


def _run_through(live: LiveRun):
    """Start a live run, run its clock to the end, stop every process; the Result."""
    try:
        live.start()
        live.run_clock()
        live.wait(TIMEOUT)
    finally:
        live.close()
    return live.result()


def _lockstep(tmp_path, preset: str, over: dict, **kw):
    sets = [f"{k}={json.dumps(v)}" for k, v in over.items()]  # TOML values
    live = LiveRun(preset, sets, lockstep=True, nodes_dir=tmp_path / "nodes",
                   timeout=TIMEOUT, **kw)
    return live


@pytest.mark.parametrize("node_start", ["fork", "exec"])
def test_lockstep_etc_equals_smms_run_and_mcap(tmp_path, node_start):
    """paper-etc (N = 3, sine delays both ways) as six processes on the lockstep clock, the
    nodes forked from the preloaded server (the default, every other live test) or started as
    fresh interpreters (smms.live.launch)."""
    if node_start == "fork" and "forkserver" not in multiprocessing.get_all_start_methods():
        pytest.skip("no forkserver on this platform")
    over = {"duration": 0.4}
    live = _lockstep(tmp_path, "paper-etc", over, node_start=node_start)
    assert live.node_start == node_start
    res = _run_through(live)
    forked = {type(p).__name__ for p in live.procs.values()}
    assert forked == {"ForkedNode" if node_start == "fork" else "Popen"}
    _same_as_run(res, "paper-etc", over)
    s = res.summary
    assert s["live"]["mode"] == "lockstep" and s["live"]["rejected"] == {}
    assert set(s["live"]["nodes"]) == {"master", "slave1", "slave2", "slave3", "gateway",
                                       "netem"}
    # MCAP read back: one file per node, counts that match the run
    nd = tmp_path / "nodes"
    c = read_counts(nd / "master.mcap")
    fwd, bwd = s["transmissions"]["forward"], s["transmissions"]["backward"]
    assert c["/master/tx"] == fwd
    assert c["/master/state"] == len(res.t)
    assert c["/master/events"] == s["control_updates"][0] + fwd
    g = read_counts(nd / "gateway.mcap")
    assert g["/gateway/tx"] == bwd == sum(s["tod_picks"])
    assert g["/gateway/rx"] == 3 * (s["steps"] // load_scenario("paper-etc", over).h_steps + 1)
    links = s["live"]["links"]
    assert c["/master/rx"] == links["backward"]["delivered"]
    for i in (1, 2, 3):
        ci = read_counts(nd / f"slave{i}.mcap")
        assert ci[f"/slave{i}/rx"] == links["forward"]["delivered"] + bwd
        assert ci[f"/slave{i}/events"] == s["control_updates"][i]
    lat = [r["latency"] for _, _, r in iter_records(nd / "master.mcap", ["/master/rx"])]
    assert min(lat) > 0  # the backward delay is positive
    # the offline layout has the same topics for the same nodes
    off = write_result_mcap(simulate(load_scenario("paper-etc", over)), tmp_path / "off.mcap")
    oc = read_counts(off)
    assert oc["/master/tx"] == c["/master/tx"] and oc["/gateway/tx"] == g["/gateway/tx"]
    assert oc["/master/events"] == c["/master/events"]
    assert oc["/master/state"] == c["/master/state"]


# small thresholds and no heartbeat: the communication triggers decide every transmission
_CHATTY = {"duration": 1.0, "trigger.c_m": 0.001, "trigger.c_s": 0.001,
           "trigger.epsilon_c": 0.0, "network.heartbeat": False}


@pytest.mark.parametrize("preset,over", [
    # 21 transmissions each way against the paper family's 45
    ("paper-etcom", {**_CHATTY, "trigger.comm_kind": "regularized",
                     "trigger.tau_min_c": 0.05}),
    # 40 / 41 against 45 / 45
    ("paper-etcom", {**_CHATTY, "trigger.comm_kind": "dynamic"}),
    ("paper-etc", {"duration": 0.4, "trigger.kind": "dynamic"}),
])
def test_lockstep_trigger_families_equal_smms_run(tmp_path, preset, over):
    """Trigger families in the nodes (per-agent η and last-event times in AgentKernels; the
    master's last send, a slave's last instant): lockstep equals smms run bit for bit."""
    _same_as_run(_run_through(_lockstep(tmp_path, preset, over)), preset, over)


def test_lockstep_serial_chain_equals_smms_run(tmp_path):
    """ur5-etc (6-DOF chains through the robot-generic engine, N = 2) on the lockstep clock."""
    over = {"duration": 0.2}
    _same_as_run(_run_through(_lockstep(tmp_path, "ur5-etc", over)), "ur5-etc", over)


class Injector:
    """A lockstep participant that publishes bad packets on every key of the run: forged
    (another key), replayed (real packets captured earlier), malformed, truncated and
    random bytes. It declares its deliveries to the clock like any node."""

    def __init__(self, tr: Transport, live: LiveRun, node_id: int, every: int) -> None:
        k = live.keys
        N = live.sc.N
        P = len(live.groups)
        self.fanout = {k.master_x: 1, k.master_x_net: P, k.gw_pick: 1 + P, k.gw_pick_net: 1,
                       **{k.slave_x(i): 1 for i in range(1, N + 1)}}
        self.control = [k.ctl("step"), k.ctl("done"), k.heartbeat("master")]
        self.tr, self.every, self.key = tr, every, live.key
        # packets without a readable header go through the link's delay from "now": stop
        # 0.1 s (> the largest delay) before the end so that every one is released
        self.last = 2 * (live.sc.n_steps - 100)
        self.forger = Sender(SessionKey(b"f" * 32), 0, start_seq=10**15)
        self.captured: dict[str, bytes] = {}
        self.rng = np.random.default_rng(3)
        self.injected = {"data": 0, "control": 0}
        self.per_key = dict.fromkeys(self.fanout, 0)
        # authentic packets re-published on another key (re-routed past the netem, or
        # cross-posted): misrouted at every subscriber, never in the lockstep balance
        self.reroutes = [(k.master_x, k.master_x_net), (k.gw_pick, k.gw_pick_net),
                         (k.master_x, k.slave_x(1)), (k.slave_x(1), k.slave_x(2)),
                         (k.master_x_net, k.gw_pick_net)]
        self.misrouted = 0
        self.lock = threading.Lock()
        for key in self.fanout:
            tr.subscribe_raw(key, lambda d, key=key: self._capture(key, d))
        self.node = LockstepNode(tr, live.keys, live.key, node_id, self.on_step)

    def _capture(self, key: str, data: bytes) -> None:
        # authentic for this key (not our own injections, nor our re-routed copies)
        if isinstance(decode(data, self.key, expect=expect_for(key)), Message):
            with self.lock:
                self.captured.setdefault(key, data)  # the first real packet, replayed later

    def packets(self, key: str) -> list[bytes]:
        # t_send = 0: the netem releases every injected packet at its next delivery phase
        forged = encode(self.forger.message(Kind.MASTER, np.array([9.0, 9.0]), t_send=0.0),
                        self.forger.key)
        with self.lock:
            replay = self.captured.get(key)
        out = [forged, forged[:20], forged[:-1] + bytes([forged[-1] ^ 1]),
               b"SMMS\x09\x01" + bytes(40), bytes(self.rng.integers(0, 256, 64, dtype=np.uint8))]
        if replay is not None:
            out.append(replay)
        return out

    def on_step(self, k: int) -> int:
        if k == 0 or k % self.every or k > self.last:
            return 0
        sent = 0
        for key, f in self.fanout.items():
            for pkt in self.packets(key):
                self.tr.put_raw(key, pkt)
                sent += f
                self.injected["data"] += 1
                self.per_key[key] += 1
        for key in self.control:
            for pkt in self.packets(key)[:5]:
                self.tr.put_raw(key, pkt)
                self.injected["control"] += 1
        for src, dst in self.reroutes:
            with self.lock:
                pkt = self.captured.get(src)
            if pkt is not None:
                self.tr.put_raw(dst, pkt)
                self.misrouted += self.fanout[dst]
        return sent


def test_lockstep_etcom_with_attack_traffic_equals_smms_run(tmp_path):
    """paper-etcom on the lockstep clock while forged, replayed, malformed, truncated and
    random packets arrive on every key, and authentic packets are re-routed past the netem
    and cross-posted on other keys: all rejected and counted by reason, the run still equals
    smms run bit for bit."""
    over = {"duration": 0.3}
    inj_id = 0xFFFF0100
    live = _lockstep(tmp_path, "paper-etcom", over, extra_lockstep_nodes=[inj_id],
                     extra_sessions=["injector"])
    try:
        tr = Transport(live.transport_config("injector"))  # every node connects to it
        live.start()
        try:
            inj = Injector(tr, live, inj_id, every=61)
            for key in inj.fanout:  # linked to the nodes before the clock starts
                assert tr.raw_publisher(key).wait_matching(TIMEOUT)
            inj.node.start()
            live.run_clock()
            live.wait(TIMEOUT)
        finally:
            tr.close()
    finally:
        live.close()
    res = live.result()
    _same_as_run(res, "paper-etcom", over, allow=("rejected",))  # the injected packets
    assert inj.injected["data"] > 50 and inj.injected["control"] > 50
    rej = res.summary["live"]["rejected"]
    assert rej.get("forged", 0) > 0 and rej.get("truncated", 0) > 0
    assert rej.get("bad_version", 0) > 0 and rej.get("replayed", 0) > 0
    # every injected data packet was rejected once by each node subscribed to its key (the
    # netem verifies before it forwards, so nothing bad passes it); every re-routed one too
    k, P = live.keys, len(live.groups)
    n = inj.per_key
    assert inj.misrouted > 20 and rej["misrouted"] == inj.misrouted
    expect = n[k.master_x] + P * n[k.master_x_net] + (P + 1) * n[k.gw_pick] + \
        n[k.gw_pick_net] + sum(n[k.slave_x(i)] for i in (1, 2, 3)) + inj.misrouted
    reps = read_reports(tmp_path / "nodes")
    got = sum(v for r in reps.values() for why, v in r["receiver"].items() if why != "accepted")
    per_key = {}
    for r in reps.values():
        for key, c in r["channels"].items():
            per_key[key] = per_key.get(key, 0) + sum(c["rejected"].values())
    assert got == expect, {k.split("/", 2)[-1]: v for k, v in per_key.items()}
    assert live.coordinator.receiver.total_rejected > 0  # control-key packets


def test_realtime_lossy_run_sync_error_falls(tmp_path):
    """Real time at 1 kHz with 10 % loss (and duplicates, reordering, corruption) on both
    links: nodes start, the sync error falls, the summary has timing and network fields."""
    sets = ["duration=1.5", "network.faults.loss=0.1", "network.faults.duplicate=0.05",
            "network.faults.reorder=0.05", "network.faults.corrupt=0.05"]
    live = LiveRun("paper-etc", sets, nodes_dir=tmp_path / "nodes", timeout=TIMEOUT)
    res = _run_through(live)
    s = res.summary
    # a loaded machine may miss > 1 % of a loop's deadlines or starve the netem: then
    # degraded, saying so
    assert {h["kind"] for h in s["health"]} <= {"deadline_misses", "slave_absent", "netem_lag"}, \
        s["health"]
    assert s["status"] == ("degraded" if s["health"] else "ok")
    assert s["final_sync_error"] < 0.8 * s["sync_error_initial"]
    lv = s["live"]
    assert lv["mode"] == "realtime"
    for name in ("master", "slave1", "slave2", "slave3", "gateway"):
        loop = lv["nodes"][name]["loop"]
        assert loop["steps"] > 0 and loop["work_p50"] <= loop["work_p99"] <= loop["work_max"]
        assert 0 <= loop["deadline_misses"] <= loop["steps"]
        # the default real-time measures: in effect, or each refusal named (docs/realtime.md)
        m = loop["measures"]
        assert m["gc"] == "freeze" and m["spin_us"] == 0
        if m["sched"] == "fifo":
            assert m["priority"] == 10 and m["others_priority"] == 5
        else:
            assert m["refused"], m
    assert lv["links"]["forward"]["lost"] + lv["links"]["backward"]["lost"] > 0
    assert lv["rejected"].get("replayed", 0) + lv["rejected"].get("forged", 0) > 0
    ch = lv["channels"][live.keys.gw_pick_net]
    assert ch["received"] > 0 and ch["latency"]["p50"] > 0.0
    for key in (live.keys.master_x, live.keys.gw_pick):
        assert lv["channels"][key]["sent"] > 0
    assert s["transmissions"]["forward"] > 0 and s["transmissions"]["backward"] > 0
    kinds = lv["kinds"]
    assert kinds["master"]["sent"] == s["transmissions"]["forward"]
    assert kinds["pick"]["sent"] == s["transmissions"]["backward"]
    assert kinds["master"]["lost"] == lv["links"]["forward"]["lost"]
    assert kinds["pick"]["lost"] == lv["links"]["backward"]["lost"]
    assert 0 < kinds["pick"]["received"] <= kinds["pick"]["sent"] + \
        lv["links"]["backward"]["duplicated"]


def test_kill_and_restart_a_slave(tmp_path):
    """Kill slave 2 mid-run: the master and the other slaves keep running, the gateway marks
    it absent, TOD skips it; a restarted slave 2 rejoins. The run's length leaves the restart
    (at t = 1.3 s) time to link under load: forked (the default start), a restarted node
    rejoined 0.37–0.51 s after its restart here, also beside four busy processes, so 5 s; as a
    fresh interpreter it took 4.0 and 7.6 s beside four busy processes (at nice −10), so 14 s
    (a 5 s run then ended before it linked, which was once taken for a Zenoh re-link bug)."""
    duration = RESTART_RUN_S
    live = LiveRun("paper-etc", [f"duration={duration}"], nodes_dir=tmp_path / "nodes",
                   absent_after=0.1, timeout=TIMEOUT)
    try:
        live.start()
        t0 = live.start_realtime()
        while time.time() < t0 + 1.0:
            time.sleep(0.05)
        live.kill("slave2")
        while time.time() < t0 + 1.3:
            time.sleep(0.05)
        live.restart("slave2")
        live.finish_realtime()
        live.wait(TIMEOUT)
    finally:
        live.close()
    reps = read_reports(tmp_path / "nodes")
    assert reps["slave2"]["tag"] == "r1" and reps["slave2"]["start_step"] > 1300
    for name in ("master", "slave1", "slave3", "gateway"):
        assert reps[name]["status"] == "ok" and reps[name]["steps"] >= duration * 1000
    gw = reps["gateway"]
    ev = [(t, kind) for t, i, kind in gw["events"] if i == 1]
    assert ev and ev[0][1] == "rejoin", ev
    # the kill at t = 1 s: the first absence after it (a loaded machine may also stall a node
    # for longer than absent_after earlier on, which the gateway rightly reports too)
    after_kill = [(t, k) for t, k in ev if t > 0.95]
    assert [k for _, k in after_kill[:2]] == ["absent", "rejoin"], ev
    t_absent, t_back = after_kill[0][0], after_kill[1][0]
    assert t_absent < 1.5 and t_back > t_absent
    # instants carry their step time n·dt, events the wall clock (wall − t0): a gateway
    # running late performs the instant of t_back − 4 ms after the rejoin, so leave 50 ms
    during = [picked for t, _, picked in gw["instants"] if t_absent < t < t_back - 0.05]
    assert during and all(1 not in p for p in during)
    after = [picked for t, _, picked in gw["instants"] if t > t_back]
    assert any(1 in p for p in after)
    res = live.result()
    assert res.summary["live"]["nodes"]["slave2"]["start_step"] > 0


def test_ctrl_c_stops_every_node_and_flushes(tmp_path):
    """SIGINT to ``python -m smms.live live``: every node stops, reports and MCAP files are
    complete, the summary says interrupted (exit code 130)."""
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "smms.live", "live", "paper-etc", "--duration",
                          "30", "--out", str(out), "--no-plots", "--json", "--timeout", "40"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=child_env())
    started = threading.Event()
    err: list[bytes] = []

    def read_err() -> None:
        for line in p.stderr:
            err.append(line)
            if b"started" in line:
                started.set()

    threading.Thread(target=read_err, daemon=True).start()
    try:
        assert started.wait(TIMEOUT), b"".join(err).decode()[-2000:]
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        stdout, _ = p.communicate(timeout=TIMEOUT)
        stderr = b"".join(err)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
    assert p.returncode == 130, stderr.decode()[-2000:]
    summary = json.loads(stdout)
    assert summary["status"] == "interrupted"
    reps = read_reports(out / "nodes")
    assert len(reps) == 6 and all(r["status"] == "interrupted" for r in reps.values())
    for r in reps.values():
        with pytest.raises(ProcessLookupError):
            os.kill(r["pid"], 0)
        for f in r["mcap"].values():
            assert sum(read_counts(f).values()) > 0
    assert 0 < summary["steps"] < 30000
    assert (out / "summary.json").exists()


def test_cli_registers_and_validates(tmp_path, capsys):
    """add_live_commands registers live and node on a parser; bad flags fail naming them."""
    import argparse

    from smms.live.cli import _parse_slaves, add_live_commands, main

    p = argparse.ArgumentParser()
    add_live_commands(p.add_subparsers(dest="cmd"))
    a = p.parse_args(["live", "paper-etc", "--lockstep", "--duration", "0.5", "--set", "seed=1"])
    assert a.cmd == "live" and a.lockstep and a.duration == 0.5 and a.set == ["seed=1"]
    a = p.parse_args(["node", "slave", "paper-etc", "--run", "r1", "--slaves", "1-3",
                      "--connect", "tcp/127.0.0.1:7447"])
    assert a.slaves == (1, 2, 3) and a.connect == ["tcp/127.0.0.1:7447"]
    assert _parse_slaves("2,1,2") == (1, 2)
    with pytest.raises(argparse.ArgumentTypeError, match="--slaves"):
        _parse_slaves("0")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    assert main(["live", "paper-etc", "--out", str(tmp_path / "full")]) == 2  # bad input
    assert "--out" in capsys.readouterr().err
    assert main(["node", "slave", "paper-etc", "--run", "r", "--key-file",
                 str(tmp_path / "missing.key")]) == 2
    assert "key file" in capsys.readouterr().err
    from smms.live.messages import generate_key, write_key

    kf = write_key(tmp_path / "k.hex", generate_key())
    assert oct(kf.stat().st_mode & 0o777) == "0o600"
    assert main(["node", "slave", "paper-etc", "--run", "r", "--key-file", str(kf)]) == 2
    assert "--slaves" in capsys.readouterr().err


@pytest.mark.parametrize("lockstep", [True, False])
def test_a_node_that_dies_fails_the_clock_at_once(tmp_path, lockstep):
    """A node process that crashes before the clock runs (here: SIGTERM from outside, not
    LiveRun.kill) ends run_clock within seconds with its name and exit code, not after the
    40 s timeout waiting for its HELLO."""
    live = LiveRun("paper-etc", ["duration=0.5"], lockstep=lockstep,
                   nodes_dir=tmp_path / "nodes", timeout=TIMEOUT)
    try:
        live.start()
        p = live.procs["slave2"]
        p.send_signal(signal.SIGTERM)
        p.wait(10)
        t0 = time.monotonic()
        live.run_clock()  # a lost node: failed at once, the others stopped safely
        assert time.monotonic() - t0 < 10.0
        assert live.failed and "slave2" in live.failed
        lost = [h for h in live.health if h["kind"] == "node_lost"]
        assert lost and lost[0]["node"] == "slave2" and lost[0]["severity"] == "failed"
    finally:
        live.close()


def test_node_exit_codes_follow_smms_run():
    """A node's exit code is its status's, as smms run / smms live give theirs: 0 ok,
    3 diverged, 130 interrupted by SIGINT, 143 by SIGTERM, 1 an error."""
    from types import SimpleNamespace

    from smms.live.node import Node

    def code(status, sig=None):
        return Node.exit_code(SimpleNamespace(status=status, stop_signal=sig))

    assert [code("ok"), code("diverged"), code("error")] == [0, 3, 1]
    assert [code("interrupted", signal.SIGINT), code("interrupted", signal.SIGTERM)] == [130, 143]


def test_an_interrupt_is_recognised_through_the_errors_python_wraps_it_in():
    """Python wraps a KeyboardInterrupt raised in a class body's `__set_name__` in a
    RuntimeError; smms.exitcodes.caused_by_interrupt sees it through the chain, and nothing
    else."""
    import dataclasses

    from smms.exitcodes import caused_by_interrupt

    class Interrupting:
        def __set_name__(self, owner, name):
            raise KeyboardInterrupt

    with pytest.raises(RuntimeError) as wrapped:
        type("Owner", (), {"field": Interrupting()})
    assert caused_by_interrupt(wrapped.value) and caused_by_interrupt(KeyboardInterrupt())
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ValueError("while handling it") from None
    except ValueError as exc:
        assert caused_by_interrupt(exc)  # its __context__ (kept although suppressed)
    assert not caused_by_interrupt(RuntimeError("plain"))
    assert not caused_by_interrupt(dataclasses.FrozenInstanceError("x"))


def _master_node(tmp_path, out) -> subprocess.Popen:
    """`python -m smms.live node master paper-etc` alone (its own key file and loopback port,
    output in ``out``), waiting for a run that never starts."""
    from smms.live.messages import generate_key, write_key
    from smms.live.transport import free_port

    kf = write_key(tmp_path / "k.hex", generate_key())
    cmd = [sys.executable, "-m", "smms.live", "node", "master", "paper-etc", "--run", "alone",
           "--key-file", str(kf), "--out", str(out), "--timeout", "60",
           "--listen", f"tcp/127.0.0.1:{free_port()}"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=child_env())


def test_smms_node_stopped_by_sigterm_says_so_in_its_exit_code(tmp_path):
    """`smms node master` waiting for its run's start, stopped by SIGTERM: it ends cleanly
    with its report ("interrupted") and exit 143, not 0 (SIGINT → 130: the mapping above; one
    process start here, ~20 s of the serial live group)."""
    sig, want = signal.SIGTERM, 143
    out = tmp_path / "node"
    p = _master_node(tmp_path, out)
    try:
        deadline = time.monotonic() + 90
        while not (out / "master.json").exists() and time.monotonic() < deadline:
            assert p.poll() is None, p.communicate()[1].decode()[-2000:]
            time.sleep(0.1)  # its first checkpoint report: built and waiting
        assert (out / "master.json").exists(), "no report within 90 s"
        p.send_signal(sig)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert p.returncode == want, err.decode()[-2000:]
    assert json.loads((out / "master.json").read_text())["status"] == "interrupted"


@pytest.mark.parametrize("after", [0.3, 0.4, 0.8, 1.5])
def test_smms_node_interrupted_while_starting_exits_130_without_a_traceback(tmp_path, after):
    """SIGINT (a terminal's Ctrl-C reaches a node with its process group) while `smms node`
    still imports, loads the scenario and runs its checks — before it takes SIGINT over —
    exits 130 with one line, no traceback (a CI run's node log had a KeyboardInterrupt
    traceback from the step-size check; at ~0.4 s an interrupt inside a namedtuple's `eval`
    ended the process by SIGINT, −2, and one inside a dataclass's `__set_name__` came out as
    a RuntimeError with exit 1: smms.exitcodes)."""
    p = _master_node(tmp_path, tmp_path / "node")
    try:
        time.sleep(after)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert p.returncode == 130 and "Traceback" not in err.decode(), err.decode()[-2000:]

"""The pieces of a live run's safety, without processes: the health entries derived from node
reports (smms.live.health), the checkpoint journal (smms.live.journal), the run fingerprint
(smms.live.clocksync), the safe hold of AgentKernels, the e-stop command and the console's
refusal before START."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smms.live.health import derive_health, status_of
from smms.live.journal import journal_lines, read_reports
from smms.scenario import load_scenario


def _rep(name: str, **kw) -> dict:
    base = {"role": name.rstrip("0123456789"), "name": name, "tag": "", "status": "ok",
            "steps": 100, "channels": {}, "health": [], "running": False}
    return {**base, **kw}


def test_health_from_reports():
    sc = load_scenario("paper-etc", {"duration": 0.1})
    loop = {"steps": 1000, "deadline_misses": 30, "skipped": 0, "miss_fraction": 0.03}
    reps = {
        "master": _rep("master", loop=loop, channels={"smms/r/net/gw/pick": {
            "sent": 0, "received": 10, "rejected": {"stale": 5}}}, steps=1000),
        "gateway": _rep("gateway", instants=[[0.01 * i, i, [i % 3]] for i in range(100)],
            events=[[0.5, 1, "absent"], [0.9, 1, "rejoin"], [1.2, 2, "absent"]]),
        "slave1": _rep("slave1", running=True, checkpoint_t=0.4),
    }
    h = derive_health(sc, reports=reps, max_miss=0.01, expected=["master", "gateway",
                                                                 "slave1", "netem"])
    kinds = {(e["kind"], e["node"]): e for e in h}
    assert kinds[("no_report", "netem")]["severity"] == "failed"
    assert kinds[("node_lost", "slave1")]["severity"] == "degraded"
    assert kinds[("deadline_misses", "master")]["severity"] == "degraded"
    assert "stale" in {k for k, _ in kinds} and "picks_lost" in {k for k, _ in kinds}
    absent = [e for e in h if e["kind"] == "slave_absent"]
    assert [(e["node"], e["t"], e["until"]) for e in absent] == [("slave2", 0.5, 0.9),
                                                                ("slave3", 1.2, None)]
    assert status_of(h) == "failed"
    assert status_of([e for e in h if e["severity"] != "failed"]) == "degraded"
    assert status_of([]) == "ok"
    # the core nodes: a lost master fails the run
    h = derive_health(sc, {"master": _rep("master", running=True)})
    assert h[0]["kind"] == "node_lost" and h[0]["severity"] == "failed"


def test_journal_rebuilds_a_killed_nodes_report(tmp_path):
    """Checkpoints append only what is new; read_reports replays them; a torn last line
    (killed while writing) is left out."""
    rows = {"1": [[1.0], [2.0]]}
    rep = {"name": "slave1", "tag": "", "log_steps": [0, 10], "log_rows": rows,
           "final_state": {"1": [0.0]}}
    at: dict = {}
    lines = journal_lines(dict(rep, log_rows={"1": list(rows["1"])}), at, 0.5)
    rows["1"].append([3.0])
    lines += journal_lines(dict(rep, log_steps=[0, 10, 20], log_rows={"1": list(rows["1"])}),
                           at, 1.5)
    ck = dict(rep, log_steps=[], log_rows={"1": []}, running=True, checkpoint_t=1.5)
    (tmp_path / "slave1.json").write_text(json.dumps(ck))
    (tmp_path / "slave1.journal").write_text("\n".join(lines) + '\n{"f": "log_st')
    back = read_reports(tmp_path)["slave1"]
    assert back["log_steps"] == [0, 10, 20] and back["log_rows"]["1"] == [[1.0], [2.0], [3.0]]
    assert back["running"] is True


def test_fingerprint_names_the_resolved_scenario():
    from smms.live.clocksync import run_fingerprint

    a = run_fingerprint(load_scenario("paper-etc", {"duration": 1.0}))
    assert a == run_fingerprint(load_scenario("paper-etc", ["duration=1.0"]))
    assert a != run_fingerprint(load_scenario("paper-etc", {"duration": 1.0, "seed": 99}))
    assert a != run_fingerprint(load_scenario("paper-etc", {"duration": 2.0}))


@pytest.mark.parametrize("preset", ["paper-etc", "ur5-etc"])
def test_safe_hold_keeps_the_arm_still(preset):
    """AgentKernels.hold: from a moving state, the arm comes to rest (|q̇| < 0.05 rad/s; the
    master still feels the scenario's operator force) near where it was held, under gravity
    (the hold torque's Ĝ from θ̂), for the lane and the chain kernels."""
    from smms.sim.agents import AgentKernels

    sc = load_scenario(preset, {"duration": 2.0})
    kern = AgentKernels(sc)
    agents = list(range(sc.N + 1))
    kern.initialize(agents)
    for n in range(300):  # let the closed loop move first
        kern.step(n, agents)
        kern.step_end(agents)
        for k in agents:
            kern.take_update(k)
    q_hold = {k: kern.q(k) for k in agents}
    for n in range(300, 1800):
        kern.step(n, agents)
        kern.step_end(agents)
        for k in agents:
            kern.hold(k, q_hold[k])
    for k in agents:
        dq = kern.state(k)[sc.n:2 * sc.n]
        assert np.all(np.abs(dq) < 0.05), (k, dq)
        # the spring κλ e balances the master's operator force with an offset (ur5: 0.10 rad)
        assert np.all(np.abs(kern.q(k) - q_hold[k]) < 0.15), (k, kern.q(k), q_hold[k])
        assert np.array_equal(kern.x(k), q_hold[k]) and not kern.dx(k).any()


def test_estop_command_and_refusal_before_start():
    from smms.console.commands import CommandError, Commands, validate

    assert validate({"cmd": "estop", "engaged": True}) == {"cmd": "estop", "engaged": True}
    with pytest.raises(CommandError, match="estop.engaged"):
        validate({"cmd": "estop", "engaged": 1})
    with pytest.raises(CommandError, match="required"):
        validate({"cmd": "estop"})

    class NoTransport:
        def raw_publisher(self, key):  # pragma: no cover - never reached when refused
            raise AssertionError("published before START")

    c = Commands(NoTransport(), "r1", b"k" * 32, ready=lambda: "the run has not started yet")
    with pytest.raises(CommandError, match="refused: the run has not started yet"):
        c.send({"cmd": "pause", "paused": True})
    assert c.sent == []

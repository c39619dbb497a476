"""Slave groups (``--slaves-per-process K``, :mod:`smms.live.slave_group`): K slaves stepped as
arrays in one process, one batched report per group and step. Lockstep equals ``smms run`` bit
for bit with groups (mixed with a single slave), the gateway's batch handling and compiled
TOD pick against the per-slave path, and a real-time group run whose lost group marks its
slaves.

Every live test starts and stops its own processes, bounds every wait and listens on 127.0.0.1
only; durations are short (2 shared cores)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
pytest.importorskip("mcap", reason="mcap is not installed (the 'live' extra)")

from smms.laws.network import tod_pick  # noqa: E402
from smms.live.gateway import Gateway, tod_pick_present  # noqa: E402
from smms.live.messages import (  # noqa: E402
    Kind,
    Sender,
    SessionKey,
    batch_rows,
    batch_x,
    decode,
)
from smms.live.run import LiveRun  # noqa: E402
from smms.live.slave_group import check_group  # noqa: E402
from smms.live.transport import expect_for  # noqa: E402
from smms.scenario import load_scenario  # noqa: E402
from smms.simulate import simulate  # noqa: E402

TIMEOUT = 90.0


def _same_as_run(res, preset: str, over: dict) -> None:
    e = simulate(load_scenario(preset, over))
    s = res.summary
    assert s["health"] == [] and s["status"] == "ok", s["health"]
    for f in ("control_updates", "transmissions", "tod_picks", "final_sync_error",
              "sync_error_rms", "min_inter_event", "steps"):
        assert s[f] == e.summary[f], f
    assert np.array_equal(res.final_state, e.final_state)
    assert np.array_equal(res.q, e.q) and np.array_equal(res.sync_max, e.sync_max)
    for f in ("t", "agent", "kind", "slave"):
        assert np.array_equal(res.events[f], e.events[f]), f


def _run_through(live: LiveRun):
    try:
        live.start()
        live.run_clock()
        live.wait(TIMEOUT)
    finally:
        live.close()
    return live.result()


@pytest.mark.parametrize("preset,over,k,names", [
    # groups (1, 2) and a single slave 3: batched and per-slave reports in one run; the held
    # model term (the logged τ is −Yθ̂ − κ r)
    ("paper-etc", {"duration": 0.3, "trigger.hold": "model"}, 2, {"slave1-2", "slave3"}),
    # N = 5 in groups of 3: (1, 2, 3), (4, 5); periodic, the P+d baseline (q sent, not x)
    ("e7-many-slaves", {"duration": 0.3, "plant.slave.count": 5, "scheme": "periodic",
                        "controller.kind": "pd"}, 3,
     {"slave1-3", "slave4-5"}),
    # every step a batch with the fired flags of each slave (the comm triggers decide)
    ("paper-etcom", {"duration": 0.3, "trigger.c_s": 0.001, "network.heartbeat": False}, 3,
     {"slave1-3"}),
    # 6-DOF chains (the robot-generic engine's agent state) in one group
    ("ur5-etc", {"duration": 0.2}, 2, {"slave1-2"}),
])
def test_lockstep_groups_equal_smms_run(tmp_path, preset, over, k, names):
    sets = [f"{a}={json.dumps(v)}" for a, v in over.items()]
    live = LiveRun(preset, sets, lockstep=True, nodes_dir=tmp_path / "nodes",
                   timeout=TIMEOUT, slaves_per_process=k, record=k == 2,
                   run=f"grp{k}{preset}")
    res = _run_through(live)
    _same_as_run(res, preset, over)
    if k == 2:  # recordings per slave; the group's batches in its first slave's
        from smms.live.recording import read_counts

        nd = tmp_path / "nodes"
        firsts = {int(n.removeprefix("slave").split("-")[0]) for n in names}
        for i in range(1, load_scenario(preset, sets).N + 1):
            c = read_counts(nd / f"slave{i}.mcap")
            assert c[f"/slave{i}/state"] == len(res.t), i
            assert c[f"/slave{i}/events"] == res.summary["control_updates"][i], i
            assert (c.get(f"/slave{i}/tx", 0) > 0) == (i in firsts), i
    nodes = res.summary["live"]["nodes"]
    assert {n for n in nodes if n.startswith("slave")} == names
    assert res.summary["live"]["rejected"] == {}


def test_batch_codec_route_and_gateway_rows():
    """A batch decodes to its rows on its first slave's key (misrouted on another); the
    gateway takes it as the same reports one by one; the compiled TOD pick over the present
    slaves equals tod_pick on their rows, ties to the lowest index."""
    key = SessionKey(bytes(range(32)))
    xs = np.array([[0.1, 0.2], [0.3, -0.4], [1.0, 2.0]])
    fired = np.array([False, True, False])
    snd = Sender(key, 3)
    chan = "smms/r/s/3/x"
    _, data = snd.encode(Kind.SLAVES, batch_x(xs, fired), t_send=1.0, channel=chan, step=7,
                         slave=2, count=3)
    m = decode(data, key, expect=expect_for(chan))
    assert m.kind == Kind.SLAVES and m.step == 7 and m.count == 3
    got, fl = batch_rows(m, 2)
    assert np.array_equal(got, xs) and np.array_equal(fl, fired)
    assert batch_rows(m, 3) is None  # not rows of n = 3
    assert decode(data, key, expect=expect_for("smms/r/s/4/x")).value == "misrouted"
    a, b = Gateway(6, 2), Gateway(6, 2)
    a.update_rows(2, xs, 0.5, np.array([True, True, False]))
    for i in (0, 1):
        b.update(2 + i, xs[i], 0.5)
    assert np.array_equal(a.latest, b.latest) and a.events == b.events
    rng = np.random.default_rng(1)
    for _ in range(200):
        xhat, lat = rng.normal(size=(7, 2)), rng.normal(size=(7, 2))
        lat[3] = lat[1] + xhat[3] - xhat[1]  # a tie between slaves 1 and 3
        q = rng.uniform(0.5, 2, size=7)
        pres = rng.random(7) < 0.6
        idx = np.flatnonzero(pres)
        want = -1 if idx.size == 0 else int(idx[tod_pick(
            np.ascontiguousarray(xhat[idx] - lat[idx]), np.ascontiguousarray(q[idx]))])
        assert tod_pick_present(xhat, lat, q, pres) == want


def test_group_too_large_is_bad_input():
    sc = load_scenario("e7-many-slaves", ["plant.slave.count=2000"])
    with pytest.raises(ValueError, match="--slaves-per-process 2000"):
        check_group(sc, 2000)
    check_group(sc, 1365)  # 1365 · 3 = 4095 values fit


def test_realtime_group_lost_marks_its_slaves(tmp_path):
    """A real-time run with slaves in groups of 2: the group process killed by SIGKILL is a
    ``node_lost`` naming both of its slaves, the gateway marks each of them absent (its own
    entry per slave), the other group goes on; the run is degraded, never ok or failed."""
    live = LiveRun("e7-many-slaves", ["duration=3.0", "plant.slave.count=4"],
                   nodes_dir=tmp_path / "nodes", timeout=TIMEOUT, slaves_per_process=2,
                   run="grplost")
    try:
        live.start()
        t = threading_run(live)
        deadline = time.monotonic() + TIMEOUT
        while live.t0 is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert live.t0 is not None
        time.sleep(1.6)  # a checkpoint of the group after the start (every 1 s)
        p = live.procs["slave3-4"]
        live.killed.discard("slave3-4")
        p.kill()  # a crash, not LiveRun.kill (on purpose): the coordinator must see a loss
        t.join(TIMEOUT)
        live.wait(TIMEOUT)
    finally:
        live.close()
    res = live.result()
    s = res.summary
    assert s["status"] == "degraded", s["health"]
    # the lost group's log rows up to its last checkpoint, read back from its binary journal
    assert (tmp_path / "nodes" / "slave3-4.log_rows.f64").exists()
    seen = np.isfinite(res.q[:, 3:5, 0])
    # rows from t = 0 up to its last checkpoint (how many depends on the load: a CI run kept
    # 17 before the kill at t0 + 1.6 s), none after it
    kept = int(np.argmin(seen.all(axis=1)))
    assert kept >= 5 and seen[:kept].all() and not seen[kept:].any(), kept
    assert np.isfinite(res.q[:, 1:3, 0]).all()  # the other group: every row
    from smms.live.recording import read_counts

    rows = len(json.loads((tmp_path / "nodes" / "slave1-2.json").read_text())["log_steps"])
    for i in (1, 2):  # the writer thread's state records, drained at the end
        assert read_counts(tmp_path / "nodes" / f"slave{i}.mcap")[f"/slave{i}/state"] == rows
    lost = [h for h in s["health"] if h["kind"] == "node_lost"]
    assert [h["node"] for h in lost] == ["slave3-4"] and lost[0]["slaves"] == [3, 4]
    absent = {h["node"] for h in s["health"] if h["kind"] == "slave_absent"}
    assert {"slave3", "slave4"} <= absent and not absent & {"slave1", "slave2"}


def threading_run(live: LiveRun):
    import threading

    t = threading.Thread(target=live.run_clock, daemon=True)
    t.start()
    return t


def test_binary_journal_replays_rows_and_cuts_a_torn_tail(tmp_path):
    """A killed group's checkpoint: its log rows come back per slave from the binary journal
    (cut to the log steps journaled and to whole blocks), the gateway's x̂ log as [step, x̂]."""
    from smms.live.journal import append_binary, read_reports

    blocks = np.arange(3 * 2 * 4, dtype=float).reshape(3, 2, 4)
    append_binary(tmp_path / "slave1-2.log_rows.f64", blocks[:2])
    append_binary(tmp_path / "slave1-2.log_rows.f64", blocks[2])
    with open(tmp_path / "slave1-2.log_rows.f64", "ab") as fh:
        fh.write(b"\0" * 12)  # a torn block
    rep = {"name": "slave1-2", "running": True, "log_steps": [], "log_rows": {"1": [], "2": []},
           "binary_journal": [{"field": "log_rows", "file": "slave1-2.log_rows.f64",
                               "layout": "per_key", "keys": ["1", "2"], "width": 4,
                               "steps_field": "log_steps"}]}
    (tmp_path / "slave1-2.json").write_text(json.dumps(rep))
    (tmp_path / "slave1-2.journal").write_text(
        json.dumps({"f": "log_steps", "k": "", "v": [0, 10]}) + "\n")
    got = read_reports(tmp_path)["slave1-2"]
    assert got["log_steps"] == [0, 10]  # the third block has no journaled step: cut
    assert got["log_rows"]["2"] == blocks[:2, 1].tolist()
    gw = {"name": "gateway", "running": True, "binary_journal": [
        {"field": "xhat_log", "file": "gateway.xhat_log.f64", "layout": "stepped", "width": 2}]}
    append_binary(tmp_path / "gateway.xhat_log.f64", np.array([[0, 1.5, 2.5], [10, 3, 4]]))
    (tmp_path / "gateway.json").write_text(json.dumps(gw))
    assert read_reports(tmp_path)["gateway"]["xhat_log"] == [[0, [1.5, 2.5]], [10, [3.0, 4.0]]]

"""The ROS 2 bridge (smms.live.ros2, issue 21): the safety rules of the operator input, the
operator force in the kernels, and a real-time live run seen and driven by an independent
Cyclone DDS peer process (tests/ros2_peer.py, its own ROS 2 IDL; no smms code) on loopback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from smms.live.messages import encode_signed_json, generate_key
from smms.live.ros2_link import OperatorInput

PEER = Path(__file__).with_name("ros2_peer.py")
CYCLONE_LO = """<CycloneDDS><Domain id="any"><General>
<Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast>
</General><Discovery><ParticipantIndex>auto</ParticipantIndex>
<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>"""


def _packet(key, seq, f, t=None):
    import time

    return encode_signed_json({"v": 1, "seq": seq, "t": time.time() if t is None else t,
                               "f": f, "stamp": 0.0}, key)


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_operator_input_clips_refuses_and_zeroes_a_stale_force():
    key, clock = generate_key(), FakeClock()
    op = OperatorInput(key, 2, max_force=5.0, watchdog=0.1, max_age=1.0, clock=clock)
    assert op.poll() is None  # nothing yet, nothing active
    op.on_packet(_packet(key, 10, [30.0, -2.0]))
    np.testing.assert_array_equal(op.poll(), [5.0, -2.0])  # clipped component-wise
    assert op.poll() is None  # unchanged: keep what is applied
    op.on_packet(_packet(key, 10, [1.0, 1.0]))  # the same seq again
    op.on_packet(_packet(generate_key(), 11, [1.0, 1.0]))  # another key
    op.on_packet(_packet(key, 12, [1.0]))  # wrong length
    op.on_packet(_packet(key, 13, [1.0, 1.0], t=0.0))  # sent long ago
    op.on_packet(b"\x00" * 8)
    assert op.rejected == {"truncated": 1, "forged": 1, "malformed": 1, "replayed": 1,
                           "stale": 1}
    clock.t = 0.05
    assert op.poll() is None
    clock.t = 0.2  # 0.2 s after the last accepted packet: zeroed once
    np.testing.assert_array_equal(op.poll(), [0.0, 0.0])
    assert op.poll() is None
    assert op.counts == {"received": 1, "applied": 1, "clipped": 1, "watchdog": 1}
    with pytest.raises(ValueError, match="--ros2-max-force"):
        OperatorInput(key, 2, max_force=0.0)


def test_domain_and_names():
    from smms.live.ros2 import domain_id
    from smms.live.ros2_messages import dds_topic, dds_type_name, ros_topic

    assert domain_id(7) == 7
    with pytest.raises(ValueError, match="--ros2-domain 300"):
        domain_id(300)
    os.environ["ROS_DOMAIN_ID"], old = "x", os.environ.get("ROS_DOMAIN_ID")
    try:
        with pytest.raises(ValueError, match=r"\$ROS_DOMAIN_ID 'x'"):
            domain_id()
    finally:
        if old is None:
            del os.environ["ROS_DOMAIN_ID"]
        else:
            os.environ["ROS_DOMAIN_ID"] = old
    assert dds_topic(ros_topic("a-1", "master", "joint_states")) == \
        "rt/smms/a_1/master/joint_states"
    assert dds_type_name("sensor_msgs/msg/JointState") == "sensor_msgs::msg::dds_::JointState_"


def _master_alone(sc, force=None):
    """The master's kernels alone (nothing received) over the run; ``force(t)``: the operator
    force held over the step starting at t (set_operator_force)."""
    from smms.sim.agents import AgentKernels

    kern = AgentKernels(sc)
    kern.initialize([0])
    kern.set_received(mean_slaves=np.zeros(sc.n))
    for n in range(sc.n_steps):
        if force is not None:
            kern.set_operator_force(force(n * sc.dt))
        kern.step(n, [0])
        kern.step_end([0], logging=False)
        kern.control_event(0, (n + 1) * sc.dt)
    return kern.state(0)


def _without_operator(preset: str, tmp_path: Path) -> str:
    """The preset's TOML without its [operator] table (a file in tmp_path)."""
    import re

    import smms

    text = (Path(smms.__file__).parent / "presets" / f"{preset}.toml").read_text()
    text = re.sub(r"(?ms)^\[operator\]\n.*?(?=^\[|\Z)", "", text)
    out = tmp_path / f"{preset}-no-operator.toml"
    out.write_text(text)
    return str(out)


@pytest.mark.parametrize("preset", ["paper-etc", "ur5-etc"])
def test_operator_force_enters_as_the_scenarios_pulse(preset, tmp_path):
    """set_operator_force(F) held over each step, F the scenario's pulse force at the step's
    midpoint, follows the engine's own per-stage pulse force (operator.kind = 'pulse') to
    O(dt²), while the force moves the master by far more: the sign, scale and joints of f_m
    are the engine's (planar2 lanes and serial chains)."""
    from smms.scenario import load_scenario

    preset = _without_operator(preset, tmp_path)
    base = load_scenario(preset, ["duration=0.2"])
    amp = np.linspace(2.0, -2.0, base.n)
    pulse = load_scenario(preset, ["duration=0.2", "operator.kind='pulse'",
                                   f"operator.amplitude={amp.tolist()}", "operator.t_on=0.0",
                                   "operator.width=0.2"])
    ref = _master_alone(pulse)
    free = _master_alone(base)
    got = _master_alone(base, lambda t: amp * np.sin(np.pi * (t + 0.5 * base.dt) / 0.2) ** 2)
    moved = np.abs(ref - free).max()
    assert moved > 1e-3
    assert np.abs(got - ref).max() < 1e-3 * moved
    zero = _master_alone(base, lambda t: np.zeros(base.n))
    np.testing.assert_allclose(zero, free, rtol=0, atol=1e-12)


def _dds_env(tmp_path: Path) -> dict[str, str]:
    """Cyclone DDS on loopback only (no multicast, the lo interface, unicast discovery to
    127.0.0.1) and a ROS_DOMAIN_ID of this test alone (parallel tests never meet)."""
    cfg = tmp_path / "cyclonedds.xml"
    cfg.write_text(CYCLONE_LO)
    dom = 1 + (os.getpid() * 31 + uuid.uuid4().int) % 200
    return {"CYCLONEDDS_URI": cfg.as_uri(), "ROS_DOMAIN_ID": str(dom)}


def _peer(mode: str, run: str, seconds: float, args: list[str], env: dict[str, str]):
    p = subprocess.Popen([sys.executable, str(PEER), mode, run, str(seconds), *args],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=env, text=True)
    line = p.stdout.readline()  # {"ready": true} once its DDS entities exist
    assert json.loads(line) == {"ready": True}, p.stderr.read()
    return p


def test_live_run_seen_and_driven_by_an_independent_ros2_peer(tmp_path, monkeypatch):
    """A real-time paper-etc run with the bridge: an independent DDS process receives every
    arm's sensor_msgs/JointState (ROS 2 names and type names, CDR) equal to the run's logged
    q, q̇, τ, and the virtual states and sync errors equal to the result's; another publishes
    a JointState effort that drives the master — clipped to --ros2-max-force, zeroed by the
    watchdog once it stops. Normal scheduling (no SCHED_FIFO nodes): on a loaded 2-core
    machine FIFO nodes starve the peers' DDS threads (docs/ros2.md)."""
    pytest.importorskip("cyclonedds", reason="the ros2 extra (cyclonedds) is not installed")
    from smms.live.ros2 import start_ros2
    from smms.live.run import LiveRun

    env = _dds_env(tmp_path)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    penv = {**os.environ, **env}
    run = f"ros{uuid.uuid4().hex[:8]}"
    agents = ["master", "slave1", "slave2", "slave3"]
    samples = tmp_path / "samples.jsonl"
    listener = _peer("listen", run, 120.0, [",".join(agents), str(samples)], penv)
    live = LiveRun("paper-etc", ["duration=1.5"], nodes_dir=tmp_path / "nodes", run=run,
                   timeout=30.0, rt_priority=0, rt_others_priority=0,
                   node_args=["--ros2", "--ros2-max-force", "4", "--ros2-watchdog", "0.1"])
    driver = None
    try:
        live.start()
        bridge = start_ros2(live)
        driver = _peer("drive", run, 5.0, ["30", "-2"], penv)
        try:
            assert bridge.wait_matched(20.0, list(bridge.matched())), bridge.matched()
            live.start_realtime()
            driver.stdin.write("go 0.6\n")  # f_m for ≈ 0.6 s, then the watchdog zeroes it
            driver.stdin.flush()
            live.finish_realtime()
            live.wait()  # the nodes' last states reach the bridge before it closes
        finally:
            bridge.close()
        res = live.result()
    finally:
        live.close()
        if driver is not None and driver.poll() is None:
            driver.kill()
    stats = bridge.stats()
    try:
        _, err = listener.communicate("stop\n", timeout=30)
    finally:
        if listener.poll() is None:
            listener.kill()
    assert listener.returncode == 0, err
    # the nodes run without SCHED_FIFO here (see above): deadline misses beyond --max-miss,
    # or a slave process stalled past the gateway's absent_after, make the run honestly
    # 'degraded'; nothing may be lost or failed, and every node ends its run
    assert res.summary["status"] in ("ok", "degraded"), res.summary.get("health")
    assert {h["kind"] for h in res.summary.get("health", [])} <= {
        "deadline_misses", "stale", "slave_absent"}, res.summary
    assert res.summary["steps"] == live.sc.n_steps, res.summary
    t0 = live.t0
    recs = [json.loads(line) for line in samples.read_text().splitlines()]
    topics = recs[-1]["topics"]
    for a in agents:
        assert topics[f"rt/smms/{run}/{a}/joint_states"] == "sensor_msgs::msg::dds_::JointState_"
    assert topics[f"rt/smms/{run}/sync_errors"] == "std_msgs::msg::dds_::Float64MultiArray_"
    t_log = np.round(res.t / res.scenario.dt).astype(int)
    row = {int(s): j for j, s in enumerate(t_log)}
    seen = dict.fromkeys(agents, 0)
    arrays = 0
    for r in recs[:-1]:
        tp = r["topic"].split("/")
        if tp[-1] == "joint_states":
            k = agents.index(tp[-2])
            step = round((r["sec"] + r["nanosec"] * 1e-9 - t0) / res.scenario.dt)
            j = row[step]
            assert r["name"] == ["joint1", "joint2"]
            assert r["position"] == res.q[j, k].tolist()
            assert r["velocity"] == res.dq[j, k].tolist()
            assert r["effort"] == res.tau[j, k].tolist()
            seen[tp[-2]] += 1
        elif tp[-1] in ("virtual_states", "sync_errors"):
            arrays += 1
    assert min(seen.values()) >= 0.8 * len(t_log), (seen, stats)  # best effort: most arrive
    assert arrays > len(t_log)
    sync = [r for r in recs[:-1] if r["topic"].endswith("sync_errors")]
    assert sync[0]["dims"] == [["slave", 3, 6], ["joint", 2, 2]]
    e_all = [(res.q[j, 0] - (res.q[j, 1:] - res.offsets[1:])).ravel().tolist()
             for j in range(len(t_log))]
    assert all(r["data"] in e_all for r in sync)
    virt = [r for r in recs[:-1] if r["topic"].endswith("virtual_states")]
    x_all = [res.x[j].ravel().tolist() for j in range(len(t_log))]
    assert all(r["data"] in x_all for r in virt)
    master = json.loads((tmp_path / "nodes" / "master.json").read_text())
    opf = master["operator_force"]
    sent = json.loads(driver.stdout.readline())["sent"]
    assert sent > 0 and stats["counts"]["operator_forwarded"] >= 0.9 * sent, (sent, stats)
    assert opf["received"] == stats["counts"]["operator_forwarded"]
    assert 1 <= opf["applied"] <= opf["received"] and opf["clipped"] == opf["applied"]
    # zeroed at the end (and also at any gap > 0.1 s between packets on a loaded machine)
    assert opf["watchdog"] >= 1 and opf["last"] == [0.0, 0.0] and not opf["active"]
    assert sum(opf["rejected"].values()) == 0


def test_ros2_bridge_node_command(tmp_path):
    """``smms node ros2-bridge``: joins the domain, waits for states, ends after --timeout
    without any (exit 0, its counters on stderr); a bad ROS_DOMAIN_ID is an error naming the
    variable, before any work."""
    pytest.importorskip("cyclonedds", reason="the ros2 extra (cyclonedds) is not installed")
    from smms.live.messages import write_key
    from smms.live.transport import free_port

    key_file = write_key(tmp_path / "k.hex", generate_key())
    base = [sys.executable, "-m", "smms.live", "node", "ros2-bridge", "paper-etc", "--run",
            f"b{uuid.uuid4().hex[:6]}", "--key-file", str(key_file), "--timeout", "0.5",
            "--listen", f"tcp/127.0.0.1:{free_port()}"]
    env = {**os.environ, **_dds_env(tmp_path)}
    p = subprocess.run(base, env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert f"DDS domain {env['ROS_DOMAIN_ID']}" in p.stderr
    assert '"operator_forwarded": 0' in p.stderr
    p = subprocess.run(base, env={**env, "ROS_DOMAIN_ID": "999"}, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "$ROS_DOMAIN_ID 999: must be in 0..232" in p.stderr  # bad input

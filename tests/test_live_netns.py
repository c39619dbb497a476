"""The documented multi-machine steps across two Linux network namespaces joined by a veth
pair (two "hosts" with their own IP stacks; root only): a router-mode ``smms node
coordinator``, the master, netem and gateway on host A, the three slaves on host B as
clients of A's router; ``smms merge`` of the copied node files. Lockstep equals ``smms
run``; a real-time run ends ``ok`` (or ``degraded`` by deadline misses only, on a loaded
machine) with every slave picked."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, timeout=20)


def _netns_or_skip(tag: str) -> tuple[str, str]:
    if os.geteuid() != 0:
        pytest.skip("ip netns needs root (CAP_SYS_ADMIN): the multi-host test runs as root only")
    if shutil.which("ip") is None:
        pytest.skip("the ip command (iproute2) is not installed")
    a, b = f"smms{tag}a", f"smms{tag}b"
    r = _ip("netns", "add", a)
    if r.returncode != 0:
        pytest.skip(f"ip netns add refused: {r.stderr.decode().strip()}")
    _ip("netns", "add", b)
    va, vb = f"v{tag}a"[:15], f"v{tag}b"[:15]
    steps = [("link", "add", va, "type", "veth", "peer", "name", vb),
             ("link", "set", va, "netns", a), ("link", "set", vb, "netns", b),
             ("-n", a, "addr", "add", "10.231.0.1/24", "dev", va),
             ("-n", b, "addr", "add", "10.231.0.2/24", "dev", vb),
             ("-n", a, "link", "set", va, "up"), ("-n", b, "link", "set", vb, "up"),
             ("-n", a, "link", "set", "lo", "up"), ("-n", b, "link", "set", "lo", "up")]
    for s in steps:
        r = _ip(*s)
        if r.returncode != 0:
            _ip("netns", "delete", a)
            _ip("netns", "delete", b)
            pytest.skip(f"ip {' '.join(s)}: {r.stderr.decode().strip()}")
    return a, b


def _run_two_hosts(tmp_path, lockstep: bool, duration: float):
    from smms.live.messages import generate_key, write_key
    from smms.live.run import child_env

    tag = f"{os.getpid() % 10000}{'l' if lockstep else 'r'}"
    a, b = _netns_or_skip(tag)
    key = write_key(tmp_path / "k.hex", generate_key())
    port = 7447
    router = f"tcp/10.231.0.1:{port}"
    run = f"ns{tag}"
    base = ["paper-etc", "--run", run, "--key-file", str(key), "--duration", str(duration),
            "--timeout", "180"] + (["--lockstep"] if lockstep else [])
    procs = []
    env = child_env()

    def node(ns: str, role: str, *extra: str) -> subprocess.Popen:
        out = tmp_path / ns
        out.mkdir(exist_ok=True)
        cmd = ["ip", "netns", "exec", ns, sys.executable, "-m", "smms.live", "node", role,
               *base, "--out", str(out), *extra]
        log = open(out / f"{role}{len(procs)}.stderr", "wb")  # noqa: SIM115
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
        log.close()
        procs.append(p)
        return p

    try:
        coord = node(a, "coordinator", "--mode", "router", "--listen", router)
        log = tmp_path / a / "coordinator0.stderr"
        deadline = time.monotonic() + 120
        while "waiting for" not in log.read_text() and time.monotonic() < deadline:
            assert coord.poll() is None, log.read_text()[-2000:]
            time.sleep(0.1)  # the router listens: clients fail at once if it does not yet
        for role in ("master", "netem", "gateway"):
            node(a, role, "--mode", "client", "--connect", router)
        for i in (1, 2, 3):
            node(b, "slave", "--mode", "client", "--connect", router, "--slaves", str(i))
        coord.wait(400)
        for p in procs:
            p.wait(200)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
        _ip("netns", "delete", a)
        _ip("netns", "delete", b)
    assert coord.returncode == 0, (tmp_path / a / "coordinator0.stderr").read_text()[-3000:]
    nodes = tmp_path / "nodes"  # the node files copied to one place, as the docs say
    nodes.mkdir()
    for ns in (a, b):
        for f in (tmp_path / ns).glob("*.json"):
            shutil.copy(f, nodes / f.name)
    out = tmp_path / "merged"
    r = subprocess.run([sys.executable, "-m", "smms.live", "merge", str(nodes), "--out", str(out),
                        "--no-plots", "--json"], capture_output=True, timeout=120, env=env)
    return r, out


def test_lockstep_across_two_hosts_equals_smms_run(tmp_path):
    from smms.scenario import load_scenario
    from smms.simulate import simulate

    r, out = _run_two_hosts(tmp_path, True, 0.2)
    assert r.returncode == 0, r.stderr.decode()[-3000:]
    s = json.loads(r.stdout)
    e = simulate(load_scenario("paper-etc", {"duration": 0.2}))
    assert s["status"] == "ok"
    for f in ("control_updates", "transmissions", "tod_picks", "final_sync_error"):
        assert s[f] == e.summary[f], f
    res = np.load(out / "result.npz")
    assert np.array_equal(res["final_state"], e.final_state)
    for f in ("t", "agent", "kind", "slave"):
        assert np.array_equal(res[f"events_{f}"], e.events[f]), f


def test_realtime_across_two_hosts_ends_ok(tmp_path):
    r, _ = _run_two_hosts(tmp_path, False, 2.0)
    s = json.loads(r.stdout) if r.stdout else None
    assert s is not None, r.stderr.decode()[-3000:]
    # a loaded machine may miss deadlines, starve the netem, or stall a slave past the
    # gateway's --absent-after (0.1 s): degraded, saying so — but no slave is absent for long
    assert {h["kind"] for h in s["health"]} <= {"deadline_misses", "netem_lag",
                                                 "slave_absent"}, s["health"]
    absent = [(h["until"] if h.get("until") is not None else 2.0) - h["t"]
              for h in s["health"] if h["kind"] == "slave_absent"]
    assert sum(absent) < 0.5, s["health"]
    assert r.returncode == (4 if s["health"] else 0)
    assert all(p > 0 for p in s["tod_picks"])
    assert all(abs(nd["clock"]["offset"]) < 0.01 for name, nd in s["live"]["nodes"].items()
               if nd.get("clock") and nd["clock"].get("offset") is not None)

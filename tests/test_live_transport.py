"""The live transport over real Zenoh on loopback (smms.live.transport, smms.live.netem):
two processes exchange authenticated messages with injected bad packets; the netem forwarder
delays and drops over Zenoh. Every wait is bounded; every session listens on 127.0.0.1."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")

from smms.laws.network import DelayModel  # noqa: E402
from smms.live.messages import (  # noqa: E402
    SENDER_NETEM,
    Kind,
    Message,
    Receiver,
    Sender,
    SessionKey,
    generate_key,
)
from smms.live.netem import Faults, Forwarder, Link, resigner  # noqa: E402
from smms.live.transport import (  # noqa: E402
    Keys,
    Transport,
    TransportConfig,
    free_port,
    loopback,
    mesh_configs,
)

CHILD = r"""
import json, os, sys, time
import numpy as np
from smms.live.messages import Kind, Sender, SessionKey, load_key
from smms.live.transport import Keys, Transport, TransportConfig

port, n_good = int(sys.argv[1]), int(sys.argv[2])
key = load_key()                                    # from $SMMS_KEY
keys = Keys("t-proc")
with Transport(TransportConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",),
                               data_qos="reliable")) as tr:  # an unpaced burst: every one
    pub = tr.raw_publisher(keys.slave_x(1))
    assert pub.wait_matching(10.0), "no subscriber"
    s = Sender(key, 1, clock=time.time)
    ch = keys.slave_x(1)  # packets are signed for the key they are published on
    forger = Sender(SessionKey(os.urandom(32)), 1, start_seq=2**62)
    rng = np.random.default_rng(0)
    bad = {"forged": 0, "replayed": 0, "truncated": 0, "random": 0, "stale": 0, "bad_magic": 0}
    last = None
    for k in range(n_good):
        msg, data = s.encode(Kind.SLAVE, np.array([k, 0.5 * k]), step=k, slave=0, channel=ch)
        pub.put(data)
        if k % 10 == 5:
            what = list(bad)[(k // 10) % len(bad)]
            if what == "forged":
                pkt = forger.encode(Kind.SLAVE, np.array([-1.0, -1.0]), step=-1, slave=0,
                                    channel=ch)[1]
            elif what == "replayed":
                pkt = last
            elif what == "truncated":
                pkt = data[: int(rng.integers(1, len(data)))]
            elif what == "random":
                pkt = bytes(rng.integers(0, 256, int(rng.integers(1, 120)), dtype=np.uint8))
            elif what == "stale":
                pkt = s.encode(Kind.SLAVE, np.array([-2.0, -2.0]), t_send=time.time() - 60.0,
                               step=-2, slave=0, channel=ch)[1]
            else:
                pkt = b"EVIL" + data[4:]
            pub.put(pkt)
            bad[what] += 1
        last = data
    time.sleep(0.2)
print(json.dumps(bad), flush=True)
"""


def test_two_processes_exchange_authenticated_messages_with_bad_packets():
    key = generate_key()
    port = free_port()
    keys = Keys("t-proc")
    n_good = 1000
    env = {**os.environ, "SMMS_KEY": key.hex()}
    with Transport(TransportConfig(listen=(loopback(port),))) as tr:
        rx = Receiver(key, max_age=5.0, window=64)
        sub = tr.subscriber(keys.slaves_x, rx)
        child = subprocess.Popen([sys.executable, "-c", CHILD, str(port), str(n_good)], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            got: list[Message] = []
            deadline = time.monotonic() + 30.0
            while len(got) < n_good and time.monotonic() < deadline:
                d = sub.recv(timeout=0.5)
                if d is not None:
                    assert d.key == keys.slave_x(1)
                    got.append(d.message)
            out, err = child.communicate(timeout=20.0)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(5)
        assert child.returncode == 0, err
        bad = json.loads(out.strip().splitlines()[-1])
        time.sleep(0.1)
        got += [d.message for d in sub.drain()]
    # every good message, once, in order; nothing bad got through
    assert [m.step for m in got] == list(range(n_good))
    assert all(np.array_equal(m.x, [k, 0.5 * k]) for k, m in enumerate(got))
    assert np.all(np.diff([m.seq for m in got]) > 0)  # (stale packets used seqs too)
    st = rx.stats()
    assert st["accepted"] == n_good
    assert st["forged"] == bad["forged"] and st["replayed"] == bad["replayed"]
    assert st["stale"] == bad["stale"]
    assert st["bad_magic"] + st["truncated"] + st["malformed"] \
        == bad["bad_magic"] + bad["truncated"] + bad["random"]
    assert rx.total_rejected == sum(bad.values()) == 100
    assert sub.callback_errors == 0


def test_netem_forwarder_over_zenoh_delays_and_drops():
    """A constant 30 ms link with 20 % loss between two keys: every delivered packet arrives
    no earlier than 30 ms after it was sent; the number delivered is what the link kept."""
    key = SessionKey(b"n" * 32)
    keys = Keys("t-netem")
    ports = [free_port(), free_port()]
    # the link's own loss is under test: no best-effort drop on a loaded machine (issue 21)
    cfg_a, cfg_b = mesh_configs(ports, data_qos="reliable")
    with Transport(cfg_a) as a, Transport(cfg_b) as b:
        link = Link(DelayModel("constant", 0.03, 0.0, value=0.03), Faults(loss=0.2), seed=4)
        forwarded: list[float] = []
        # the netem's hop: verify for m/x, re-sign as the netem for net/m/x
        resign = resigner(Receiver(key), Sender(key, SENDER_NETEM), keys.master_x,
                          keys.master_x_net)
        fwd = Forwarder(a, keys.master_x, keys.master_x_net, link,
                        on_forward=lambda t, data: forwarded.append(t), resign=resign)
        rx = Receiver(key)
        arrivals: list[tuple[float, Message]] = []
        b.subscriber(keys.master_x_net, rx,
                     callback=lambda m, k: arrivals.append((time.monotonic(), m)))
        pub = b.publisher(keys.master_x, Sender(key, 0, clock=time.monotonic))
        assert pub.wait_matching(10.0)
        fwd._pub.wait_matching(10.0)
        for k in range(200):
            pub.send(Kind.MASTER, np.array([float(k)]), step=k)
            time.sleep(0.001)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (link.stats.sent < 200 or link.pending
                                               or len(arrivals) < link.stats.delivered):
            time.sleep(0.02)
        fwd.close()
    lat = np.array([t - m.t_send for t, m in arrivals])
    assert link.stats.sent == 200
    assert len(arrivals) == 200 - link.stats.lost == link.stats.delivered == len(forwarded)
    assert forwarded == sorted(forwarded) and forwarded[0] >= 0.03
    assert 0.02 * 200 < link.stats.lost < 0.4 * 200
    assert lat.min() >= 0.03 - 1e-3           # never early
    assert np.median(lat) < 0.03 + 0.05        # and not absurdly late on a loaded machine
    steps = [m.step for _, m in arrivals]
    assert steps == sorted(steps)              # a constant delay keeps the order


def test_keys_and_config_validation():
    k = Keys("run-1")
    assert k.master_x == "smms/run-1/m/x" and k.slave_x(3) == "smms/run-1/s/3/x"
    assert k.gw_pick_net == "smms/run-1/net/gw/pick" and k.ctl("step") == "smms/run-1/ctl/step"
    with pytest.raises(ValueError, match="run name"):
        Keys("a/b")
    with pytest.raises(ValueError, match="run name"):
        Keys("**")
    with pytest.raises(ValueError, match="slave index 0"):
        k.slave_x(0)
    with pytest.raises(ValueError, match="--connect 'localhost:7447'"):
        TransportConfig(connect=("localhost:7447",))
    with pytest.raises(ValueError, match="--mode"):
        TransportConfig(mode="broker")
    cfg = json.loads(TransportConfig(listen=(loopback(7000),)).zenoh_config().get_json(
        "scouting/multicast/enabled"))
    assert cfg is False


def test_busy_listen_port_names_the_endpoint():
    port = free_port()
    with Transport(TransportConfig(listen=(loopback(port),))):
        with pytest.raises(RuntimeError, match=rf"--listen tcp/127.0.0.1:{port}.*cannot open"):
            Transport(TransportConfig(listen=(loopback(port),)))


def test_data_keys_are_best_effort_and_control_keys_reliable():
    """Issue 21: under the default ``realtime`` data QoS the value keys go best effort,
    dropping on congestion, at real-time priority; control keys (and every key under
    ``reliable``) stay reliable and blocking."""
    import zenoh

    from smms.live.transport import is_data_key

    k = Keys("q-1")
    data = [k.master_x, k.master_x_net, k.slave_x(12), k.gw_pick, k.gw_pick_net,
            "smms/q-1/ros/state/slave1-3"]
    ctl = [k.ctl("step"), k.ctl("done"), k.heartbeat("master"), "smms/q-1/ctl/op/target",
           "smms/q-1/stat/master", "smms/q-1/ros/operator", "smms/q-1/s/x/x"]
    assert all(is_data_key(s) for s in data) and not any(is_data_key(s) for s in ctl)
    with pytest.raises(ValueError, match="--data-qos 'fast'"):
        TransportConfig(data_qos="fast")
    for qos in ("realtime", "reliable"):
        with Transport(TransportConfig(listen=(loopback(free_port()),), data_qos=qos)) as tr:
            d, c = tr.raw_publisher(k.master_x)._pub, tr.raw_publisher(k.ctl("step"))._pub
            assert c.congestion_control == zenoh.CongestionControl.BLOCK
            assert c.reliability != zenoh.Reliability.BEST_EFFORT
            if qos == "realtime":
                assert d.congestion_control == zenoh.CongestionControl.DROP
                assert d.reliability == zenoh.Reliability.BEST_EFFORT
                assert d.priority == zenoh.Priority.REAL_TIME
            else:
                assert d.congestion_control == zenoh.CongestionControl.BLOCK


def test_free_port_picks_distinct_free_ports_in_its_range(monkeypatch):
    """free_port picks from SMMS_PORT_RANGE (default below the kernel's ephemeral range, where
    outgoing connections take their source ports), never a bound port, never one twice."""
    from smms.live import transport

    monkeypatch.delenv(transport.PORT_RANGE_ENV, raising=False)
    assert transport.port_range() == transport.DEFAULT_PORT_RANGE
    lo_eph = int(open("/proc/sys/net/ipv4/ip_local_port_range").read().split()[0])
    assert transport.DEFAULT_PORT_RANGE[1] < lo_eph
    import socket

    with socket.socket() as busy:  # the only other port of a 2-port range is taken
        busy.bind(("127.0.0.1", 0))
        taken = busy.getsockname()[1]
        monkeypatch.setenv(transport.PORT_RANGE_ENV, f"{taken}-{taken}")
        with pytest.raises(OSError, match="SMMS_PORT_RANGE"):
            free_port()
    monkeypatch.setenv(transport.PORT_RANGE_ENV, "21000-21063")
    ports = [free_port() for _ in range(20)]
    assert len(set(ports)) == 20 and all(21000 <= p <= 21063 for p in ports)
    for bad in ("21000", "9-80", "30000-20000", "x-y"):
        monkeypatch.setenv(transport.PORT_RANGE_ENV, bad)
        with pytest.raises(ValueError, match="SMMS_PORT_RANGE"):
            free_port()

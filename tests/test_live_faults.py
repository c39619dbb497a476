"""Kill and restart a slave process over real Zenoh: the gateway logic marks it absent after
its timeout, the protocol skips it, and the restarted process (a new incarnation with the same
sender id) rejoins without being refused as a replay. Dummy slaves publish counters only."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")

from smms.live.gateway import Gateway  # noqa: E402
from smms.live.messages import Receiver, generate_key  # noqa: E402
from smms.live.transport import Keys, Transport, TransportConfig, free_port, loopback  # noqa: E402

SLAVE = r"""
import sys, time
import numpy as np
from smms.live.messages import Kind, Sender, load_key
from smms.live.transport import Keys, Transport, TransportConfig

port, i = int(sys.argv[1]), int(sys.argv[2])
keys = Keys("t-faults")
with Transport(TransportConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",),
                               data_qos="reliable")) as tr:  # an unpaced burst: every one
    pub = tr.publisher(keys.slave_x(i), Sender(load_key(), i, clock=time.monotonic))
    pub.wait_matching(10.0)
    t_end = time.monotonic() + 30.0          # never outlives the test
    k = 0
    while time.monotonic() < t_end:
        pub.send(Kind.SLAVE, np.array([float(k), float(i)]), step=k, slave=i - 1)
        k += 1
        time.sleep(0.005)
"""


def _start(port: int, i: int, env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", SLAVE, str(port), str(i)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _run_instants(gw: Gateway, seconds: float, t0: float, tr_recv) -> list[int]:
    picks = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        tr_recv()
        picks += [f.slave for f in gw.instant(time.monotonic() - t0)]
        time.sleep(0.01)
    return picks


def test_killed_slave_is_skipped_and_rejoins():
    key = generate_key()
    env = {**os.environ, "SMMS_KEY": key.hex()}
    port = free_port()
    keys = Keys("t-faults")
    gw = Gateway(3, 2, "rr", absent_after=0.15)
    procs: list[subprocess.Popen] = []
    with Transport(TransportConfig(listen=(loopback(port),))) as tr:
        rx = Receiver(key)
        sub = tr.subscriber(keys.slaves_x, rx)
        t0 = time.monotonic()

        def pump() -> None:
            for d in sub.drain():
                gw.update(d.message.slave, d.message.x, time.monotonic() - t0)

        try:
            procs = [_start(port, i, env) for i in (1, 2, 3)]
            deadline = time.monotonic() + 20.0
            while not all(np.isfinite(gw.last_seen)) and time.monotonic() < deadline:
                pump()
                time.sleep(0.01)
            assert all(np.isfinite(gw.last_seen)), "slaves did not start"
            before = _run_instants(gw, 0.3, t0, pump)
            assert set(before) == {0, 1, 2}

            procs[1].kill()
            procs[1].wait(5)
            _run_instants(gw, 0.4, t0, pump)            # the timeout passes
            absent = _run_instants(gw, 0.3, t0, pump)
            assert absent and 1 not in absent and set(absent) == {0, 2}
            assert any(ev[1:] == (1, "absent") for ev in gw.events)

            procs[1] = _start(port, 2, env)               # same sender id, new incarnation
            deadline = time.monotonic() + 20.0
            while sum(ev[1:] == (1, "rejoin") for ev in gw.events) < 2 \
                    and time.monotonic() < deadline:
                pump()
                time.sleep(0.01)
            after = _run_instants(gw, 0.3, t0, pump)
            assert set(after) == {0, 1, 2}
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                p.wait(5)
    assert rx.rejected["replayed"] == 0          # the restart was not taken for a replay
    assert rx.accepted > 0 and rx.total_rejected == 0
    assert [kind for _, i, kind in gw.events if i == 1] == ["rejoin", "absent", "rejoin"]
    assert gw.skipped == 0

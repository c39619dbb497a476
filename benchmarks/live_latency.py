"""Per-message loopback latency of the live transport (Zenoh peer sessions on 127.0.0.1).

Measures the one-way latency of authenticated smms messages (encode + HMAC + Zenoh put →
Zenoh callback + decode + MAC check + replay window), from a publisher session to a
subscriber session, either in one process (two sessions) or across two processes. Send and
receive times are ``time.monotonic()``, which Linux shares between processes of one machine,
so the cross-process one-way latency is meaningful on loopback. Messages go out at a fixed
rate (default 1 kHz, the control-loop rate) so the numbers are those of paced traffic, not of
a burst. The machine's load average (``/proc/loadavg``) before and after is reported with the
numbers, since the machine may be shared.

Usage::

    python benchmarks/live_latency.py [--n 5000] [--rate 1000] [--dim 2] [--processes]
                                      [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from smms.live.messages import Kind, Receiver, Sender, generate_key, load_key
from smms.live.transport import Keys, Transport, TransportConfig, free_port, loopback

KEYS = Keys("bench")


def publish(port: int, n: int, rate: float, dim: int, key) -> None:
    """Connect to ``port`` and send ``n`` messages at ``rate`` per second."""
    with Transport(TransportConfig(listen=(), connect=(loopback(port),))) as tr:
        pub = tr.publisher(KEYS.master_x, Sender(key, 0, clock=time.monotonic))
        if not pub.wait_matching(10.0):
            raise SystemExit("live_latency: no subscriber matched within 10 s")
        time.sleep(0.2)
        x = np.linspace(0.0, 1.0, dim)
        period = 1.0 / rate
        t0 = time.monotonic()
        for k in range(n):
            due = t0 + k * period
            while (now := time.monotonic()) < due:
                if due - now > 2e-4:
                    time.sleep(due - now - 2e-4)
            pub.send(Kind.MASTER, x, step=k)
        time.sleep(0.3)


def loadavg() -> list[float]:
    """The 1, 5 and 15 min load averages (``/proc/loadavg``), or [] where there is none."""
    try:
        with open("/proc/loadavg") as f:
            return [float(v) for v in f.read().split()[:3]]
    except OSError:
        return []


def measure(n: int, rate: float, dim: int, processes: bool) -> dict:
    load_before = loadavg()
    key = generate_key()
    port = free_port()
    lat = np.full(n, np.nan)
    with Transport(TransportConfig(listen=(loopback(port),))) as tr:
        rx = Receiver(key)

        def on_msg(msg, _key):
            lat[msg.step] = time.monotonic() - msg.t_send

        tr.subscriber(KEYS.master_x, rx, callback=on_msg)
        if processes:
            env = {**os.environ, "SMMS_KEY": key.hex()}
            child = subprocess.run(
                [sys.executable, __file__, "--child", str(port), "--n", str(n),
                 "--rate", str(rate), "--dim", str(dim)],
                env=env, timeout=60 + 2 * n / rate, capture_output=True, text=True)
            if child.returncode != 0:
                raise SystemExit(f"live_latency: publisher failed: {child.stderr}")
        else:
            publish(port, n, rate, dim, key)
        time.sleep(0.2)
    got = lat[np.isfinite(lat)]
    us = got * 1e6
    return {"transport": "zenoh peer, tcp/127.0.0.1", "processes": 2 if processes else 1,
            "messages": n, "received": int(got.size), "rate_hz": rate, "dim": dim,
            "latency_us_p50": float(np.percentile(us, 50)),
            "latency_us_p99": float(np.percentile(us, 99)),
            "latency_us_max": float(us.max()), "rejected": rx.total_rejected,
            "load_before": load_before, "load_after": loadavg()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000, help="messages to send")
    ap.add_argument("--rate", type=float, default=1000.0, help="messages per second")
    ap.add_argument("--dim", type=int, default=2, help="length of x")
    ap.add_argument("--processes", action="store_true", help="publisher in a second process")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child is not None:
        publish(a.child, a.n, a.rate, a.dim, load_key())
        return
    res = measure(a.n, a.rate, a.dim, a.processes)
    if a.json:
        print(json.dumps(res))
        return
    print(f"{res['transport']}, {res['processes']} process(es), {res['received']}/"
          f"{res['messages']} messages of dim {res['dim']} at {res['rate_hz']:.0f} Hz: "
          f"one-way latency p50 {res['latency_us_p50']:.0f} µs, "
          f"p99 {res['latency_us_p99']:.0f} µs, max {res['latency_us_max']:.0f} µs "
          f"(load {'/'.join(map(str, res['load_before']))})")


if __name__ == "__main__":
    main()

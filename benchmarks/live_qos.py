"""The live transport's data QoS (issue 21, item 3): ``realtime`` (best effort, congestion
control *drop*, real-time priority, express) against ``reliable`` (reliable, *block*), on a
data key between two Zenoh sessions on loopback (tcp or udp).

Two cases, each for both QoS settings:

- **paced**: ``--n`` values at ``--rate`` per second to a prompt subscriber: one-way latency
  p50/p99/max, delivered/sent, and the publisher's ``put`` time p99/max;
- **congested**: the same to a subscriber that takes ``--slow-ms`` per value (a consumer
  slower than the sender): how many are delivered, how old they are when they arrive (a queued
  value ages; a dropped one does not), and how long ``put`` blocked the sender (its longest
  call and the sum) — the sender is a control loop, a blocked put is a missed deadline.

Times are ``time.monotonic`` in one process (the sessions are separate). The load average is
printed with the numbers.

Usage::

    python benchmarks/live_qos.py [--n 3000] [--rate 1000] [--size 4096] [--slow-ms 2]
                                  [--link tcp|udp] [--json]
"""

from __future__ import annotations

import argparse
import json
import struct
import threading
import time

import numpy as np

from smms.live.transport import Keys, Transport, TransportConfig, free_port

KEY = Keys("qosbench").master_x  # a data key


def _ep(link: str, port: int) -> str:
    return f"{link}/127.0.0.1:{port}"


def run_case(qos: str, *, n: int, rate: float, size: int, slow_s: float,
             link: str) -> dict:
    """One case: ``n`` puts at ``rate``/s of ``size`` bytes; the subscriber sleeps
    ``slow_s`` per value."""
    port = free_port()
    sub_cfg = TransportConfig(listen=(_ep(link, port),), data_qos=qos)
    pub_cfg = TransportConfig(listen=(), connect=(_ep(link, port),), data_qos=qos)
    lat: list[float] = []
    done = threading.Event()
    with Transport(sub_cfg) as a, Transport(pub_cfg) as b:
        def on(data: bytes) -> None:
            (t_send, i) = struct.unpack_from("<dq", data)
            lat.append(time.monotonic() - t_send)
            if slow_s:
                time.sleep(slow_s)
            if i == n - 1:
                done.set()

        a.subscribe_raw(KEY, on)
        pub = b.raw_publisher(KEY)
        if not pub.wait_matching(10.0):
            raise SystemExit("live_qos: no subscriber matched within 10 s")
        time.sleep(0.3)
        pad = b"\0" * max(size - 16, 0)
        puts = np.zeros(n)
        t0 = time.monotonic()
        for i in range(n):
            due = t0 + i / rate
            while (d := due - time.monotonic()) > 0:
                time.sleep(d)
            s = time.monotonic()
            pub.put(struct.pack("<dq", s, i) + pad)
            puts[i] = time.monotonic() - s
        done.wait(5.0 + n * slow_s)
        time.sleep(0.2)
    la = np.asarray(lat) * 1e3
    return {"qos": qos, "link": link, "sent": n, "delivered": int(la.size),
            "latency_ms": {"p50": float(np.percentile(la, 50)) if la.size else None,
                           "p99": float(np.percentile(la, 99)) if la.size else None,
                           "max": float(la.max()) if la.size else None},
            "put_ms": {"p99": float(np.percentile(puts, 99) * 1e3),
                       "max": float(puts.max() * 1e3), "sum": float(puts.sum() * 1e3)},
            "send_s": float(time.monotonic() - t0)}


def fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--slow-ms", type=float, default=2.0)
    ap.add_argument("--link", choices=("tcp", "udp"), default="tcp")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    load0 = open("/proc/loadavg").read().split()[:3]
    rows = []
    for case, slow in (("paced", 0.0), ("congested", a.slow_ms * 1e-3)):
        for qos in ("reliable", "realtime"):
            r = run_case(qos, n=a.n, rate=a.rate, size=a.size, slow_s=slow, link=a.link)
            r["case"] = case
            rows.append(r)
    load1 = open("/proc/loadavg").read().split()[:3]
    if a.json:
        print(json.dumps({"rows": rows, "load": [load0, load1]}))
        return 0
    print(f"{a.n} values of {a.size} B at {a.rate:g}/s over {a.link}; congested: the "
          f"subscriber takes {a.slow_ms:g} ms per value; load {' '.join(load0)} → "
          f"{' '.join(load1)}")
    print("case       qos       delivered  latency p50/p99/max (ms)     put p99/max/sum (ms)")
    for r in rows:
        lt, pt = r["latency_ms"], r["put_ms"]
        print(f"{r['case']:<10} {r['qos']:<9} {r['delivered']:>5}/{r['sent']:<5} "
              f"{fmt(lt['p50'])} / {fmt(lt['p99'])} / {fmt(lt['max'])}       "
              f"{pt['p99']:.3f} / {pt['max']:.1f} / {pt['sum']:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

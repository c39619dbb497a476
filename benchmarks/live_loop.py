"""Timing of the real-time loop (smms.live.clock.RealtimeLoop) on this machine, without control
math: an empty step, and a step that publishes one authenticated message over Zenoh to a
subscriber in a second session (the communication part of a node's tick).

Usage::

    python benchmarks/live_loop.py [--dt 0.001] [--seconds 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from smms.live.clock import RealtimeLoop
from smms.live.messages import Kind, Receiver, Sender, generate_key
from smms.live.transport import Keys, Transport, free_port, mesh_configs


def run(dt: float, seconds: float) -> dict:
    n = int(round(seconds / dt))
    out = {"dt": dt, "steps": n}
    out["empty"] = RealtimeLoop(dt, lambda k, t: None).run(n).as_dict()
    key = generate_key()
    keys = Keys("bench-loop")
    a_cfg, b_cfg = mesh_configs([free_port(), free_port()])
    with Transport(a_cfg) as a, Transport(b_cfg) as b:
        rx = Receiver(key)
        b.subscriber(keys.master_x, rx, callback=lambda m, k: None)
        pub = a.publisher(keys.master_x, Sender(key, 0, clock=time.monotonic))
        pub.wait_matching(10.0)
        x = np.zeros(2)
        out["publish"] = RealtimeLoop(
            dt, lambda k, t: pub.send(Kind.MASTER, x, step=k)).run(n).as_dict()
        time.sleep(0.2)
        out["publish"]["received"] = rx.accepted
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=1e-3, help="loop period, s")
    ap.add_argument("--seconds", type=float, default=5.0, help="length of each run, s")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    res = run(a.dt, a.seconds)
    if a.json:
        print(json.dumps(res))
        return
    for name in ("empty", "publish"):
        s = res[name]
        print(f"{name:8s} {s['steps']} steps at {1 / a.dt:.0f} Hz: work p50 "
              f"{s['work_p50'] * 1e6:.0f} µs p99 {s['work_p99'] * 1e6:.0f} µs max "
              f"{s['work_max'] * 1e6:.0f} µs; start lateness p50 {s['late_p50'] * 1e6:.0f} µs "
              f"p99 {s['late_p99'] * 1e6:.0f} µs max {s['late_max'] * 1e6:.0f} µs; "
              f"deadline misses {s['deadline_misses']} ({100 * s['miss_fraction']:.2f} %)")


if __name__ == "__main__":
    main()

"""How the live runtime scales with the number of slaves (issue 21, item 4 "Scale").

Runs ``smms live e7-many-slaves`` in real time at 1 kHz for N slaves (``plant.slave.count``)
grouped ``--slaves-per-process K`` per process (K > 1: a slave group, :mod:`smms.live.slave_group`),
and reports per role (master, gateway, the slave processes pooled; the netem is event-driven)
the deadline misses — missed plus skipped steps, in % of the steps due, as the run's
``miss_fraction`` — and the loop work p50/p99 (the worst process of the role), with the run's
status, the load average before → after and the CPU steal time of the run (``/proc/stat``).
The targets of issue 21: N = 100 with < 1 % misses on the robot nodes, N = 30 with < 1 %
everywhere.

Usage::

    python benchmarks/live_scale.py [--n 10 30 100] [--k auto | K] [--duration 8]
                                    [--repeat 1] [--json] [--rt-priority 10]

``--k auto`` (default): K = min(50, ⌈N/2⌉), i.e. two slave processes up to N = 100.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time

ROBOT_ROLES = ("master", "slaves")


def loadavg() -> str:
    return " ".join(open("/proc/loadavg").read().split()[:3])


def steal_ticks() -> int:
    """CPU steal time so far (USER_HZ ticks, all CPUs): the hypervisor running others."""
    f = open("/proc/stat").readline().split()
    return int(f[8]) if len(f) > 8 else 0


def auto_k(N: int) -> int:  # noqa: N803 - the paper's N
    return min(50, math.ceil(N / 2))


def _roles(nodes: dict) -> dict:
    roles: dict[str, dict] = {}
    for name, nd in nodes.items():
        lp = nd.get("loop")
        if not lp:
            continue
        role = "slaves" if name.startswith("slave") else name
        r = roles.setdefault(role, {"procs": 0, "steps": 0, "misses": 0, "skipped": 0,
                                    "work_p50": [], "work_p99": []})
        r["procs"] += 1
        r["steps"] += int(lp.get("steps") or 0)
        r["misses"] += int(lp["deadline_misses"])
        r["skipped"] += int(lp.get("skipped") or 0)
        r["work_p50"].append(lp["work_p50"])
        r["work_p99"].append(lp["work_p99"])
    return {role: {"procs": r["procs"], "steps": r["steps"], "misses": r["misses"],
                   "skipped": r["skipped"],
                   "miss_pct": 100.0 * (r["misses"] + r["skipped"]) /
                   max(r["steps"] + r["skipped"], 1),
                   "work_p50_us": 1e6 * max(r["work_p50"]),
                   "work_p99_us": 1e6 * max(r["work_p99"])} for role, r in roles.items()}


def run(N: int, k: int, duration: float, rt: int) -> dict:  # noqa: N803 - the paper's N
    """One real-time run; per-role loop statistics from its summary."""
    with tempfile.TemporaryDirectory(prefix="smms-scale-") as d:
        cmd = [sys.executable, "-m", "smms.live", "live", "e7-many-slaves",
               "--set", f"plant.slave.count={N}", "--duration", repr(duration),
               "--slaves-per-process", str(k), "--no-record", "--json",
               "--rt-priority", str(rt), "--rt-others-priority", str(max(rt - 5, 0)),
               "--timeout", "120", "--run", f"scale{N}x{k}", "--out", f"{d}/out"]
        load0, st0 = loadavg(), steal_ticks()
        t = time.monotonic()
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=d, timeout=900)
        wall = time.monotonic() - t
        load1, st1 = loadavg(), steal_ticks()
    base = {"N": N, "K": k, "load": [load0, load1], "steal_ms": 10 * (st1 - st0),
            "wall_s": wall}
    if p.returncode not in (0, 3, 4):  # ok, interrupted, degraded
        return {**base, "error": p.stderr.strip().splitlines()[-3:]}
    s = json.loads(p.stdout)
    roles = _roles(s["live"]["nodes"])
    health = sorted({h["kind"] for h in s["health"]})
    return {**base, "status": s["status"], "health": health, "roles": roles}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10, 30, 100])
    ap.add_argument("--k", default="auto", help="slaves per process: auto (min(50, ⌈N/2⌉)) "
                                                "or a number")
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--repeat", type=int, default=1, help="runs per N (interleaved)")
    ap.add_argument("--rt-priority", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    ks = {N: auto_k(N) if a.k == "auto" else min(int(a.k), N) for N in a.n}
    rows = [run(N, ks[N], a.duration, a.rt_priority) for _ in range(a.repeat) for N in a.n]
    if a.json:
        print(json.dumps(rows))
        return 0
    print(f"e7-many-slaves, real time 1 kHz, {a.duration:g} s; misses = (missed + skipped) in "
          "% of the steps due; work = the loop's per-step work (the worst process of a role)")
    for r in rows:
        head = (f"N = {r['N']} (K = {r['K']}), load {r['load'][0]} → {r['load'][1]}, steal "
                f"{r['steal_ms']} ms")
        if "error" in r:
            print(f"{head}: failed: {r['error']}")
            continue
        print(f"{head}, status {r['status']} {r['health']}")
        for role, v in r["roles"].items():
            print(f"  {role:<8} ×{v['procs']:<3} misses {v['miss_pct']:6.2f} % ({v['misses']} + "
                  f"{v['skipped']} skipped of {v['steps']})   work p50 {v['work_p50_us']:5.0f} µs"
                  f"  p99 {v['work_p99_us']:5.0f} µs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How the live runtime scales with the number of slaves (issue 21, item 4 "Scale").

Runs ``smms live e7-many-slaves`` in real time at 1 kHz for N slaves (``plant.slave.count``)
grouped ``--slaves-per-process K`` per process, and reports per role (master, gateway, netem,
the slave processes aggregated) the deadline-miss fraction and the loop work p50/p99, with the
load average before and after each run. The targets of issue 21: N = 100 with < 1 % misses on
the robot nodes, N = 30 with < 1 % everywhere.

Usage::

    python benchmarks/live_scale.py [--n 10 30 100] [--k 5] [--duration 2] [--json]
                                    [--rt-priority 10]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time


def loadavg() -> str:
    return " ".join(open("/proc/loadavg").read().split()[:3])


def run(N: int, k: int, duration: float, rt: int) -> dict:  # noqa: N803 - the paper's N
    """One real-time run; returns per-role loop statistics from its summary."""
    with tempfile.TemporaryDirectory(prefix="smms-scale-") as d:
        cmd = [sys.executable, "-m", "smms.live", "live", "e7-many-slaves",
               "--set", f"plant.slave.count={N}", "--duration", repr(duration),
               "--slaves-per-process", str(k), "--no-record", "--json",
               "--rt-priority", str(rt), "--rt-others-priority", str(max(rt - 5, 0)),
               "--timeout", "120", "--run", f"scale{N}x{k}"]
        load0 = loadavg()
        t = time.monotonic()
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=d, timeout=900)
        wall = time.monotonic() - t
        load1 = loadavg()
    if p.returncode not in (0, 3):
        return {"N": N, "K": k, "error": p.stderr.strip().splitlines()[-3:], "load": [load0, load1]}
    s = json.loads(p.stdout)
    roles: dict[str, dict] = {}
    for name, nd in s["live"]["nodes"].items():
        lp = nd.get("loop")
        if not lp:
            continue
        role = "slaves" if name.startswith("slave") else name
        r = roles.setdefault(role, {"procs": 0, "steps": 0, "misses": 0, "work_p50": [],
                                    "work_p99": []})
        r["procs"] += 1
        r["steps"] += int(lp.get("steps", nd.get("steps", 0)) or 0)
        r["misses"] += int(lp["deadline_misses"])
        r["work_p50"].append(lp["work_p50"])
        r["work_p99"].append(lp["work_p99"])
    out = {}
    for role, r in roles.items():
        out[role] = {"procs": r["procs"],
                     "miss_pct": 100.0 * r["misses"] / max(r["steps"], 1),
                     "work_p50_us": 1e6 * max(r["work_p50"]),
                     "work_p99_us": 1e6 * max(r["work_p99"])}
    return {"N": N, "K": k, "status": s["status"], "roles": out, "wall_s": wall,
            "load": [load0, load1]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10, 30, 100])
    ap.add_argument("--k", type=int, default=5, help="slaves per process (default 5)")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--rt-priority", type=int, default=10)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = [run(N, min(a.k, N), a.duration, a.rt_priority) for N in a.n]
    if a.json:
        print(json.dumps(rows))
        return 0
    print(f"e7-many-slaves, real time 1 kHz, {a.duration:g} s, slaves per process {a.k}; "
          "misses in % of steps; work = the loop's per-step work (the worst process of a role)")
    for r in rows:
        if "error" in r:
            print(f"N = {r['N']}: failed: {r['error']} (load {r['load']})")
            continue
        print(f"N = {r['N']} (K = {r['K']}), status {r['status']}, load {r['load'][0]} → "
              f"{r['load'][1]}")
        for role, v in r["roles"].items():
            print(f"  {role:<8} ×{v['procs']:<3} misses {v['miss_pct']:6.2f} %   work p50 "
                  f"{v['work_p50_us']:7.0f} µs  p99 {v['work_p99_us']:7.0f} µs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

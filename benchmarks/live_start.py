"""Wall time of a short ``smms live`` run with its nodes forked from the preloaded server
(``--node-start fork``) and as fresh interpreters (``--node-start exec``), and their ratio.

Each repeat runs ``smms live SCENARIO --lockstep --duration D --no-plots --json`` as a process of
its own, alternating the two ways so a change in the machine's load hits both; the run's status
must be ``ok``. The machine's load average (``/proc/loadavg``) before and after is reported,
since the machine may be shared (docs/live.md, "How the nodes start").

Usage::

    python benchmarks/live_start.py [--scenario paper-etc] [--duration 0.3] [--repeat 3]
                                    [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time


def _load() -> float:
    try:
        with open("/proc/loadavg") as f:
            return float(f.read().split()[0])
    except OSError:
        return float("nan")


def one_run(scenario: str, duration: float, how: str) -> float:
    """Seconds of wall time of one ``smms live`` run (its status must be ok)."""
    smms = shutil.which("smms") or os.path.join(os.path.dirname(sys.executable), "smms")
    cmd = [smms, "live", scenario, "--lockstep", "--duration", repr(duration), "--no-plots",
           "--json", "--node-start", how]
    t = time.perf_counter()
    cp = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - t
    if cp.returncode != 0 or json.loads(cp.stdout)["status"] != "ok":
        raise SystemExit(f"live_start: {' '.join(cmd)} failed ({cp.returncode}):\n"
                         f"{cp.stderr[-2000:]}")
    return wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper-etc")
    p.add_argument("--duration", type=float, default=0.3)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    load0 = _load()
    walls: dict[str, list[float]] = {"exec": [], "fork": []}
    one_run(a.scenario, a.duration, "fork")  # the kernels in Numba's cache, both ways alike
    for _ in range(a.repeat):
        for how in ("exec", "fork"):
            walls[how].append(one_run(a.scenario, a.duration, how))
    out = {"scenario": a.scenario, "duration": a.duration, "repeat": a.repeat,
           "wall_s": {h: [round(w, 2) for w in ws] for h, ws in walls.items()},
           "median_s": {h: round(sorted(ws)[len(ws) // 2], 2) for h, ws in walls.items()},
           "load_before": load0, "load_after": _load(), "cpus": os.cpu_count()}
    out["exec_over_fork"] = round(out["median_s"]["exec"] / out["median_s"]["fork"], 2)
    if a.json:
        print(json.dumps(out))
    else:
        print(f"smms live {a.scenario} --lockstep --duration {a.duration:g}, "
              f"{a.repeat} runs each (load {load0:.2f} -> {out['load_after']:.2f}, "
              f"{out['cpus']} CPUs)")
        for h in ("exec", "fork"):
            print(f"  --node-start {h}: median {out['median_s'][h]:.2f} s  "
                  f"({', '.join(f'{w:.2f}' for w in walls[h])})")
        print(f"  exec / fork: {out['exec_over_fork']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())

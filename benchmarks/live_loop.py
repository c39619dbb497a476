"""Timing of the real-time loop (smms.live.clock.RealtimeLoop) on this machine.

Two kinds of measurement, each with the loop options given on the command line and the
machine's load average (``/proc/loadavg``) read before and after every run, since the machine
is shared:

- in process, without control math: an empty step, and a step that publishes one
  authenticated message over Zenoh to a subscriber in a second session (the communication
  part of a node's tick);
- ``--live SCENARIO``: the whole runtime, ``smms live SCENARIO --duration S --json
  --no-record`` (master, slaves, gateway, netem as processes), every node's loop built with
  the options given here (a ``sitecustomize`` on the children's ``PYTHONPATH`` sets them as
  the defaults of ``RealtimeLoop``; nothing else changes). It reports each node's loop.

``--repeat R`` runs everything R times; ``--configs FILE`` (a JSON list of option objects
with the keys ``spin_us``, ``gc``, ``priority``, ``others_priority``, ``catch_up``,
``label``) measures several loop configurations interleaved (configuration 1, 2, …, then
again), so that a change of load falls on all of them alike.

Usage::

    python benchmarks/live_loop.py [--dt 0.001] [--seconds 5] [--spin-us 0] [--gc freeze]
                                   [--priority P] [--others-priority Q] [--catch-up burst]
                                   [--repeat R] [--json]
    python benchmarks/live_loop.py --live paper-etc [--seconds 10] [--slaves-per-process K]
                                   [loop options] [--repeat R] [--configs FILE] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from smms.live.clock import RealtimeLoop
from smms.live.messages import Kind, Receiver, Sender, generate_key
from smms.live.transport import Keys, Transport, free_port, mesh_configs

#: sitecustomize for ``--live``: the options in SMMS_BENCH_LOOP become RealtimeLoop's defaults
_SITECUSTOMIZE = '''
import json as _json, os as _os
_opts = _json.loads(_os.environ.get("SMMS_BENCH_LOOP", "{}"))
if _opts:
    import smms.live.clock as _clock
    _init = _clock.RealtimeLoop.__init__
    def __init__(self, dt, step, **kw):
        _init(self, dt, step, **{**_opts, **kw})
    _clock.RealtimeLoop.__init__ = __init__
'''


def loadavg() -> list[float]:
    """The 1, 5 and 15 min load averages (``/proc/loadavg``), or [] where there is none."""
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return []


def cpu_ticks() -> dict[str, int]:
    """The machine's CPU time counters (``/proc/stat``, in clock ticks): busy, idle, steal
    (time the hypervisor ran something else while this VM's CPUs wanted to run)."""
    try:
        v = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return {}
    return {"busy": sum(v[:3]) + sum(v[5:7]), "idle": v[3] + v[4],
            "steal": v[7] if len(v) > 7 else 0}


def ticks_since(before: dict[str, int]) -> dict[str, int]:
    """CPU time counters since ``before`` (see :func:`cpu_ticks`)."""
    now = cpu_ticks()
    return {k: now[k] - before[k] for k in before if k in now}


def loop_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """RealtimeLoop keyword arguments of a configuration (keys as on the command line)."""
    kw: dict[str, Any] = {}
    if cfg.get("spin_us") is not None:
        kw["spin"] = float(cfg["spin_us"]) * 1e-6
    if cfg.get("gc") is not None:
        kw["gc_policy"] = cfg["gc"]
    if cfg.get("priority") is not None:
        kw["priority"] = int(cfg["priority"])
    if cfg.get("others_priority") is not None:
        kw["others_priority"] = int(cfg["others_priority"])
    if cfg.get("catch_up") is not None:
        kw["catch_up"] = cfg["catch_up"]
    return kw


def run_inprocess(dt: float, seconds: float, kw: dict[str, Any]) -> dict:
    """The empty step and the one-publish step, in this process."""
    n = int(round(seconds / dt))
    out: dict[str, Any] = {"dt": dt, "steps": n, "load_before": loadavg()}
    ticks = cpu_ticks()
    out["empty"] = RealtimeLoop(dt, lambda k, t: None, **kw).run(n).as_dict()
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
            dt, lambda k, t: pub.send(Kind.MASTER, x, step=k), **kw).run(n).as_dict()
        time.sleep(0.2)
        out["publish"]["received"] = rx.accepted
    out["load_after"] = loadavg()
    out["cpu_ticks"] = ticks_since(ticks)
    return out


def run_live(scenario: str, seconds: float, per_process: int, kw: dict[str, Any],
             site_dir: str) -> dict:
    """One ``smms live`` run with the loop options ``kw``; each node's loop timing."""
    env = {**os.environ, "SMMS_BENCH_LOOP": json.dumps(kw),
           "PYTHONPATH": os.pathsep.join([site_dir, os.environ.get("PYTHONPATH", "")])}
    smms = Path(sys.executable).with_name("smms")
    cmd = [str(smms), "live", scenario, "--duration", repr(seconds), "--json", "--no-record",
           "--slaves-per-process", str(per_process)]
    before, ticks = loadavg(), cpu_ticks()
    t = time.monotonic()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300 + 3 * seconds)
    out: dict[str, Any] = {"command": " ".join(cmd[1:]), "options": kw, "load_before": before,
                           "load_after": loadavg(), "cpu_ticks": ticks_since(ticks),
                           "elapsed_s": time.monotonic() - t,
                           "returncode": p.returncode}
    if p.returncode != 0:
        out["error"] = p.stderr[-2000:]
        return out
    s = json.loads(p.stdout)
    out["status"] = s["status"]
    out["sync_error_final"] = s.get("final_sync_error")
    out["nodes"] = {name: nd["loop"] for name, nd in s["live"]["nodes"].items() if nd["loop"]}
    out["latency_ms"] = {key.split("/", 2)[-1]: [round(ch["latency"][q] * 1e3, 3)
                                                 for q in ("p50", "p99")]
                         for key, ch in s["live"]["channels"].items() if ch.get("latency")}
    return out


def _us(v: float) -> str:
    return f"{v * 1e6:.0f}"


def print_live(res: dict) -> None:
    load = "/".join(f"{v:.2f}" for v in res["load_before"])
    print(f"{res.get('label', '')} {json.dumps(res['options'])} load {load}, CPU ticks "
          f"{res['cpu_ticks']}: {res.get('status', 'FAILED')}")
    if "error" in res:
        print("   ", res["error"].strip().splitlines()[-1:])
        return
    for name, lp in res["nodes"].items():
        m = lp.get("measures", {})
        print(f"    {name:<10} {lp['steps']:>6} steps  work p50/p99/max {_us(lp['work_p50'])}/"
              f"{_us(lp['work_p99'])}/{_us(lp['work_max'])} µs  late p99 {_us(lp['late_p99'])} "
              f"µs  misses {lp['deadline_misses']} ({100 * lp['miss_fraction']:.2f} %)  "
              f"cpu {lp.get('cpu_s', 0):.2f} s  {m.get('sched', '?')}/{m.get('gc', '?')}")


def print_inprocess(res: dict, dt: float) -> None:
    load = "/".join(f"{v:.2f}" for v in res["load_before"])
    for name in ("empty", "publish"):
        s = res[name]
        print(f"{name:8s} {s['steps']} steps at {1 / dt:.0f} Hz (load {load}): work p50 "
              f"{_us(s['work_p50'])} µs p99 {_us(s['work_p99'])} µs max {_us(s['work_max'])} µs;"
              f" start lateness p50 {_us(s['late_p50'])} µs p99 {_us(s['late_p99'])} µs max "
              f"{_us(s['late_max'])} µs; deadline misses {s['deadline_misses']} "
              f"({100 * s['miss_fraction']:.2f} %); cpu {s['cpu_s']:.2f} s")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=1e-3, help="loop period, s (in process)")
    ap.add_argument("--seconds", type=float, default=None,
                    help="length of each run, s (default 5; 10 with --live)")
    ap.add_argument("--spin-us", type=float, default=None, help="RealtimeLoop spin, µs")
    ap.add_argument("--gc", choices=("keep", "freeze", "off"), default=None,
                    help="RealtimeLoop gc_policy")
    ap.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority")
    ap.add_argument("--others-priority", type=int, default=None,
                    help="SCHED_FIFO priority of the process's other threads")
    ap.add_argument("--catch-up", choices=("burst", "skip"), default=None)
    ap.add_argument("--live", default=None, metavar="SCENARIO",
                    help="measure smms live SCENARIO instead of the in-process loops")
    ap.add_argument("--slaves-per-process", type=int, default=1, metavar="K")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each configuration")
    ap.add_argument("--configs", default=None, metavar="FILE",
                    help="JSON list of configurations (see the module docstring)")
    ap.add_argument("--json", action="store_true", help="print one JSON object per run")
    a = ap.parse_args(argv)
    cli = {"spin_us": a.spin_us, "gc": a.gc, "priority": a.priority,
           "others_priority": a.others_priority, "catch_up": a.catch_up}
    configs = json.loads(Path(a.configs).read_text()) if a.configs else [cli]
    seconds = a.seconds if a.seconds is not None else (10.0 if a.live else 5.0)
    with tempfile.TemporaryDirectory(prefix="smms-bench-") as site:
        Path(site, "sitecustomize.py").write_text(_SITECUSTOMIZE)
        for rep in range(a.repeat):
            for cfg in configs:
                kw = loop_kwargs(cfg)
                if a.live:
                    res = run_live(a.live, seconds, a.slaves_per_process, kw, site)
                else:
                    res = run_inprocess(a.dt, seconds, kw)
                    res["options"] = kw
                res.update(label=cfg.get("label", ""), repeat=rep)
                if a.json:
                    print(json.dumps(res), flush=True)
                elif a.live:
                    print_live(res)
                else:
                    print_inprocess(res, a.dt)


if __name__ == "__main__":
    main()

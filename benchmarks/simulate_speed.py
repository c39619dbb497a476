"""Microseconds per simulated base step (all agents) of ``smms.simulate.simulate`` on shipped
presets: best of ``--repeat`` after a warm-up run that compiles or loads the kernels.

Public API only (``smms.scenario.load_scenario``, ``smms.simulate.simulate``), so the same file
times an older tree too — the way issue 17's "speeds within 5 %" was checked against d971e38::

    git worktree add /tmp/old d971e38
    PYTHONPATH=/tmp/old/src SMMS_CACHE_DIR=/tmp/old-cache python benchmarks/simulate_speed.py
    python benchmarks/simulate_speed.py

(alternate the two a few times: the machine's load is printed with each line).
"""

from __future__ import annotations

import argparse
import json
import time

#: preset → simulated seconds (long enough that building the run and its Result is small)
PRESETS = {"paper-etc": 20.0, "paper-etcom": 20.0, "ur5-etc": 2.0}


def us_per_step(preset: str, duration: float, repeat: int) -> float:
    from smms.scenario import load_scenario
    from smms.simulate import simulate

    simulate(load_scenario(preset, {"duration": 0.01}))  # compile or load the kernels
    sc = load_scenario(preset, {"duration": duration})
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        simulate(sc)
        best = min(best, time.perf_counter() - t)
    return best / sc.n_steps * 1e6


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    a = p.parse_args(argv)
    import smms

    with open("/proc/loadavg") as f:
        load = f.read().split()[0]
    out = {name: round(us_per_step(name, d, a.repeat), 3) for name, d in PRESETS.items()}
    print(json.dumps({"smms": smms.__file__, "us_per_step": out, "load": load}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

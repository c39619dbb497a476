"""``make bench``: speed of the compiled engine against a plain-NumPy per-step loop.

Prints and (with ``--write PATH``) writes a Markdown report with

* robot-steps per second of one run (one core) per scheme for N = 3, 100, 10 000 slaves;
* the same scenario through the plain-NumPy loops (``benchmarks/numpy_loop.py``: per agent, and
  vectorised over agents) and the ratios;
* the fitted cost exponents in N and in duration (cost ∝ N^a, ∝ T^b);
* batched throughput (runs/s) and sweep throughput on a local Dask cluster, when available;
* the wall time of a second ``smms run`` of the default scenario (compile cache);
* machine and date.

A robot-step is one agent advanced by one base step ``dt`` (RK4, triggers, network).
"""

from __future__ import annotations

import argparse
import copy
import datetime as _dt
import importlib.util
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _numpy_loop():
    spec = importlib.util.spec_from_file_location("numpy_loop", ROOT / "benchmarks" /
                                                  "numpy_loop.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def scenario(scheme: str, N: int, duration: float, **over):
    """The default preset with N identical-shape slaves (cycled parameters), radius formation."""
    from smms.scenario import load_scenario

    base = load_scenario("paper-etc")
    slaves = base.data["plant"]["slaves"]
    return load_scenario("paper-etc", {
        "scheme": scheme, "duration": duration, "formation": {"radius": 0.2},
        "plant.slaves": [copy.deepcopy(slaves[i % len(slaves)]) for i in range(N)],
        "log.max_events": 100_000, **over})


def bench_engine(sc, repeats: int = 3) -> dict:
    """Best-of-``repeats`` engine time for scenario ``sc`` (after a warm-up that compiles)."""
    from smms.sim.build import build_state
    from smms.simulate import run_state

    st = build_state(sc)
    run_state(st, min(sc.n_steps, 10))
    best_wall = best_cpu = np.inf
    for _ in range(repeats):
        st = build_state(sc)
        c0 = time.process_time()
        w = run_state(st, sc.n_steps, progress=False)
        best_cpu = min(best_cpu, time.process_time() - c0)
        best_wall = min(best_wall, w)
    rs = (sc.N + 1) * sc.n_steps
    return {"robot_steps": rs, "wall_s": best_wall, "cpu_s": best_cpu,
            "rsps": rs / best_wall, "ns_per_robot_step": 1e9 * best_wall / rs}


def bench_numpy(sc, steps: int, per_agent: bool = False) -> dict:
    """A plain-NumPy loop on the same scenario (first ``steps`` steps): per agent and step,
    or (default) vectorised over the agents of each step."""
    mod = _numpy_loop()
    cfg = copy.deepcopy(sc.data)
    if cfg["gains"].get("theta0") == "zero":
        del cfg["gains"]["theta0"]
    steps = min(steps, sc.n_steps)
    res = mod.simulate_numpy(cfg, max_steps=steps, per_agent=per_agent)
    rs = (sc.N + 1) * res["steps"]
    return {"robot_steps": rs, "wall_s": res["wall_time_s"], "rsps": rs / res["wall_time_s"],
            "ns_per_robot_step": 1e9 * res["wall_time_s"] / rs}


def fit_exponent(xs, ys) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def cold_run_seconds() -> float:
    """Wall time of ``smms run`` of the default scenario in a fresh process (cache warm)."""
    cmd = [sys.executable, "-m", "smms.cli", "run", "--no-certify", "--json"]
    subprocess.run(cmd, capture_output=True, check=True)  # make sure the cache is warm
    t0 = time.perf_counter()
    subprocess.run(cmd, capture_output=True, check=True)
    return time.perf_counter() - t0


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba

    return (f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} cores; "
            f"Python {platform.python_version()}, NumPy {np.__version__}, Numba "
            f"{numba.__version__}")


def _subprocess_json(code: str, threads: int) -> dict:
    """Run ``code`` (which prints one JSON line) in a fresh process with ``threads`` threads."""
    import json

    env = {**os.environ, "NUMBA_NUM_THREADS": str(threads)}
    cp = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                        check=True, cwd=ROOT)
    return json.loads(cp.stdout.strip().splitlines()[-1])


_BIG_RUN = """
import json, sys
sys.path.insert(0, "benchmarks")
from run_all import scenario, bench_engine
sc = scenario("{scheme}", {N}, {dur})
print(json.dumps(bench_engine(sc, repeats=1)))
"""

_BATCH = """
import json, time, sys
sys.path.insert(0, "benchmarks")
from run_all import scenario
from smms.batch import run_many
runs = [scenario("etc", 3, 2.0).with_overrides({{"seed": s, "network.protocol": "random"}})
        for s in range({n})]
run_many(runs[:4])
t0 = time.perf_counter()
run_many(runs)
dt = time.perf_counter() - t0
print(json.dumps({{"runs": len(runs), "wall_s": dt, "steps": runs[0].n_steps}}))
"""

_SWEEP = """
import json, time, shutil, tempfile
from pathlib import Path
from smms.sweep import run_sweep
warm = Path(tempfile.mkdtemp())  # a first sweep so that the workers' compile cache is warm
run_sweep(Path("examples/sweeps/demo.toml"), out=warm, workers=2, progress=False, plots=False)
shutil.rmtree(warm)
out = Path(tempfile.mkdtemp())
t0 = time.perf_counter()
df = run_sweep(Path("examples/sweeps/large.toml"), out=out, workers=2, progress=False,
               plots=False)
dt = time.perf_counter() - t0
shutil.rmtree(out)
print(json.dumps({"runs": len(df), "wall_s": dt}))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, default=None, help="write the Markdown report here")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    args = ap.parse_args(argv)
    if os.environ.get("NUMBA_NUM_THREADS") != "1":
        # the single-run tables are one-core numbers: rerun this script with one thread
        env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
        return subprocess.call([sys.executable, *sys.argv], env=env)
    quick = args.quick
    lines: list[str] = []

    def out(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    out("# Performance")
    out()
    out(f"Generated by `make bench` (`benchmarks/run_all.py`) on "
        f"{_dt.date.today().isoformat()}; machine: {machine()}.")
    out()
    out("A robot-step is one agent (master or slave) advanced by one base step dt = 1 ms: RK4 on")
    out("plant, observer and adaptation, triggers, protocol and delayed channels. Scenario: the")
    out("default preset (planar2 arms, gravity on, sine delays, TOD) with N slaves. Single-run")
    out("numbers are on one core (`NUMBA_NUM_THREADS=1`), best of 3 runs (1 for N = 10 000),")
    out("wall clock, after a warm-up run that loads the compile cache.")
    out()
    out("The baselines are the two forms of `benchmarks/numpy_loop.py`, an independent")
    out("plain-NumPy implementation, on the first steps of the same scenario (they agree with")
    out("each other bit for bit and with the engine to 1e-7, tested):")
    out()
    out("* **per agent**: one Python iteration per step and per agent, the paper's per-agent")
    out("  equations on NumPy 2-vectors; its cost per robot-step does not depend on N;")
    out("* **vectorised**: one Python iteration per step, NumPy over all agents at once. Its")
    out("  interpreter overhead is shared by the agents, so it gets cheaper per robot-step as N")
    out("  grows, and the ratio against it shrinks accordingly.")
    out()
    sizes = [(3, 10.0), (100, 2.0)] + ([] if quick else [(10_000, 10.0)])
    if quick:
        sizes = [(3, 2.0), (100, 0.5)]
    out("## One run, one core: engine vs the plain-NumPy loops")
    out()
    out("| scheme | N | steps | engine robot-steps/s | ns / robot-step | per-agent NumPy"
        " robot-steps/s | ratio | vectorised NumPy robot-steps/s | ratio |")
    out("|---|---|---|---|---|---|---|---|---|")
    for scheme in ("etc", "etcom", "periodic"):
        for N, dur in sizes:
            sc = scenario(scheme, N, dur)
            e = bench_engine(sc, repeats=1 if N >= 10_000 else 3)
            np_steps = 200 if N >= 10_000 else (1000 if quick else 3000)
            vres = bench_numpy(sc, np_steps)
            pa_steps = max(2, min(np_steps, 12_000 // (N + 1)))
            pres = bench_numpy(sc, pa_steps, per_agent=True)
            out(f"| {scheme} | {N} | {sc.n_steps} | {e['rsps']:.3g} | "
                f"{e['ns_per_robot_step']:.0f} | {pres['rsps']:.3g} | "
                f"{e['rsps'] / pres['rsps']:.0f}× | {vres['rsps']:.3g} | "
                f"{e['rsps'] / vres['rsps']:.0f}× |")
    out()
    if not quick:
        out("## N = 10 000 slaves for 10 s (dt = 1 ms), both cores")
        out()
        out("| scheme | wall time | robot-steps/s |")
        out("|---|---|---|")
        for scheme in ("etc", "etcom", "periodic"):
            r = _subprocess_json(_BIG_RUN.format(scheme=scheme, N=10_000, dur=10.0), threads=2)
            out(f"| {scheme} | {r['wall_s']:.1f} s | {r['rsps']:.3g} |")
        out()
    out("## Growth")
    out()
    Ns = [10, 30, 100, 300, 1000, 3000] if not quick else [10, 30, 100]
    Ts = [1.0, 2.0, 4.0, 8.0] if not quick else [0.5, 1.0, 2.0]
    out("Least-squares exponents of wall time ∝ N^a (N = " + ", ".join(map(str, Ns))
        + "; 1 s) and ∝ T^b (N = 100; T = " + ", ".join(f"{t:g}" for t in Ts) + " s).")
    out("The agent kernel runs 4 (N ≤ 3) or 8 agents per SIMD block (`smms.sim.lanes`); "
        "the per-step")
    out("network and trigger bookkeeping is a fixed cost plus O(N) scans, so a ≤ 1.")
    out()
    out("| scheme | a (in N) | b (in duration) |")
    out("|---|---|---|")
    for scheme in ("etc", "etcom", "periodic"):
        tN = [bench_engine(scenario(scheme, N, 1.0), repeats=2)["wall_s"] for N in Ns]
        tT = [bench_engine(scenario(scheme, 100, T), repeats=2)["wall_s"] for T in Ts]
        out(f"| {scheme} | {fit_exponent(Ns, tN):.2f} | {fit_exponent(Ts, tT):.2f} |")
    out()
    out("## Many runs")
    out()
    nb = 32 if quick else 256
    r = _subprocess_json(_BATCH.format(n=nb), threads=2)
    out("`smms.batch.run_many` (each run on one of 2 threads, through the single run's "
        f"compiled kernels): "
        f"{r['runs']} runs (etc, N = 3, 2 s each) in {r['wall_s']:.2f} s → "
        f"{r['runs'] / r['wall_s']:.0f} runs/s, "
        f"{r['runs'] * 4 * r['steps'] / r['wall_s']:.3g} robot-steps/s.")
    out()
    if not quick:
        r = _subprocess_json(_SWEEP, threads=1)
        out(f"`smms sweep examples/sweeps/large.toml` on a local Dask cluster (2 worker "
            f"processes, 1 thread each; cluster start-up included, compile cache warm): "
            f"{r['runs']} runs (2 s each) in {r['wall_s']:.1f} s → "
            f"{r['runs'] / r['wall_s']:.0f} runs/s.")
        out()
    sys.path.insert(0, str(Path(__file__).parent))
    from bench_chain import report as chain_report

    chain_report(out, quick=quick)
    out("## Start-up")
    out()
    out(f"A second `smms run` of the default scenario (30 s simulated, fresh process, compile "
        f"cache warm, no figures): {cold_run_seconds():.2f} s wall. The first run after "
        "installation compiles the engine (about a minute on this machine) and caches it.")
    out()
    if args.write:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text("\n".join(lines) + "\n")
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

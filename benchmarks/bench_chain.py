"""Robot-generic engine speed: µs per robot-step for 6- and 7-DOF arms, a 10-slave Panda team
against real time, and the one-time compile of the chain engine (``make bench`` calls
:func:`report`; ``python benchmarks/bench_chain.py`` prints it)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def bench_preset(preset: str, duration: float, repeats: int = 3,
                 slave: dict | None = None) -> dict:
    """Best-of-``repeats`` wall time of ``preset`` on the robot-generic engine (one core);
    ``slave`` replaces the preset's slaves by one ``[plant.slave]`` table (``count`` = N)."""
    import tomllib

    from smms.scenario import apply_overrides, from_dict, preset_path
    from smms.sim.build import build_any
    from smms.simulate import run_state

    raw = tomllib.loads(preset_path(preset).read_text())
    if slave is not None:
        del raw["plant"]["slaves"]
        raw["plant"]["slave"] = slave
    sc = from_dict(apply_overrides(raw, {"duration": duration}))
    run_state(build_any(sc), 10)  # load the compile cache
    best = np.inf
    for _ in range(repeats):
        best = min(best, run_state(build_any(sc), sc.n_steps, progress=False))
    rs = (sc.N + 1) * sc.n_steps
    return {"preset": preset, "N": sc.N, "n": sc.n, "steps": sc.n_steps, "wall_s": best,
            "us_per_robot_step": 1e6 * best / rs, "realtime_factor": duration / best}


def versus_pinocchio(scheme: str, duration: float) -> tuple[float, float]:
    """(Pinocchio loop, engine) µs per robot-step on the same free-motion Panda scenario."""
    sys.path.insert(0, os.path.dirname(__file__))
    from pinocchio_loop import simulate_pinocchio

    from smms.scenario import load_scenario
    from smms.sim.build import build_any
    from smms.simulate import run_state

    sc = load_scenario("panda-etc-ideal", {"scheme": scheme, "operator": {"kind": "none"},
                                           "duration": duration, "network.backward": {
                                               "kind": "constant", "value": 0.08}})
    pl = simulate_pinocchio(sc)["us_per_robot_step"]
    run_state(build_any(sc), 10)
    wall = min(run_state(build_any(sc), sc.n_steps, progress=False) for _ in range(3))
    return pl, 1e6 * wall / ((sc.N + 1) * sc.n_steps)


def compile_seconds() -> float:
    """First run of ``smms run ur5-etc`` (1 s) with an empty Numba cache, in a fresh process."""
    with tempfile.TemporaryDirectory() as d:
        env = {k: v for k, v in os.environ.items()
               if k not in ("NUMBA_CACHE_DIR", "SMMS_NUMBA_CACHE")}
        env["SMMS_CACHE_DIR"] = d
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "smms.cli", "run", "ur5-etc", "--set",
                        "duration=1.0", "--json"], env=env, check=True, capture_output=True)
        return time.perf_counter() - t0


def report(out, quick: bool = False) -> None:
    """Write the Markdown section through ``out``."""
    dur = 2.0 if quick else 10.0
    out("## Serial chains (robot-generic engine), one core")
    out()
    out("Shipped presets (payload-heterogeneous slaves, armature, delays, operator), "
        f"{dur:g} s simulated, best of 3. A robot-step is one 6- or 7-DOF arm advanced by")
    out("dt = 1 ms: four RK4 stages of the Slotine–Li pass, Yᵀr, CRBA + Cholesky, then the")
    out("step-end controller outputs, triggers and network.")
    out()
    out("| preset | N | n | µs / robot-step | faster than real time |")
    out("|---|---|---|---|---|")
    for preset in ("panda-etc-ideal", "panda-etc", "panda-etcom", "ur5-etc"):
        r = bench_preset(preset, dur)
        out(f"| {preset} | {r['N']} | {r['n']} | {r['us_per_robot_step']:.1f} | "
            f"{r['realtime_factor']:.1f}× |")
    out()
    out("Against `benchmarks/pinocchio_loop.py` (the same closed loop in plain Python with every")
    out("dynamics quantity from Pinocchio per RK4 stage: `aba`, and the Slotine–Li regressor")
    out("polarized from `computeJointTorqueRegressor`; equal to the engine to 1e-12, tested), on")
    out("a free-motion Panda team (N = 3, constant delays), one core:")
    out()
    out("| scheme | Pinocchio loop µs / robot-step | engine µs / robot-step | ratio |")
    out("|---|---|---|---|")
    for scheme in ("etc", "etcom"):
        pl, en = versus_pinocchio(scheme, 0.2 if quick else 1.0)
        out(f"| {scheme} | {pl:.0f} | {en:.1f} | {pl / en:.0f}× |")
    if not quick:
        r = bench_preset("panda-etc", 60.0, repeats=1,
                         slave={"q0": [0.2, -0.5, 0.0, -1.9, 0.0, 1.5, 0.8], "count": 10,
                                "q0_spread": 0.2, "payload_mass": 0.5,
                                "payload_com": [0.0, 0.0, 0.05]})
        out()
        out(f"N = 10 Panda slaves, 60 s at dt = 1 ms: {r['wall_s']:.1f} s wall, "
            f"{r['realtime_factor']:.1f}× faster than real time "
            f"({r['us_per_robot_step']:.1f} µs per robot-step).")
        out()
        out(f"Compiling the robot-generic engine (first run with an empty cache, one process, "
            f"planar2 engine not needed): {compile_seconds():.0f} s, once for every robot "
            f"(the robot is data).")
    out()


if __name__ == "__main__":
    report(print, quick="--quick" in sys.argv)


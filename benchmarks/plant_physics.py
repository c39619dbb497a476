"""The numbers of docs/plants.md, "Unmodelled physics": friction, saturation and the sensor
model in both engines and on MuJoCo.

    PYTHONPATH=src python benchmarks/plant_physics.py [planar2|panda|mujoco ...]

* planar2: paper-etc's team (one arm model for every agent, so that the closed-form lanes and
  the robot-generic engine run the same plant) for 30 s, on both engines: controller updates
  per second and agent over the last 10 s (at rest) and the final sync error, ideal and with
  each unmodelled term; the sensor model on the robot-generic engine (planar2 as a DH table).
* panda: panda-etc-ideal against panda-etc (Franka's effort limits, Gaz et al.'s friction).
* mujoco: ur5-etc for 2 s through ``run_local`` with the smms plant and with MuJoCo.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def rates(res, t0: float) -> list[float]:
    """Controller updates per second of each agent after t0."""
    dur = res.scenario.data["duration"]
    return [round(float(np.sum(res.event_times("control", k) >= t0) / (dur - t0)), 1)
            for k in range(res.scenario.N + 1)]


def planar2_pair(extra: dict, duration: float):
    """paper-etc with every arm the master's, as planar2 (None with a sensor: the closed form
    has none) and as a DH chain, both with the ``[plant]`` keys ``extra``."""
    from test_chain import _planar2_dh

    from smms.scenario import from_dict, load_scenario

    raw = load_scenario("paper-etc", {"duration": duration}).data
    arms = [raw["plant"]["master"], *raw["plant"]["slaves"]]
    keep = ("q0", "dq0")
    dh = _planar2_dh(l1=arms[0]["l1"], l2=0.25,
                     **{k: arms[0][k] for k in ("m1", "m2", "lc1", "lc2", "I1", "I2")})
    plant_c = {"model": "planar2", "gravity": 9.81, "master": arms[0],
               "slaves": [{**arms[0], **{k: a[k] for k in keep}} for a in arms[1:]], **extra}
    plant_g = {"model": "dh", "gravity": 9.81, "dh": {**dh, "gravity_dir": [0.0, -1.0, 0.0]},
               "master": {k: arms[0][k] for k in keep},
               "slaves": [{k: a[k] for k in keep} for a in arms[1:]], **extra}
    base = {k: v for k, v in raw.items() if k != "plant"}
    closed = None if "sensor" in extra else from_dict({**base, "plant": plant_c})
    return closed, from_dict({**base, "plant": plant_g})


def planar2(duration: float = 30.0) -> dict:
    from smms.simulate import simulate

    out = {}
    for name, extra in {
            "ideal": {},
            "coulomb 0.1 N m (s = 0.01 rad/s)": {"friction": {"coulomb": 0.1, "smoothing": 0.01}},
            "viscous 0.05 N m s/rad": {"friction": {"viscous": 0.05}},
            "effort limit 1 N m": {"effort_limit": 1.0},
            "16-bit encoders": {"sensor": {"counts_per_rev": 65536}},
            "16-bit encoders + 1e-4 rad noise": {"sensor": {"counts_per_rev": 65536,
                                                            "noise": 1e-4}}}.items():
        closed, chain = planar2_pair(extra, duration)
        row = {}
        for engine, sc in (("lanes", closed), ("chain", chain)):
            if sc is not None:
                r = simulate(sc)
                row[engine] = {"updates_per_s": rates(r, duration - 10.0),
                               "final_sync": r.summary["final_sync_error"]}
        out[name] = row
        print(name, json.dumps(row), flush=True)
    return out


def panda() -> dict:
    from smms.scenario import load_scenario
    from smms.simulate import simulate

    out = {}
    for preset in ("panda-etc-ideal", "panda-etc"):
        r = simulate(load_scenario(preset))
        out[preset] = {"control_updates": r.summary["control_updates"],
                       "updates_per_s_50_60": rates(r, 50.0),
                       "final_sync": r.summary["final_sync_error"],
                       "limits": r.summary["plant"]["limits"]}
        print(preset, json.dumps(out[preset]), flush=True)
    return out


def mujoco() -> dict:
    from smms.scenario import load_scenario
    from smms.sim.agents import run_local
    from smms.simulate import simulate

    n, over = 6, {"duration": 2.0}
    out = {}
    ideal = run_local(load_scenario("ur5-etc", {**over, "plant.engine": "mujoco"}))
    combined = {"friction": {"viscous": 0.2, "coulomb": 0.3, "smoothing": 0.01},
                "effort_limit": [150.0, 150.0, 150.0, 1.0, 1.0, 1.0],
                "sensor": {"counts_per_rev": 65536, "noise": 1e-5}}
    for name, keys in {"ideal": {}, "viscous 0.5": {"friction": {"viscous": 0.5}},
                       "viscous 0.2 + coulomb 0.3 (s = 0.01)": {"friction": combined["friction"]},
                       "coulomb 0.3 (s = 0.001)": {"friction": {"coulomb": 0.3,
                                                                "smoothing": 0.001}},
                       "friction + wrist effort limit 1 N m + 16-bit encoders": combined}.items():
        plant = {f"plant.{k}": v for k, v in keys.items()}
        a = run_local(load_scenario("ur5-etc", {**over, **plant}))
        b = run_local(load_scenario("ur5-etc", {**over, **plant, "plant.engine": "mujoco"}))
        row = {"model_updates": a["control_updates"], "mujoco_updates": b["control_updates"],
               "same_transmissions": a["transmissions"] == b["transmissions"],
               "max_state_diff": float(np.max(np.abs(a["final_state"][:, :4 * n]
                                                     - b["final_state"][:, :4 * n]))),
               "moved_from_ideal_mujoco": float(np.max(np.abs(
                   b["final_state"][:, :4 * n] - ideal["final_state"][:, :4 * n])))}
        if keys is combined:
            s = simulate(load_scenario("ur5-etc", {**over, **plant}))
            row["simulate_equals_run_local"] = bool(np.array_equal(s.final_state,
                                                                   a["final_state"]))
            row["limits"] = s.summary["plant"]["limits"]
        out[name] = row
        print(name, json.dumps(row), flush=True)
    return out


if __name__ == "__main__":
    parts = sys.argv[1:] or ["planar2", "panda", "mujoco"]
    print(json.dumps({p: globals()[p]() for p in parts}, indent=1))

r"""The ``[plant]`` and ``[formation]`` sections: the robot model (a built-in, a URDF or DH
table), the master's and the slaves' arms (parameters, payloads, initial states, a slave
table with ``count``), the unmodelled physics each arm may carry (friction, sensors, effort
limits: :mod:`smms.plants.physics`) and the formation offsets γ_i."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from smms.robots import get_model
from smms.robots.base import model_names
from smms.scenario.values import (
    _check_keys,
    _choice,
    _compact,
    _fail,
    _int,
    _list,
    _num,
    _vec,
)

_ARM_KEYS_EXTRA = {"q0", "dq0"}
#: per-arm overrides of the plant's unmodelled physics (_parse_plant_physics)
_ARM_PHYSICS = {"friction", "sensor", "effort_limit"}
_FRICTION_KEYS = {"viscous": 0.0, "coulomb": 0.0, "smoothing": 0.01}
_SENSOR_KEYS = {"noise": 0.0, "counts_per_rev": 0, "seed": None}
_STOP_KEYS = {"stiffness": 1000.0, "damping": 10.0}
_PAYLOAD_KEYS = {"payload_mass", "payload_com", "payload_frame"}
_SLAVE_TABLE_EXTRA = {"count", "q0_spread"}


def _parse_arm(key: str, table: Any, model, extra: set[str] = frozenset()) -> dict:
    chain = not model.physical_keys
    allowed = set(model.physical_keys) | _ARM_KEYS_EXTRA | _ARM_PHYSICS | set(extra)
    if chain:
        allowed |= _PAYLOAD_KEYS
    elif isinstance(table, dict):
        for k in _PAYLOAD_KEYS & set(table):
            _fail(f"{key}.{k}", f"payloads are for serial-chain models (urdf, dh, shipped "
                  f"robots); a {model.name} arm sets its link parameters directly")
    table = _check_keys(key, table, allowed)
    out = {}
    if chain:
        mass = _num(f"{key}.payload_mass", table.get("payload_mass", 0.0), nonneg=True)
        com = _list(f"{key}.payload_com", table.get("payload_com", [0.0, 0.0, 0.0]), 3)
        if mass > 0 or "payload_mass" in table:
            out["payload_mass"] = mass
            out["payload_com"] = com.tolist()
        if "payload_frame" in table:
            frame = table["payload_frame"]
            if not isinstance(frame, str):
                _fail(f"{key}.payload_frame", f"must be a link name (got {frame!r})")
            try:
                model.desc.frame(frame)
            except ValueError as exc:
                _fail(f"{key}.payload_frame", str(exc))
            out["payload_frame"] = frame
    for k in model.physical_keys:
        if k not in table:
            _fail(f"{key}.{k}", "missing physical parameter")
        out[k] = _num(f"{key}.{k}", table[k], positive=not k.startswith("I"), nonneg=True)
    if "q0" not in table:
        _fail(f"{key}.q0", "missing initial joint positions")
    out["q0"] = _list(f"{key}.q0", table["q0"], model.n).tolist()
    out["dq0"] = _list(f"{key}.dq0", table.get("dq0", [0.0] * model.n), model.n).tolist()
    for k in set(extra) | _ARM_PHYSICS:
        if k in table:
            out[k] = table[k]
    return out


def _plant_model(plant: dict, base_dir: Path | None):
    """``plant.model`` (and its robot keys), ``plant.engine``, ``plant.substeps``: (model
    name, RobotModel, the resolved robot keys)."""
    model_name = _choice("plant.model", plant.get("model", "planar2"), model_names())
    robot_out: dict[str, Any] = {}
    if model_name != "planar2":
        from smms.robots.chain import model_from_plant

        model, robot_out = model_from_plant(model_name, plant, base_dir)
    else:
        for k in ("urdf", "dh", "lock", "tip", "armature"):
            if k in plant:
                _fail(f"plant.{k}", "used by serial-chain models (urdf, dh, shipped robots), "
                      "not by planar2")
        model = get_model(model_name)
    engine = _choice("plant.engine", plant.get("engine", "model"), ("model", "mujoco"))
    substeps = _int("plant.substeps", plant.get("substeps", 1), minimum=1)
    if engine == "mujoco" and model_name == "planar2":
        _fail("plant.engine", "'mujoco' builds the arm from a serial-chain description "
              "(model = urdf, dh or a shipped robot); planar2 is the closed form — describe "
              "it as model = 'dh' (two revolute links about z)")
    robot_out.update(engine=engine, substeps=substeps)
    return model_name, model, robot_out


def _parse_arms(plant: dict, model, ss_spread: np.random.SeedSequence, head: dict):
    """``plant.master`` and ``[[plant.slaves]]`` / ``[plant.slave]``: (resolved ``[plant]``
    starting with ``head``, the master's table, θ (A, p), q0 and q̇0 (A, n))."""
    rng = np.random.default_rng(ss_spread)
    if "master" not in plant:
        _fail("plant.master", "missing (the master arm's parameters)")
    master = _parse_arm("plant.master", plant["master"], model)
    if ("slaves" in plant) == ("slave" in plant):
        _fail("plant.slaves", "give either [[plant.slaves]] (a list) or [plant.slave] with "
              "count, not both and not neither")
    if "slaves" in plant:
        if not isinstance(plant["slaves"], list) or not plant["slaves"]:
            _fail("plant.slaves", "must be a non-empty list of tables")
        slaves = [_parse_arm(f"plant.slaves[{i}]", t, model)
                  for i, t in enumerate(plant["slaves"])]
        plant_out = {**head, "master": master, "slaves": slaves}
        slave_q0 = np.array([s["q0"] for s in slaves])
        slave_dq0 = np.array([s["dq0"] for s in slaves])
        slave_theta = np.array([model.theta(s) for s in slaves])
    else:
        st = _parse_arm("plant.slave", plant["slave"], model, extra=_SLAVE_TABLE_EXTRA)
        count = _int("plant.slave.count", st.get("count", 1), minimum=1)
        spread = _num("plant.slave.q0_spread", st.get("q0_spread", 0.0), nonneg=True)
        st["count"] = count
        st["q0_spread"] = spread
        plant_out = {**head, "master": master, "slave": st}
        base = np.array(st["q0"])
        slave_q0 = base + rng.uniform(-spread, spread, size=(count, model.n)) * (spread > 0)
        slave_dq0 = np.tile(st["dq0"], (count, 1))
        slave_theta = np.tile(model.theta(st), (count, 1))
    theta = np.vstack([model.theta(master), slave_theta])
    q0 = np.vstack([master["q0"], slave_q0])
    dq0 = np.vstack([master["dq0"], slave_dq0])
    return plant_out, master, theta, q0, dq0


def _physics_table(key: str, t: Any, spec: dict, n: int) -> dict:
    """A ``friction`` / ``sensor`` table: known keys, numbers ≥ 0 (smoothing > 0), compact."""
    t = _check_keys(key, t, set(spec))
    out: dict[str, Any] = {}
    for k, v in t.items():
        if k in ("counts_per_rev", "seed"):
            out[k] = _int(f"{key}.{k}", v, minimum=0)
        elif k == "noise":  # one σ_q for every joint (rad)
            out[k] = _num(f"{key}.{k}", v, nonneg=True)
        else:
            out[k] = _compact(_vec(f"{key}.{k}", v, n, nonneg=True, positive=k == "smoothing"))
    return out


def _parse_plant_physics(plant: dict, plant_out: dict, model, q0: np.ndarray) -> None:
    """``plant.effort_limit``, ``plant.joint_stops``, ``plant.friction``, ``plant.sensor`` and
    their per-arm overrides (:mod:`smms.plants.physics`) into ``plant_out``; q0 inside the
    position limits (serial chains), each error naming the key."""
    n = model.n
    desc = getattr(model, "desc", None)
    arms = [("plant.master", plant_out["master"])]
    if "slaves" in plant_out:
        arms += [(f"plant.slaves[{i}]", a) for i, a in enumerate(plant_out["slaves"])]
    else:
        arms.append(("plant.slave", plant_out["slave"]))
    for key, table in [("plant", plant)] + arms:
        out = plant_out if key == "plant" else table
        if table.get("effort_limit") is not None:
            v = table["effort_limit"]
            if v == "urdf":
                if desc is None:
                    _fail(f"{key}.effort_limit", "'urdf' reads the robot description's "
                          "limits (serial chains); planar2 takes a number or 2 values")
                bad = [j for j in range(n) if not desc.effort[j] > 0]
                if bad:
                    _fail(f"{key}.effort_limit", f"the description's effort limit of joint "
                          f"'{desc.joint_names[bad[0]]}' is {desc.effort[bad[0]]:g}; give "
                          "numbers instead")
                out["effort_limit"] = "urdf"
            else:
                out["effort_limit"] = _compact(_vec(f"{key}.effort_limit", v, n, positive=True))
        for name, spec in (("friction", _FRICTION_KEYS), ("sensor", _SENSOR_KEYS)):
            if table.get(name) is not None:
                out[name] = _physics_table(f"{key}.{name}", table[name], spec, n)
    if desc is None:
        for key, table in [("plant", plant)] + arms:
            if table.get("sensor") is not None:
                _fail(f"{key}.sensor", "the sensor model runs on the robot-generic engine; "
                      "describe the planar2 arm as model = 'dh' (two revolute links about z)")
    js = plant.get("joint_stops", False)
    if isinstance(js, dict):
        js = {**_STOP_KEYS, **{k: _num(f"plant.joint_stops.{k}", v, nonneg=True) for k, v in
                               _check_keys("plant.joint_stops", js, set(_STOP_KEYS)).items()}}
    elif js is True:
        js = dict(_STOP_KEYS)
    elif js is not False:
        _fail("plant.joint_stops", f"must be true, false or a table of stiffness, damping "
              f"(got {js!r})")
    if js and (desc is None or not np.any(np.isfinite(desc.lower) | np.isfinite(desc.upper))):
        _fail("plant.joint_stops", "needs position limits (a URDF's <limit>, or a DH table's "
              "lower/upper); this robot has none")
    if js:
        plant_out["joint_stops"] = js
    if desc is None:
        return
    for k, row in enumerate(q0):
        key = arms[min(k, len(arms) - 1)][0]
        for j in range(n):
            if not desc.lower[j] <= row[j] <= desc.upper[j]:
                _fail(f"{key}.q0[{j}]", f"{row[j]:g} is outside joint '{desc.joint_names[j]}'"
                      f"'s position limits [{desc.lower[j]:g}, {desc.upper[j]:g}]")


def _parse_formation(form: dict, N: int, n: int) -> tuple[dict, np.ndarray]:  # noqa: N803
    """``[formation]``: (resolved table, offsets γ (A, n), the master's row zero)."""
    if "offsets" in form and "radius" in form:
        _fail("formation", "give offsets or radius, not both")
    if "offsets" in form:
        off = form["offsets"]
        if not isinstance(off, list) or len(off) != N:
            _fail("formation.offsets", f"must be a list of N = {N} rows of {n} numbers")
        offs = np.array([_list(f"formation.offsets[{i}]", row, n) for i, row in enumerate(off)])
        if np.max(np.abs(offs.sum(axis=0))) > 1e-9 * max(1.0, float(np.abs(offs).max())):
            _fail("formation.offsets", f"must sum to zero over the slaves (Σγ_i = 0); sum = "
                  f"{offs.sum(axis=0).tolist()}")
        form_out = {"offsets": offs.tolist()}
    elif "radius" in form:
        radius = _num("formation.radius", form["radius"], nonneg=True)
        if N == 1 and radius > 0:
            _fail("formation.radius", "a single slave has offset zero (Σγ_i = 0)")
        phi = 2 * np.pi * np.arange(N) / N
        offs = np.zeros((N, n))
        offs[:, 0] = radius * np.cos(phi)
        offs[:, 1] = radius * np.sin(phi)
        offs[np.abs(offs) < 1e-15] = 0.0
        form_out = {"radius": radius}
    else:
        offs = np.zeros((N, n))
        form_out = {}
    offsets = np.vstack([np.zeros(n), offs])

    return form_out, offsets

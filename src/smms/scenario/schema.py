"""A JSON Schema (draft 2020-12) for scenario TOML files, generated from the validator's tables.

``smms schema > smms-scenario.schema.json`` lets editors with TOML schema support (for example
Taplo / "Even Better TOML": ``#:schema ./smms-scenario.schema.json`` on the first line of a
scenario, or a ``[[schema]]`` rule in ``.taplo.toml``) complete and check scenario keys.

Generated, not restated: the key sets and defaults come from the tables that
:func:`smms.scenario.from_dict` checks against (``_TOP``, ``_SECTIONS``, ``_DELAY_KEYS``,
``_DELAY_KIND_KEYS``, ``_WALL_KEYS``, ``_ARM_KEYS_EXTRA``, ``_PAYLOAD_KEYS``,
``_SLAVE_TABLE_EXTRA``), the choices from ``SCHEMES``, ``PROTOCOLS``, ``DELAY_KINDS`` and
``model_names()``, and the physical keys of each closed-form robot model from the model itself.
What this module adds is the JSON type and a description of every key (``_INFO``); a key that
the validator accepts and ``_INFO`` does not describe still appears in the schema (typed from its
default), and ``tests/test_schema.py`` fails until it is described.

The schema checks keys, types, ranges and the per-kind keys of the delay tables; rules that
involve several values (offsets summing to zero, ``h`` a multiple of ``dt``, shapes that depend
on N and n, the operator's per-kind keys) remain the validator's: ``smms run`` reports them.
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["scenario_schema", "schema_keys"]

_NUM: dict = {"type": "number"}
_POS: dict = {"type": "number", "exclusiveMinimum": 0}
_NONNEG: dict = {"type": "number", "minimum": 0}
_STR: dict = {"type": "string"}
_BOOL: dict = {"type": "boolean"}


def _list(item: dict, min_items: int = 1) -> dict:
    return {"type": "array", "items": item, "minItems": min_items}


def _or_list(item: dict) -> dict:
    """A number, or a list of them (per agent / per slave / per joint)."""
    return {"anyOf": [item, _list(item)]}


_NUMS = _list(_NUM)
_AGENT_JOINT_POS = {"anyOf": [_POS, _list(_POS), _list(_list(_POS))]}
_INT0 = {"type": "integer", "minimum": 0}
# the plant's unmodelled physics (smms.plants.physics; docs/plants.md "Unmodelled physics")
_FRICTION = {"type": "object", "additionalProperties": False, "properties": {
    "viscous": {**_or_list(_NONNEG), "description": "Viscous friction b per joint "
                                                    "[N m s/rad or N s/m]; default 0."},
    "coulomb": {**_or_list(_NONNEG), "description": "Coulomb friction level c per joint "
                                                    "[N m or N]; default 0."},
    "smoothing": {**_or_list(_POS), "description": "Smoothing velocity s of c tanh(q̇/s) "
                                                   "[rad/s or m/s]; default 0.01."}}}
_SENSOR = {"type": "object", "additionalProperties": False, "properties": {
    "noise": {**_NONNEG, "description": "Standard deviation σ_q of the noise on the q the "
                                        "controller reads, every joint [rad]."},
    "counts_per_rev": {**_INT0, "description": "Encoder counts per revolution (q quantized "
                                               "to 2π/counts); 0: not quantized."},
    "seed": {**_INT0, "description": "Seed of the noise (default: the scenario's seed)."}}}
_EFFORT = {"anyOf": [{"const": "urdf"}, _POS, _list(_POS)]}

# JSON type and description of every key, by dotted path ("[]": every item of an array).
_INFO: dict[str, tuple[dict, str]] = {
    # top level
    "name": (_STR, "Scenario name (used in outputs)."),
    "description": (_STR, "One line saying what the scenario is for."),
    "scheme": (_STR, "etc: Algorithm 1 (event-triggered control); etcom: Algorithm 2 "
                     "(event-triggered communication); periodic: the baseline."),
    "duration": (_POS, "Simulated time [s]; a whole multiple of dt."),
    "dt": (_POS, "Base step [s] (the haptic loop period)."),
    "log_dt": (_POS, "Logging period [s]; a whole multiple of dt."),
    "seed": ({"type": "integer", "minimum": 0}, "Seed of every random stream (initial spread, "
                                                 "random delays, random protocol)."),
    "plant": ({"type": "object"}, "The arms: model, gravity, master and slaves."),
    "formation": ({"type": "object"}, "Formation offsets γ_i of the slaves (Σγ_i = 0)."),
    "gains": ({"type": "object"}, "Controller, adaptation and virtual-system gains."),
    "trigger": ({"type": "object"}, "Control-trigger (σ, ε, ν) and communication-trigger "
                                    "(c, ε′, ν′) constants."),
    "network": ({"type": "object"}, "Protocol, interval h, TOD weights, delays."),
    "operator": ({"type": "object"}, "Operator force f on the master."),
    "environment": ({"type": "object"}, "Environment forces on the slaves (walls)."),
    "disturbance": ({"type": "object"}, "Disturbance torque d(t) = amplitude e^{-decay t} "
                                        "sin(2π frequency t + phase)."),
    "limits": ({"type": "object"}, "Torque saturation and the divergence cap."),
    "log": ({"type": "object"}, "What is logged and how much."),
    "controller": ({"type": "object"}, "The controller: the paper's adaptive one or the P+d "
                                       "baseline."),
    # plant
    "plant.model": (_STR, "Robot model: planar2 (closed form), urdf, dh or a shipped robot."),
    "plant.gravity": (_NUM, "Gravitational acceleration [m/s²]."),
    "plant.master": ({"type": "object"}, "The master arm."),
    "plant.slaves": ({"type": "array", "minItems": 1}, "The slave arms, one table each "
                                                       "([[plant.slaves]]); or [plant.slave]."),
    "plant.slave": ({"type": "object"}, "count identical slaves (instead of [[plant.slaves]])."),
    "plant.urdf": (_STR, "Path of a URDF file (model = 'urdf'), relative to the scenario."),
    "plant.dh": ({"type": "object"}, "Denavit–Hartenberg table (model = 'dh'): convention, "
                                     "links, name, gravity_dir."),
    "plant.lock": ({"type": "object", "additionalProperties": _NUM},
                   "Joints to lock: joint name = position [rad or m]."),
    "plant.tip": (_STR, "URDF models: the chain's end link; the chain from the root to it, "
                        "every other joint locked at plant.lock or 0 (a reduced model)."),
    "plant.armature": (_or_list(_NONNEG), "Reflected rotor inertia per joint [kg m²]."),
    "plant.effort_limit": (_EFFORT, "Effort limits: 'urdf' (the description's), a number or "
                                    "n values [N m or N]; the plant applies τ clipped to them."),
    "plant.joint_stops": ({"anyOf": [_BOOL, {
        "type": "object", "additionalProperties": False,
        "properties": {"stiffness": _NONNEG, "damping": _NONNEG}}]},
        "Stiff spring–dampers beyond the position limits: true (K = 1000 N m/rad, B = 10 "
        "N m s/rad) or {stiffness, damping}."),
    "plant.friction": (_FRICTION, "Friction in the plant only: b q̇ + c tanh(q̇/s) per joint "
                                  "(viscous, coulomb, smoothing); per arm too."),
    "plant.sensor": (_SENSOR, "Encoder model of the q the controller reads: noise, "
                              "counts_per_rev, seed; per arm too."),
    "friction": (_FRICTION, "This arm's friction (keys on top of plant.friction)."),
    "sensor": (_SENSOR, "This arm's sensor model (keys on top of plant.sensor)."),
    "effort_limit": (_EFFORT, "This arm's effort limits (instead of plant.effort_limit)."),
    "plant.engine": ({"type": "string", "enum": ["model", "mujoco"]},
                     "Who integrates the arms: the smms model (the compiled RK4 step) or MuJoCo "
                     "(live nodes and smms.sim.local.run_local; serial chains only)."),
    "plant.substeps": ({"type": "integer", "minimum": 1},
                       "MuJoCo steps per control period dt (plant.engine = 'mujoco')."),
    # arms
    "q0": (_NUMS, "Initial joint positions (n values) [rad]."),
    "dq0": (_NUMS, "Initial joint velocities (n values) [rad/s]; default zero."),
    "payload_mass": (_NONNEG, "Payload mass at the last link [kg] (serial chains)."),
    "payload_com": ({"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3},
                    "Payload centre of mass in the payload_frame link's frame (default the "
                    "last link's) [m] (serial chains)."),
    "payload_frame": (_STR, "The link whose frame payload_com is given in, e.g. a fixed tool "
                            "link such as tool0 (serial chains)."),
    "count": ({"type": "integer", "minimum": 1}, "Number of identical slaves N."),
    "q0_spread": (_NONNEG, "Slave q0 spread uniformly by ± this (seeded) [rad]."),
    # formation
    "formation.offsets": (_list(_NUMS), "N rows of n offsets γ_i (summing to zero) [rad]."),
    "formation.radius": (_NONNEG, "N offsets evenly spaced on a circle of this radius "
                                  "(first two joints) [rad]."),
    # gains
    "gains.kappa": (_AGENT_JOINT_POS, "Controller gain κ: a number, N + 1 values (per agent, "
                                      "master first), n values (per joint) or N + 1 rows of n."),
    "gains.lam": (_AGENT_JOINT_POS, "Error weight λ in r = q̇ + λe (shapes as kappa)."),
    "gains.Gamma": (_or_list(_NONNEG), "Adaptation gain Γ (a number or N + 1 values)."),
    "gains.alpha_m": (_POS, "Master virtual-system damping α_m."),
    "gains.alpha_s": (_or_list(_POS), "Slave virtual-system damping α_s (a number or N)."),
    "gains.beta_m": (_POS, "Master virtual-system coupling β_m."),
    "gains.beta_s": (_or_list(_POS), "Slave virtual-system coupling β_s (a number or N)."),
    "gains.theta0": ({"anyOf": [{"enum": ["zero", "true"]}, _NUMS]},
                     "Initial parameter estimates θ̂(0): 'zero', 'true' or p values."),
    # trigger
    "trigger.sigma": (_or_list(_POS), "Control-trigger constant σ (γ_z in the paper); κ > σ."),
    "trigger.epsilon": (_or_list(_NONNEG), "Control-trigger offset ε (of ε e^{-νt})."),
    "trigger.nu": (_or_list(_POS), "Control-trigger decay rate ν [1/s]."),
    "trigger.c_m": (_POS, "Master communication-trigger constant c_m (Theorem 2)."),
    "trigger.c_s": (_or_list(_POS), "Slave communication-trigger constant c_s (a number or N)."),
    "trigger.epsilon_c": (_NONNEG, "Communication-trigger offset ε′."),
    "trigger.nu_c": (_POS, "Communication-trigger decay rate ν′ [1/s]."),
    # network
    "network.protocol": (_STR, "Slave-to-master scheduling: tod (Try-Once-Discard), rr "
                               "(Round-Robin), random, all (unconstrained baseline)."),
    "network.h": (_POS, "Sampling period / maximum transmission interval h [s]; a multiple of "
                        "dt."),
    "network.Q": ({"anyOf": [_POS, _list(_POS), {"const": "certificate"}]},
                  "TOD weights Q_i (a number or N), or 'certificate' (from the LMIs)."),
    "network.heartbeat": (_BOOL, "etcom: a slave-side instant at least every h (Assumption 2)."),
    "network.hold_init": ({"enum": ["zero", "initial"]},
                          "Held value before the first arrival: zero or the initial state."),
    "network.forward": ({"type": "object"}, "Master → slaves delay T_m."),
    "network.backward": ({"type": "object"}, "Slaves → master delay T_s."),
    "trigger.kind": ({"enum": ["paper", "dynamic", "mixed", "regularized"]},
                     "Control-trigger family (Algorithm 1): paper, dynamic, mixed, regularized."),
    "trigger.comm_kind": ({"enum": ["paper", "dynamic", "mixed", "regularized"]},
                          "Communication-trigger family (Algorithm 2)."),
    "trigger.floor": (_NONNEG, "mixed control trigger: absolute floor added to the guard [N m]."),
    "trigger.tau_min": (_NONNEG, "regularized control trigger: minimum inter-event time [s]."),
    "trigger.lambda_eta": (_POS, "dynamic control trigger: decay λ_η of η [1/s]."),
    "trigger.theta_eta": (_POS, "dynamic control trigger: weight θ_η of the guard."),
    "trigger.floor_c": (_NONNEG, "mixed communication trigger: floor on |δ| [rad]."),
    "trigger.tau_min_c": (_NONNEG, "regularized communication trigger: minimum interval [s]."),
    "trigger.lambda_eta_c": (_POS, "dynamic communication trigger: decay λ_η [1/s]."),
    "trigger.theta_eta_c": (_POS, "dynamic communication trigger: weight θ_η."),
    "trigger.hold": ({"enum": ["torque", "model"]},
                     "What Algorithm 1 holds between controller events: torque (the whole "
                     "τ(t_k), the paper) or model (only Y θ̂(t_k); −κ r every step)."),
    "controller.kind": ({"enum": ["paper", "pd"]},
                        "paper (adaptive, the paper's) or pd (the P+d baseline: P on the "
                        "received positions, damping κ, gravity compensated; scheme periodic)."),
    "controller.gravity": ({"enum": ["true", "theta0", "none"]},
                           "P+d gravity compensation from the plant's θ, gains.theta0, or none."),
    "network.faults": ({"type": "object"}, "Packet faults of the live runtime's network "
                       "emulator (smms live; the simulator's channels are lossless)."),
    "network.faults.loss": ({"type": "number", "minimum": 0, "maximum": 1},
                            "Probability that a packet is lost."),
    "network.faults.duplicate": ({"type": "number", "minimum": 0, "maximum": 1},
                                 "Probability that a packet is delivered twice."),
    "network.faults.reorder": ({"type": "number", "minimum": 0, "maximum": 1},
                               "Probability that a packet is held back (reordered)."),
    "network.faults.corrupt": ({"type": "number", "minimum": 0, "maximum": 1},
                               "Probability that a packet's bytes are corrupted."),
    "network.faults.reorder_delay": (_POS, "Extra hold of a reordered packet [s]."),
    # delay tables
    "kind": (_STR, "Delay kind: none, constant, sine, random or trace."),
    "bound": (_NONNEG, "Delay bound d [s]."),
    "rate": ({"type": "number", "minimum": 0, "exclusiveMaximum": 1},
             "Delay-rate bound p (Ṫ ≤ p < 1)."),
    "value": (_NONNEG, "Constant delay [s] (≤ bound)."),
    "period": (_POS, "Sine period [s]."),
    "phase": (_NUM, "Sine phase [rad]."),
    "interval": (_POS, "Random walk: time between slope changes [s]."),
    "start": (_NONNEG, "Random walk: initial delay [s]."),
    "file": (_STR, "Trace: CSV of (time, delay), relative to the scenario file."),
    # operator
    "operator.kind": ({"enum": ["none", "spring", "pulse"]},
                      "none, spring (a spring-damper towards a moving target) or pulse."),
    "operator.stiffness": (_or_list(_NONNEG), "Spring stiffness (a number or n) [N m/rad]."),
    "operator.damping": (_or_list(_NONNEG), "Spring damping (a number or n) [N m s/rad]."),
    "operator.amplitude": (_or_list(_NUM), "Target amplitude (spring) [rad] or torque "
                                           "(pulse) [N m] (a number or n)."),
    "operator.frequency": (_NONNEG, "Target frequency [Hz] (spring)."),
    "operator.phase": (_or_list(_NUM), "Target phase (a number or n) [rad] (spring)."),
    "operator.center": (_NUMS, "Target centre (n values) [rad] (spring; default master q0)."),
    "operator.t_on": (_NONNEG, "Force on at [s]."),
    "operator.t_off": (_NONNEG, "Force off at [s] (spring; > t_on)."),
    "operator.width": (_POS, "Pulse width [s] (pulse)."),
    # environment
    "environment.walls": ({"type": "array"}, "Walls: one [[environment.walls]] table each "
                                             "(at most one per slave joint)."),
    "environment.walls[].slave": ({"type": "integer", "minimum": 1}, "Slave index (1..N)."),
    "environment.walls[].joint": ({"type": "integer", "minimum": 1}, "Joint index (1..n)."),
    "environment.walls[].position": (_NUM, "Wall position [rad]."),
    "environment.walls[].side": ({"enum": ["upper", "lower"]},
                                 "upper: pushes back above position; lower: below."),
    "environment.walls[].stiffness": (_POS, "Wall stiffness [N m/rad]."),
    "environment.walls[].damping": (_NONNEG, "Wall damping [N m s/rad]."),
    # disturbance
    "disturbance.amplitude": (_or_list(_NUM), "Amplitude (a number or n) [N m]."),
    "disturbance.frequency": (_NONNEG, "Frequency [Hz]."),
    "disturbance.decay": (_NONNEG, "Decay rate [1/s] (0: persistent)."),
    "disturbance.phase": (_NUM, "Phase [rad]."),
    "disturbance.agents": ({"anyOf": [{"enum": ["all", "master", "slaves"]},
                                      _list({"type": "integer", "minimum": 0})]},
                           "Who is disturbed: all, master, slaves or agent indices (0 = m)."),
    # limits and log
    "limits.tau_max": (_or_list(_POS), "Torque saturation per agent (a number or N + 1) [N m]."),
    "limits.divergence": ({"type": "number", "exclusiveMinimum": 0, "maximum": 1e6},
                          "A run stops as diverged beyond |q| > divergence [rad] (≤ 1e6)."),
    "log.agents": ({"anyOf": [{"enum": ["all", "default"]},
                              _list({"type": "integer", "minimum": 0})]},
                   "Logged agents: all, default (the first 17) or indices (0 = master)."),
    "log.max_events": ({"type": "integer", "minimum": 0}, "Event-log capacity."),
    "log.max_rows": ({"type": "integer", "minimum": 2}, "At most this many logged rows."),
}


def _typed_default(v: Any) -> dict:
    """A schema fragment from a default value (for keys ``_INFO`` does not describe)."""
    if isinstance(v, bool):
        return dict(_BOOL)
    if isinstance(v, int):
        return {"type": "integer"}
    if isinstance(v, float):
        return dict(_NUM)
    if isinstance(v, str):
        return dict(_STR)
    return {}


def _prop(path: str, default: Any = None, info_key: str | None = None) -> dict:
    frag, desc = _INFO.get(info_key or path, (_typed_default(default), ""))
    out = copy.deepcopy(frag)
    if desc:
        out["description"] = desc
    if default is not None and not isinstance(default, dict):
        out["default"] = default
    return out


def _table(path: str, keys: dict[str, Any]) -> dict:
    """A closed object with exactly ``keys`` (mapped to their defaults); ``path`` is the
    table's dotted path (``""``: top level), under which ``_INFO`` describes the keys."""
    props = {k: _prop(f"{path}.{k}" if path else k, d) for k, d in keys.items()}
    return {"type": "object", "properties": props, "additionalProperties": False}


def _arm(closed_form: dict[str, tuple[str, ...]], extra: set[str] = frozenset()) -> dict:
    """An arm table: every key any model accepts (physical keys of the closed-form models,
    ``_ARM_KEYS_EXTRA``, ``_PAYLOAD_KEYS``, ``extra``); which ones apply depends on the model
    (``allOf`` at the plant level)."""
    from smms import scenario as S

    keys: dict[str, Any] = {}
    for phys in closed_form.values():
        for k in phys:
            keys[k] = None
    for k in sorted(S._ARM_KEYS_EXTRA | S._PAYLOAD_KEYS | S._ARM_PHYSICS | set(extra)):
        keys[k] = None
    out = {"type": "object", "additionalProperties": False, "required": ["q0"],
           "properties": {}}
    for k in keys:
        if k in _INFO:
            out["properties"][k] = _prop(k, info_key=k)
        else:  # a physical parameter of a closed-form model
            models = [m for m, phys in closed_form.items() if k in phys]
            out["properties"][k] = {
                **copy.deepcopy(_NONNEG if k.startswith("I") else _POS),
                "description": f"Physical parameter {k} of the {', '.join(models)} model "
                               "(SI units; inertias I* ≥ 0, the others > 0)."}
    return out


def _delay_table(path: str) -> dict:
    from smms import scenario as S
    from smms.laws.network import DELAY_KINDS

    t = {"type": "object", "additionalProperties": False,
         "description": _INFO[path][1],
         "properties": {k: _prop(f"{path}.{k}", info_key=k) for k in sorted(S._DELAY_KEYS)}}
    t["properties"]["kind"]["enum"] = list(DELAY_KINDS)
    t["properties"]["kind"]["default"] = "none"
    rules = []
    for kind, used in S._DELAY_KIND_KEYS.items():
        cond: dict = {"properties": {"kind": {"const": kind}}}
        if kind != "none":
            cond["required"] = ["kind"]
        rules.append({"if": cond, "then": {"propertyNames": {"enum": sorted(used)}}})
    t["allOf"] = rules
    return t


def scenario_schema() -> dict:
    """JSON Schema (draft 2020-12) of a scenario TOML file.

    Generated from the validator's own tables in :mod:`smms.scenario` (see the module
    docstring); every table is closed (``additionalProperties: false``), so an unknown key
    fails, as it does in :func:`smms.scenario.from_dict`.

    Returns
    -------
    dict
        The schema, JSON-serializable (``json.dumps``).
    """
    from smms import scenario as S
    from smms.laws.network import PROTOCOLS
    from smms.robots import get_model
    from smms.robots.base import model_names

    names = list(model_names())
    closed_form: dict[str, tuple[str, ...]] = {}
    for name in names:
        try:
            phys = tuple(get_model(name).physical_keys)
        except (ValueError, KeyError, ImportError):  # a serial chain needs [plant] data
            continue
        if phys:
            closed_form[name] = phys

    top = _table("", S._TOP)
    top["properties"]["scheme"]["enum"] = list(S.SCHEMES)
    for sec, keys in S._SECTIONS.items():
        top["properties"][sec] = {**_table(sec, keys),
                                  "description": _INFO.get(sec, ({}, ""))[1]}
    plant = top["properties"]["plant"]
    plant["properties"]["model"]["enum"] = names
    plant["properties"]["master"] = {**_arm(closed_form), "description": _INFO["plant.master"][1]}
    plant["properties"]["slaves"] = {**_prop("plant.slaves"), "items": _arm(closed_form)}
    plant["properties"]["slave"] = {**_arm(closed_form, S._SLAVE_TABLE_EXTRA),
                                    "description": _INFO["plant.slave"][1]}
    plant["required"] = ["master"]
    plant["oneOf"] = [{"required": ["slaves"]}, {"required": ["slave"]}]
    arms = ("master", "slave")
    rules = []
    for name, phys in closed_form.items():
        cond: dict = {"properties": {"model": {"const": name}}}
        if name != S._SECTIONS["plant"]["model"]:
            cond["required"] = ["model"]
        arm_rule = {"required": ["q0", *phys],
                    "not": {"anyOf": [{"required": [k]} for k in sorted(S._PAYLOAD_KEYS)]}}
        rules.append({"if": cond, "then": {"properties": {
            **{a: arm_rule for a in arms}, "slaves": {"items": arm_rule}}}})
    others = [n for n in names if n not in closed_form]
    if closed_form and others:
        phys_all = sorted({k for p in closed_form.values() for k in p})
        chain_rule = {"not": {"anyOf": [{"required": [k]} for k in phys_all]}}
        rules.append({"if": {"required": ["model"], "properties": {"model": {"enum": others}}},
                      "then": {"properties": {**{a: chain_rule for a in arms},
                                              "slaves": {"items": chain_rule}}}})
    plant["allOf"] = rules
    form = top["properties"]["formation"]
    form["not"] = {"required": ["offsets", "radius"]}
    net = top["properties"]["network"]
    net["properties"]["protocol"]["enum"] = list(PROTOCOLS)
    for ch in ("forward", "backward"):
        net["properties"][ch] = _delay_table(f"network.{ch}")
    net["properties"]["faults"] = {**_table("network.faults", S._FAULT_KEYS),
                                   "description": _INFO["network.faults"][1]}
    walls = top["properties"]["environment"]["properties"]["walls"]
    walls["items"] = {**_table("environment.walls[]", dict.fromkeys(sorted(S._WALL_KEYS))),
                      "required": ["slave", "joint", "position"]}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://smms.invalid/smms-scenario.schema.json",
        "title": "smms scenario",
        "description": "A scenario file of smms (single-master multi-slave teleoperation). "
                       "Generated by smms.scenario.schema.scenario_schema() from the validator's "
                       "tables "
                       "(smms.scenario); cross-field rules are checked by the validator.",
        **top,
    }


def schema_keys(schema: dict, prefix: str = "") -> dict[str, set[str]]:
    """Keys of every table in ``schema``: ``{dotted path of the table: its property names}``.

    Paths: ``""`` (top level), ``"plant"``, ``"plant.slaves[]"`` (every item of an array of
    tables), ``"network.forward"``, ... .
    """
    out: dict[str, set[str]] = {}
    props = schema.get("properties")
    if isinstance(props, dict):
        out[prefix] = set(props)
        for k, sub in props.items():
            path = f"{prefix}.{k}" if prefix else k
            out.update(schema_keys(sub, path))
    items = schema.get("items")
    if isinstance(items, dict) and "properties" in items:
        out.update(schema_keys(items, f"{prefix}[]"))
    for alt in schema.get("anyOf", []):  # a value that may be a table (plant.joint_stops)
        if isinstance(alt, dict) and "properties" in alt:
            out.update(schema_keys(alt, prefix))
    return out

r"""The sections of a scenario: the schema (allowed keys and defaults) and one parser per
section (``[gains]``, ``[trigger]``, ``[network]``, ``[operator]``, ``[environment]``,
``[disturbance]``, ``[limits]``, ``[log]``; ``[plant]`` and ``[formation]`` in
:mod:`smms.scenario.plant`), which :func:`smms.scenario.from_dict` calls in order. The value
validators live in :mod:`smms.scenario.values`; both are re-exported here."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from smms.laws.control import CONTROLLER_KINDS, HOLDS
from smms.laws.network import DELAY_KINDS, PROTOCOLS, DelayModel, load_trace, random_walk_knots
from smms.laws.triggers import TRIGGER_KINDS
from smms.scenario.plant import (  # noqa: F401 - re-exported for smms.scenario
    _ARM_KEYS_EXTRA,
    _ARM_PHYSICS,
    _FRICTION_KEYS,
    _PAYLOAD_KEYS,
    _SENSOR_KEYS,
    _SLAVE_TABLE_EXTRA,
    _STOP_KEYS,
    _parse_arm,
    _parse_arms,
    _parse_formation,
    _parse_plant_physics,
    _physics_table,
    _plant_model,
)
from smms.scenario.values import (  # noqa: F401 - re-exported for smms.scenario
    MAX_STEPS,
    _agent_joint,
    _check_keys,
    _choice,
    _compact,
    _compact_aj,
    _fail,
    _int,
    _list,
    _multiple,
    _num,
    _steps,
    _vec,
)

SCHEMES = ("etc", "etcom", "periodic")
DEFAULT_PRESET = "paper-etc"


# --------------------------------------------------------------------------- schema
# Each section maps allowed keys to a default (None: required or derived).
_TOP = {"name": "scenario", "description": "", "scheme": "etc", "duration": 10.0,
        "dt": 1e-3, "log_dt": 0.01, "seed": 0}
_SECTIONS = {
    "plant": {"model": "planar2", "gravity": 9.81, "master": None, "slaves": None,
              "slave": None, "urdf": None, "dh": None, "lock": None, "tip": None,
              "armature": None,
              "engine": "model", "substeps": 1,
              # the plant's unmodelled physics (smms.plants.physics; _parse_plant_physics)
              "effort_limit": None, "joint_stops": False, "friction": None, "sensor": None},
    "formation": {"offsets": None, "radius": None},
    "gains": {"kappa": 5.0, "lam": 1.5, "Gamma": 1.0, "alpha_m": 8.0, "alpha_s": 8.0,
              "beta_m": 4.0, "beta_s": 4.0, "theta0": "zero"},
    "trigger": {"sigma": 0.8, "epsilon": 0.05, "nu": 0.2, "c_m": 0.3, "c_s": 0.3,
                "epsilon_c": 1e-4, "nu_c": 0.2,
                # trigger families (smms.laws.triggers.family_event; docs/semantics.md)
                "kind": "paper", "comm_kind": "paper", "floor": 0.05, "tau_min": 0.002,
                "lambda_eta": 1.0, "theta_eta": 1.0, "floor_c": 1e-3, "tau_min_c": 0.005,
                "lambda_eta_c": 1.0, "theta_eta_c": 1.0,
                # what Algorithm 1 holds between events (smms.laws.control.HOLDS)
                "hold": "torque"},
    "network": {"protocol": "tod", "h": 0.02, "Q": 1.0, "heartbeat": True, "hold_init": "zero",
                "forward": None, "backward": None, "faults": None},
    "operator": {"kind": "none", "stiffness": 20.0, "damping": 2.0, "amplitude": None,
                 "frequency": 0.2, "phase": None, "center": None, "t_on": 0.0, "t_off": None,
                 "width": None},
    "environment": {"walls": None},
    "disturbance": {"amplitude": 0.0, "frequency": 1.0, "decay": 0.5, "phase": 0.0,
                    "agents": "all"},
    "limits": {"tau_max": None, "divergence": 1e6},
    # the controller (smms.laws.control.CONTROLLER_KINDS): the paper's adaptive one or the P+d
    # baseline; gravity: the P+d's gravity compensation ("true": the plant's θ, "theta0":
    # gains.theta0, "none")
    "controller": {"kind": "paper", "gravity": "true"},
    "log": {"agents": None, "max_events": 1_000_000, "max_rows": 100_000},
}
_DELAY_KEYS = {"kind", "bound", "rate", "value", "period", "phase", "interval", "start", "file"}
# the keys each delay kind uses (any other key is an error, never silently dropped)
_DELAY_KIND_KEYS = {
    "none": {"kind"},
    "constant": {"kind", "value", "bound"},
    "sine": {"kind", "bound", "period", "phase", "rate"},
    "random": {"kind", "bound", "rate", "interval", "start"},
    "trace": {"kind", "file", "bound", "rate"},
}
_WALL_KEYS = {"slave", "joint", "position", "side", "stiffness", "damping"}
#: ``[network.faults]``: per-packet probabilities and the extra hold of a reordered packet (s);
#: applied by the live runtime's network emulator (``smms live``), not by the simulator
_FAULT_KEYS = {"loss": 0.0, "duplicate": 0.0, "reorder": 0.0, "corrupt": 0.0,
               "reorder_delay": 0.005}


# --------------------------------------------------------------------------- parsing


def _parse_delay(key: str, table: Any, duration: float, rng_seed: np.random.SeedSequence,
                 base_dir: Path | None) -> tuple[dict, DelayModel]:
    if table is None:
        table = {"kind": "none"}
    table = _check_keys(key, table, _DELAY_KEYS)
    kind = _choice(f"{key}.kind", table.get("kind", "none"), DELAY_KINDS)
    out: dict[str, Any] = {"kind": kind}
    for k in table:
        if k not in _DELAY_KIND_KEYS[kind]:
            _fail(f"{key}.{k}", f"not used by kind = '{kind}' (it uses: "
                  f"{', '.join(sorted(_DELAY_KIND_KEYS[kind] - {'kind'})) or 'nothing'}); "
                  f"to change the kind, set the whole table, e.g. --set "
                  f"'{key}={{kind=\"{kind}\", ...}}'")
    if kind == "none":
        return out, DelayModel()
    if kind == "constant":
        value = _num(f"{key}.value", table.get("value", table.get("bound")), nonneg=True)
        bound = _num(f"{key}.bound", table.get("bound", value), nonneg=True)
        if value > bound:
            _fail(f"{key}.value", f"must be ≤ bound = {bound:g} (got {value:g})")
        out.update(value=value, bound=bound)
        return out, DelayModel("constant", bound, 0.0, value=value)
    if kind == "sine":
        if "bound" not in table:
            _fail(f"{key}.bound", "required for kind = 'sine'")
        bound = _num(f"{key}.bound", table["bound"], positive=True)
        period = _num(f"{key}.period", table.get("period", 1.0), positive=True)
        phase = _num(f"{key}.phase", table.get("phase", 0.0))
        rate = math.pi * bound / period
        if rate >= 1.0:
            _fail(f"{key}.period", f"rate bound π·bound/period = {rate:.3g} must be < 1 "
                  "(Assumption 3)")
        if "rate" in table:
            given = _num(f"{key}.rate", table["rate"], nonneg=True)
            if given < rate - 1e-12:
                _fail(f"{key}.rate", f"{given:g} is below the sine's true rate bound {rate:.4g}")
            rate = given
            if rate >= 1.0:
                _fail(f"{key}.rate", f"must be < 1 (got {rate:g})")
        out.update(bound=bound, period=period, phase=phase, rate=rate)
        return out, DelayModel("sine", bound, rate, period=period, phase=phase)
    if kind == "random":
        for k in ("bound", "rate"):
            if k not in table:
                _fail(f"{key}.{k}", "required for kind = 'random'")
        bound = _num(f"{key}.bound", table["bound"], positive=True)
        rate = _num(f"{key}.rate", table["rate"], nonneg=True)
        if rate >= 1.0:
            _fail(f"{key}.rate", f"must be < 1 (Assumption 3; got {rate:g})")
        interval = _num(f"{key}.interval", table.get("interval", 0.05), positive=True)
        start = _num(f"{key}.start", table.get("start", bound / 2), nonneg=True)
        if start > bound:
            _fail(f"{key}.start", f"must be ≤ bound = {bound:g}")
        rng = np.random.default_rng(rng_seed)
        kt, kv = random_walk_knots(bound, rate, interval, duration, start, rng)
        out.update(bound=bound, rate=rate, interval=interval, start=start)
        return out, DelayModel("random", bound, rate, knots_t=kt, knots_v=kv)
    # trace
    if "file" not in table:
        _fail(f"{key}.file", "required for kind = 'trace'")
    if not isinstance(table["file"], str):
        _fail(f"{key}.file", f"must be a path string (got {table['file']!r})")
    path = Path(table["file"])
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        kt, kv = load_trace(path)
    except ValueError as exc:
        _fail(f"{key}.file", str(exc))
    slopes = np.diff(kv) / np.diff(kt)
    bound = _num(f"{key}.bound", table.get("bound", float(kv.max())), nonneg=True)
    if kv.max() > bound + 1e-12:
        _fail(f"{key}.bound", f"trace reaches {kv.max():g} > bound {bound:g}")
    rate = _num(f"{key}.rate", table.get("rate", max(float(slopes.max()), 0.0)), nonneg=True)
    if slopes.max() > rate + 1e-12:
        _fail(f"{key}.rate", f"trace slope reaches {slopes.max():g} > rate {rate:g}")
    if rate >= 1.0:
        _fail(f"{key}.rate", f"the trace's rate bound {rate:g} must be < 1 (Assumption 3)")
    out.update(file=str(path), bound=bound, rate=rate)
    return out, DelayModel("trace", bound, rate, knots_t=kt, knots_v=kv)


def _parse_gains(gains: dict, model_name: str, A: int, N: int, n: int, p: int,  # noqa: N803
                 theta: np.ndarray) -> tuple[dict, dict[str, np.ndarray]]:
    """``[gains]``: (resolved table, the Scenario's gain arrays)."""
    gsec = {**_SECTIONS["gains"], **gains}
    kappa_joint = _agent_joint("gains.kappa", gsec["kappa"], A, n)
    lam_joint = _agent_joint("gains.lam", gsec["lam"], A, n)
    for key, v in (("gains.kappa", kappa_joint), ("gains.lam", lam_joint)):
        if model_name == "planar2" and np.any(v != v[:, :1]):
            _fail(key, "per-joint gains need a serial-chain model (planar2's closed-form "
                  "engine takes one value per agent); describe the arm as model = 'dh'")
    kappa = kappa_joint.min(axis=1)
    lam = lam_joint.min(axis=1)
    Gamma = _vec("gains.Gamma", gsec["Gamma"], A, nonneg=True)
    alpha_m = _num("gains.alpha_m", gsec["alpha_m"], positive=True)
    beta_m = _num("gains.beta_m", gsec["beta_m"], positive=True)
    alpha_s = _vec("gains.alpha_s", gsec["alpha_s"], N, positive=True)
    beta_s = _vec("gains.beta_s", gsec["beta_s"], N, positive=True)
    th0 = gsec["theta0"]
    if th0 == "zero":
        theta0 = np.zeros((A, p))
    elif th0 == "true":
        theta0 = theta.copy()
    elif isinstance(th0, list):
        theta0 = np.tile(_list("gains.theta0", th0, p), (A, 1))
    else:
        hint = (f" (got {str(th0).lower()}, a TOML boolean: write the string \"true\" or "
                "\"zero\", with quotes)") if isinstance(th0, bool) else f" (got {th0!r})"
        _fail("gains.theta0", f"must be 'zero', 'true' or a list of p = {p} numbers{hint}")
    gains_out = {"kappa": _compact_aj(kappa_joint), "lam": _compact_aj(lam_joint),
                 "Gamma": _compact(Gamma),
                 "alpha_m": alpha_m, "alpha_s": _compact(alpha_s), "beta_m": beta_m,
                 "beta_s": _compact(beta_s), "theta0": th0}

    arrays = {"kappa": kappa, "lam": lam, "kappa_joint": kappa_joint, "lam_joint": lam_joint,
              "Gamma": Gamma, "alpha": np.concatenate([[alpha_m], alpha_s]),
              "beta": np.concatenate([[beta_m], beta_s]), "theta0": theta0}
    return gains_out, arrays


def _parse_hold(hold: Any, scheme: str) -> str:
    """``trigger.hold``: ``"torque"`` (the paper: Algorithm 1 holds τ(t_k)) or ``"model"``
    (only Yθ̂(t_k) is held, −κ r runs every step); meaningful for the held controllers of
    ``etc`` and ``periodic`` only (``etcom``'s controller is continuous)."""
    hold = _choice("trigger.hold", hold, HOLDS)
    if hold == "model" and scheme == "etcom":
        _fail("trigger.hold", "'model' needs scheme = 'etc' or 'periodic': Algorithm 2's "
              "controller (scheme etcom) is continuous, nothing is held")
    return hold


def _parse_controller(csec: dict, scheme: str, hold: str, G: dict[str, np.ndarray],
                      theta: np.ndarray) -> dict:
    """``[controller]``: the resolved table; for ``kind = "pd"`` (the P+d baseline,
    :func:`smms.laws.control.pd_law_s`) the gain arrays ``G`` get Γ = 0 (no adaptation) and the
    fixed θ̂ of the gravity compensation (``gravity``: the plant's θ, ``gains.theta0``, or
    zero)."""
    c = {**_SECTIONS["controller"], **csec}
    kind = _choice("controller.kind", c["kind"], CONTROLLER_KINDS)
    gravity = _choice("controller.gravity", c["gravity"], ("true", "theta0", "none"))
    if kind == "pd":
        if scheme != "periodic":
            _fail("controller.kind", f"'pd' (the P+d baseline: a continuous controller, no "
                  f"control trigger) needs scheme = 'periodic' (both channels every h), not "
                  f"{scheme!r}")
        if hold != "torque":
            _fail("trigger.hold", "'model' is a hold of the paper's controller; the P+d "
                  "baseline (controller.kind = 'pd') holds nothing")
        G["Gamma"] = np.zeros_like(G["Gamma"])
        if gravity == "true":
            G["theta0"] = np.array(theta, dtype=float)
        elif gravity == "none":
            G["theta0"] = np.zeros_like(G["theta0"])
    elif gravity != _SECTIONS["controller"]["gravity"]:
        _fail("controller.gravity", "used by kind = 'pd' only (the paper's controller "
              "estimates gravity: θ̂ adapts)")
    return {"kind": kind, "gravity": gravity}


def _parse_trigger(trigger: dict, A: int, N: int, scheme: str = "etc"):  # noqa: N803
    """``[trigger]``: (resolved table, σ, ε, ν (A,), c = (c_m, c_s…) (A,))."""
    tsec = {**_SECTIONS["trigger"], **trigger}
    sigma = _vec("trigger.sigma", tsec["sigma"], A, positive=True)
    epsilon = _vec("trigger.epsilon", tsec["epsilon"], A, nonneg=True)
    nu = _vec("trigger.nu", tsec["nu"], A, positive=True)
    c_m = _num("trigger.c_m", tsec["c_m"], positive=True)
    c_s = _vec("trigger.c_s", tsec["c_s"], N, positive=True)
    eps_c = _num("trigger.epsilon_c", tsec["epsilon_c"], nonneg=True)
    nu_c = _num("trigger.nu_c", tsec["nu_c"], positive=True)
    trig_out = {"sigma": _compact(sigma), "epsilon": _compact(epsilon), "nu": _compact(nu),
                "c_m": c_m, "c_s": _compact(c_s), "epsilon_c": eps_c, "nu_c": nu_c}
    trig_out["kind"] = _choice("trigger.kind", tsec["kind"], TRIGGER_KINDS)
    trig_out["comm_kind"] = _choice("trigger.comm_kind", tsec["comm_kind"], TRIGGER_KINDS)
    for k in ("floor", "tau_min", "floor_c", "tau_min_c"):
        trig_out[k] = _num(f"trigger.{k}", tsec[k], nonneg=True)
    for k in ("lambda_eta", "theta_eta", "lambda_eta_c", "theta_eta_c"):
        trig_out[k] = _num(f"trigger.{k}", tsec[k], positive=True)
    trig_out["hold"] = _parse_hold(tsec["hold"], scheme)

    return trig_out, sigma, epsilon, nu, np.concatenate([[c_m], c_s])


#: which trigger family each scheme uses (docs/semantics.md): etc the control trigger
#: (Algorithm 1), etcom the communication triggers (Algorithm 2), periodic neither
_FAMILY_OF_SCHEME = {"etc": ("kind",), "etcom": ("comm_kind",), "periodic": ()}


def _check_trigger_families(scheme: str, trigger: dict) -> None:
    """Refuse a trigger family (``trigger.kind`` / ``trigger.comm_kind`` other than the
    paper's) that the scheme does not use: it would change nothing, yet be reported."""
    used = _FAMILY_OF_SCHEME.get(scheme)
    if used is None:
        return
    for k, alg in (("kind", "the control trigger (Algorithm 1, scheme = 'etc')"),
                   ("comm_kind", "the communication triggers (Algorithm 2, scheme = 'etcom')")):
        if k not in used and trigger.get(k, "paper") != "paper":
            _fail(f"trigger.{k}", f"{trigger[k]!r} selects {alg}, which scheme = {scheme!r} "
                  "does not use; remove it (or change scheme)")


def _parse_network(network: dict, N: int, dt: float, duration: float,  # noqa: N803
                   seeds: tuple, base_dir: Path | None):
    """``[network]``: (resolved table, h in steps, Q, forward and backward delay models);
    ``seeds`` are the forward and backward delays' random streams."""
    ss_fwd, ss_bwd = seeds
    nsec = {**_SECTIONS["network"], **network}
    protocol = _choice("network.protocol", nsec["protocol"], PROTOCOLS)
    h = _num("network.h", nsec["h"], positive=True)
    h_steps = _multiple("network.h", h, dt)
    if isinstance(nsec["Q"], str):
        if nsec["Q"] != "certificate":
            _fail("network.Q", f"must be positive numbers or 'certificate' (got {nsec['Q']!r})")
        Q: np.ndarray | str = "certificate"
        q_out: Any = "certificate"
    else:
        Q = _vec("network.Q", nsec["Q"], N, positive=True)
        q_out = _compact(Q)
    if not isinstance(nsec["heartbeat"], bool):
        _fail("network.heartbeat", f"must be true or false (got {nsec['heartbeat']!r})")
    hold_init = _choice("network.hold_init", nsec["hold_init"], ("zero", "initial"))
    fwd_out, forward = _parse_delay("network.forward", nsec["forward"], duration,
                                    ss_fwd, base_dir)
    bwd_out, backward = _parse_delay("network.backward", nsec["backward"], duration,
                                     ss_bwd, base_dir)
    net_out = {"protocol": protocol, "h": h, "Q": q_out, "heartbeat": nsec["heartbeat"],
               "hold_init": hold_init, "forward": fwd_out, "backward": bwd_out}
    if nsec.get("faults") is not None:
        ft = _check_keys("network.faults", nsec["faults"], set(_FAULT_KEYS))
        faults = {}
        for k, default in _FAULT_KEYS.items():
            v = _num(f"network.faults.{k}", ft.get(k, default), nonneg=True,
                     positive=k == "reorder_delay")
            if k != "reorder_delay" and v > 1.0:
                _fail(f"network.faults.{k}", f"must be a probability in [0, 1] (got {v:g})")
            faults[k] = v
        net_out["faults"] = faults

    return net_out, h_steps, Q, forward, backward


def _parse_operator(osec: dict, n: int, master_q0: list, duration: float) -> dict:
    """``[operator]``: the resolved table (kind none, spring or pulse)."""
    kind = _choice("operator.kind", osec.get("kind", "none"), ("none", "spring", "pulse"))
    op_out: dict[str, Any] = {"kind": kind}
    if kind == "none":
        for k in osec:
            if k != "kind":
                _fail(f"operator.{k}", "not used by kind = 'none'")
    elif kind == "spring":
        for k in ("width",):
            if k in osec:
                _fail(f"operator.{k}", "not used by kind = 'spring'")
        op_out["stiffness"] = _compact(_vec("operator.stiffness", osec.get("stiffness", 20.0), n,
                                            nonneg=True))
        op_out["damping"] = _compact(_vec("operator.damping", osec.get("damping", 2.0), n,
                                          nonneg=True))
        op_out["amplitude"] = _compact(_vec("operator.amplitude", osec.get("amplitude", 0.3), n))
        op_out["frequency"] = _num("operator.frequency", osec.get("frequency", 0.2), nonneg=True)
        op_out["phase"] = _compact(_vec("operator.phase", osec.get("phase", 0.0), n))
        op_out["center"] = _list("operator.center", osec.get("center", master_q0), n).tolist()
        op_out["t_on"] = _num("operator.t_on", osec.get("t_on", 0.0), nonneg=True)
        op_out["t_off"] = _num("operator.t_off", osec.get("t_off", duration / 2), nonneg=True)
        if op_out["t_off"] <= op_out["t_on"]:
            _fail("operator.t_off", "must be > t_on (a finite-energy operator force)")
    else:
        for k in ("stiffness", "damping", "frequency", "phase", "center", "t_off"):
            if k in osec:
                _fail(f"operator.{k}", "not used by kind = 'pulse' (amplitude, t_on, width)")
        op_out["amplitude"] = _compact(_vec("operator.amplitude", osec.get("amplitude", 1.0), n))
        op_out["t_on"] = _num("operator.t_on", osec.get("t_on", 1.0), nonneg=True)
        op_out["width"] = _num("operator.width", osec.get("width", 1.0), positive=True)

    return op_out


def _parse_walls(esec: dict, N: int, n: int) -> dict:  # noqa: N803
    """``[environment]``: the resolved table (``[[environment.walls]]``, one per joint)."""
    walls_in = esec.get("walls", [])
    if not isinstance(walls_in, list):
        _fail("environment.walls", "must be a list of tables ([[environment.walls]])")
    walls = []
    for w, wt in enumerate(walls_in):
        key = f"environment.walls[{w}]"
        wt = _check_keys(key, wt, _WALL_KEYS)
        for k in ("slave", "joint", "position"):
            if k not in wt:
                _fail(f"{key}.{k}", "required")
        slave = _int(f"{key}.slave", wt["slave"], minimum=1)
        if slave > N:
            _fail(f"{key}.slave", f"must be in 1..N = {N} (got {slave})")
        joint = _int(f"{key}.joint", wt["joint"], minimum=1)
        if joint > n:
            _fail(f"{key}.joint", f"must be in 1..n = {n} (got {joint})")
        walls.append({
            "slave": slave, "joint": joint,
            "position": _num(f"{key}.position", wt["position"]),
            "side": _choice(f"{key}.side", wt.get("side", "upper"), ("upper", "lower")),
            "stiffness": _num(f"{key}.stiffness", wt.get("stiffness", 500.0), positive=True),
            "damping": _num(f"{key}.damping", wt.get("damping", 5.0), nonneg=True),
        })
    seen = set()
    for w, wall in enumerate(walls):
        if (wall["slave"], wall["joint"]) in seen:
            _fail(f"environment.walls[{w}]", f"a second wall on slave {wall['slave']} joint "
                  f"{wall['joint']}: at most one wall per joint")
        seen.add((wall["slave"], wall["joint"]))
    env_out = {"walls": walls} if walls else {}

    return env_out


def _parse_disturbance(disturbance: dict, N: int, n: int) -> dict:  # noqa: N803
    """``[disturbance]``: the resolved table."""
    dsec = {**_SECTIONS["disturbance"], **disturbance}
    dist_out = {
        "amplitude": _compact(_vec("disturbance.amplitude", dsec["amplitude"], n)),
        "frequency": _num("disturbance.frequency", dsec["frequency"], nonneg=True),
        "decay": _num("disturbance.decay", dsec["decay"], nonneg=True),
        "phase": _num("disturbance.phase", dsec["phase"]),
        "agents": dsec["agents"],
    }
    ag = dsec["agents"]
    if isinstance(ag, str):
        _choice("disturbance.agents", ag, ("all", "master", "slaves"))
    elif isinstance(ag, list):
        for i, a in enumerate(ag):
            if _int(f"disturbance.agents[{i}]", a, minimum=0) > N:
                _fail(f"disturbance.agents[{i}]", f"agent index must be in 0..N = {N}")
    else:
        _fail("disturbance.agents", "must be 'all', 'master', 'slaves' or a list of indices")

    return dist_out


def _parse_limits(lsec: dict, A: int):  # noqa: N803
    """``[limits]``: (resolved table, τ_max (A,) or None)."""
    tau_max = None
    if lsec.get("tau_max") is not None:
        tau_max = _vec("limits.tau_max", lsec["tau_max"], A, positive=True)
    divergence = _num("limits.divergence", lsec.get("divergence", 1e6), positive=True)
    if divergence > 1e6:
        _fail("limits.divergence", f"must be ≤ 1e6 (got {divergence:g}): beyond it the "
              "engine's sin/cos range reduction loses accuracy (|q| < 2^20 rad)")
    lim_out = {"divergence": divergence}
    if tau_max is not None:
        lim_out["tau_max"] = _compact(tau_max)
    return lim_out, tau_max


def _parse_log(gsec_log: dict, A: int, N: int, n_steps: int, log_every: int):  # noqa: N803
    """``[log]``: (resolved table, logged agents, log every k steps, capped to max_rows)."""
    agents = gsec_log.get("agents")
    if agents is None:
        log_agents = np.arange(min(A, 17))
        agents_out: Any = "default"
    elif agents == "all":
        log_agents = np.arange(A)
        agents_out = "all"
    elif agents == "default":
        log_agents = np.arange(min(A, 17))
        agents_out = "default"
    elif isinstance(agents, list) and agents:
        idx = [_int(f"log.agents[{i}]", a, minimum=0) for i, a in enumerate(agents)]
        if max(idx) > N:
            _fail("log.agents", f"agent indices must be in 0..N = {N}")
        log_agents = np.array(sorted(set(idx)))
        agents_out = log_agents.tolist()
    else:
        _fail("log.agents", "must be 'all', 'default' or a non-empty list of agent indices")
    max_events = _int("log.max_events", gsec_log.get("max_events", 1_000_000), minimum=0)
    max_rows = _int("log.max_rows", gsec_log.get("max_rows", 100_000), minimum=2)
    log_out = {"agents": agents_out, "max_events": max_events, "max_rows": max_rows}
    # memory stays bounded on long runs: at most max_rows log rows; a longer run logs every
    # log_every_eff steps instead (reported as log_dt_effective in the summary)
    log_every = max(log_every, -(-n_steps // (max_rows - 1)))

    return log_out, log_agents, log_every



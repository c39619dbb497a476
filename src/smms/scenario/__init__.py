r"""Scenarios: the TOML schema, strict validation, load/save, ``--set`` overrides and presets.

A scenario is validated completely before any work starts: unknown keys, wrong shapes,
out-of-range values and non-finite numbers raise :class:`ScenarioError` naming the dotted key
and the reason (DESIGN §3). The result is a frozen :class:`Scenario` that holds the resolved
data (every default filled in) and the typed arrays the simulator needs.

Keys (SI units; ``N`` slaves, ``n`` joints, ``p`` parameters)::

    name scheme duration dt log_dt seed description
    [plant]        model gravity urdf dh lock armature; [plant.master] and
                   [[plant.slaves]] or [plant.slave] count (arms: physical keys of planar2, or
                   q0 dq0 payload_mass payload_com for serial chains)
    [formation]    offsets (N×n) | radius
    [gains]        kappa lam (scalar, N+1 per agent, n per joint, or (N+1)×n) Gamma
                   (scalar or N+1, master first) alpha_m beta_m
                   alpha_s beta_s (scalar or N) theta0 ("zero" | "true" | p values)
    [trigger]      sigma epsilon nu (scalar or N+1) c_m c_s (scalar or N) epsilon_c nu_c;
                   hold = torque | model (what Algorithm 1 holds between events)
    [controller]   kind = paper | pd (the P+d baseline, scheme periodic); gravity = true |
                   theta0 | none (the P+d's gravity compensation)
    [network]      protocol h Q heartbeat hold_init; [network.forward], [network.backward]
    [operator]     kind = none | spring | pulse
    [environment]  [[environment.walls]] slave joint position side stiffness damping
    [disturbance]  amplitude frequency decay phase agents
    [limits]       tau_max divergence
    [log]          agents max_events max_rows
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from smms.errors import ScenarioError
from smms.laws.network import DelayModel
from smms.scenario.sections import (  # noqa: F401 - the schema tables are re-exported
    _ARM_KEYS_EXTRA,
    _ARM_PHYSICS,
    _DELAY_KEYS,
    _DELAY_KIND_KEYS,
    _FAULT_KEYS,
    _PAYLOAD_KEYS,
    _SECTIONS,
    _SLAVE_TABLE_EXTRA,
    _TOP,
    _WALL_KEYS,
    DEFAULT_PRESET,
    MAX_STEPS,
    SCHEMES,
    _check_keys,
    _check_trigger_families,
    _choice,
    _fail,
    _int,
    _multiple,
    _num,
    _parse_arms,
    _parse_controller,
    _parse_disturbance,
    _parse_formation,
    _parse_gains,
    _parse_limits,
    _parse_log,
    _parse_network,
    _parse_operator,
    _parse_plant_physics,
    _parse_trigger,
    _parse_walls,
    _plant_model,
    _steps,
)


# --------------------------------------------------------------------------- typed scenario
@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the resolved data plus the typed arrays of the closed loop.

    Build with :func:`load_scenario`, :func:`from_dict` or :func:`preset`; every array has a
    leading agent axis (0 = master) or a slave axis (length N) as noted.
    """

    data: dict
    source: str = "<dict>"
    N: int = 0
    n: int = 2
    p: int = 5
    scheme: str = "etc"
    n_steps: int = 0
    h_steps: int = 1
    log_every: int = 1
    theta: np.ndarray = field(default=None, repr=False)  # (A, p) true plant parameters
    theta0: np.ndarray = field(default=None, repr=False)  # (A, p) initial estimates
    q0: np.ndarray = field(default=None, repr=False)  # (A, n)
    dq0: np.ndarray = field(default=None, repr=False)  # (A, n)
    offsets: np.ndarray = field(default=None, repr=False)  # (A, n), row 0 zero
    kappa: np.ndarray = field(default=None, repr=False)  # (A,) min over joints
    lam: np.ndarray = field(default=None, repr=False)  # (A,) min over joints
    kappa_joint: np.ndarray = field(default=None, repr=False)  # (A, n) per agent and joint
    lam_joint: np.ndarray = field(default=None, repr=False)  # (A, n)
    Gamma: np.ndarray = field(default=None, repr=False)
    alpha: np.ndarray = field(default=None, repr=False)  # (A,) α_m, α_s1..α_sN
    beta: np.ndarray = field(default=None, repr=False)  # (A,) β_m, β_s1..β_sN
    sigma: np.ndarray = field(default=None, repr=False)  # (A,)
    epsilon: np.ndarray = field(default=None, repr=False)
    nu: np.ndarray = field(default=None, repr=False)
    c: np.ndarray = field(default=None, repr=False)  # (A,) c_m, c_s1..c_sN
    Q: np.ndarray | str = field(default=None, repr=False)  # (N,) or "certificate"
    forward: DelayModel = field(default=None, repr=False)
    backward: DelayModel = field(default=None, repr=False)
    tau_max: np.ndarray | None = field(default=None, repr=False)
    log_agents: np.ndarray = field(default=None, repr=False)
    model: Any = field(default=None, repr=False)  # the robot model (smms.robots)

    # -- convenience
    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def duration(self) -> float:
        return float(self.data["duration"])

    @property
    def dt(self) -> float:
        return float(self.data["dt"])

    @property
    def h(self) -> float:
        return float(self.data["network"]["h"])

    @property
    def seed(self) -> int:
        return int(self.data["seed"])

    @property
    def gravity(self) -> float:
        return float(self.data["plant"]["gravity"])

    @property
    def protocol(self) -> str:
        return self.data["network"]["protocol"]

    @property
    def per_joint_gains(self) -> bool:
        """True when κ or λ differ across the joints of some agent."""
        return bool(np.any(self.kappa_joint != self.kappa_joint[:, :1])
                    or np.any(self.lam_joint != self.lam_joint[:, :1]))

    @property
    def closed_form(self) -> bool:
        """True for planar2: the run uses its closed-form SIMD engine (:mod:`smms.sim.lanes`);
        every other model runs on the robot-generic engine (:mod:`smms.sim.chain_engine`)."""
        return self.data["plant"]["model"] == "planar2"

    def with_overrides(self, overrides: dict[str, Any] | list[str]) -> Scenario:
        """A new validated scenario with dotted-key overrides (``{"network.h": 0.01}`` or
        ``["network.h=0.01"]``)."""
        return from_dict(apply_overrides(self.data, overrides), source=self.source)

    def to_toml(self) -> str:
        """The resolved scenario as TOML (every default written out)."""
        import tomli_w

        return tomli_w.dumps(_toml_safe(self.data))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.to_toml())
        return path


def _toml_safe(obj):
    if isinstance(obj, dict):
        return {k: _toml_safe(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_toml_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _toml_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _parse_top(raw: dict) -> tuple[dict[str, Any], str, int, int]:
    """The top-level keys (name, description, scheme, duration, dt, log_dt, seed), resolved:
    (the resolved table, the scheme, the number of steps, the log period in steps)."""
    d: dict[str, Any] = {}
    for k, default in _TOP.items():
        d[k] = raw.get(k, default)
    if not isinstance(d["name"], str):
        _fail("name", "must be a string")
    if not isinstance(d["description"], str):
        _fail("description", "must be a string")
    scheme = _choice("scheme", d["scheme"], SCHEMES)
    duration = _num("duration", d["duration"], positive=True)
    dt = _num("dt", d["dt"], positive=True)
    if dt > duration:
        _fail("dt", f"must be ≤ duration = {duration:g}")
    n_steps = _steps("dt", duration, dt)
    log_dt = _num("log_dt", d["log_dt"], positive=True)
    log_every = _multiple("log_dt", log_dt, dt)
    seed = _int("seed", d["seed"], minimum=0)
    if abs(n_steps * dt - duration) > 1e-9 * max(1.0, duration):
        _fail("duration", f"must be a whole multiple of dt = {dt:g} (got {duration:g})")
    d.update(duration=duration, dt=dt, log_dt=log_dt, seed=seed)
    return d, scheme, n_steps, log_every


def from_dict(raw: dict, source: str = "<dict>", base_dir: Path | None = None) -> Scenario:
    """Validate ``raw`` (a parsed TOML document) and build a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        Naming the dotted key and the reason, for every class of bad input.
    """
    raw = copy.deepcopy(raw)
    if not isinstance(raw, dict):
        _fail("", "a scenario must be a table")
    allowed = set(_TOP) | set(_SECTIONS)
    _check_keys("", raw, allowed)
    d, scheme, n_steps, log_every = _parse_top(raw)
    duration, dt, seed = d["duration"], d["dt"], d["seed"]

    sec = {}
    for s, schema in _SECTIONS.items():
        t = raw.get(s, {})
        sec[s] = _check_keys(s, t, set(schema))

    plant = sec["plant"]
    model_name, model, robot_out = _plant_model(plant, base_dir)
    gravity = _num("plant.gravity", plant.get("gravity", 9.81))
    # independent random streams per use (initial spread, forward delay, backward delay)
    ss_spread, ss_fwd, ss_bwd = np.random.SeedSequence(seed).spawn(3)
    plant_out, master, theta, q0, dq0 = _parse_arms(plant, model, ss_spread,
                                                    {"model": model_name, "gravity": gravity,
                                                     **robot_out})
    _parse_plant_physics(plant, plant_out, model, q0)
    N = q0.shape[0] - 1  # noqa: N806
    A = N + 1  # noqa: N806
    n, p = model.n, model.p

    form_out, offsets = _parse_formation(sec["formation"], N, n)

    gains_out, G = _parse_gains(sec["gains"], model_name, A, N, n, p, theta)

    trig_out, sigma, epsilon, nu, c = _parse_trigger(sec["trigger"], A, N, scheme)
    _check_trigger_families(scheme, sec["trigger"])
    ctrl_out = _parse_controller(sec["controller"], scheme, trig_out["hold"], G, theta)

    net_out, h_steps, Q, forward, backward = _parse_network(  # noqa: N806
        sec["network"], N, dt, duration, (ss_fwd, ss_bwd), base_dir)

    op_out = _parse_operator(sec["operator"], n, master["q0"], duration)

    env_out = _parse_walls(sec["environment"], N, n)

    dist_out = _parse_disturbance(sec["disturbance"], N, n)

    lim_out, tau_max = _parse_limits(sec["limits"], A)
    log_out, log_agents, log_every = _parse_log(sec["log"], A, N, n_steps, log_every)

    d.update(plant=plant_out, formation=form_out, gains=gains_out, trigger=trig_out,
             network=net_out, operator=op_out, environment=env_out, disturbance=dist_out,
             limits=lim_out, log=log_out, controller=ctrl_out)
    return Scenario(
        data=d, source=source, N=N, n=n, p=p, scheme=scheme, n_steps=n_steps, h_steps=h_steps,
        log_every=log_every, theta=theta, q0=q0, dq0=dq0, offsets=offsets,
        **G, sigma=sigma, epsilon=epsilon, nu=nu, c=c, Q=Q, forward=forward,
        backward=backward,
        tau_max=tau_max, log_agents=log_agents.astype(np.int64), model=model,
    )


# --------------------------------------------------------------------------- overrides
def parse_override(item: str) -> tuple[str, Any]:
    """``"network.h=0.02"`` → ``("network.h", 0.02)``; values are TOML literals, bare words
    are strings (``network.protocol=rr``)."""
    if "=" not in item:
        raise ScenarioError(item, "an override must look like key=value")
    key, _, text = item.partition("=")
    key = key.strip()
    text = text.strip()
    if not key:
        raise ScenarioError(item, "empty key in override")
    if "\n" in text or "\r" in text:  # TOML would read the rest as more keys, silently
        raise ScenarioError(key, f"the override value {text!r} contains a line break; give "
                            "one value per override")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    return key, value


def apply_overrides(data: dict, overrides: dict[str, Any] | list[str] | None) -> dict:
    """Set dotted keys (``plant.slave.count``, ``plant.slaves.0.m1``) in a copy of ``data``."""
    out = copy.deepcopy(data)
    if not overrides:
        return out
    items = overrides.items() if isinstance(overrides, dict) else map(parse_override, overrides)
    for key, value in items:
        parts = key.split(".")
        node: Any = out
        for i, part in enumerate(parts[:-1]):
            where = ".".join(parts[: i + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ScenarioError(where, "list index out of range in override")
                node = node[int(part)]
                continue
            if not isinstance(node, dict):
                raise ScenarioError(where, "is not a table; cannot set a sub-key")
            if part not in node or node[part] is None:
                node[part] = {}
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise ScenarioError(key, "list index out of range in override")
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ScenarioError(key, "parent is not a table")
    return out


# --------------------------------------------------------------------------- load / presets
def preset_names() -> list[str]:
    """Names of the shipped presets (``smms presets``)."""
    files = resources.files("smms") / "presets"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def preset_path(name: str) -> Path:
    path = Path(str(resources.files("smms") / "presets" / f"{name}.toml"))
    if not path.exists():
        raise ScenarioError("scenario", f"no preset called {name!r}; presets: "
                            f"{', '.join(preset_names())}")
    return path


def load_scenario(source: str | Path | None = None,
                  overrides: dict[str, Any] | list[str] | None = None) -> Scenario:
    """Load a scenario from a TOML path or a preset name (default: ``paper-etc``), apply
    dotted-key overrides, and validate.

    Raises
    ------
    ScenarioError
        On any invalid key or value (before any work starts).
    """
    path = scenario_path(source)
    raw = read_toml(path, "scenario")
    return from_dict(apply_overrides(raw, overrides), source=str(path),
                     base_dir=path.parent)


def scenario_path(source: str | Path | None = None) -> Path:
    """The TOML file of a scenario argument: a preset name (no path separator, no suffix), or
    else a path (a file of any suffix).

    Raises
    ------
    ScenarioError
        ``scenario``: a directory, a missing file, or neither a preset nor a file.
    """
    source = DEFAULT_PRESET if source is None else str(source)
    path = Path(source)
    if not path.suffix and "/" not in source and source in preset_names():
        return preset_path(source)
    if path.is_dir():
        raise ScenarioError("scenario", f"{path} is a directory, not a scenario file")
    if path.exists():
        return path
    if path.suffix == ".toml" or "/" in source:
        raise ScenarioError("scenario", f"file not found: {path}")
    raise ScenarioError("scenario", f"no preset called {source!r} and no file {source!r}; "
                        f"presets: {', '.join(preset_names())}")


def read_toml(path: str | Path, key: str = "scenario") -> dict:
    """Parse a TOML file, with one-line errors naming ``key``, the file and the reason.

    Raises
    ------
    ScenarioError
        Not found, a directory, unreadable, not UTF-8 text (the byte and its position),
        invalid TOML (line and column).
    """
    path = Path(path)
    from smms.inputs import special_file

    why = special_file(path)  # a FIFO would block, a device never end
    if why is not None:
        raise ScenarioError(key, f"{path} {why}")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(key, f"file not found: {path}") from None
    except IsADirectoryError:
        raise ScenarioError(key, f"{path} is a directory, not a TOML file") from None
    except OSError as exc:
        raise ScenarioError(key, f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(key, f"{path} is not a TOML text file (byte 0x{raw[exc.start]:02x} "
                            f"at position {exc.start} is not UTF-8)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(key, f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(key, f"{path}: invalid TOML: nested too deeply") from None

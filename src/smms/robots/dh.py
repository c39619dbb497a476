r"""Denavit–Hartenberg tables with per-link inertia to a
:class:`~smms.robots.description.ChainDescription`.

Notation: Rz(θ), Rx(α) rotations, Tz(d), Tx(a) translations (4×4 homogeneous); frame {i} is
the DH frame of link i, {0} the base; q_i the joint variable.

**Standard DH** (Denavit & Hartenberg 1955; Spong, Hutchinson & Vidyasagar; Corke's
``DHRobot``). Row i = (a_i, α_i, d_i, θ_i) and

    ^{i−1}A_i = Rz(θ_i + q_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)      (revolute)
    ^{i−1}A_i = Rz(θ_i) · Tz(d_i + q_i) · Tx(a_i) · Rx(α_i)      (prismatic)

joint i moves about / along z_{i−1}, and frame {i} sits at the *far end* of link i. The link's
inertia (mass, COM, inertia about the COM) is given in {i}. The description's joint frame
J_i is the frame in which joint i's motion is a pure Rz(q)/Tz(q) about its own z axis:

    J_i = {i−1} · Rz(θ_i)             ({i} = J_i · Rz(q) Tz(d_i) Tx(a_i) Rx(α_i))   revolute
    J_i = {i−1} · Rz(θ_i) Tz(d_i)      ({i} = J_i · Tz(q) Tx(a_i) Rx(α_i))           prismatic

so the placement of J_i in J_{i−1} is B_{i−1} · L_i with L_i = Rz(θ_i) (revolute) or
Rz(θ_i) Tz(d_i) (prismatic), B_i = Tz(d_i) Tx(a_i) Rx(α_i) (revolute) or Tx(a_i) Rx(α_i)
(prismatic) and B_{−1} = identity; the link's parameters are carried from {i} into J_i by B_i.

**Modified DH** (Craig, *Introduction to Robotics*; Khalil & Kleinfinger 1986; Corke's
``RevoluteMDH``). Row i = (a_{i−1}, α_{i−1}, d_i, θ_i) — ``a``/``alpha`` of row i describe the
link *before* joint i — and

    ^{i−1}A_i = Rx(α_{i−1}) · Tx(a_{i−1}) · Rz(θ_i + q_i) · Tz(d_i)     (revolute)
    ^{i−1}A_i = Rx(α_{i−1}) · Tx(a_{i−1}) · Rz(θ_i) · Tz(d_i + q_i)     (prismatic)

joint i moves about / along z_i and frame {i} sits at the *start* of link i, on joint i's
axis; so J_i = {i}, the placement is Rx(α_{i−1}) Tx(a_{i−1}) Rz(θ_i) Tz(d_i) and the inertia
needs no transformation.

Either way the base frame is {0}; gravity defaults to −z of {0}.

References
----------
Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control* (2nd ed.), Sec. 3.2 (standard
DH); Craig, *Introduction to Robotics* (3rd ed.), Sec. 3.4 (modified DH); Corke, *Robotics,
Vision and Control* (2nd ed.), Sec. 7.1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from smms.robots.description import (
    PRISMATIC,
    REVOLUTE,
    ChainDescription,
    RobotError,
    dynamic_parameters,
    parameter_problem,
    transform_parameters,
)

_REQUIRED = ("a", "alpha", "d", "mass", "com", "inertia")
_OPTIONAL = ("theta", "type", "armature", "name", "lower", "upper", "velocity", "effort")
_TYPES = {"revolute": REVOLUTE, "prismatic": PRISMATIC}
_COLUMNS = ("names", "lnames", "types", "axes", "rots", "trans", "params", "arm", "lo", "hi",
            "vel", "eff")


def _rz(theta: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3)


def _rx(alpha: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]), np.zeros(3)


def _tz(d: float) -> tuple[np.ndarray, np.ndarray]:
    return np.eye(3), np.array([0.0, 0.0, d])


def _tx(a: float) -> tuple[np.ndarray, np.ndarray]:
    return np.eye(3), np.array([a, 0.0, 0.0])


def _compose(*transforms: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    r, p = np.eye(3), np.zeros(3)
    for rt, pt in transforms:
        p = r @ pt + p
        r = r @ rt
    return r, p


def _scalar(row: Mapping[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in row:
        if default is None:
            raise RobotError(f"{where}: missing '{key}'")
        return default
    try:
        value = float(row[key])
    except (TypeError, ValueError):
        raise RobotError(f"{where}: '{key}' = {row[key]!r} is not a number") from None
    if math.isnan(value):
        raise RobotError(f"{where}: '{key}' is NaN")
    return value


def _vector(row: Mapping[str, Any], key: str, size: int, where: str) -> np.ndarray:
    try:
        value = np.asarray(row[key], dtype=float)
    except (TypeError, ValueError):
        raise RobotError(f"{where}: '{key}' = {row[key]!r} is not {size} numbers") from None
    if value.shape != (size,) or not np.all(np.isfinite(value)):
        raise RobotError(f"{where}: '{key}' must be {size} finite numbers, got "
                         f"{np.asarray(row[key]).tolist()}")
    return value


def from_dh(rows: Sequence[Mapping[str, Any]], convention: str = "standard", name: str = "dh",
            gravity_dir: Sequence[float] = (0.0, 0.0, -1.0)) -> ChainDescription:
    """Build a chain from a DH table (module docstring for both conventions).

    Parameters
    ----------
    rows : sequence of mappings, one per joint from the base
        Required keys: ``a`` (m), ``alpha`` (rad), ``d`` (m), ``mass`` (kg), ``com`` (3, m),
        ``inertia`` (6: Ixx Iyy Izz Ixy Ixz Iyz about the COM, kg m²) — ``com`` and
        ``inertia`` in that convention's link frame {i}. Optional: ``theta`` (rad offset,
        default 0), ``type`` (``"revolute"`` default, or ``"prismatic"``), ``armature``
        (default 0), ``name`` (default ``joint{i+1}``), ``lower``/``upper``/``velocity``/
        ``effort`` limits (default ±inf/inf). Unknown keys are errors.
    convention : {"standard", "modified"}
    name : str
        The description's name.
    gravity_dir : (3,)
        Unit gravity direction in the base frame {0}.

    Returns
    -------
    ChainDescription
        Validated, with ``source = "dh"``.
    """
    if convention not in ("standard", "modified"):
        raise RobotError(f"dh: convention must be 'standard' or 'modified', got {convention!r}")
    if isinstance(rows, (str, bytes, Mapping)) or not isinstance(rows, Sequence):
        raise RobotError(f"dh: links must be a list of tables (one per joint), got "
                         f"{type(rows).__name__}")
    rows = list(rows)
    if not rows:
        raise RobotError("dh: the table has no rows")
    cols: dict[str, list] = {k: [] for k in _COLUMNS}
    after_prev = (np.eye(3), np.zeros(3))  # B_{i-1}: last joint frame -> its DH frame {i-1}
    for i, row in enumerate(rows):
        entry, after_prev = _dh_row(row, i, convention, after_prev)
        for k in _COLUMNS:
            cols[k].append(entry[k])
    names = cols["names"]
    if len(set(names)) != len(names):
        raise RobotError(f"dh: joint names are not unique: {names}")
    g = np.asarray(gravity_dir, dtype=float)
    return ChainDescription(
        name=name, source="dh", joint_names=tuple(names), link_names=tuple(cols["lnames"]),
        joint_type=np.array(cols["types"], dtype=np.int64), axis=np.array(cols["axes"]),
        rotation=np.array(cols["rots"]), translation=np.array(cols["trans"]),
        inertia=np.array(cols["params"]), armature=np.array(cols["arm"]),
        lower=np.array(cols["lo"]), upper=np.array(cols["hi"]), velocity=np.array(cols["vel"]),
        effort=np.array(cols["eff"]), gravity_dir=g,
    ).validate()


def _dh_row(row: Mapping[str, Any], i: int, convention: str,
            after_prev: tuple[np.ndarray, np.ndarray]) -> tuple[dict, tuple]:
    """Row i of a DH table: (its description entries by column, B_i for the next row)."""
    where = f"dh: row {i}"
    if not isinstance(row, Mapping):
        raise RobotError(f"{where}: expected a mapping with keys {list(_REQUIRED)}, "
                         f"got {type(row).__name__}")
    unknown = sorted(set(row) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise RobotError(f"{where}: unknown keys {unknown}; known: "
                         f"{sorted(_REQUIRED + _OPTIONAL)}")
    a = _scalar(row, "a", where)
    alpha = _scalar(row, "alpha", where)
    d = _scalar(row, "d", where)
    theta = _scalar(row, "theta", where, 0.0)
    jtype_name = str(row.get("type", "revolute"))
    if jtype_name not in _TYPES:
        raise RobotError(f"{where}: type must be 'revolute' or 'prismatic', got "
                         f"{jtype_name!r}")
    jtype = _TYPES[jtype_name]
    mass = _scalar(row, "mass", where)
    com = _vector(row, "com", 3, where)
    ixx, iyy, izz, ixy, ixz, iyz = _vector(row, "inertia", 6, where)
    ic = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    local = dynamic_parameters(mass, com, ic)
    problem = parameter_problem(local)
    jname = str(row.get("name", f"joint{i + 1}"))
    if problem is not None:
        raise RobotError(f"{where} (link of joint '{jname}'): {problem}")
    if convention == "standard":
        left = _rz(theta) if jtype == REVOLUTE else _compose(_rz(theta), _tz(d))
        right = (_compose(_tz(d), _tx(a), _rx(alpha)) if jtype == REVOLUTE
                 else _compose(_tx(a), _rx(alpha)))
        placement = _compose(after_prev, left)
        link_params = transform_parameters(local, *right)  # {i} -> J_i
        after_prev = right
    else:
        placement = _compose(_rx(alpha), _tx(a), _rz(theta), _tz(d))
        link_params = local
    entry = {"names": jname, "lnames": f"link{i + 1}", "types": jtype,
             "axes": np.array([0.0, 0.0, 1.0]), "rots": placement[0], "trans": placement[1],
             "params": link_params, "arm": _scalar(row, "armature", where, 0.0),
             "lo": _scalar(row, "lower", where, -math.inf),
             "hi": _scalar(row, "upper", where, math.inf),
             "vel": _scalar(row, "velocity", where, math.inf),
             "eff": _scalar(row, "effort", where, math.inf)}
    return entry, after_prev

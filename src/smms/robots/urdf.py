r"""URDF files to :class:`~smms.robots.description.ChainDescription` (fixed-base serial chains,
read from any tree as leniently as Pinocchio's ``buildModelFromUrdf``).

Read with :mod:`xml.etree.ElementTree` (no dependency). What is read:

========================  ===================================================================
URDF                      use
========================  ===================================================================
``<joint type>``          ``revolute``, ``prismatic`` and ``continuous`` (an unbounded
                          revolute joint) move; ``fixed`` is merged into its parent;
                          ``floating``, ``planar`` (and unknown types) are refused on the
                          chain, merged at the identity off it (``tip``)
``<origin xyz rpy>``      the joint placement, R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes);
                          composed through fixed joints
``<axis xyz>``            normalised; default (1, 0, 0) as in the URDF spec; zero is refused
``<limit>``               per the URDF spec: ``lower``/``upper`` default 0 when the element is
                          there (Pinocchio too); ``velocity``/``effort`` inf when absent (the
                          spec requires them; Pinocchio refuses the file); a revolute or
                          prismatic joint without ``<limit>`` is unbounded (the spec and
                          Pinocchio refuse it); a continuous joint has no position limits
``<mimic>``               refused on the chain (lock the joint instead)
``<inertial>``            ``<origin>`` (COM position and the rotation of the inertia axes),
                          ``<mass value>``, ``<inertia ixx ixy ixz iyy iyz izz>`` (all six
                          required, about the COM); a link without it is massless (a moving
                          link without it warns, :class:`MasslessLinkWarning`)
ignored                   ``<visual>``, ``<collision>``, ``<dynamics>`` (damping/friction),
                          ``<transmission>``, ``<gazebo>`` and any other extension element
========================  ===================================================================

The base frame is the root link's frame (the link that is no joint's child); everything fixed
to it before the first moving joint is static and dropped. Physical consistency is checked on
each *merged body* (a moving link with everything fixed to it), as Pinocchio's merged
inertias are: a sensor link whose own inertia violates the triangle inequality loads when its
body is consistent.

The moving joints must form one chain. With ``tip`` (a link name) the chain is the path from
the root to that link and every other joint is locked, at its ``lock`` value or 0 (its
subtree merged into the body it hangs from): Pinocchio's ``buildReducedModel`` with those
joints and that configuration. Without ``tip``, a link from which two branches lead to moving
joints is refused, naming the link and both joints. A joint in ``lock`` becomes a fixed joint
at that value (its origin composed with the joint motion at ``q = value``).

Every link ends up in one body: ``ChainDescription.frames`` maps a link name to (body index,
R, p), its placement in that body's joint frame (payloads by ``payload_frame``).

Errors are :class:`~smms.robots.description.RobotError` messages of the form
``"FILE: joint 'x': reason"`` / ``"FILE: link 'x': reason"`` / ``"FILE:LINE: malformed XML
(...)"``.

References
----------
ROS URDF XML specification (wiki.ros.org/urdf/XML: ``joint``, ``link``, ``inertial``,
``limit``); Pinocchio ``parsers/urdf`` (fixed-joint merging, placements) and
``buildReducedModel``; Featherstone (2008) Sec. 4.1.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from smms.robots.description import (
    PRISMATIC,
    REVOLUTE,
    ChainDescription,
    RobotError,
    dynamic_parameters,
    joint_transform,
    parameter_problem,
    rpy_matrix,
    transform_parameters,
)

_MOVING = {"revolute": REVOLUTE, "prismatic": PRISMATIC, "continuous": REVOLUTE}
_REFUSED = {
    "floating": "floating joints are not supported (fixed-base serial chains only)",
    "planar": "planar joints are not supported (serial chains of 1-DOF joints only)",
}
_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


class MasslessLinkWarning(UserWarning):
    """A moving link without ``<inertial>``, read as massless (as Pinocchio does)."""


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf
    effort: float = math.inf
    mimic: bool = False


@dataclass
class _Tree:
    src: str
    robot_name: str
    link_elems: dict[str, ET.Element]
    joints: dict[str, _Joint]
    children: dict[str, list[str]]  # link -> joint names
    parent_of: dict[str, str]  # link -> joint name
    root: str
    order: list[str] = field(default_factory=list)  # links, parents before children


# --------------------------------------------------------------------------- parsing helpers
def _floats(text: str | None, count: int, default: tuple[float, ...], where: str,
            what: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    parts = text.split()
    try:
        values = [float(s) for s in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise RobotError(f"{where}: {what} '{text}' is not {count} finite numbers")
    return np.array(values, dtype=float)


def _number(elem: ET.Element, key: str, where: str, default: float | None = None) -> float:
    text = elem.get(key)
    if text is None:
        if default is None:
            raise RobotError(f"{where}: <{elem.tag}> has no '{key}' attribute")
        return default
    try:
        value = float(text)
    except ValueError:
        raise RobotError(f"{where}: <{elem.tag}> {key}='{text}' is not a number") from None
    if math.isnan(value):
        raise RobotError(f"{where}: <{elem.tag}> {key} is NaN")
    return value


def _origin(elem: ET.Element, where: str) -> tuple[np.ndarray, np.ndarray]:
    origin = elem.find("origin")
    if origin is None:
        return np.eye(3), np.zeros(3)
    xyz = _floats(origin.get("xyz"), 3, (0.0, 0.0, 0.0), where, "origin xyz")
    rpy = _floats(origin.get("rpy"), 3, (0.0, 0.0, 0.0), where, "origin rpy")
    return rpy_matrix(rpy), xyz


def _parse_inertial(link: ET.Element, where: str) -> np.ndarray | None:
    """π of a link's ``<inertial>`` about the link frame origin, or None without one. Only
    finiteness and m ≥ 0 are checked here; consistency is a merged body's (module docstring)."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    rot, com = _origin(inertial, where)
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise RobotError(f"{where}: <inertial> has no <mass>")
    mass = _number(mass_el, "value", where)
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        raise RobotError(f"{where}: <inertial> has no <inertia>")
    ixx, ixy, ixz, iyy, iyz, izz = (_number(inertia_el, k, where) for k in _INERTIA_KEYS)
    ic = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if not (math.isfinite(mass) and np.all(np.isfinite(ic))):
        raise RobotError(f"{where}: inertial values are not finite")
    if mass < 0.0:
        raise RobotError(f"{where}: negative mass {mass:g} kg")
    # the <inertia> values are about the COM, in the axes of the inertial <origin>
    return dynamic_parameters(mass, com, rot @ ic @ rot.T)


def _parse_limit(elem: ET.Element, joint: _Joint, where: str) -> None:
    """``<limit>`` per the URDF spec (module docstring) into ``joint``."""
    limit = elem.find("limit")
    if limit is None:
        return
    if joint.type != "continuous":
        joint.lower = _number(limit, "lower", where, 0.0)
        joint.upper = _number(limit, "upper", where, 0.0)
    joint.velocity = _number(limit, "velocity", where, math.inf)
    joint.effort = _number(limit, "effort", where, math.inf)


def _parse_joint(elem: ET.Element, path: str, links: dict[str, ET.Element]) -> _Joint:
    name = elem.get("name")
    if not name:
        raise RobotError(f"{path}: a <joint> has no name")
    where = f"{path}: joint '{name}'"
    jtype = elem.get("type")
    if jtype is None:
        raise RobotError(f"{where}: no type")
    ends = {}
    for tag in ("parent", "child"):
        el = elem.find(tag)
        if el is None or not el.get("link"):
            raise RobotError(f"{where}: no <{tag} link=...>")
        if el.get("link") not in links:
            raise RobotError(f"{where}: {tag} link '{el.get('link')}' is not defined")
        ends[tag] = el.get("link")
    rot, xyz = _origin(elem, where)
    axis_el = elem.find("axis")
    axis = _floats(None if axis_el is None else axis_el.get("xyz"), 3, (1.0, 0.0, 0.0),
                   where, "axis xyz")
    norm = float(np.linalg.norm(axis))
    if jtype != "fixed" and norm == 0.0:
        raise RobotError(f"{where}: axis is the zero vector")
    joint = _Joint(name=name, type=jtype, parent=ends["parent"], child=ends["child"],
                   rotation=rot, translation=xyz, axis=axis / norm if norm > 0 else axis,
                   mimic=elem.find("mimic") is not None)
    _parse_limit(elem, joint, where)
    return joint


def _read_tree(path: str | os.PathLike[str]) -> _Tree:
    """Parse the file into links, joints and the tree (root, parents before children)."""
    src = str(path)
    from smms.inputs import special_file

    why = special_file(path)  # a FIFO would block the parser forever
    if why is not None:
        raise RobotError(f"{src}: {why}")
    try:
        tree = ET.parse(path)
    except FileNotFoundError:
        raise RobotError(f"{src}: no such file") from None
    except IsADirectoryError:
        raise RobotError(f"{src}: is a directory, not a URDF file") from None
    except ET.ParseError as err:
        line, _ = err.position
        raise RobotError(f"{src}:{line}: malformed XML ({err})") from None
    root = tree.getroot()
    if root.tag != "robot":
        raise RobotError(f"{src}: root element is <{root.tag}>, expected <robot>")
    link_elems: dict[str, ET.Element] = {}
    for el in root.findall("link"):
        lname = el.get("name")
        if not lname:
            raise RobotError(f"{src}: a <link> has no name")
        if lname in link_elems:
            raise RobotError(f"{src}: link '{lname}': defined twice")
        link_elems[lname] = el
    if not link_elems:
        raise RobotError(f"{src}: no <link>")
    joints: dict[str, _Joint] = {}
    parent_of: dict[str, str] = {}
    children: dict[str, list[str]] = {k: [] for k in link_elems}
    for el in root.findall("joint"):
        j = _parse_joint(el, src, link_elems)
        if j.name in joints:
            raise RobotError(f"{src}: joint '{j.name}': defined twice")
        if j.child in parent_of:
            raise RobotError(f"{src}: link '{j.child}': child of two joints "
                             f"('{parent_of[j.child]}' and '{j.name}'), not a tree")
        joints[j.name] = j
        parent_of[j.child] = j.name
        children[j.parent].append(j.name)
    roots = [k for k in link_elems if k not in parent_of]
    if len(roots) != 1:
        raise RobotError(f"{src}: expected one root link (a link that is no joint's child), "
                         f"found {len(roots)}: {roots}")
    t = _Tree(src, root.get("name") or Path(src).stem, link_elems, joints, children,
              parent_of, roots[0])
    # iterative DFS; a cycle leaves links unreached (every link has one parent, the root none)
    stack = [t.root]
    while stack:
        lname = stack.pop()
        t.order.append(lname)
        stack.extend(joints[jn].child for jn in children[lname])
    if len(t.order) != len(link_elems):
        unreached = sorted(set(link_elems) - set(t.order))
        raise RobotError(f"{src}: link '{unreached[0]}': not connected to the root link "
                         f"'{t.root}' (a cycle or a separate tree)")
    return t


# --------------------------------------------------------------------------- locking
def _path_joints(t: _Tree, tip: str) -> set[str]:
    """The joints on the path from the root to link ``tip``."""
    if tip not in t.link_elems:
        raise RobotError(f"{t.src}: link '{tip}': named as the tip but not in the file")
    path, link = set(), tip
    while link in t.parent_of:
        path.add(t.parent_of[link])
        link = t.joints[t.parent_of[link]].parent
    return path


def _lock_values(t: _Tree, lock: dict[str, float], tip: str | None) -> dict[str, float]:
    """Joint → value for every joint to lock: ``lock``, and with ``tip`` every movable joint
    off the root-to-tip path (at its ``lock`` value or 0; floating and planar at the
    identity, marked NaN)."""
    for jname in lock:
        if jname not in t.joints:
            raise RobotError(f"{t.src}: joint '{jname}': named in lock but not in the file")
    values = {k: float(v) for k, v in lock.items()}
    if tip is None:
        return values
    on_path = _path_joints(t, tip)
    for j in t.joints.values():
        if j.name in on_path or j.name in values or j.type == "fixed":
            continue
        values[j.name] = math.nan if j.type in _REFUSED else 0.0
    return values


def _lock(t: _Tree, j: _Joint, value: float, auto: bool) -> None:
    """Make ``j`` a fixed joint at ``value`` (NaN: the identity of a floating/planar joint)."""
    where = f"{t.src}: joint '{j.name}'"
    if math.isnan(value) and j.type in _REFUSED:
        j.type = "fixed"
        return
    if not math.isfinite(value):
        raise RobotError(f"{where}: lock value {value} is not finite")
    if j.type not in _MOVING:
        if j.type == "fixed":
            raise RobotError(f"{where}: named in lock but already fixed")
        raise RobotError(f"{where}: a {j.type} joint cannot be locked at one value")
    if not (j.lower <= value <= j.upper):
        how = ("is off the chain to the tip and locked at 0 by default; give plant.lock a "
               "value inside them" if auto else "")
        raise RobotError(f"{where}: lock value {value} outside its limits "
                         f"[{j.lower}, {j.upper}]{'; it ' + how if how else ''}")
    rj, pj = joint_transform(_MOVING[j.type], j.axis, value)
    j.translation = j.rotation @ pj + j.translation
    j.rotation = j.rotation @ rj
    j.type = "fixed"


def _moving_chain(t: _Tree) -> list[str]:
    """The moving joints from the base, refusing unsupported joints and branches."""
    src = t.src
    moving = set()
    for j in t.joints.values():
        if j.type == "fixed":
            continue
        if j.type in _REFUSED:
            raise RobotError(f"{src}: joint '{j.name}': {_REFUSED[j.type]}")
        if j.type not in _MOVING:
            raise RobotError(f"{src}: joint '{j.name}': unknown joint type '{j.type}'")
        if j.mimic:
            raise RobotError(f"{src}: joint '{j.name}': <mimic> joints are not supported; "
                             f"lock it (lock={{'{j.name}': 0.0}})")
        moving.add(j.name)
    if not moving:
        raise RobotError(f"{src}: no revolute, continuous or prismatic joint to move")
    has_moving: dict[str, bool] = {}
    for lname in reversed(t.order):
        has_moving[lname] = any(jn in moving or has_moving[t.joints[jn].child]
                                for jn in t.children[lname])
    chain, current = [], t.root
    while True:
        branches = [jn for jn in t.children[current]
                    if jn in moving or has_moving[t.joints[jn].child]]
        if len(branches) > 1:
            raise RobotError(f"{src}: link '{current}': the chain branches into several moving "
                             f"chains (joints {', '.join(repr(b) for b in branches)}); name the "
                             "chain's end link (plant.tip) or lock all but one branch, e.g. "
                             "lock={'" + branches[1] + "': 0.0}")
        if not branches:
            return chain
        if branches[0] in moving:
            chain.append(branches[0])
        current = t.joints[branches[0]].child


# --------------------------------------------------------------------------- bodies
def _bodies(t: _Tree, chain: list[str]) -> tuple[list[np.ndarray], dict, list[str]]:
    """Merge every link into its body: (π per body about its joint frame, frames: link →
    (body, R, p), the moving links without ``<inertial>``). Links before the first moving
    joint are static (body −1) and dropped."""
    index = {jn: i for i, jn in enumerate(chain)}
    params = [np.zeros(10) for _ in chain]
    frames: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
    massless = []
    place = {t.root: (-1, np.eye(3), np.zeros(3))}
    for lname in t.order:  # parents before children
        body, rot, pos = place[lname]
        if body >= 0:
            frames[lname] = (body, rot, pos)
            own = _parse_inertial(t.link_elems[lname], f"{t.src}: link '{lname}'")
            if own is not None:
                params[body] += transform_parameters(own, rot, pos)
            elif lname in t.parent_of and t.parent_of[lname] in index:
                massless.append(lname)
        for jn in t.children[lname]:
            j = t.joints[jn]
            if jn in index:
                place[j.child] = (index[jn], np.eye(3), np.zeros(3))
            else:
                place[j.child] = (body, rot @ j.rotation, rot @ j.translation + pos)
    return params, frames, massless


def _placements(t: _Tree, chain: list[str], frames: dict) -> tuple[list, list]:
    """(R_i, p_i) of each moving joint in the previous joint frame (the base for i = 0)."""
    rots, trans = [], []
    for jn in chain:
        j = t.joints[jn]
        if j.parent in frames:
            _, r0, p0 = frames[j.parent]
        else:  # the static base: the root's frame, composed through fixed joints
            r0, p0 = _static_placement(t, j.parent)
        rots.append(r0 @ j.rotation)
        trans.append(r0 @ j.translation + p0)
    return rots, trans


def _static_placement(t: _Tree, link: str) -> tuple[np.ndarray, np.ndarray]:
    """A static link's placement in the root frame."""
    rot, pos = np.eye(3), np.zeros(3)
    while link in t.parent_of:
        j = t.joints[t.parent_of[link]]
        rot, pos = j.rotation @ rot, j.rotation @ pos + j.translation
        link = j.parent
    return rot, pos


# --------------------------------------------------------------------------- the loader
def load_urdf(path: str | os.PathLike[str], lock: dict[str, float] | None = None, *,
              name: str | None = None, tip: str | None = None) -> ChainDescription:
    """Load the serial chain of a URDF file (module docstring for what is read and refused).

    Parameters
    ----------
    path : str or path-like
        The URDF file.
    lock : dict, optional
        Joint name → value (rad or m): those joints are treated as fixed at that value.
    name : str, optional
        The description's name (default: the ``<robot name>``).
    tip : str, optional
        A link: the chain from the root to it; every other joint locked (module docstring).

    Returns
    -------
    ChainDescription
        Validated (:meth:`ChainDescription.validate`), with ``source`` = ``str(path)``,
        zero armature, gravity along −z of the root link and ``frames`` for every link of a
        moving body.

    Raises
    ------
    RobotError
        Naming the file and the joint, link or XML line and the reason.

    Warns
    -----
    MasslessLinkWarning
        For each moving link without ``<inertial>``.
    """
    t = _read_tree(path)
    src = t.src
    user_lock = dict(lock or {})
    for jname, value in _lock_values(t, user_lock, tip).items():
        _lock(t, t.joints[jname], value, auto=jname not in user_lock)
    chain = _moving_chain(t)
    params, frames, massless = _bodies(t, chain)
    for lname in massless:
        warnings.warn(f"{src}: link '{lname}': no <inertial> on a moving link; read as "
                      "massless (as Pinocchio does)", MasslessLinkWarning, stacklevel=2)
    rots, trans = _placements(t, chain, frames)
    joints = [t.joints[jn] for jn in chain]
    lnames = [j.child for j in joints]
    for i, ln in enumerate(lnames):
        problem = parameter_problem(params[i])
        if problem is not None:
            raise RobotError(f"{src}: link '{ln}': {problem} (the merged body: the link and "
                             "every link fixed to it)")
    desc = ChainDescription(
        name=name if name is not None else t.robot_name,
        source=src,
        joint_names=tuple(chain),
        link_names=tuple(lnames),
        joint_type=np.array([_MOVING[j.type] for j in joints], dtype=np.int64),
        axis=np.array([j.axis for j in joints]),
        rotation=np.array(rots),
        translation=np.array(trans),
        inertia=np.array(params),
        armature=np.zeros(len(chain)),
        lower=np.array([j.lower for j in joints]),
        upper=np.array([j.upper for j in joints]),
        velocity=np.array([j.velocity for j in joints]),
        effort=np.array([j.effort for j in joints]),
        gravity_dir=np.array([0.0, 0.0, -1.0]),
        frames=frames,
    )
    return desc.validate()

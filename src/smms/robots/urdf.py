r"""URDF files to :class:`~smms.robots.description.ChainDescription` (serial chains only).

Read with :mod:`xml.etree.ElementTree` (no dependency). What is read:

========================  ===================================================================
URDF                      use
========================  ===================================================================
``<joint type>``          ``revolute`` and ``prismatic`` move; ``fixed`` is merged into its
                          parent; ``continuous``, ``floating``, ``planar`` (and unknown types)
                          are refused unless named in ``lock``
``<origin xyz rpy>``      the joint placement, R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes);
                          composed through fixed joints
``<axis xyz>``            normalised; default (1, 0, 0) as in the URDF spec; zero is refused
``<limit>``               ``lower``/``upper``/``velocity``/``effort``; an absent attribute (or
                          element) means −inf/+inf/inf/inf
``<mimic>``               refused (lock the joint instead)
``<inertial>``            ``<origin>`` (COM position and the rotation of the inertia axes),
                          ``<mass value>``, ``<inertia ixx ixy ixz iyy iyz izz>`` (all six
                          required, about the COM); required on every link that moves right
                          after a moving joint; optional (zero) on fixed-attached frames
ignored                   ``<visual>``, ``<collision>``, ``<dynamics>`` (damping/friction),
                          ``<transmission>``, ``<gazebo>`` and any other extension element
========================  ===================================================================

The base frame is the root link's frame (the link that is no joint's child); everything fixed
to it before the first moving joint is static and dropped. The moving joints must form one
chain: a link from which two different branches lead to moving joints is refused, naming the
link and both joints. A joint in ``lock`` becomes a fixed joint at that value (its origin
composed with the joint motion at ``q = value``), which is how Pinocchio's
``buildReducedModel`` locks joints; mimic and continuous joints may be locked.

Errors are :class:`~smms.robots.description.RobotError` messages of the form
``"FILE: joint 'x': reason"`` / ``"FILE: link 'x': reason"`` / ``"FILE:LINE: malformed XML
(...)"``.

References
----------
ROS URDF XML specification (wiki.ros.org/urdf/XML: ``joint``, ``link``, ``inertial``);
Pinocchio ``parsers/urdf`` (fixed-joint merging, placements); Featherstone (2008) Sec. 4.1.
"""

from __future__ import annotations

import math
import os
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

_MOVING = {"revolute": REVOLUTE, "prismatic": PRISMATIC}
_REFUSED = {
    "continuous": "continuous (unbounded revolute) joints are not supported; give it limits "
                  "(type=\"revolute\") or lock it",
    "floating": "floating joints are not supported (fixed-base serial chains only)",
    "planar": "planar joints are not supported (serial chains of 1-DOF joints only)",
}
_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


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
class _Link:
    name: str
    params: np.ndarray | None  # π about the link frame origin, or None when no <inertial>
    children: list[str] = field(default_factory=list)  # joint names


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
    problem = parameter_problem(dynamic_parameters(mass, np.zeros(3), ic))
    if problem is not None:
        raise RobotError(f"{where}: {problem}")
    return dynamic_parameters(mass, com, rot @ ic @ rot.T)


def _parse_joint(elem: ET.Element, path: str, links: dict[str, _Link]) -> _Joint:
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
    limit = elem.find("limit")
    if limit is not None:
        joint.lower = _number(limit, "lower", where, -math.inf)
        joint.upper = _number(limit, "upper", where, math.inf)
        joint.velocity = _number(limit, "velocity", where, math.inf)
        joint.effort = _number(limit, "effort", where, math.inf)
    return joint


# --------------------------------------------------------------------------- the loader
def load_urdf(path: str | os.PathLike[str], lock: dict[str, float] | None = None, *,
              name: str | None = None) -> ChainDescription:
    """Load the serial chain of a URDF file (module docstring for what is read and refused).

    Parameters
    ----------
    path : str or path-like
        The URDF file.
    lock : dict, optional
        Joint name → value (rad or m): those joints are treated as fixed at that value.
    name : str, optional
        The description's name (default: the ``<robot name>``).

    Returns
    -------
    ChainDescription
        Validated (:meth:`ChainDescription.validate`), with ``source`` = ``str(path)``,
        zero armature and gravity along −z of the root link.

    Raises
    ------
    RobotError
        Naming the file and the joint, link or XML line and the reason.
    """
    src = str(path)
    lock = dict(lock or {})
    try:
        tree = ET.parse(path)
    except FileNotFoundError:
        raise RobotError(f"{src}: no such file") from None
    except IsADirectoryError:
        raise RobotError(f"{src}: is a directory, not a URDF file") from None
    except ET.ParseError as err:
        line, col = err.position
        raise RobotError(f"{src}:{line}: malformed XML ({err})") from None
    root = tree.getroot()
    if root.tag != "robot":
        raise RobotError(f"{src}: root element is <{root.tag}>, expected <robot>")

    # links (inertials are parsed lazily below: only where they are used)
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
    links = {k: _Link(k, None) for k in link_elems}

    joints: dict[str, _Joint] = {}
    parent_of: dict[str, str] = {}
    for el in root.findall("joint"):
        j = _parse_joint(el, src, links)
        if j.name in joints:
            raise RobotError(f"{src}: joint '{j.name}': defined twice")
        if j.child in parent_of:
            raise RobotError(f"{src}: link '{j.child}': child of two joints "
                             f"('{parent_of[j.child]}' and '{j.name}'), not a tree")
        joints[j.name] = j
        parent_of[j.child] = j.name
        links[j.parent].children.append(j.name)

    for jname in lock:
        if jname not in joints:
            raise RobotError(f"{src}: joint '{jname}': named in lock but not in the file")

    # joint types after locking
    moving: dict[str, int] = {}
    for j in joints.values():
        if j.name in lock:
            value = float(lock[j.name])
            where = f"{src}: joint '{j.name}'"
            if not math.isfinite(value):
                raise RobotError(f"{where}: lock value {value} is not finite")
            if j.type in ("revolute", "continuous", "prismatic"):
                if j.type != "continuous" and not (j.lower <= value <= j.upper):
                    raise RobotError(f"{where}: lock value {value} outside its limits "
                                     f"[{j.lower}, {j.upper}]")
                jt = PRISMATIC if j.type == "prismatic" else REVOLUTE
                rj, pj = joint_transform(jt, j.axis, value)
                j.translation = j.rotation @ pj + j.translation
                j.rotation = j.rotation @ rj
                j.type = "fixed"
            elif j.type == "fixed":
                raise RobotError(f"{where}: named in lock but already fixed")
            else:
                raise RobotError(f"{where}: a {j.type} joint cannot be locked at one value")
            continue
        if j.type == "fixed":
            continue
        if j.type in _REFUSED:
            raise RobotError(f"{src}: joint '{j.name}': {_REFUSED[j.type]}")
        if j.type not in _MOVING:
            raise RobotError(f"{src}: joint '{j.name}': unknown joint type '{j.type}'")
        if j.mimic:
            raise RobotError(f"{src}: joint '{j.name}': <mimic> joints are not supported; "
                             f"lock it (lock={{'{j.name}': 0.0}})")
        moving[j.name] = _MOVING[j.type]

    roots = [k for k in links if k not in parent_of]
    if len(roots) != 1:
        raise RobotError(f"{src}: expected one root link (a link that is no joint's child), "
                         f"found {len(roots)}: {roots}")
    root_link = roots[0]

    # reachability and the links whose subtree holds a moving joint (iterative DFS; a cycle
    # would leave links unreached since every link has one parent and the root none)
    order: list[str] = []
    stack = [root_link]
    while stack:
        lname = stack.pop()
        order.append(lname)
        stack.extend(joints[jn].child for jn in links[lname].children)
    if len(order) != len(links):
        unreached = sorted(set(links) - set(order))
        raise RobotError(f"{src}: link '{unreached[0]}': not connected to the root link "
                         f"'{root_link}' (a cycle or a separate tree)")
    has_moving: dict[str, bool] = {}
    for lname in reversed(order):
        has_moving[lname] = any(jn in moving or has_moving[joints[jn].child]
                                for jn in links[lname].children)
    if not moving:
        raise RobotError(f"{src}: no revolute or prismatic joint to move")

    def params_of(lname: str) -> np.ndarray | None:
        return _parse_inertial(link_elems[lname], f"{src}: link '{lname}'")

    def fixed_subtree(lname: str, rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Parameters, in the frame where ``lname`` sits at (rot, pos), of ``lname``'s
        own inertial and of every link fixed below it."""
        total = np.zeros(10)
        own = params_of(lname)
        if own is not None:
            total += transform_parameters(own, rot, pos)
        for jn in links[lname].children:
            j = joints[jn]
            total += fixed_subtree(j.child, rot @ j.rotation, rot @ j.translation + pos)
        return total

    # walk the chain
    names, lnames, types, axes, rots, trans, params = [], [], [], [], [], [], []
    lo, hi, vel, eff = [], [], [], []
    current = root_link
    acc_r, acc_p = np.eye(3), np.zeros(3)  # placement of `current` in the last moving frame
    body = -1  # index of the body `current` belongs to (-1: the static base)
    while True:
        branches = [jn for jn in links[current].children
                    if jn in moving or has_moving[joints[jn].child]]
        if len(branches) > 1:
            raise RobotError(f"{src}: link '{current}': the chain branches into several moving "
                             f"chains (joints {', '.join(repr(b) for b in branches)}); lock "
                             "all but one branch, e.g. lock={'" + branches[1] + "': 0.0}")
        # merge everything fixed below `current` that does not lead to a moving joint
        for jn in links[current].children:
            if jn in branches:
                continue
            j = joints[jn]
            if body >= 0:
                params[body] += fixed_subtree(j.child, acc_r @ j.rotation,
                                              acc_r @ j.translation + acc_p)
        if not branches:
            break
        j = joints[branches[0]]
        r_j = acc_r @ j.rotation
        p_j = acc_r @ j.translation + acc_p
        if j.name in moving:
            child_params = params_of(j.child)
            if child_params is None:
                raise RobotError(f"{src}: link '{j.child}': no <inertial> on a moving link "
                                 f"(the child of joint '{j.name}')")
            names.append(j.name)
            lnames.append(j.child)
            types.append(moving[j.name])
            axes.append(j.axis)
            rots.append(r_j)
            trans.append(p_j)
            params.append(child_params.copy())
            lo.append(j.lower)
            hi.append(j.upper)
            vel.append(j.velocity)
            eff.append(j.effort)
            body += 1
            acc_r, acc_p = np.eye(3), np.zeros(3)
        else:
            # a fixed link on the way to the next moving joint: merge its own inertial
            if body >= 0:
                own = params_of(j.child)
                if own is not None:
                    params[body] += transform_parameters(own, r_j, p_j)
            acc_r, acc_p = r_j, p_j
        current = j.child

    n = len(names)
    desc = ChainDescription(
        name=name if name is not None else (root.get("name") or Path(src).stem),
        source=src,
        joint_names=tuple(names),
        link_names=tuple(lnames),
        joint_type=np.array(types, dtype=np.int64),
        axis=np.array(axes),
        rotation=np.array(rots),
        translation=np.array(trans),
        inertia=np.array(params),
        armature=np.zeros(n),
        lower=np.array(lo),
        upper=np.array(hi),
        velocity=np.array(vel),
        effort=np.array(eff),
        gravity_dir=np.array([0.0, 0.0, -1.0]),
    )
    return desc.validate()

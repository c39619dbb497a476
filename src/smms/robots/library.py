"""Shipped robots by name: small vendored URDF texts in ``smms/robots/data/``.

=========  ====  ======================================================================
name       DOF   file and notes
=========  ====  ======================================================================
``panda``  7     ``panda.urdf`` (Franka Emika Panda); the two finger joints are locked at 0
                 and the hand and fingers merged into link 7
``ur5``    6     ``ur5.urdf`` (Universal Robots UR5, CB3); the reference cases' UR5
``ur10``   6     ``ur10.urdf`` (Universal Robots UR10, CB3)
``xarm7``  7     ``xarm7.urdf`` (UFACTORY xArm7); its last link is light (I ≈ 1e-4 kg m²)
=========  ====  ======================================================================

All come from the PyPI package ``example-robot-data`` 6.0.0 with meshes, visual and collision
elements stripped; ``data/README.md`` lists sources, licences and documented armature values
(:func:`documented_armature`). Descriptions are built once per process and cached (they are
immutable). URDFs carry no armature, so shipped descriptions have zero armature; add it with
:meth:`ChainDescription.with_armature`.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

import numpy as np

from smms.robots.description import ChainDescription, RobotError
from smms.robots.urdf import load_urdf

#: name -> (file in data/, joints locked at a value)
_SHIPPED: dict[str, tuple[str, dict[str, float]]] = {
    "panda": ("panda.urdf", {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}),
    "ur5": ("ur5.urdf", {}),
    "ur10": ("ur10.urdf", {}),
    "xarm7": ("xarm7.urdf", {}),
}

#: name -> (armature per joint in kg m², source). Reflected rotor inertias from public
#: sources; see data/README.md for the exact provenance and caveats. Robots without a
#: published value are absent.
_ARMATURE: dict[str, tuple[tuple[float, ...], str]] = {
    "panda": (
        (0.605721456, 0.605721456, 0.462474144, 0.462474144,
         0.205544064, 0.205544064, 0.205544064),
        "Franka's motor_inertia x gear_ratio^2 (4.206399e-5 x 120^2 for joints 1-2, "
        "3.211626e-5 x 120^2 for joints 3-4, 3.211626e-5 x 80^2 for joints 5-7) from "
        "franka_description robots/fp3/dynamics.yaml, stated by Drake's "
        "manipulation/models/franka_description/README.md to be Franka's reflected inertias "
        "for the FR3; the Panda (FER) itself has no published value",
    ),
    "ur5": (
        (0.1,) * 6,
        "MuJoCo Menagerie universal_robots_ur5e/ur5e.xml (armature 0.1 on every joint; its "
        "README says these values 'have not been carefully tuned'); UR5e, not the CB3 UR5; "
        "Universal Robots publishes no rotor inertia",
    ),
    "ur10": (
        (0.1,) * 6,
        "MuJoCo Menagerie universal_robots_ur10e/ur10e.xml (armature 0.1 on every joint, a "
        "modelling value); UR10e, not the CB3 UR10; Universal Robots publishes no rotor inertia",
    ),
}


def shipped_names() -> tuple[str, ...]:
    """Names accepted by :func:`shipped`, sorted."""
    return tuple(sorted(_SHIPPED))


def data_path(name: str) -> str:
    """Path of a shipped robot's vendored URDF file."""
    if name not in _SHIPPED:
        raise RobotError(f"unknown robot {name!r}; shipped robots: {', '.join(shipped_names())}")
    return str(resources.files("smms.robots").joinpath("data", _SHIPPED[name][0]))


def shipped(name: str, lock: dict[str, float] | None = None,
            tip: str | None = None) -> ChainDescription:
    """The shipped robot ``name`` (module docstring) as a validated description with
    ``source = name``, zero armature and gravity along −z of the URDF base.

    ``lock`` (joint name → value) locks further joints on top of the robot's own locks (the
    Panda's fingers), e.g. ``shipped("panda", lock={"panda_joint7": 0.0})`` for a 6-DOF arm.
    ``tip`` (a link) ends the chain there (:func:`~smms.robots.urdf.load_urdf`). Without
    ``lock`` and ``tip`` the description is built once per process and cached (it is
    immutable).
    """
    if not isinstance(name, str) or name not in _SHIPPED:
        raise RobotError(f"unknown robot {name!r}; shipped robots: {', '.join(shipped_names())}")
    if not lock and tip is None:
        return _shipped_cached(name)
    return _load(name, {**_SHIPPED[name][1], **(lock or {})}, tip)


@cache
def _shipped_cached(name: str) -> ChainDescription:
    return _load(name, _SHIPPED[name][1])


def _load(name: str, lock: dict[str, float], tip: str | None = None) -> ChainDescription:
    return load_urdf(data_path(name), lock=lock, name=name, tip=tip).replace(source=name)


def documented_armature(name: str) -> tuple[np.ndarray, str] | None:
    """(armature (n,), source) documented for the shipped robot ``name``, or ``None`` when no
    public source was found (``xarm7``). Not applied by :func:`shipped`."""
    if name not in _SHIPPED:
        raise RobotError(f"unknown robot {name!r}; shipped robots: {', '.join(shipped_names())}")
    if name not in _ARMATURE:
        return None
    values, source = _ARMATURE[name]
    return np.array(values), source

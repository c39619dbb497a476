"""Test helpers (not a test module): Pinocchio models and URDF text from a ChainDescription.

* :func:`to_pinocchio` builds a ``pin.Model`` joint by joint from a description (placements,
  axes, inertias, armature, limits, gravity), so that the dynamics kernels can be
  cross-checked on descriptions no URDF has (payloads, armature, DH tables);
* :func:`urdf_model` loads a URDF with Pinocchio's own parser (locking joints through
  ``buildReducedModel``), the independent reference for :func:`smms.robots.urdf.load_urdf`;
* :func:`to_urdf` writes a description as URDF text (for round-trip tests), optionally with
  each link's inertia split over extra fixed-jointed links and each placement split over a
  fixed intermediate frame, which ``load_urdf`` must merge back.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from smms.robots.description import PRISMATIC, REVOLUTE, ChainDescription, transform_parameters

G0 = 9.81


def _pin():
    import pinocchio as pin

    return pin


def _joint_model(jtype: int, axis: np.ndarray):
    pin = _pin()
    axis = np.asarray(axis, dtype=float)
    unit = {0: "X", 1: "Y", 2: "Z"}
    k = int(np.argmax(np.abs(axis)))
    aligned = np.array_equal(axis, np.eye(3)[k])
    if jtype == REVOLUTE:
        if aligned:
            return getattr(pin, f"JointModelR{unit[k]}")()
        return pin.JointModelRevoluteUnaligned(axis)
    if jtype == PRISMATIC:
        if aligned:
            return getattr(pin, f"JointModelP{unit[k]}")()
        return pin.JointModelPrismaticUnaligned(axis)
    raise ValueError(f"joint type {jtype}")


def to_pinocchio(desc: ChainDescription, g: float = G0):
    """A ``pin.Model`` of ``desc``: one joint per entry (RX/RY/RZ, PX/PY/PZ for axes equal to a
    unit vector, else Revolute/PrismaticUnaligned) placed at (rotation, translation), one body
    with ``Inertia.FromDynamicParameters(inertia[i])``, ``model.armature = desc.armature``,
    limits copied, gravity ``g * gravity_dir``; a body frame per link name."""
    pin = _pin()
    model = pin.Model()
    model.name = desc.name
    parent, frame = 0, 0
    for i in range(desc.n):
        placement = pin.SE3(np.array(desc.rotation[i]), np.array(desc.translation[i]))
        jid = model.addJoint(
            parent, _joint_model(int(desc.joint_type[i]), desc.axis[i]), placement,
            desc.joint_names[i],
            np.array([desc.effort[i]]), np.array([desc.velocity[i]]),
            np.array([desc.lower[i]]), np.array([desc.upper[i]]),
        )
        body = (pin.Inertia.Zero() if not np.any(desc.inertia[i])  # massless: no 0/0 COM
                else pin.Inertia.FromDynamicParameters(np.array(desc.inertia[i])))
        model.appendBodyToJoint(jid, body, pin.SE3.Identity())
        joint_frame = model.addJointFrame(jid, frame)
        frame = model.addBodyFrame(desc.link_names[i], jid, pin.SE3.Identity(), joint_frame)
        parent = jid
    model.armature = np.array(desc.armature)
    model.gravity = pin.Motion(np.concatenate([g * np.array(desc.gravity_dir), np.zeros(3)]))
    return model


def urdf_model(path: str | Path, lock: dict[str, float] | None = None):
    """Pinocchio's own model of a URDF file, with the joints in ``lock`` locked at their values
    (``buildReducedModel``); gravity is Pinocchio's default (0, 0, −9.81)."""
    pin = _pin()
    model = pin.buildModelFromUrdf(str(path))
    if lock:
        q = pin.neutral(model)
        ids = []
        for name, value in lock.items():
            jid = model.getJointId(name)
            q[model.joints[jid].idx_q] = value
            ids.append(jid)
        model = pin.buildReducedModel(model, ids, q)
    return model


def joint_axis(model, data, jid: int) -> np.ndarray:
    """Unit axis of 1-DOF joint ``jid`` in its own frame (from the local joint Jacobian)."""
    pin = _pin()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    jac = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL)
    col = jac[:, model.joints[jid].idx_v]
    lin, ang = col[:3], col[3:]
    return ang if np.linalg.norm(ang) > 0.5 else lin


# --------------------------------------------------------------------------- URDF writing
def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(values))


def _rpy(rot: np.ndarray) -> np.ndarray:
    """URDF rpy of a rotation (extrinsic x-y-z, R = Rz Ry Rx), via SciPy (independent)."""
    with warnings.catch_warnings():  # gimbal lock: SciPy still returns angles giving rot
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_matrix(rot).as_euler("xyz")


def _inertial_xml(params: np.ndarray, indent: str, rpy_inertia: np.ndarray | None = None) -> str:
    m = float(params[0])
    if m > 0:
        c = params[1:4] / m
    else:
        c = np.zeros(3)
    io = np.array([[params[4], params[5], params[7]],
                   [params[5], params[6], params[8]],
                   [params[7], params[8], params[9]]])
    ic = io - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    rot = np.eye(3) if rpy_inertia is None else Rotation.from_euler("xyz", rpy_inertia).as_matrix()
    ic_local = rot.T @ ic @ rot  # inertia in the axes of the inertial <origin>
    rpy = np.zeros(3) if rpy_inertia is None else rpy_inertia
    keys = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2),
            "izz": (2, 2)}
    attrs = " ".join(f'{k}="{float(ic_local[ij])!r}"' for k, ij in keys.items())
    return (f'{indent}<inertial>\n'
            f'{indent}  <origin xyz="{_fmt(c)}" rpy="{_fmt(rpy)}"/>\n'
            f'{indent}  <mass value="{m!r}"/>\n'
            f'{indent}  <inertia {attrs}/>\n'
            f'{indent}</inertial>\n')


def _limit_xml(desc: ChainDescription, i: int) -> str:
    attrs = []
    for key, value in (("lower", desc.lower[i]), ("upper", desc.upper[i]),
                       ("velocity", desc.velocity[i]), ("effort", desc.effort[i])):
        if np.isfinite(value):
            attrs.append(f'{key}="{float(value)!r}"')
    return f'    <limit {" ".join(attrs)}/>\n' if attrs else ""


def _rotation(rpy) -> np.ndarray:
    return Rotation.from_euler("xyz", np.asarray(rpy, dtype=float)).as_matrix()


def to_urdf(desc: ChainDescription, path: str | Path, *, origin_rpy: list | None = None,
            split_inertia: list | None = None, split_placement: list | None = None,
            inertia_rpy: list | None = None) -> Path:
    """Write ``desc`` as a URDF file and return its path.

    Rotations are written as URDF rpy; where the caller knows the angles it passes them, since
    recovering rpy from a matrix is ill-conditioned near pitch = ±π/2:

    * ``origin_rpy[i]``: the rpy of joint i's ``<origin>`` (of the part after the intermediate
      frame, when there is one); default: SciPy's extraction from the matrix;
    * ``split_placement[i]`` = ``(rpy, xyz)`` of a fixed intermediate frame between joint
      i−1's link and joint i (the joint's origin is then the rest of the placement);
    * ``split_inertia[i]`` = ``(fraction, rpy, xyz)``: that fraction of link i's parameters goes
      to an extra link fixed to link i at that placement;
    * ``inertia_rpy[i]`` rotates link i's ``<inertial>`` frame.
    """
    path = Path(path)
    out = [f'<?xml version="1.0"?>\n<robot name="{desc.name}">\n', '  <link name="base"/>\n']
    parent = "base"
    for i in range(desc.n):
        rot, pos = np.array(desc.rotation[i]), np.array(desc.translation[i])
        if split_placement is not None and split_placement[i] is not None:
            rpy1, p1 = split_placement[i]
            r1 = _rotation(rpy1)
            mid = f"mid{i}"
            out.append(f'  <link name="{mid}"/>\n')
            out.append(f'  <joint name="fixed_mid{i}" type="fixed">\n'
                       f'    <parent link="{parent}"/>\n    <child link="{mid}"/>\n'
                       f'    <origin xyz="{_fmt(p1)}" rpy="{_fmt(rpy1)}"/>\n  </joint>\n')
            # remaining placement: (r1, p1)^-1 (rot, pos)
            pos = r1.T @ (pos - np.asarray(p1, dtype=float))
            rot = r1.T @ rot
            parent = mid
        rpy = _rpy(rot) if origin_rpy is None or origin_rpy[i] is None else origin_rpy[i]
        child = desc.link_names[i]
        params = np.array(desc.inertia[i])
        extra = None
        if split_inertia is not None and split_inertia[i] is not None:
            frac, rpy2, p2 = split_inertia[i]
            r2, p2 = _rotation(rpy2), np.asarray(p2, dtype=float)
            extra_here = frac * params
            params = params - extra_here
            # express the split-off part in the extra link's frame: x_link = r2 x_extra + p2
            extra = (transform_parameters(extra_here, r2.T, -r2.T @ p2), rpy2, p2)
        rpy_i = None if inertia_rpy is None else inertia_rpy[i]
        out.append(f'  <link name="{child}">\n{_inertial_xml(params, "    ", rpy_i)}  </link>\n')
        jtype = "revolute" if desc.joint_type[i] == REVOLUTE else "prismatic"
        out.append(f'  <joint name="{desc.joint_names[i]}" type="{jtype}">\n'
                   f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
                   f'    <origin xyz="{_fmt(pos)}" rpy="{_fmt(rpy)}"/>\n'
                   f'    <axis xyz="{_fmt(desc.axis[i])}"/>\n{_limit_xml(desc, i)}  </joint>\n')
        if extra is not None:
            e_params, rpy2, p2 = extra
            out.append(f'  <link name="{child}_extra">\n{_inertial_xml(e_params, "    ")}'
                       '  </link>\n')
            out.append(f'  <joint name="{child}_extra_fixed" type="fixed">\n'
                       f'    <parent link="{child}"/>\n    <child link="{child}_extra"/>\n'
                       f'    <origin xyz="{_fmt(p2)}" rpy="{_fmt(rpy2)}"/>\n  </joint>\n')
        parent = child
    out.append("</robot>\n")
    path.write_text("".join(out))
    return path

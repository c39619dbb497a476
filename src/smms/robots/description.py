r"""Serial-chain robot descriptions as flat arrays (``ChainDescription``).

A :class:`ChainDescription` is the data the compiled n-DOF dynamics kernels run on: one entry
per moving joint, in chain order from the base, with every fixed joint already merged. It is
built by :func:`smms.robots.urdf.load_urdf`, :func:`smms.robots.dh.from_dh` or
:func:`smms.robots.library.shipped` and never changes (arrays are read-only; the ``with_*``
methods return new descriptions).

Frames and conventions (the same as Pinocchio's ``Model``):

=====================  ==========================================================  ===========
symbol                 meaning                                                     field
=====================  ==========================================================  ===========
n                      moving joints (revolute or prismatic)                       ``n``
{0}                    base frame: the URDF root link (gravity is expressed here)  —
{i}                    joint frame i = frame of the moving body after joint i      —
(R_i, p_i)             placement of {i} in {i−1} at q = 0: x_{i−1} = R_i x_i + p_i  ``rotation``,
                       (Pinocchio's ``model.jointPlacements[i+1]``)                ``translation``
s_i                    unit joint axis, expressed in {i}                           ``axis``
^{i−1}T_i(q_i)         (R_i, p_i) · exp(q_i s_i): rotation about / shift along s_i  —
π_i                    link i's 10 dynamic parameters about the origin of {i}      ``inertia``
I_a,i                  reflected rotor inertia (armature) of joint i               ``armature``
ĝ                      unit vector of gravity in {0}, default (0, 0, −1)           ``gravity_dir``
=====================  ==========================================================  ===========

Dynamic parameters use Pinocchio's order (``pin.Inertia.toDynamicParameters()``)::

    π = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

where c is the centre of mass in {i} and I = I_c + m (cᵀc 𝟙 − c cᵀ) the rotational inertia about
the origin of {i} (parallel-axis theorem).

Physical consistency (:meth:`ChainDescription.validate`): each link must be realisable by a
non-negative mass density — m ≥ 0, I_c positive semidefinite and its principal moments obeying
the triangle inequalities (equivalently, Wensing's 4×4 pseudo-inertia is PSD). Zero-mass links
are *allowed* (a massless link with zero inertia is a valid rigid body); whether M(q) is then
positive definite depends on the rest of the chain and on the armature, and is checked on
M(q0) by the dynamics layer, not here.

References
----------
Featherstone, *Rigid Body Dynamics Algorithms* (2008), Sec. 2.13 (spatial inertia) and 4.1
(model data). Wensing, Kim & Slotine, "Linear matrix inequalities for physically consistent
inertial parameter identification", IEEE RA-L 2(1), 2017 (pseudo-inertia, triangle inequality).
Pinocchio, ``Inertia::toDynamicParameters`` (parameter order).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

REVOLUTE = 0  #: ``joint_type`` code of a revolute joint
PRISMATIC = 1  #: ``joint_type`` code of a prismatic joint

_ARRAY_FIELDS = (
    ("joint_type", np.int64, (None,)),
    ("axis", np.float64, (None, 3)),
    ("rotation", np.float64, (None, 3, 3)),
    ("translation", np.float64, (None, 3)),
    ("inertia", np.float64, (None, 10)),
    ("armature", np.float64, (None,)),
    ("lower", np.float64, (None,)),
    ("upper", np.float64, (None,)),
    ("velocity", np.float64, (None,)),
    ("effort", np.float64, (None,)),
)


class RobotError(ValueError):
    """A robot description that cannot be used, with the file/joint/link and the reason."""


# --------------------------------------------------------------------------- small helpers
def skew(v: np.ndarray) -> np.ndarray:
    """The 3×3 cross-product matrix S(v) with S(v) w = v × w."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to a rotation: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr = np.cos(r), np.sin(r)
    cp, sp = np.cos(p), np.sin(p)
    cy, sy = np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit vector ``axis`` (Rodrigues' formula)."""
    k = skew(np.asarray(axis, dtype=float))
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def inertia_matrix(params: np.ndarray) -> np.ndarray:
    """The symmetric 3×3 rotational inertia about the frame origin from π (Pinocchio order)."""
    _, _, _, _, ixx, ixy, iyy, ixz, iyz, izz = params
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def dynamic_parameters(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """π (10,) in Pinocchio's order from a mass, its centre of mass c and the 3×3 inertia I_c
    about c (all in the same frame): I_origin = I_c + m (cᵀc 𝟙 − c cᵀ)."""
    c = np.asarray(com, dtype=float).reshape(3)
    ic = np.asarray(inertia_com, dtype=float).reshape(3, 3)
    io = ic + mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
    h = mass * c
    return np.array([mass, h[0], h[1], h[2],
                     io[0, 0], io[0, 1], io[1, 1], io[0, 2], io[1, 2], io[2, 2]])


def _params_from(mass: float, h: np.ndarray, io: np.ndarray) -> np.ndarray:
    io = 0.5 * (io + io.T)
    return np.array([mass, h[0], h[1], h[2],
                     io[0, 0], io[0, 1], io[1, 1], io[0, 2], io[1, 2], io[2, 2]])


def transform_parameters(params: np.ndarray, rotation: np.ndarray,
                         translation: np.ndarray) -> np.ndarray:
    """Express π given in frame B in frame A, where x_A = R x_B + p.

    m' = m, h' = R h + m p and (no division by m, so it also holds for m = 0)
    I'_A = R I_B Rᵀ − S(R h) S(p) − S(p) S(R h) − m S(p)².
    """
    params = np.asarray(params, dtype=float)
    r = np.asarray(rotation, dtype=float)
    p = np.asarray(translation, dtype=float)
    m = params[0]
    rh = r @ params[1:4]
    sp, srh = skew(p), skew(rh)
    io = r @ inertia_matrix(params) @ r.T - srh @ sp - sp @ srh - m * (sp @ sp)
    return _params_from(m, rh + m * p, io)


def point_mass_parameters(mass: float, com: np.ndarray) -> np.ndarray:
    """π of a point mass ``mass`` at ``com``."""
    return dynamic_parameters(mass, com, np.zeros((3, 3)))


def parameter_problem(params: np.ndarray, rtol: float = 1e-9) -> str | None:
    """Why π is not physically consistent, or ``None`` when it is.

    Checks m ≥ 0; for m = 0 that the first moments vanish; that I_c (the inertia about the
    centre of mass) is positive semidefinite; and the triangle inequalities of its principal
    moments (I_1 + I_2 ≥ I_3 for every ordering). Tolerance ``rtol`` relative to the largest
    entry involved (so rounding in published values and in c-shifts passes).
    """
    params = np.asarray(params, dtype=float)
    if not np.all(np.isfinite(params)):
        return "inertial parameters are not finite"
    m = params[0]
    h = params[1:4]
    io = inertia_matrix(params)
    scale = max(float(np.max(np.abs(io))), abs(m), float(np.max(np.abs(h))), 1e-300)
    if m < 0.0:
        return f"negative mass {m:g} kg"
    if m == 0.0:
        if np.max(np.abs(h)) > rtol * scale:
            return f"zero mass with a non-zero first moment {h.tolist()}"
        ic = io
    else:
        c = h / m
        ic = io - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    ev = np.linalg.eigvalsh(0.5 * (ic + ic.T))
    tol = rtol * max(scale, float(np.max(np.abs(ev))))
    if ev[0] < -tol:
        return ("inertia about the centre of mass is not positive (semi)definite "
                f"(principal moments {ev.tolist()})")
    if ev[0] + ev[1] < ev[2] - tol:
        return ("principal moments of inertia violate the triangle inequality "
                f"I1 + I2 >= I3 ({ev.tolist()})")
    return None


def joint_transform(joint_type: int, axis: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of the joint motion exp(q s): rotation about or translation along ``axis``."""
    if joint_type == REVOLUTE:
        return axis_angle_matrix(axis, q), np.zeros(3)
    return np.eye(3), np.asarray(axis, dtype=float) * q


# --------------------------------------------------------------------------- the description
@dataclass(frozen=True, eq=False)
class ChainDescription:
    """A serial chain of n revolute/prismatic joints as flat float64/int64 arrays.

    See the module docstring for frames, the parameter order and consistency rules. Arrays are
    converted to the stated dtypes and made read-only; shapes are checked on construction,
    physics by :meth:`validate`.

    Attributes
    ----------
    name, source : str
        Robot name; where it came from (a file path, ``"dh"`` or a shipped robot's name).
    joint_names, link_names : tuple of str
        The n moving joints, and the moving body after each joint.
    joint_type : (n,) int64
        :data:`REVOLUTE` (0) or :data:`PRISMATIC` (1).
    axis : (n, 3)
        Unit joint axis in the joint frame.
    rotation, translation : (n, 3, 3), (n, 3)
        Placement of joint frame i in joint frame i − 1 (the base for i = 0) at q = 0.
    inertia : (n, 10)
        Dynamic parameters of each link about its joint-frame origin, Pinocchio's order.
    armature : (n,)
        Reflected rotor inertia per joint (kg m² or kg), 0 when unknown.
    lower, upper, velocity, effort : (n,)
        Position limits (±inf when absent), velocity and effort limits (inf when absent).
    gravity_dir : (3,)
        Unit vector of gravity in the base frame.
    frames : dict
        Link name → (body index i, R, p): the link's placement in joint frame i,
        x_i = R x_link + p (every link merged into a moving body; a body's own link is
        (i, 𝟙, 0) and need not be listed). Payloads use it (:meth:`with_payload`).
    """

    name: str
    source: str
    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    joint_type: np.ndarray
    axis: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    gravity_dir: np.ndarray = dataclasses.field(
        default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    frames: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "joint_names", tuple(str(s) for s in self.joint_names))
        object.__setattr__(self, "link_names", tuple(str(s) for s in self.link_names))
        n = len(self.joint_names)
        if n == 0:
            raise RobotError(f"{self.source}: robot '{self.name}' has no moving joint")
        if len(self.link_names) != n:
            raise RobotError(f"{self.source}: {n} joint names but {len(self.link_names)} "
                             "link names")
        for field, dtype, shape in _ARRAY_FIELDS:
            value = np.array(getattr(self, field), dtype=dtype, copy=True)
            want = tuple(n if s is None else s for s in shape)
            if value.shape != want:
                raise RobotError(f"{self.source}: {field} has shape {value.shape}, "
                                 f"expected {want}")
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        g = np.array(self.gravity_dir, dtype=np.float64, copy=True)
        if g.shape != (3,):
            raise RobotError(f"{self.source}: gravity_dir has shape {g.shape}, expected (3,)")
        g.setflags(write=False)
        object.__setattr__(self, "gravity_dir", g)

    # ----------------------------------------------------------------- basic properties
    @property
    def n(self) -> int:
        """Number of moving joints."""
        return len(self.joint_names)

    def as_arrays(self) -> dict[str, np.ndarray]:
        """The numeric fields by name (read-only views), for passing to compiled kernels."""
        out = {field: getattr(self, field) for field, _, _ in _ARRAY_FIELDS}
        out["gravity_dir"] = self.gravity_dir
        return out

    def replace(self, **changes: Any) -> ChainDescription:
        """A copy with the given fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    # ----------------------------------------------------------------- checks
    def validate(self) -> ChainDescription:
        """Check physical consistency; return ``self`` or raise :class:`RobotError`.

        Rejects: joint types other than 0/1; axes that are not unit vectors; rotations that
        are not proper orthonormal; non-finite placements; link parameters that no
        non-negative mass density realises (negative mass, I_c not PSD, triangle inequality
        — see :func:`parameter_problem`), naming the link; negative or non-finite armature;
        lower > upper or NaN limits; negative velocity/effort limits (the dynamics do not use
        limits; 0 is accepted as written); a gravity direction
        that is not a unit vector. Zero-mass links are allowed (module docstring).
        """
        src = self.source
        for i in range(self.n):
            jn, ln = self.joint_names[i], self.link_names[i]
            if self.joint_type[i] not in (REVOLUTE, PRISMATIC):
                raise RobotError(f"{src}: joint '{jn}': joint_type {self.joint_type[i]} is "
                                 "neither REVOLUTE (0) nor PRISMATIC (1)")
            a = self.axis[i]
            if not np.all(np.isfinite(a)) or abs(float(np.linalg.norm(a)) - 1.0) > 1e-9:
                raise RobotError(f"{src}: joint '{jn}': axis {a.tolist()} is not a unit vector")
            r = self.rotation[i]
            if (not np.all(np.isfinite(r)) or np.max(np.abs(r.T @ r - np.eye(3))) > 1e-9
                    or np.linalg.det(r) < 0.0):
                raise RobotError(f"{src}: joint '{jn}': placement rotation is not a proper "
                                 "rotation matrix")
            if not np.all(np.isfinite(self.translation[i])):
                raise RobotError(f"{src}: joint '{jn}': placement translation is not finite")
            problem = parameter_problem(self.inertia[i])
            if problem is not None:
                raise RobotError(f"{src}: link '{ln}': {problem}")
            if not np.isfinite(self.armature[i]) or self.armature[i] < 0.0:
                raise RobotError(f"{src}: joint '{jn}': armature {self.armature[i]} must be "
                                 "finite and >= 0")
            lo, hi = self.lower[i], self.upper[i]
            if np.isnan(lo) or np.isnan(hi) or lo > hi:
                raise RobotError(f"{src}: joint '{jn}': position limits [{lo}, {hi}] are "
                                 "not an interval")
            for what in ("velocity", "effort"):
                v = getattr(self, what)[i]
                if np.isnan(v) or v < 0.0:
                    raise RobotError(f"{src}: joint '{jn}': {what} limit {v} must be >= 0")
        g = self.gravity_dir
        if not np.all(np.isfinite(g)) or abs(float(np.linalg.norm(g)) - 1.0) > 1e-9:
            raise RobotError(f"{src}: gravity_dir {g.tolist()} is not a unit vector")
        return self

    # ----------------------------------------------------------------- variants
    def frame(self, link: str) -> tuple[int, np.ndarray, np.ndarray]:
        """(body index i, R, p) of link ``link`` in joint frame i (``frames``)."""
        if link in self.link_names:
            return self.link_names.index(link), np.eye(3), np.zeros(3)
        if link not in self.frames:
            known = sorted(set(self.link_names) | set(self.frames))
            raise RobotError(f"{self.source}: link '{link}' is not part of a moving body "
                             f"(links: {', '.join(known)})")
        body, rot, pos = self.frames[link]
        return int(body), np.asarray(rot, dtype=float), np.asarray(pos, dtype=float)

    def with_payload(self, mass: float, com: np.ndarray,
                     frame: str | None = None) -> ChainDescription:
        """This chain with a point mass ``mass`` (kg, ≥ 0) at ``com`` (3,) added to a body's
        parameters: π_i += [m, m c, m(cᵀc 𝟙 − c cᵀ)] with c = R com + p. ``com`` is in the
        frame of link ``frame`` (default: the last link's joint frame), which sits at (R, p)
        in body i's joint frame (:meth:`frame`; e.g. a fixed tool link such as ``tool0``)."""
        mass = float(mass)
        c = np.asarray(com, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise RobotError(f"{self.source}: payload com must be 3 finite numbers, "
                             f"got {np.asarray(com).tolist()}")
        if not np.isfinite(mass) or mass < 0.0:
            raise RobotError(f"{self.source}: payload mass {mass} must be finite and >= 0")
        body = self.n - 1
        if frame is not None:
            body, rot, pos = self.frame(frame)
            c = rot @ c + pos
        inertia = np.array(self.inertia)
        inertia[body] += point_mass_parameters(mass, c)
        return self.replace(inertia=inertia)

    def with_armature(self, armature: float | np.ndarray) -> ChainDescription:
        """This chain with the armature replaced by ``armature`` (a scalar for every joint or
        an (n,) array), each finite and ≥ 0."""
        a = np.asarray(armature, dtype=float)
        if a.ndim == 0:
            a = np.full(self.n, float(a))
        if a.shape != (self.n,):
            raise RobotError(f"{self.source}: armature needs {self.n} values (one per joint) "
                             f"or one scalar, got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0.0):
            raise RobotError(f"{self.source}: armature {a.tolist()} must be finite and >= 0")
        return self.replace(armature=a)

    # ----------------------------------------------------------------- kinematics
    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """Poses (n, 4, 4) of every joint frame in the base frame at configuration ``q``:
        ^0T_i = ^0T_{i−1} · (R_i, p_i) · exp(q_i s_i) (plain NumPy; for tests and plots)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise RobotError(f"{self.source}: q needs {self.n} values, got shape {q.shape}")
        out = np.empty((self.n, 4, 4))
        r_acc, p_acc = np.eye(3), np.zeros(3)
        for i in range(self.n):
            rj, pj = joint_transform(int(self.joint_type[i]), self.axis[i], q[i])
            r_loc = self.rotation[i] @ rj
            p_loc = self.rotation[i] @ pj + self.translation[i]
            p_acc = r_acc @ p_loc + p_acc
            r_acc = r_acc @ r_loc
            out[i] = np.eye(4)
            out[i, :3, :3] = r_acc
            out[i, :3, 3] = p_acc
        return out

    def __repr__(self) -> str:
        types = "".join("R" if t == REVOLUTE else "P" for t in self.joint_type)
        return (f"ChainDescription(name={self.name!r}, source={self.source!r}, n={self.n}, "
                f"joints={types}, mass={float(self.inertia[:, 0].sum()):.4g} kg)")

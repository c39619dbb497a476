r"""A MuJoCo plant: the scenario's robot built into MuJoCo, driven as a :class:`RobotInterface`.

``plant.engine = "mujoco"`` makes each robot node (and :func:`smms.sim.local.run_local`) step
its arms in MuJoCo — physics no one here wrote — instead of the smms model's own RK4 step.
The controller, observer, adaptation law and triggers stay the simulator's compiled kernels
(:func:`smms.sim.chain_agent.measured_input`, :func:`smms.sim.chain_agent.controller_step`).

The model (:func:`mjcf`) is generated from the same
:class:`~smms.robots.description.ChainDescription` the smms model is built from (the URDF,
DH table or shipped robot with ``plant.lock`` and ``plant.armature``), with each arm's true
parameters θ (so the payload of ``payload_mass`` / ``payload_com`` is in the last link):

- one MJCF body per moving joint, placed at (R_i, p_i) in its parent, a ``hinge`` or
  ``slide`` joint about s_i at its origin with the joint's ``armature``, no damping or
  friction;
- the link's inertial element from its 10 parameters π_i: mass m, centre c = (m c)/m and the
  inertia about c, I_c = I_o − m (cᵀc 𝟙 − c cᵀ) (a massless link gets no inertial element);
- no geoms (so no contacts between links), gravity g · ĝ, MuJoCo's RK4 integrator with
  ``timestep = dt / substeps``;
- the plant's unmodelled physics (:mod:`smms.plants.physics`) from the same keys: viscous
  friction b as the joint's ``damping`` (MuJoCo's passive force −b q̇, the same law), Coulomb
  friction c as its ``frictionloss`` (MuJoCo's dry-friction constraint: the same level c,
  not the smoothed c tanh(q̇/s) of the smms plant, so the two agree to the smoothing), joint
  stops as two-sided soft joint limits (the walls' conversion below); effort limits are the
  sat(τ) of :func:`smms.sim.chain_agent.measured_input` before the torque is written (the input
  also carries the operator's and the disturbance's torques, which a motor limit must not
  clip), and the sensor model is :meth:`MujocoPlant.read` (q quantized and noisy with
  :func:`smms.plants.physics.measure`, the same counter-based stream as the smms model);
- a joint-space wall of ``[[environment.walls]]`` becomes a one-sided MuJoCo joint limit at
  the wall's position. MuJoCo's soft constraint is specified by a reference acceleration
  a_ref = −b v − k r; it is given ``solreflimit = (−K/m_j, −B/m_j)`` with m_j = 1/(M⁻¹(q0))_jj,
  the joint's effective inertia at the initial pose, and impedance 0.99 — the wall's stiffness
  and damping in MuJoCo's units, not the smms spring–damper law itself.

:func:`dynamics` returns MuJoCo's M(q) and bias C q̇ + G, which the tests compare with the
smms kernels (and those with Pinocchio) on random states of every shipped robot: they agree to
about 1e-15.

The ``mujoco`` package is the ``mujoco`` extra: ``pip install 'smms[mujoco]'``.
"""

from __future__ import annotations

from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from smms.robots.description import PRISMATIC, ChainDescription

#: MuJoCo's constraint impedance used for the walls (the soft limit's d, MuJoCo's solimp)
WALL_IMPEDANCE = 0.99


def require_mujoco():
    """Import ``mujoco`` or raise an error naming the extra."""
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - the test environment has it
        raise ImportError("plant.engine = 'mujoco' needs the mujoco package: "
                          "pip install 'smms[mujoco]'") from exc
    return mujoco


def _f(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def _quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (MuJoCo's ``mju_mat2Quat``)."""
    out = np.zeros(4)
    require_mujoco().mju_mat2Quat(out, np.ascontiguousarray(rotation, dtype=float).ravel())
    return out


def _inertial(pi: np.ndarray) -> str:
    """The MJCF inertial element of one link's parameters (about its centre of mass)."""
    m = float(pi[0])
    if m <= 0.0:
        return ""
    c = pi[1:4] / m
    ixx, ixy, iyy, ixz, iyz, izz = pi[4:10]
    i_o = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    i_c = i_o - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    full = [i_c[0, 0], i_c[1, 1], i_c[2, 2], i_c[0, 1], i_c[0, 2], i_c[1, 2]]
    return f'<inertial pos="{_f(c)}" mass="{m!r}" fullinertia="{_f(full)}"/>'


def mjcf(desc: ChainDescription, theta: np.ndarray, *, dt: float, gravity: float,
         substeps: int = 1, walls: np.ndarray | None = None,
         wall_mass: np.ndarray | None = None, friction: np.ndarray | None = None,
         stops: np.ndarray | None = None) -> str:
    """MJCF text of one arm (module docstring).

    Parameters
    ----------
    desc : ChainDescription
        Kinematics (placements, axes, joint types).
    theta : (p,) array
        The arm's true parameters: 10 per link (Pinocchio's order), then one armature per joint
        when ``p = 11 n`` (the smms θ layout).
    dt, substeps : float, int
        Control period and MuJoCo steps per period (``timestep = dt / substeps``).
    gravity : float
        g (m/s²); the direction is ``desc.gravity_dir``.
    walls : (n, 4) array, optional
        Per joint (position, side ±1, K, B) as the engine stores them; K = 0: no wall.
    wall_mass : (n,) array, optional
        Effective joint inertias m_j for the walls' and stops' MuJoCo units (required with
        walls or stops).
    friction : (n, 3) array, optional
        Per joint (viscous b, Coulomb c, smoothing s): ``damping`` = b, ``frictionloss`` = c.
    stops : (n, 4) array, optional
        Per joint (lower, upper, K, B); K > 0: a two-sided soft limit (where no wall is).
    """
    n = desc.n
    theta = np.asarray(theta, dtype=float)
    links = theta[:10 * n].reshape(n, 10)
    armature = theta[10 * n:] if theta.shape[0] == 11 * n else np.asarray(desc.armature)
    g = gravity * np.asarray(desc.gravity_dir, dtype=float)
    body = []
    for i in range(n):
        jtype = "slide" if int(desc.joint_type[i]) == PRISMATIC else "hinge"
        limit = ""
        if walls is not None and walls[i, 2] > 0.0:
            pos, side, K, B = (float(v) for v in walls[i])  # noqa: N806
            lo, hi = (-1e6, pos) if side > 0 else (pos, 1e6)
            limit = _soft_limit(lo, hi, K, B, float(wall_mass[i]))
        elif stops is not None and stops[i, 2] > 0.0:
            lo, hi, K, B = (float(v) for v in stops[i])  # noqa: N806
            limit = _soft_limit(max(lo, -1e6), min(hi, 1e6), K, B, float(wall_mass[i]))
        damping = 0.0 if friction is None else float(friction[i, 0])
        if friction is not None and friction[i, 1] > 0.0:
            limit += f' frictionloss="{float(friction[i, 1])!r}"'
        body.append(
            f'<body name={quoteattr(desc.link_names[i])} pos="{_f(desc.translation[i])}" '
            f'quat="{_f(_quat(desc.rotation[i]))}">'
            f'{_inertial(links[i])}'
            f'<joint name={quoteattr(desc.joint_names[i])} type="{jtype}" '
            f'axis="{_f(desc.axis[i])}" armature="{float(armature[i])!r}" '
            f'damping="{damping!r}"{limit}/>')
    tree = "".join(body) + "</body>" * n
    return (f'<mujoco model={quoteattr(desc.name)}><compiler angle="radian" '
            f'autolimits="false"/><option timestep="{dt / substeps!r}" integrator="RK4" '
            f'gravity="{_f(g)}"><flag contact="disable"/></option>'
            f'<worldbody>{tree}</worldbody></mujoco>')


def _soft_limit(lo: float, hi: float, K: float, B: float, mj: float) -> str:  # noqa: N803
    """MJCF attributes of a soft joint limit [lo, hi] with stiffness K and damping B in
    MuJoCo's units (module docstring: solreflimit = (−K/m_j, −B/m_j), impedance 0.99)."""
    return (f' limited="true" range="{lo!r} {hi!r}" solreflimit="{-K / mj!r} '
            f'{-B / mj!r}" solimplimit="{WALL_IMPEDANCE} {WALL_IMPEDANCE} 0.001"')


class MujocoPlant:
    """One arm in MuJoCo as a :class:`~smms.plants.interface.RobotInterface`.

    Parameters
    ----------
    desc, theta, dt, gravity, substeps, walls, wall_mass, friction, stops
        As :func:`mjcf`.
    q0, dq0 : (n,) arrays
        Initial joint positions and velocities.
    sensor : (3,) array, optional
        (σ_q, counts per revolution, seed) of the encoder model; :meth:`read` reports q
        through it (:func:`smms.plants.physics.measure`, the stream of agent ``agent``).
    """

    def __init__(self, desc: ChainDescription, theta: np.ndarray, *, dt: float, gravity: float,
                 q0: np.ndarray, dq0: np.ndarray, substeps: int = 1,
                 walls: np.ndarray | None = None, wall_mass: np.ndarray | None = None,
                 friction: np.ndarray | None = None, stops: np.ndarray | None = None,
                 sensor: np.ndarray | None = None, agent: int = 0):
        mujoco = require_mujoco()
        self._mj = mujoco
        self.n = desc.n
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.xml = mjcf(desc, theta, dt=dt, gravity=gravity, substeps=substeps, walls=walls,
                        wall_mass=wall_mass, friction=friction, stops=stops)
        self.sensor = None if sensor is None or not np.any(np.asarray(sensor)[:2]) else (
            np.asarray(sensor, dtype=float))
        self.agent = int(agent)
        self.steps = 0  # control periods advanced: the sensor stream's counter
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = q0
        self.data.qvel[:] = dq0
        mujoco.mj_forward(self.model, self.data)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) now; q through the sensor model when there is one."""
        q = self.data.qpos.copy()
        if self.sensor is not None:
            from smms.plants.physics import measure

            sig, counts, seed = self.sensor
            for j in range(self.n):
                q[j] = measure(q[j], counts, sig, int(seed), self.steps, self.agent, j)
        return q, self.data.qvel.copy()

    def write(self, tau: np.ndarray) -> None:
        self.data.qfrc_applied[:] = tau

    def advance(self, dt: float) -> None:
        """``substeps`` MuJoCo steps: one control period (the model's; another ``dt`` is an
        error, not silently a different step)."""
        if abs(dt - self.dt) > 1e-12 * self.dt:
            raise ValueError(f"MujocoPlant.advance: dt = {dt!r}, the model is built for "
                             f"{self.dt!r}")
        self._mj.mj_step(self.model, self.data, nstep=self.substeps)
        self.steps += 1

    def close(self) -> None:
        pass


def dynamics(plant: MujocoPlant, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's M(q) (n, n) and bias C(q, q̇) q̇ + G(q) (n,) of a plant's model (for tests)."""
    mujoco = plant._mj
    d = mujoco.MjData(plant.model)
    d.qpos[:] = q
    d.qvel[:] = dq
    mujoco.mj_forward(plant.model, d)
    M = np.zeros((plant.n, plant.n))  # noqa: N806
    mujoco.mj_fullM(plant.model, d, M)
    return M, d.qfrc_bias.copy()


def plants_for(sc: Any, agents, walls: np.ndarray) -> dict[int, MujocoPlant]:
    """A :class:`MujocoPlant` per listed agent of a chain scenario with
    ``plant.engine = "mujoco"``: its description, true θ, initial state and ``walls``
    ((A, n, 4) as the chain engine stores them: position, side ±1, K, B; K = 0 none)."""
    from smms.plants.physics import friction_arrays, plant_tuple

    desc = sc.model.desc
    pl = plant_tuple(sc, desc)
    fric, friction_on = friction_arrays(sc.data["plant"], sc.N + 1, sc.n)
    out = {}
    for k in agents:
        k = int(k)
        stops = pl.stops[k] if pl.joint_stops else None
        need_mass = np.any(walls[k, :, 2] > 0) or stops is not None
        mass = effective_inertia(sc, k) if need_mass else None
        out[k] = MujocoPlant(desc, sc.theta[k], dt=sc.dt, gravity=sc.gravity, q0=sc.q0[k],
                             dq0=sc.dq0[k], substeps=int(sc.data["plant"]["substeps"]),
                             walls=walls[k], wall_mass=mass,
                             friction=fric[k] if friction_on else None, stops=stops,
                             sensor=pl.sensor[k] if pl.sensing else None, agent=k)
    return out


def effective_inertia(sc: Any, k: int) -> np.ndarray:
    """m_j = 1/(M⁻¹(q0))_jj of agent k: the inertia a wall on joint j pushes against."""
    M = sc.model.mass(sc.theta[k], sc.q0[k])[0]  # noqa: N806
    return 1.0 / np.diag(np.linalg.inv(M))

r"""The robot seam of a live node: read q, q̇; write τ (:class:`RobotInterface`).

In the simulator every agent's plant (eqs. (1)–(2) of the paper) is integrated together with
its virtual system and adaptation law in one RK4 step. A robot node can instead drive a plant
it does not integrate itself — a physics engine no one here wrote (:mod:`smms.plants.mujoco_plant`)
or a real arm. Such a plant is a :class:`RobotInterface`; per control period dt the node
(:class:`smms.sim.agents.AgentKernels`) does, for each agent it owns:

1. ``q, dq = robot.read()`` — the measured joint positions and velocities at t;
2. the torque to hold over [t, t + dt): τ(t_k) of the last controller event (Algorithm 1)
   or, for the continuous controller (eq. (tol_event)), τ(t), saturated, plus for the master
   the operator's force f_m and any scripted disturbance d — ``robot.write(u)``;
3. ``robot.advance(dt)`` — a simulated plant integrates one period; a real arm waits for its
   next sample (the hardware advances on its own clock);
4. ``q1, dq1 = robot.read()``, and the node integrates the controller's own states (x, ẋ, θ̂)
   over the period with (q, q̇) interpolated linearly between the two samples
   (:func:`smms.sim.chain_agent.controller_step`).

The smms model itself is not a :class:`RobotInterface`: it stays inside the compiled step, so
``plant.engine = "model"`` runs bit for bit as ``smms run``.

Implementing a real arm
-----------------------
A driver for a torque-controlled arm (e.g. a Franka Panda through libfranka's torque control,
a UR through its external control interface) implements the four members below. ``advance``
blocks until the next sample of the arm's own control loop (1 kHz for both arms named) and must
not integrate anything; gravity compensation done by the arm's firmware must be switched off
or subtracted, since the adaptive controller compensates gravity itself (Yθ̂ contains G).
The joint order is the order of the scenario's robot description
(:attr:`smms.robots.description.ChainDescription.joint_names`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class RobotInterface(Protocol):
    """A plant a robot node drives without integrating it (module docstring).

    Attributes
    ----------
    n : int
        Joints, in the scenario's description order.
    """

    n: int

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """The measured joint positions q (n,) and velocities q̇ (n,) now (copies)."""
        ...

    def write(self, tau: np.ndarray) -> None:
        """The joint torques (n,) (N·m, or N for a prismatic joint) to hold from now until the
        next :meth:`write`."""
        ...

    def advance(self, dt: float) -> None:
        """Let the plant run for one control period dt (simulated: integrate; real: wait for
        the next sample)."""
        ...

    def close(self) -> None:
        """Release the plant (a real arm: stop and brake)."""
        ...

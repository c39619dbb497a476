r"""Unmodelled physics of the plant: what a lab's arm adds to the paper's eqs. (1)-(2).

The controller and its model θ̂ stay ignorant of all of it: these terms act in the plant only
(both engines, :mod:`smms.sim.lanes` for planar2 and :mod:`smms.sim.chain_agent` for serial
chains, and the MuJoCo plant). Off (the default), every term is skipped and runs are
bit-identical to the ideal plant.

==================  ========================================================================
symbol              meaning (per agent k and joint j; scenario key)
==================  ========================================================================
τ                   the controller's torque (eq. (tol_c) held or (tol_event) continuous)
sat(τ)              τ clipped to ±τ̄_j, τ̄_j = min(``limits.tau_max``, ``plant.effort_limit``)
b_j                 viscous friction (N m s/rad or N s/m; ``plant.friction.viscous``)
c_j, s_j            Coulomb friction level and its smoothing velocity (``coulomb``,
                    ``smoothing``): τ_f = b q̇ + c tanh(q̇ / s)
K_s, B_s            joint stops at the position limits (``plant.joint_stops``): a one-sided
                    spring–damper beyond [lower, upper]
σ_q, n_c            sensor noise (rad) and encoder counts per revolution (``plant.sensor``)
==================  ========================================================================

The plant is M q̈ + C q̇ + G = sat(τ) + f − τ_f(q̇) + τ_stop(q, q̇).

The smoothed Coulomb term c tanh(q̇/s) has slope c/s at rest: near q̇ = 0 it is a viscous term
of coefficient c/s, a fast mode −(b + c/s)/M_jj that RK4 integrates only when dt (b + c/s)/M_jj
stays inside its stability interval (|z| ≤ 2.78 on the negative real axis); the pre-run
step-size check (:mod:`smms.scenario.stiffness`) includes it and names the dt or smoothing
that works.

References
----------
Olsson, Åström, Canudas de Wit, Gäfvert & Lischinsky, "Friction models and friction
compensation", European Journal of Control 4(3), 1998 (viscous + Coulomb, smooth
approximations of sign); paper eqs. (1)-(2) (the plant the terms are added to).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

#: Plant-side arrays of the robot-generic engine (leading axis A): effort bound τ̄ (A, n),
#: friction (A, n, 3: b, c, s), stops (A, n, 4: lower, upper, K_s, B_s), limits to check
#: (A, n, 3: lower, upper, velocity), violation books (A, n, 6: steps beyond position limits,
#: first time, steps beyond the velocity limit, first time, steps saturated, first time), the
#: commanded torque's log (rows, logged agents, n), sensor (A, 3: σ_q, counts/rev, seed), the
#: measured q the controller reads (A, n), a state-row scratch (4n + p) and the switches
#: (friction, stops, checks, sensor: 0/1).
Plant = namedtuple("Plant", [
    "effort", "fric", "stops", "lim", "viol", "log_cmd", "sensor", "qm", "scr", "friction",
    "joint_stops", "check", "sensing"])

#: columns of ``Plant.viol``
V_POS, V_POS_T, V_VEL, V_VEL_T, V_SAT, V_SAT_T = range(6)


@njit(cache=True, inline="always")
def friction_torque(dq, b, c, s):
    """τ_f = b q̇ + c tanh(q̇ / s) (Olsson et al. 1998, smoothed Coulomb)."""
    return b * dq + c * math.tanh(dq / s)


@njit(cache=True, inline="always")
def stop_torque(q, dq, lower, upper, K, B):  # noqa: N803
    """A joint stop: −K (q − upper) − B q̇ beyond the upper limit (pushing back only), the
    mirror below the lower one, 0 inside."""
    if q > upper:
        return min(-K * (q - upper) - B * dq, 0.0)
    if q < lower:
        return max(-K * (q - lower) - B * dq, 0.0)
    return 0.0


@njit(cache=True, inline="always")
def _mix(x):
    """splitmix64's finalizer (Steele, Lea & Flood 2014), on uint64."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@njit(cache=True, inline="always")
def gauss(seed, step, agent, joint):
    """A standard normal number from the counter (seed, step, agent, joint): splitmix64
    hashes and Box–Muller. Stateless, so a run gives the same noise in any chunking."""
    key = (np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)
           + np.uint64(step) * np.uint64(0xD1B54A32D192ED03)
           + np.uint64(agent * 4099 + joint) * np.uint64(0x8CB92BA72F3D8DD7))
    a = _mix(key)
    b = _mix(a + np.uint64(0x9E3779B97F4A7C15))
    u1 = (float(a >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
    u2 = float(b >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True, inline="always")
def measure(q, counts, sigma, seed, step, agent, joint):
    """What an encoder reports of q: rounded to the count 2π/n_c (counts > 0), plus N(0, σ²)
    noise drawn from the counter (:func:`gauss`)."""
    out = q
    if counts > 0.0:
        quantum = 2.0 * math.pi / counts
        out = quantum * math.floor(q / quantum + 0.5)
    if sigma > 0.0:
        out += sigma * gauss(seed, step, agent, joint)
    return out


@njit(cache=True)
def sense(pl, S, k, step):  # noqa: N803
    """Agent k's measured q (``pl.qm[k]``) at step ``step`` from its true q (row of S)."""
    n = pl.qm.shape[1]
    sig = pl.sensor[k, 0]
    counts = pl.sensor[k, 1]
    seed = int(pl.sensor[k, 2])
    for j in range(n):
        pl.qm[k, j] = measure(S[k, j], counts, sig, seed, step, k, j)


@njit(cache=True)
def count_violations(pl, S, tau, k, t, with_tau):  # noqa: N803
    """Agent k's limit books at a step end: position outside [lower, upper], |q̇| above the
    velocity limit and (``with_tau``) |τ| above the effort bound τ̄ (steps and the first
    time, per joint)."""
    n = pl.effort.shape[1]
    for j in range(n):
        q = S[k, j]
        v = pl.viol[k, j]
        if q < pl.lim[k, j, 0] or q > pl.lim[k, j, 1]:
            if v[V_POS] == 0.0:
                v[V_POS_T] = t
            v[V_POS] += 1.0
        if abs(S[k, n + j]) > pl.lim[k, j, 2]:
            if v[V_VEL] == 0.0:
                v[V_VEL_T] = t
            v[V_VEL] += 1.0
        if with_tau and abs(tau[k, j]) > pl.effort[k, j]:
            if v[V_SAT] == 0.0:
                v[V_SAT_T] = t
            v[V_SAT] += 1.0


# --------------------------------------------------------------------------- from a scenario
def _per_agent(plant: dict, key: str, A: int) -> list[dict]:  # noqa: N803
    """The resolved ``plant.<key>`` table of each agent (master, then slaves): the plant-level
    table with the arm's own keys on top."""
    base = plant.get(key) or {}
    arms = [plant["master"]] + (plant["slaves"] if "slaves" in plant
                                else [plant["slave"]] * (A - 1))
    return [{**base, **(arm.get(key) or {})} for arm in arms]


def effort_bounds(plant: dict, desc, A: int, n: int, tau_max) -> np.ndarray:  # noqa: N803
    """τ̄ (A, n): min(limits.tau_max, plant.effort_limit) per agent and joint (inf: none)."""
    out = np.full((A, n), np.inf)
    if tau_max is not None:
        out = np.minimum(out, np.asarray(tau_max, dtype=float)[:, None])
    arms = [plant["master"]] + (plant["slaves"] if "slaves" in plant
                                else [plant["slave"]] * (A - 1))
    for k, arm in enumerate(arms):
        spec = arm.get("effort_limit", plant.get("effort_limit"))
        if spec is None:
            continue
        lim = np.asarray(desc.effort, dtype=float) if spec == "urdf" else np.broadcast_to(
            np.asarray(spec, dtype=float), (n,))
        out[k] = np.minimum(out[k], lim)
    return out


def friction_arrays(plant: dict, A: int, n: int) -> tuple[np.ndarray, bool]:  # noqa: N803
    """((A, n, 3) of b, c, s per agent and joint, whether any friction is on)."""
    out = np.zeros((A, n, 3))
    out[:, :, 2] = 1.0
    for k, t in enumerate(_per_agent(plant, "friction", A)):
        for c, key in enumerate(("viscous", "coulomb", "smoothing")):
            if key in t:
                out[k, :, c] = np.broadcast_to(np.asarray(t[key], dtype=float), (n,))
    return out, bool(np.any(out[:, :, :2] != 0.0))


def sensor_arrays(plant: dict, A: int, seed: int) -> tuple[np.ndarray, bool]:  # noqa: N803
    """((A, 3) of σ_q, counts per revolution, seed per agent, whether any sensor model is on).
    The seed defaults to the scenario's; each agent draws its own stream (agent index)."""
    out = np.zeros((A, 3))
    for k, t in enumerate(_per_agent(plant, "sensor", A)):
        out[k] = (t.get("noise", 0.0), t.get("counts_per_rev", 0), t.get("seed", seed))
    return out, bool(np.any(out[:, :2] != 0.0))


def plant_tuple(sc, desc) -> Plant:
    """The :data:`Plant` of a robot-generic run of scenario ``sc`` (description ``desc``)."""
    plant = sc.data["plant"]
    A, n = sc.N + 1, sc.n
    effort = effort_bounds(plant, desc, A, n, sc.tau_max)
    fric, friction_on = friction_arrays(plant, A, n)
    stops = np.zeros((A, n, 4))
    stops[:, :, 0] = np.asarray(desc.lower)
    stops[:, :, 1] = np.asarray(desc.upper)
    js = plant.get("joint_stops")
    if js:
        stops[:, :, 2] = js["stiffness"]
        stops[:, :, 3] = js["damping"]
    lim = np.zeros((A, n, 3))
    lim[:, :, 0] = np.asarray(desc.lower)
    lim[:, :, 1] = np.asarray(desc.upper)
    lim[:, :, 2] = np.asarray(desc.velocity)
    check = bool(np.any(np.isfinite(lim)) or np.any(np.isfinite(effort)))
    sensor, sensing = sensor_arrays(plant, A, int(sc.data["seed"]))
    rows = sc.n_steps // sc.log_every + 1
    return Plant(effort=effort, fric=fric, stops=stops, lim=lim, viol=np.zeros((A, n, 6)),
                 log_cmd=np.full((rows, len(sc.log_agents), n), np.nan), sensor=sensor,
                 qm=np.array(sc.q0, dtype=float), scr=np.zeros(4 * n + sc.p),
                 friction=int(friction_on), joint_stops=int(bool(js)), check=int(check),
                 sensing=int(sensing))


def violation_report(pl: Plant, joint_names, agent_name) -> dict:
    """The summary's ``plant.limits``: per agent and joint with a violation, the steps beyond
    the position limits, the velocity limit and the effort bound, each with its first time."""
    out: dict = {}
    for k in range(pl.viol.shape[0]):
        for j, jn in enumerate(joint_names):
            v = pl.viol[k, j]
            entry = {}
            for what, c in (("position", V_POS), ("velocity", V_VEL), ("saturated", V_SAT)):
                if v[c] > 0:
                    entry[what] = {"steps": int(v[c]), "first": float(v[c + 1])}
            if entry:
                out.setdefault(agent_name(k), {})[jn] = entry
    return out

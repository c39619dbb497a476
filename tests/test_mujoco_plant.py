"""The MuJoCo plant (smms.plants.mujoco_plant, plant.engine = "mujoco"): the arm built into
MuJoCo from the scenario's description has the smms model's dynamics (MuJoCo's own M(q) and
bias against our kernels, which test_chain checks against Pinocchio), integrates as our RK4
does, and closes the loop with the simulator's controller through the RobotInterface seam —
in one process (run_local) and as live nodes on the lockstep clock."""

from __future__ import annotations

import builtins

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the mujoco extra is not installed: pip install "
                    "'smms[mujoco]'")

from smms.plants import RobotInterface  # noqa: E402
from smms.plants.mujoco_plant import MujocoPlant, dynamics, mjcf  # noqa: E402
from smms.robots.chain import ChainModel  # noqa: E402
from smms.robots.library import shipped  # noqa: E402
from smms.scenario import ScenarioError, load_scenario  # noqa: E402
from smms.sim.agents import AgentKernels  # noqa: E402
from smms.sim.local import run_local  # noqa: E402
from smms.simulate import simulate  # noqa: E402

G = 9.81


def _robots():
    """Each shipped robot, plus the Panda with armature and a payload (θ with 11 n entries)."""
    out = [(name, shipped(name)) for name in ("panda", "ur5", "ur10", "xarm7")]
    heavy = shipped("panda").with_armature(np.linspace(0.1, 0.3, 7)).with_payload(
        1.5, np.array([0.02, -0.01, 0.08]))
    out.append(("panda+armature+payload", heavy))
    return out


@pytest.mark.parametrize("name,desc", _robots(), ids=[r[0] for r in _robots()])
def test_mujoco_dynamics_equal_smms_kernels(name, desc):
    """MuJoCo's M(q) (mj_fullM) and bias C q̇ + G (qfrc_bias) equal the smms kernels on 50
    random states, to 1e-12 relative."""
    cm = ChainModel(desc)
    th = cm.theta({})
    n = desc.n
    plant = MujocoPlant(desc, th, dt=1e-3, gravity=G, q0=np.zeros(n), dq0=np.zeros(n))
    rng = np.random.default_rng(7)
    for _ in range(50):
        q, dq = rng.uniform(-2.5, 2.5, n), rng.uniform(-2.0, 2.0, n)
        M, bias = dynamics(plant, q, dq)
        Ms = cm.mass(th, q)[0]
        bs = cm.coriolis(th, q, dq)[0] @ dq + cm.gravity(th, q, G)[0]
        assert np.max(np.abs(M - Ms)) <= 1e-12 * np.max(np.abs(Ms))
        assert np.max(np.abs(bias - bs)) <= 1e-12 * max(1.0, np.max(np.abs(bs)))


def test_mujoco_integrates_as_smms_rk4():
    """Under a held torque, MuJoCo's RK4 step and classic RK4 on the smms forward dynamics
    agree over 500 steps (same integrator, same dynamics)."""
    desc = shipped("ur5")
    cm = ChainModel(desc)
    th = cm.theta({"payload_mass": 0.5, "payload_com": [0.0, 0.0, 0.05]})
    n, dt = desc.n, 1e-3
    q0 = np.array([0.3, -1.2, 1.0, -0.5, 0.4, 0.2])
    tau = np.array([1.0, -2.0, 0.5, 0.2, -0.1, 0.05])
    plant = MujocoPlant(desc, th, dt=dt, gravity=G, q0=q0, dq0=np.zeros(n))

    def f(x):
        return np.concatenate([x[n:], cm.forward_dynamics(th, x[:n], x[n:], tau, G)[0]])

    x = np.concatenate([q0, np.zeros(n)])
    for _ in range(500):
        plant.write(tau)
        plant.advance(dt)
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q, dq = plant.read()
    assert np.max(np.abs(q - x[:n])) < 1e-9
    assert np.max(np.abs(dq - x[n:])) < 1e-9
    assert np.max(np.abs(q - q0)) > 0.1  # it moved: the comparison is not vacuous
    assert isinstance(plant, RobotInterface)


@pytest.mark.parametrize("preset", ["ur5-etc", "panda-etcom"])
def test_closed_loop_in_mujoco_matches_the_model(preset):
    """The simulator's controller against MuJoCo (run_local, plant.engine = mujoco) against
    the smms model: the sampled-data loop (input held over dt, controller states driven by the
    measured q, q̇) changes events by at most 1 %, the arms' and virtual systems' states by
    < 1e-3 and θ̂ by < 5 %; and the team converges (sync error below its initial value)."""
    over = {"duration": 2.0}
    a = run_local(load_scenario(preset, over))
    sc = load_scenario(preset, {**over, "plant.engine": "mujoco"})
    b = run_local(sc)
    for ua, ub in zip(a["control_updates"], b["control_updates"], strict=True):
        assert abs(ua - ub) <= max(2, 0.01 * ua)
    assert b["transmissions"] == a["transmissions"]
    n = sc.n
    sa, sb = a["final_state"], b["final_state"]
    assert np.max(np.abs(sb[:, :4 * n] - sa[:, :4 * n])) < 1e-3
    assert not np.array_equal(sb, sa)  # a different integrator
    th_a, th_b = sa[:, 4 * n:], sb[:, 4 * n:]
    assert np.linalg.norm(th_b - th_a) < 0.05 * np.linalg.norm(th_a)
    x = sb[:, 2 * n:3 * n]
    x0 = sc.q0
    for i in range(1, sc.N + 1):
        e_end = np.linalg.norm(x[0] - (x[i] - sc.offsets[i]))
        e_0 = np.linalg.norm(x0[0] - (x0[i] - sc.offsets[i]))
        assert e_end < e_0


def test_wall_becomes_a_mujoco_limit():
    """A joint-space wall on slave 1 stops its first joint in MuJoCo as in the smms model:
    without it the joint passes 0.2 rad; with it neither plant passes 0.1 by more than 5 mrad."""
    over = {"duration": 3.0}
    wall = {"environment": {"walls": [{"slave": 1, "joint": 1, "position": 0.1,
                                       "side": "upper", "stiffness": 2000.0, "damping": 10.0}]}}
    free = run_local(load_scenario("ur5-etc", {**over, "plant.engine": "mujoco"}), trace=True)
    assert free["states"][:, 1, 0].max() > 0.2
    for engine in ("model", "mujoco"):
        sc = load_scenario("ur5-etc", {**over, **wall, "plant.engine": engine})
        q = run_local(sc, trace=True)["states"][:, 1, 0]
        assert q.max() < 0.105, engine
        assert q[-1] > 0.095, engine  # pressed against it, not stopped short
    xml = mjcf(sc.model.desc, sc.theta[1], dt=sc.dt, gravity=G,
               walls=np.array([[0.1, 1.0, 2000.0, 10.0]] + [[0.0, 1.0, 0.0, 0.0]] * 5),
               wall_mass=np.ones(6))
    assert xml.count('limited="true"') == 1 and 'range="-1000000.0 0.1"' in xml


def test_mujoco_plant_refusals(monkeypatch):
    with pytest.raises(ScenarioError, match="plant.engine.*planar2 is the closed form"):
        load_scenario("paper-etc", {"plant.engine": "mujoco"})
    with pytest.raises(ScenarioError, match="plant.engine.*must be one of"):
        load_scenario("ur5-etc", {"plant.engine": "bullet"})
    with pytest.raises(ScenarioError, match="plant.substeps"):
        load_scenario("ur5-etc", {"plant.engine": "mujoco", "plant.substeps": 0})
    sc = load_scenario("ur5-etc", {"duration": 0.1, "plant.engine": "mujoco"})
    with pytest.raises(ScenarioError, match="plant.engine.*smms live"):
        simulate(sc)
    real_import = builtins.__import__

    def no_mujoco(name, *a, **k):
        if name == "mujoco":
            raise ImportError("no mujoco")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_mujoco)
    kern = AgentKernels(sc)
    with pytest.raises(ImportError, match=r"smms\[mujoco\]"):
        kern.step(0, [0])


def test_substeps_refine_the_plant():
    """plant.substeps = 4 runs MuJoCo at dt/4: the closed loop stays within 1e-6 of
    substeps = 1 (RK4 at 1 ms is converged) and is not identical (it did substep)."""
    over = {"duration": 0.5, "plant.engine": "mujoco"}
    a = run_local(load_scenario("ur5-etc", over))
    b = run_local(load_scenario("ur5-etc", {**over, "plant.substeps": 4}))
    d = np.max(np.abs(a["final_state"] - b["final_state"]))
    assert 0 < d < 1e-6


def test_lockstep_live_nodes_on_mujoco_equal_run_local(tmp_path):
    """Master and slave nodes as processes over Zenoh, each stepping its arms in MuJoCo:
    the lockstep run equals run_local with the same plants (events, picks, every state bit)."""
    pytest.importorskip("zenoh", reason="the live extra is not installed")
    from smms.live.run import LiveRun

    over = {"duration": 0.2, "plant.engine": "mujoco"}
    sets = [f"{k}={v!r}" for k, v in over.items()]
    live = LiveRun("ur5-etc", sets, lockstep=True, nodes_dir=tmp_path / "nodes", timeout=60.0)
    try:
        live.start()
        live.run_clock()
        live.wait(60.0)
    finally:
        live.close()
    res = live.result()
    ref = run_local(load_scenario("ur5-etc", over))
    s = res.summary
    assert s["status"] == "ok"
    assert s["control_updates"] == ref["control_updates"]
    assert s["transmissions"] == ref["transmissions"]
    assert s["tod_picks"] == ref["tod_picks"]
    assert np.array_equal(res.final_state, ref["final_state"])


def test_friction_in_mujoco_matches_the_model():
    """plant.friction in MuJoCo (viscous as the joint's damping, Coulomb as frictionloss)
    against the smms plant (b q̇ + c tanh(q̇/s)) in the same sampled-data loop: viscous alone
    agrees as the ideal plants do (states within 1e-3); with Coulomb friction (MuJoCo's
    dry-friction constraint, not the smoothed law) within 2e-2 rad — and both differ from the
    ideal plant by more than that (the friction acts)."""
    over = {"duration": 2.0}
    ideal = run_local(load_scenario("ur5-etc", {**over, "plant.engine": "mujoco"}))
    n = 6
    for fric, tol in (({"viscous": 0.5}, 1e-3), ({"viscous": 0.2, "coulomb": 0.3,
                                                   "smoothing": 0.01}, 2e-2)):
        a = run_local(load_scenario("ur5-etc", {**over, "plant.friction": fric}))
        b = run_local(load_scenario("ur5-etc", {**over, "plant.friction": fric,
                                                "plant.engine": "mujoco"}))
        d = np.max(np.abs(a["final_state"][:, :4 * n] - b["final_state"][:, :4 * n]))
        assert d < tol, (fric, d)
        moved = np.max(np.abs(b["final_state"][:, :4 * n] - ideal["final_state"][:, :4 * n]))
        assert moved > 2 * d, (fric, moved, d)


def test_mujoco_effort_limit_and_sensor():
    """The same keys reach the MuJoCo plant: the written torque is sat(τ) (measured_input),
    and read() reports an encoder's q (quantized to 2π/n_c), the plant's own qpos is exact."""
    sc = load_scenario("ur5-etc", {"duration": 0.2, "plant.engine": "mujoco",
                                   "plant.effort_limit": 0.5,
                                   "plant.sensor": {"counts_per_rev": 4096}})
    kern = AgentKernels(sc)
    kern.initialize([1])  # a slave: no operator force on top of sat(τ)
    robot = kern.plant(1)
    asked = 0.0
    for n in range(100):  # the unsupported arm sags, the controller pushes back
        kern.step(n, [1])
        assert np.all(np.abs(robot.data.qfrc_applied) <= 0.5 + 1e-12)
        kern.step_end([1])
        kern.take_update(1)
        asked = max(asked, float(np.max(np.abs(kern.tau(1)))))
    assert asked > 0.5  # the controller asked for more than the plant applied
    q, _ = robot.read()
    quantum = 2 * np.pi / 4096
    assert np.allclose(q / quantum, np.round(q / quantum), atol=1e-9, rtol=0)
    assert not np.allclose(robot.data.qpos / quantum, np.round(robot.data.qpos / quantum),
                           atol=1e-6, rtol=0)
    kern.close()

"""Per-agent kernels (smms.sim.agents): a process that steps some agents through AgentKernels and
does the network bookkeeping itself reproduces smms.simulate bit for bit (the property a
lockstep live run relies on)."""

from __future__ import annotations

import numpy as np
import pytest

from smms.scenario import load_scenario
from smms.sim.agents import AgentKernels
from smms.sim.local import run_local
from smms.simulate import simulate


@pytest.mark.parametrize("preset,over", [
    ("paper-etc", {}),
    ("paper-etcom", {}),
    ("paper-periodic", {}),
    ("paper-etc-rr", {}),
    ("e2-teleop", {"duration": 1.0}),
    ("ur5-etc", {}),
    ("panda-etcom", {}),
    # trigger families (smms.laws.triggers.family_event), both engines
    ("paper-etc", {"trigger.kind": "dynamic"}),
    ("paper-etc", {"trigger.kind": "regularized", "trigger.tau_min": 0.002}),
    ("paper-etc", {"trigger.kind": "mixed"}),
    ("paper-etcom", {"trigger.comm_kind": "dynamic"}),
    ("paper-etcom", {"trigger.comm_kind": "regularized", "trigger.tau_min_c": 0.05}),
    ("paper-etcom", {"trigger.comm_kind": "mixed"}),
    ("ur5-etc", {"trigger.kind": "dynamic"}),
    ("panda-etcom", {"trigger.comm_kind": "regularized", "trigger.tau_min_c": 0.05}),
    # trigger.hold = "model" (only Y θ̂(t_k) held), both engines
    ("paper-etc", {"trigger.hold": "model"}),
    ("ur5-etc", {"trigger.hold": "model"}),
    # controller.kind = "pd" (the P+d baseline), both engines
    ("paper-periodic", {"controller.kind": "pd"}),
    ("ur5-etc", {"scheme": "periodic", "controller.kind": "pd"}),
])
def test_run_local_equals_simulate(preset, over):
    """Every agent through AgentKernels: identical events and bit-identical final states."""
    sc = load_scenario(preset, {"duration": 1.5, **over})
    a = run_local(sc)
    e = simulate(sc)
    assert a["control_updates"] == e.summary["control_updates"]
    assert a["transmissions"] == e.summary["transmissions"]
    assert a["tod_picks"] == e.summary["tod_picks"]
    assert np.array_equal(a["final_state"], e.final_state)


def test_agents_step_independently():
    """Stepping agents one at a time or all together gives the same states (lanes and
    chains are decoupled within a step)."""
    for preset in ("paper-etc", "ur5-etc"):
        sc = load_scenario(preset, {"duration": 0.1})
        one, all_ = AgentKernels(sc), AgentKernels(sc)
        A = sc.N + 1
        for kern in (one, all_):
            kern.initialize(range(A))
            kern.set_received(mean_slaves=np.full(sc.n, 0.1), master=np.full(sc.n, -0.2))
        for step in range(5):
            for k in range(A):
                one.step(step, [k])
            all_.step(step, range(A))
        for k in range(A):
            assert np.array_equal(one.state(k), all_.state(k))
            assert np.array_equal(one.tau(k), all_.tau(k))


def test_state_reads_the_lane_rows_the_compiled_index_names():
    """state(k) and its parts (q, x, ẋ) read agent k's rows of the blocked lane array — the
    flat indices the compiled kernels use (smms.sim.lanes.index), looked up from Python
    without Numba's dispatch — for agents in the first and later lane blocks."""
    from smms.sim import lanes as La
    from smms.sim.lanes import index

    sc = load_scenario("e7-many-slaves", {"duration": 0.1, "plant.slave.count": 9})
    kern = AgentKernels(sc)
    A, n = sc.N + 1, sc.n
    kern.initialize(range(A))
    kern.set_received(mean_slaves=np.full(n, 0.1), master=np.full(n, -0.2))
    for step in range(3):
        kern.step(step, range(A))
    lg = kern.lg
    assert A > 1 << lg  # the agents fill more than one block of lanes
    for k in range(A):
        rows = np.array([kern.st.ag[index(lg, k, La.R_S + c)] for c in range(La.NS)])
        s = kern.state(k)
        assert s.dtype == np.float64 and np.array_equal(s, rows), k
        assert np.array_equal(kern.q(k), rows[:n]) and np.array_equal(kern.x(k),
                                                                       rows[2 * n:3 * n])
        assert np.array_equal(kern.dx(k), rows[3 * n:4 * n])
        s[:] = np.nan  # a copy: the kernels' arrays are untouched
        assert np.array_equal(kern.state(k), rows)


@pytest.mark.parametrize("preset", ["paper-etc", "ur5-etc"])
def test_operator_target_is_the_scripted_spring(preset):
    """The console's virtual haptic device (a target q*, spring K, damper D) drives the master
    exactly as the scenario's scripted spring operator with zero amplitude centred on q*."""
    base = load_scenario(preset, {"duration": 1.0, "operator": {"kind": "none"}})
    q_star = base.q0[0] + 0.2
    spring = load_scenario(preset, {"duration": 1.0, "operator": {
        "kind": "spring", "stiffness": 15.0, "damping": 1.5, "amplitude": 0.0,
        "center": q_star.tolist(), "t_on": 0.0, "t_off": 1.0}})
    a = run_local(base, operator_target=(q_star, 15.0, 1.5))
    e = simulate(spring)
    assert a["control_updates"] == e.summary["control_updates"]
    assert np.array_equal(a["final_state"], e.final_state)
    free = run_local(base)
    assert not np.array_equal(free["final_state"], a["final_state"])


def test_operator_target_validation_and_release():
    sc = load_scenario("paper-etc", {"duration": 0.1})
    kern = AgentKernels(sc)
    with pytest.raises(ValueError, match="2 finite"):
        kern.set_operator_target(np.zeros(3))
    with pytest.raises(ValueError, match="stiffness"):
        kern.set_operator_target(np.zeros(2), stiffness=0.0)
    kern.set_operator_target(np.zeros(2))
    kern.step(0, [0])
    kern.set_operator_target(None)
    assert not np.any(kern.st.stage)


@pytest.mark.parametrize("preset", ["paper-etc", "paper-etcom", "ur5-etc"])
def test_set_trigger_equals_scenario_constants(preset):
    """σ, c_m, c_s changed at run time (the console's sliders) act exactly as the same
    constants given in the scenario; without a change nothing moves."""
    new = {"sigma": 0.4, "c_m": 0.12, "c_s": 0.2}
    base = load_scenario(preset, {"duration": 1.0})
    other = load_scenario(preset, {"duration": 1.0, "trigger": new})
    a = run_local(base, trigger=new)
    e = simulate(other)
    assert a["control_updates"] == e.summary["control_updates"]
    assert a["transmissions"] == e.summary["transmissions"]
    assert np.array_equal(a["final_state"], e.final_state)
    assert not np.array_equal(simulate(base).final_state, a["final_state"])


def test_set_trigger_validation():
    kern = AgentKernels(load_scenario("paper-etc", {"duration": 0.1}))
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="trigger.sigma"):
            kern.set_trigger([0], sigma=bad)
    kern.set_trigger([1], sigma=0.3, c=0.5)
    assert kern.sigma(1) == 0.3 and kern.c[1] == 0.5 and kern.sigma(0) != 0.3


def test_set_trigger_leaves_the_scenario_alone():
    for preset in ("paper-etc", "ur5-etc"):
        sc = load_scenario(preset, {"duration": 0.1})
        before = (sc.sigma.copy(), sc.c.copy())
        AgentKernels(sc).set_trigger(range(sc.N + 1), sigma=0.3, c=0.7)
        assert np.array_equal(sc.sigma, before[0]) and np.array_equal(sc.c, before[1])

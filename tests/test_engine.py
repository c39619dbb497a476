"""The compiled engine: reference values, an independent cross-check, and the contract.

References
----------
* ``tests/reference/golden-*.json``: an independent implementation of DESIGN.md (see
  ``tests/reference/PROVENANCE.md``); tolerances from its README (counts within a few percent,
  errors within ~10 %).
* ``benchmarks/numpy_loop.py``: a second, independent plain-NumPy implementation written from
  the paper and DESIGN only (it imports nothing from smms); it must agree to rounding.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smms.laws.network import DelayModel, random_walk_knots, tod_pick
from smms.scenario import ScenarioError, apply_overrides, from_dict, load_scenario
from smms.sim import engine as E
from smms.sim.build import build_state
from smms.simulate import run_state, simulate

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "tests" / "reference"


def _numpy_loop():
    name = "smms_numpy_loop_reference"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "numpy_loop.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def _golden(name: str) -> tuple[dict, dict]:
    raw = tomllib.loads((REF / f"golden-{name}.toml").read_text())
    ref = json.loads((REF / f"golden-{name}.json").read_text())
    return raw, ref


# --------------------------------------------------------------------------- reference values
@pytest.mark.parametrize("name", ["etc", "etcom"])
def test_golden_reference(name):
    """Engine vs the golden reference (provenance: tests/reference/golden-*.json)."""
    raw, ref = _golden(name)
    res = simulate(from_dict(raw))
    s = res.summary
    assert s["status"] == "ok"
    # their "final" is the error at t = 9.981 s (README: logged at k·0.02 + 0.001); ours at
    # t = 10 s: allow the 10 % the README states
    assert s["final_sync_error"] == pytest.approx(ref["final_sync_error"], rel=0.10)
    for t, v in ref["sync_error_at"].items():
        assert res.sync_error_at(float(t)) == pytest.approx(v, rel=0.10), t
    assert s["transmissions"] == ref["transmissions"]
    assert s["tod_picks"] == pytest.approx(ref["tod_picks"], rel=0.03)
    if "control_updates" in ref:
        assert s["control_updates"] == pytest.approx(ref["control_updates"], rel=0.03)


# --------------------------------------------------------------------------- cross-check
CASES = [
    {"scheme": "etc"},
    {"scheme": "etcom"},
    {"scheme": "periodic"},
    {"scheme": "etc", "network.protocol": "rr", "plant.gravity": 9.81},
    {"scheme": "etc", "network.protocol": "all", "network.hold_init": "initial"},
    {"scheme": "etcom", "network.forward": {"kind": "sine", "bound": 0.06, "period": 1.3},
     "network.backward": {"kind": "sine", "bound": 0.09, "period": 2.1, "phase": 0.7},
     "plant.gravity": 9.81},
    {"scheme": "etcom", "network.heartbeat": False, "network.Q": [2.0, 0.5]},
    {"scheme": "periodic", "network.forward": {"kind": "none"},
     "network.backward": {"kind": "none"}},
    # trigger.hold = "model": only Y θ̂(t_k) held, −κ r every stage (both loops, independently)
    {"scheme": "etc", "trigger.hold": "model"},
    {"scheme": "periodic", "trigger.hold": "model", "network.protocol": "rr"},
    # controller.kind = "pd": the P+d baseline (transmits q, gravity from θ), TOD and RR
    {"scheme": "periodic", "controller.kind": "pd", "plant.gravity": 9.81},
    {"scheme": "periodic", "controller.kind": "pd", "network.protocol": "rr",
     "plant.gravity": 9.81, "network.hold_init": "initial"},
]


@pytest.mark.parametrize("over", CASES, ids=lambda o: "-".join(f"{v}" for v in o.values())[:60])
def test_engine_matches_independent_numpy_loop(over):
    """Same scenario through the engine and through benchmarks/numpy_loop.py (independent)."""
    raw, _ = _golden("etc")
    raw = apply_overrides(raw, {"duration": 3.0, **over})
    ref = _numpy_loop().simulate_numpy(raw)
    res = simulate(from_dict(raw))
    s = res.summary
    assert s["control_updates"] == list(ref["control_updates"])
    assert s["transmissions"] == dict(ref["transmissions"])
    assert s["tod_picks"] == list(ref["tod_picks"])
    assert s["final_sync_error"] == pytest.approx(ref["final_sync_error"], rel=1e-7, abs=1e-12)
    np.testing.assert_allclose(res.final_state, ref["state"], rtol=1e-7, atol=1e-10)


# --------------------------------------------------------------------------- contract
def test_t0_events_and_periodic_instants():
    sc = load_scenario("paper-etc", {"duration": 1.0})
    res = simulate(sc)
    ev = res.events
    fwd = ev["t"][ev["kind"] == E.EV_FORWARD]
    np.testing.assert_allclose(fwd, np.arange(0, 1.0 + 1e-9, sc.h))  # s_0 = 0, then k h
    ctrl0 = ev["t"][(ev["kind"] == E.EV_CONTROL) & (ev["t"] == 0.0)]
    assert ctrl0.size == sc.N + 1  # every controller at t_0 = 0
    assert res.summary["transmissions"]["backward"] == 51


def test_one_slave_per_instant_and_picks_add_up():
    for protocol in ("tod", "rr", "random"):
        res = simulate(load_scenario("paper-etc", {"duration": 2.0, "network.protocol": protocol}))
        ev = res.events
        b = ev["kind"] == E.EV_BACKWARD
        assert np.all((ev["slave"][b] >= 1) & (ev["slave"][b] <= res.summary["N"]))
        assert sum(res.summary["tod_picks"]) == res.summary["transmissions"]["backward"]
        assert np.unique(ev["t"][b]).size == b.sum()
    res = simulate(load_scenario("paper-etc", {"duration": 1.0, "network.protocol": "all"}))
    nb = res.summary["transmissions"]["backward"]
    assert res.summary["tod_picks"] == [nb] * res.summary["N"]


def test_rr_cycles_through_slaves():
    res = simulate(load_scenario("paper-etc", {"duration": 1.0, "network.protocol": "rr"}))
    ev = res.events
    picks = ev["slave"][ev["kind"] == E.EV_BACKWARD]
    np.testing.assert_array_equal(picks, (np.arange(picks.size) % 3) + 1)


@pytest.mark.parametrize("scheme", ["etc", "etcom"])
def test_no_agent_has_two_events_in_one_step(scheme):
    sc = load_scenario("paper-etc", {"duration": 5.0, "scheme": scheme})
    res = simulate(sc)
    ev = res.events
    for kind in (E.EV_CONTROL, E.EV_FORWARD, E.EV_BACKWARD):
        for agent in np.unique(ev["agent"][ev["kind"] == kind]):
            t = ev["t"][(ev["kind"] == kind) & (ev["agent"] == agent)]
            if kind == E.EV_BACKWARD:
                t = ev["t"][ev["kind"] == kind]
            assert np.all(np.diff(t) >= sc.dt * (1 - 1e-9))


def test_etcom_heartbeat_bounds_backward_intervals():
    sc = load_scenario("paper-etcom", {"duration": 5.0})
    res = simulate(sc)
    tb = res.event_times("backward")
    assert np.max(np.diff(tb)) <= sc.h + 1e-9
    off = simulate(sc.with_overrides({"network.heartbeat": False}))
    assert off.summary["transmissions"]["backward"] < res.summary["transmissions"]["backward"]


def test_chunked_run_equals_single_run():
    sc = load_scenario("paper-etc", {"duration": 1.0})
    a = build_state(sc)
    run_state(a, sc.n_steps)
    b = build_state(sc)
    run_state(b, sc.n_steps, chunk=37)
    np.testing.assert_array_equal(a.S, b.S)
    np.testing.assert_array_equal(a.st_ctrl, b.st_ctrl)


def test_timed_chunks_stay_near_their_target_and_equal_one_chunk(monkeypatch):
    """Chunks sized by their wall time (so that a Ctrl-C is seen within ~0.25 s, not after a
    2e7-agent-step chunk: 53 s under load for 3000 slaves before) give the same run."""
    import smms.simulate as S

    assert S._next_chunk(1000, 1000, 0.025) == 4000  # 10x under target: grows by at most 4x
    assert S._next_chunk(1000, 1000, 1.0) == 250  # 4x over target: shrinks to it
    assert S._next_chunk(5, 5, 10.0) == 10 and S._next_chunk(7, 7, 0.0) == 28
    sc = load_scenario("paper-etc", {"duration": 1.0})
    sizes: list[int] = []
    real = S._next_chunk
    monkeypatch.setattr(S, "FIRST_CHUNK_AGENT_STEPS", 300)
    monkeypatch.setattr(S, "_next_chunk", lambda c, n, t: sizes.append(n) or real(c, n, t))
    a = build_state(sc)
    run_state(a, sc.n_steps)
    b = build_state(sc)
    run_state(b, sc.n_steps, chunk=sc.n_steps)
    assert sizes[0] == 300 // a.n_agents and len(sizes) > 2 and sum(sizes) == sc.n_steps
    np.testing.assert_array_equal(a.S, b.S)
    np.testing.assert_array_equal(a.st_ctrl, b.st_ctrl)


def test_divergence_stops_with_time_agent_quantity_and_keeps_partial():
    sc = load_scenario("paper-etc", {"duration": 5.0, "gains.kappa": [5.0, 5.0, 4000.0, 5.0],
                                     "dt": 0.005, "network.h": 0.02, "log_dt": 0.01})
    with pytest.raises(ScenarioError, match="too large for RK4") as err:
        simulate(sc)  # the step-size check sees it coming (smms.scenario.stiffness) ...
    assert err.value.key == "dt" and "slave 2" in err.value.reason
    res = simulate(sc, check_step=False)  # ... and the engine reports it when run anyway
    s = res.summary
    assert s["status"] == "diverged"
    div = s["divergence"]
    assert div["agent"] == "s2" and div["quantity"] in ("q", "dq", "x", "dx", "theta_hat")
    assert 0 < div["time"] < 5.0
    assert res.t.size >= 1 and np.all(np.isfinite(res.sync_max))
    assert res.t[-1] <= div["time"]


def test_walls_push_back():
    sc = load_scenario("paper-etc", {
        "duration": 4.0, "plant.gravity": 0.0,
        "environment.walls": [{"slave": 1, "joint": 1, "position": 0.15, "side": "upper",
                               "stiffness": 2000.0, "damping": 20.0}]})
    res = simulate(sc)
    assert res.summary["status"] == "ok"
    col = list(res.log_agents).index(1)
    assert np.nanmax(res.q[:, col, 0]) < 0.15 + 0.02  # penetration stays small
    free = simulate(sc.with_overrides({"environment.walls": []}))
    assert np.nanmax(free.q[:, col, 0]) > 0.3  # without the wall the slave goes past it


def test_saturation_limits_applied_torque():
    sc = load_scenario("paper-etc", {"duration": 2.0, "limits.tau_max": 2.0})
    res = simulate(sc)
    assert np.nanmax(np.abs(res.tau)) <= 2.0 + 1e-12
    free = simulate(sc.with_overrides({"limits": {}}))
    assert np.nanmax(np.abs(free.tau)) > 2.5


def test_hold_init_initial_changes_the_start():
    sc = load_scenario("paper-etc", {"duration": 0.5})
    a = simulate(sc)
    b = simulate(sc.with_overrides({"network.hold_init": "initial"}))
    assert a.summary["final_sync_error"] != b.summary["final_sync_error"]


# --------------------------------------------------------------------------- properties
@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12), st.data())
def test_tod_picks_argmax_lowest_index_on_ties(N, data):
    vals = st.sampled_from([0.0, 0.5, -0.5, 1.0, 2.0])  # small alphabet → many ties
    eta = np.array(data.draw(st.lists(st.lists(vals, min_size=2, max_size=2), min_size=N,
                                      max_size=N)))
    Q = np.array(data.draw(st.lists(st.sampled_from([0.5, 1.0, 2.0]), min_size=N, max_size=N)))
    score = Q * (eta**2).sum(axis=1)
    assert tod_pick(eta, Q) == int(np.flatnonzero(score == score.max())[0])


@settings(max_examples=60, deadline=None)
@given(bound=st.floats(0.001, 0.5), rate=st.floats(0.0, 0.99), interval=st.floats(0.01, 0.5),
       seed=st.integers(0, 2**31), frac=st.floats(0, 1))
def test_random_delay_within_bound_and_rate(bound, rate, interval, seed, frac):
    kt, kv = random_walk_knots(bound, rate, interval, 5.0, frac * bound,
                               np.random.default_rng(seed))
    dm = DelayModel("random", bound, rate, knots_t=kt, knots_v=kv)
    t = np.linspace(0, 5.0, 5001)
    T = dm(t)
    assert np.all(T >= 0) and np.all(T <= bound * (1 + 1e-12))
    assert np.all(np.abs(np.diff(kv) / np.diff(kt)) <= rate * (1 + 1e-9) + 1e-15)


@settings(max_examples=40, deadline=None)
@given(bound=st.floats(0.001, 0.3), period=st.floats(1.0, 10.0), phase=st.floats(-3, 3))
def test_sine_delay_within_bound_and_rate(bound, period, phase):
    raw, _ = _golden("etc")
    sc = from_dict(apply_overrides(raw, {"network.backward": {
        "kind": "sine", "bound": bound, "period": period, "phase": phase}}))
    dm = sc.backward
    t = np.linspace(0, 20, 200_001)
    T = dm(t)
    assert np.all(T >= -1e-15) and np.all(T <= bound + 1e-12)
    assert np.max(np.abs(np.diff(T) / np.diff(t))) <= dm.rate * (1 + 1e-6)
    assert dm.rate == pytest.approx(np.pi * bound / period)


@pytest.mark.parametrize("preset", ["paper-etc", "ur5-etc"])
def test_network_error_logged(preset):
    """|x̂_i − x_si| is logged: zero after every instant when every slave transmits every step
    (protocol all, h = dt), positive under TOD at h = 20 ms; summary fields present."""
    sc = load_scenario(preset, {"duration": 0.3, "network.protocol": "all", "network.h": 0.001,
                                "log_dt": 0.01})
    res = simulate(sc)
    assert np.all(res.net_err_max[1:] == 0.0) and np.all(res.net_err_mean[1:] == 0.0)
    res = simulate(load_scenario(preset, {"duration": 0.3}))
    assert np.all(res.net_err_mean[1:] <= res.net_err_max[1:] + 1e-15)
    assert res.net_err_max[1:].max() > 0
    ne = res.summary["network_error"]
    assert ne["max"] >= ne["rms_of_max"] >= 0 and ne["final_max"] == res.net_err_max[-1]

"""Tests of the plain-NumPy reference simulator ``benchmarks/numpy_loop.py``.

The golden-run tests compare against reference answers produced by an independent
implementation of DESIGN.md, copied into ``tests/reference/`` from the shared folder
(``golden-etc.toml/json``, ``golden-etcom.toml/json``; tolerances from that directory's
README.md: event counts within a few
percent, errors within ~10 %).

Note on the golden files: their ``sync_error_at`` values are logged at t = key + 0.001 s (the
README says "logged at t = k·0.02 + 0.001"), and their ``final_sync_error`` equals the entry
"9.98", i.e. the error at t = 9.981 s, not at t = duration = 10 s. The 10 % checks below compare
our end-of-run error with it anyway; the exact-time checks use t = key + 0.001.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "reference"


def _load_module():
    name = "smms_numpy_loop_reference"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "numpy_loop.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


nl = _load_module()


def _golden(name: str):
    toml_path = REFERENCE / f"golden-{name}.toml"
    json_path = REFERENCE / f"golden-{name}.json"
    if not toml_path.exists() or not json_path.exists():
        pytest.skip(f"reference files for {name} not available in {REFERENCE}")
    with open(toml_path, "rb") as fh:
        cfg = tomllib.load(fh)
    with open(json_path) as fh:
        gold = json.load(fh)
    return cfg, gold


_RUNS: dict[str, tuple[dict, dict, dict]] = {}


def _golden_run(name: str):
    """Run a golden scenario once (logging every step; the log grid does not affect dynamics)."""
    if name not in _RUNS:
        cfg, gold = _golden(name)
        cfg = copy.deepcopy(cfg)
        cfg["log_dt"] = cfg["dt"]
        _RUNS[name] = (cfg, gold, nl.simulate_numpy(cfg))
    return _RUNS[name]


def _at(res: dict, t: float) -> float:
    i = int(np.argmin(np.abs(res["t_log"] - t)))
    assert abs(res["t_log"][i] - t) < 1e-9
    return float(res["sync_error"][i])


# ----------------------------------------------------------------------------- golden runs


@pytest.mark.parametrize("name", ["etc", "etcom"])
def test_golden_errors_within_10_percent(name):
    cfg, gold, res = _golden_run(name)
    assert res["steps"] == 10_000
    assert res["t_final"] == pytest.approx(cfg["duration"])
    for key, ref in gold["sync_error_at"].items():
        assert _at(res, round(float(key), 3)) == pytest.approx(ref, rel=0.10), key
    assert res["final_sync_error"] == pytest.approx(gold["final_sync_error"], rel=0.10)


@pytest.mark.parametrize("name", ["etc", "etcom"])
def test_golden_event_counts_within_3_percent(name):
    cfg, gold, res = _golden_run(name)
    for ch in ("forward", "backward"):
        assert res["transmissions"][ch] == pytest.approx(gold["transmissions"][ch], rel=0.03), ch
    assert len(res["tod_picks"]) == len(gold["tod_picks"])
    for mine, ref in zip(res["tod_picks"], gold["tod_picks"], strict=True):
        assert mine == pytest.approx(ref, rel=0.03)
    assert sum(res["tod_picks"]) == res["transmissions"]["backward"]
    if "control_updates" in gold:
        for mine, ref in zip(res["control_updates"], gold["control_updates"], strict=True):
            assert mine == pytest.approx(ref, rel=0.03)
    else:  # etcom: continuous controller, one update per tick (t = 0 included)
        assert res["control_updates"] == [res["steps"] + 1] * (len(res["tod_picks"]) + 1)


@pytest.mark.parametrize("name", ["etc", "etcom"])
def test_golden_errors_at_logged_instants(name):
    """The golden values were logged at t = key + 1 ms; there the agreement is far tighter."""
    cfg, gold, res = _golden_run(name)
    for key, ref in gold["sync_error_at"].items():
        assert _at(res, round(float(key) + 0.001, 3)) == pytest.approx(ref, rel=1e-6), key


# ----------------------------------------------------------------------------- robot model


def test_regressor_identity_and_model_properties():
    rng = np.random.default_rng(1)
    A = 7
    theta = rng.uniform(0.05, 1.5, size=(A, 5))
    q, dq, a, b = (rng.normal(size=(A, 2)) for _ in range(4))
    g = 9.81
    M, C, G = nl.planar2_mcg(theta, q, dq, g)
    Y = nl.planar2_regressor(q, dq, a, b, g)
    lhs = np.einsum("aij,aj->ai", M, a) + np.einsum("aij,aj->ai", C, b) - G
    np.testing.assert_allclose(np.einsum("aij,aj->ai", Y, theta), lhs, atol=1e-12)
    # M symmetric; Ṁ − 2C skew-symmetric (Ṁ by central difference along dq)
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2))
    h = 1e-6
    Mp, _, _ = nl.planar2_mcg(theta, q + h * dq, dq, g)
    Mm, _, _ = nl.planar2_mcg(theta, q - h * dq, dq, g)
    N = (Mp - Mm) / (2 * h) - 2 * C
    np.testing.assert_allclose(N, -np.swapaxes(N, 1, 2), atol=1e-7)


def test_planar2_theta_is_positive_definite_inertia():
    p = dict(m1=1.2, m2=1.0, l1=0.3, lc1=0.15, lc2=0.12, I1=0.01, I2=0.008)
    th = nl.planar2_theta(p)
    assert th[1] == pytest.approx(1.0 * 0.3 * 0.12)
    for q2 in np.linspace(-np.pi, np.pi, 13):
        M, _, _ = nl.planar2_mcg(th[None], np.array([[0.0, q2]]), np.zeros((1, 2)), 0.0)
        assert np.all(np.linalg.eigvalsh(M[0]) > 0)


# ----------------------------------------------------------------------------- network


def test_tod_pick_argmax_and_ties():
    eta = np.array([[0.1, 0.0], [0.0, -0.3], [0.2, 0.2]])
    assert nl.tod_pick(eta, np.ones(3)) == 1
    assert nl.tod_pick(eta, np.array([1.0, 0.1, 1.0])) == 2
    # ties go to the lowest index
    assert nl.tod_pick(np.array([[0.3, 0.0], [0.0, 0.3], [-0.3, 0.0]]), np.ones(3)) == 0
    assert nl.tod_pick(np.zeros((4, 2)), np.ones(4)) == 0
    # matrix weights: η_iᵀ Q_i η_i
    Q = np.array([np.diag([1.0, 0.0]), np.diag([0.0, 10.0]), np.eye(2)])
    assert nl.tod_pick(np.array([[1.0, 1.0], [0.0, 0.5], [0.5, 0.5]]), Q) == 1


def test_hold_channel_delay_and_initial_hold():
    dt = 1e-3
    ch = nl.HoldChannel(np.array([7.0, 7.0]), dt)
    ch.send(0, np.array([1.0, 1.0]))
    ch.send(20, np.array([2.0, 2.0]))
    # before any arrival: the initial hold
    np.testing.assert_array_equal(ch.receive(50, 0.0503), [7.0, 7.0])
    # sent at step 0, delay 50.3 steps: first held over the step starting at index 51
    np.testing.assert_array_equal(ch.receive(51, 0.0503), [1.0, 1.0])
    np.testing.assert_array_equal(ch.receive(70, 0.0503), [1.0, 1.0])
    np.testing.assert_array_equal(ch.receive(71, 0.0503), [2.0, 2.0])
    # a delay that is a whole number of steps arrives exactly then (0.05/1e-3 is not exactly 50)
    np.testing.assert_array_equal(ch.receive(50, 0.05), [1.0, 1.0])
    np.testing.assert_array_equal(ch.receive(49, 0.05), [7.0, 7.0])
    # zero delay: a value sent at a step end is held over the very next step
    np.testing.assert_array_equal(ch.receive(20, 0.0), [2.0, 2.0])
    np.testing.assert_array_equal(ch.receive(19, 0.0), [1.0, 1.0])


def test_delay_models():
    assert nl.Delay(None)(3.0) == 0.0
    c = nl.Delay({"kind": "constant", "value": 0.03, "bound": 0.05})
    assert c(1.0) == 0.03 and c.bound == 0.05 and c.rate == 0.0
    s = nl.Delay({"kind": "sine", "bound": 0.1, "period": 2.0, "phase": 0.5})
    assert s(0.0) == pytest.approx(0.05 * (1 + np.sin(0.5)))
    assert s.rate == pytest.approx(np.pi * 0.1 / 2.0)
    ts = np.linspace(0, 4, 401)
    assert all(0.0 <= s(t) <= 0.1 for t in ts)


# ----------------------------------------------------------------------------- small runs


def _small_cfg(**over):
    cfg, _ = _golden("etc")
    cfg = copy.deepcopy(cfg)
    for key, value in over.items():
        node = cfg
        parts = key.split(".")
        for p in parts[:-1]:
            node = node[p]
        node[parts[-1]] = value
    return cfg


def test_t0_events_are_counted():
    for scheme in ("etc", "etcom", "periodic"):
        res = nl.simulate_numpy(_small_cfg(scheme=scheme), max_steps=0)
        assert res["control_updates"] == [1, 1, 1]
        assert res["transmissions"] == {"forward": 1, "backward": 1}
        # hold_init zero: η_i = −x_si(0); slave 2 (|q0| larger) is picked first
        assert res["tod_picks"] == [0, 1]
        assert len(res["sync_error"]) == 1
        assert res["sync_error"][0] == pytest.approx(res["final_sync_error"])


def test_hold_init_initial_first_pick_is_a_tie():
    res = nl.simulate_numpy(_small_cfg(**{"network.hold_init": "initial"}), max_steps=0)
    assert res["tod_picks"] == [1, 0]  # all η_i = 0: ties go to the lowest index


def test_periodic_and_protocol_counts():
    steps = 200  # h = 20 steps
    res = nl.simulate_numpy(_small_cfg(scheme="periodic"), max_steps=steps)
    assert res["transmissions"] == {"forward": 11, "backward": 11}
    assert res["control_updates"] == [steps + 1] * 3
    assert len(res["t_log"]) == steps // 10 + 1
    np.testing.assert_allclose(res["t_log"][:3], [0.0, 0.01, 0.02])

    rr = nl.simulate_numpy(_small_cfg(**{"network.protocol": "rr"}), max_steps=steps)
    assert rr["tod_picks"] == [6, 5]  # k = 0, 2, ..., 10 -> slave 1; k = 1, ..., 9 -> slave 2
    allp = nl.simulate_numpy(_small_cfg(**{"network.protocol": "all"}), max_steps=steps)
    assert allp["tod_picks"] == [11, 11]
    assert allp["transmissions"]["backward"] == 11

    r1 = nl.simulate_numpy(_small_cfg(**{"network.protocol": "random"}), max_steps=steps)
    r2 = nl.simulate_numpy(_small_cfg(**{"network.protocol": "random"}), max_steps=steps)
    assert r1["tod_picks"] == r2["tod_picks"] and sum(r1["tod_picks"]) == 11
    np.testing.assert_array_equal(r1["state"], r2["state"])


def test_etcom_heartbeat_off_and_sine_delay_run():
    cfg = _small_cfg(scheme="etcom", **{"network.heartbeat": False})
    res = nl.simulate_numpy(cfg, max_steps=300)
    # with heartbeat off the slave side only transmits when its trigger fires
    assert res["transmissions"]["backward"] < 16
    sine = {"kind": "sine", "bound": 0.06, "period": 1.0, "phase": 0.3}
    cfg = _small_cfg(**{"network.forward": sine, "network.backward": sine, "plant.gravity": 9.81})
    res = nl.simulate_numpy(cfg, max_steps=300)
    assert np.all(np.isfinite(res["state"]))
    assert res["transmissions"]["forward"] == 300 // 20 + 1


def test_max_steps_prefix_is_consistent():
    cfg = _small_cfg()
    short = nl.simulate_numpy(cfg, max_steps=100)
    longer = nl.simulate_numpy(cfg, max_steps=250)
    np.testing.assert_array_equal(short["sync_error"], longer["sync_error"][: len(short["t_log"])])


@pytest.mark.parametrize("scheme", ["etc", "etcom", "periodic"])
def test_per_agent_loop_equals_vectorised_loop(scheme):
    """The two benchmark baselines do the same arithmetic per agent: identical runs."""
    cfg = _small_cfg(scheme=scheme, **{"plant.gravity": 9.81})
    vec = nl.simulate_numpy(cfg, max_steps=400)
    per = nl.simulate_numpy(cfg, max_steps=400, per_agent=True)
    np.testing.assert_array_equal(per["state"], vec["state"])
    np.testing.assert_array_equal(per["sync_error"], vec["sync_error"])
    for key in ("control_updates", "transmissions", "tod_picks"):
        assert per[key] == vec[key]
    if scheme == "etc":  # the trigger must have acted, or the check above is vacuous
        assert 3 < max(vec["control_updates"]) < 400

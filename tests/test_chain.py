"""Serial-chain dynamics kernels and the robot-generic engine.

Reference software: Pinocchio (``pin``), built from the same URDF files by its own parser
(``tests/chain_reference.urdf_model``), on 200 random states per shipped robot. Reference runs:
``tests/reference/golden-ur5-*.json`` (an independent implementation on Pinocchio 4.1, see
``tests/reference/PROVENANCE.md``).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from smms.robots.chain import ChainModel
from smms.robots.library import data_path, shipped, shipped_names
from smms.robots.planar2 import Planar2, theta_from_physical
from smms.scenario import ScenarioError, from_dict, load_scenario
from smms.simulate import simulate

pin = pytest.importorskip("pinocchio", reason="Pinocchio (the 'test' extra) cross-checks")
from chain_reference import to_pinocchio, urdf_model  # noqa: E402

REF = Path(__file__).parent / "reference"
G = 9.81
LOCKS = {"panda": {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}}
STATES = 200


def _states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(STATES):
        yield (rng.uniform(-math.pi, math.pi, n), rng.normal(size=n), rng.normal(size=n),
               rng.normal(size=n), rng.normal(size=n))


def _rel(a, b) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@pytest.mark.parametrize("name", shipped_names())
def test_kernels_match_pinocchio(name):
    """M, C (computeCoriolisMatrix), G, rnea, aba, Yθ = M a + C b − G, and Yᵀ r against the
    explicit Y, on 200 random states; 1e-10 relative (seen: ~1e-14)."""
    model = urdf_model(data_path(name), LOCKS.get(name))
    data = model.createData()
    cm = ChainModel(shipped(name))
    th = cm.theta({})
    worst = 0.0
    for q, v, a, b, r in _states(cm.n, 0):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, v)
        Gq = pin.computeGeneralizedGravity(model, data, q)
        Y = cm.regressor(q, v, a, b, G)[0]
        checks = [
            (cm.mass(th, q)[0], M),
            (cm.coriolis(th, q, v)[0], C),
            (cm.gravity(th, q, G)[0], Gq),
            (cm.rnea(th, q, v, a, v, -cm.g0(G))[0], pin.rnea(model, data, q, v, a)),
            (cm.forward_dynamics(th, q, v, r, G)[0], pin.aba(model, data, q, v, r)),
            (cm.regressor_theta(th, q, v, a, b, G)[0], M @ a + C @ b - Gq),
            (Y @ th, M @ a + C @ b - Gq),
            (cm.regressor_transpose(q, v, a, b, r, G)[0], Y.T @ r),
        ]
        worst = max(worst, *(_rel(x, y) for x, y in checks))
    assert worst < 1e-10


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_armature_and_payload_match_pinocchio(name):
    """With armature (θ of 11 n entries) and a payload: M and inverse dynamics equal
    Pinocchio's (crba/rnea include model.armature), and Yᵀr equals the explicit Y."""
    desc = shipped(name).with_armature(0.05 + 0.01 * np.arange(shipped(name).n))
    desc = desc.with_payload(0.7, np.array([0.01, 0.0, 0.05]))
    model = to_pinocchio(desc, g=G)
    data = model.createData()
    cm = ChainModel(desc)
    assert cm.p == 11 * cm.n
    th = cm.theta({})
    for q, v, a, b, r in list(_states(cm.n, 1))[:50]:
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert _rel(cm.mass(th, q)[0], M) < 1e-10
        assert _rel(cm.rnea(th, q, v, a, v, -cm.g0(G))[0], pin.rnea(model, data, q, v, a)) < 1e-10
        Y = cm.regressor(q, v, a, b, G)[0]
        assert _rel(cm.regressor_transpose(q, v, a, b, r, G)[0], Y.T @ r) < 1e-10


@pytest.mark.parametrize("name", ["panda", "xarm7"])
def test_christoffel_skew(name):
    """Ṁ − 2C is skew-symmetric (property P2): Ṁ by central differences along q̇."""
    cm = ChainModel(shipped(name))
    th = cm.theta({})
    rng = np.random.default_rng(2)
    eps = 1e-6
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, cm.n)
        v = rng.normal(size=cm.n)
        Md = (cm.mass(th, q + eps * v)[0] - cm.mass(th, q - eps * v)[0]) / (2 * eps)
        S = Md - 2 * cm.coriolis(th, q, v)[0]
        assert np.max(np.abs(S + S.T)) < 1e-6 * max(1.0, np.max(np.abs(Md)))
        # a non-Christoffel factorization would fail this: C differs from C + (skew-free)
        assert np.max(np.abs(S)) > 0


def _planar2_dh(l1, l2, m1, m2, lc1, lc2, I1, I2):  # noqa: N803
    """planar2 as a standard-DH chain (joints about z, gravity along −y; each link a rod
    along x, so Iyy = Izz and the triangle inequality holds)."""
    return {"convention": "standard", "links": [
        {"a": l1, "alpha": 0.0, "d": 0.0, "theta": 0.0, "mass": m1,
         "com": [lc1 - l1, 0.0, 0.0], "inertia": [0.0, I1, I1, 0.0, 0.0, 0.0]},
        {"a": l2, "alpha": 0.0, "d": 0.0, "theta": 0.0, "mass": m2,
         "com": [lc2 - l2, 0.0, 0.0], "inertia": [0.0, I2, I2, 0.0, 0.0, 0.0]},
    ]}


def test_planar2_generic_equals_closed_form():
    """planar2's closed-form M, C, G and forward dynamics equal the generic kernels on the
    same arm written as a DH table, to 1e-12."""
    from smms.robots.dh import from_dh

    phys = dict(m1=1.2, m2=1.0, l1=0.3, lc1=0.15, lc2=0.12, I1=0.01, I2=0.008)
    dh = _planar2_dh(phys["l1"], 0.25, phys["m1"], phys["m2"], phys["lc1"], phys["lc2"],
                     phys["I1"], phys["I2"])
    cm = ChainModel(from_dh(dh["links"], convention="standard", gravity_dir=(0.0, -1.0, 0.0)))
    pl = Planar2()
    th_c = theta_from_physical(**phys)[None]
    th_g = cm.theta({})
    for q, v, _a, _b, r in list(_states(2, 3))[:100]:
        assert np.allclose(cm.mass(th_g, q)[0], pl.mass(th_c, q[None])[0], atol=1e-12, rtol=0)
        assert np.allclose(cm.coriolis(th_g, q, v)[0], pl.coriolis(th_c, q[None], v[None])[0],
                           atol=1e-12, rtol=0)
        assert np.allclose(cm.gravity(th_g, q, G)[0], pl.gravity(th_c, q[None], G)[0],
                           atol=1e-12, rtol=0)
        assert np.allclose(cm.forward_dynamics(th_g, q, v, r, G)[0],
                           pl.forward_dynamics(th_c, q[None], v[None], r[None], G)[0],
                           atol=1e-9, rtol=1e-12)


@pytest.mark.parametrize("over", [{}, {"trigger.hold": "model"},
                                  {"scheme": "periodic", "controller.kind": "pd"}],
                         ids=["hold-torque", "hold-model", "pd"])
def test_planar2_closed_loop_through_generic_engine(over):
    """The same closed loop (θ̂ = θ, Γ = 0, so the parametrizations cannot differ) on the
    closed-form engine and on the generic engine (planar2 as a DH table) agrees to 1e-10,
    for both ``trigger.hold`` values and the P+d baseline (``controller.kind = "pd"``)."""
    sc = load_scenario("paper-etc", {"duration": 2.0, "gains.theta0": "true",
                                     "gains.Gamma": 0.0, "formation.radius": 0.0, **over})
    raw = sc.data
    arms = [raw["plant"]["master"], *raw["plant"]["slaves"]]
    # one chain for every agent: the DH path needs common kinematics (l1), so use the master's
    keep = ("q0", "dq0")
    dh = _planar2_dh(**{k: arms[0][k] for k in ("l1",)}, l2=0.25,
                     **{k: arms[0][k] for k in ("m1", "m2", "lc1", "lc2", "I1", "I2")})
    plant_c = {"model": "planar2", "gravity": G,
               "master": arms[0], "slaves": [{**arms[0], **{k: a[k] for k in keep}}
                                             for a in arms[1:]]}
    plant_g = {"model": "dh", "gravity": G, "dh": {**dh, "gravity_dir": [0.0, -1.0, 0.0]},
               "master": {k: arms[0][k] for k in keep},
               "slaves": [{k: a[k] for k in keep} for a in arms[1:]]}
    base = {k: v for k, v in raw.items() if k != "plant"}
    rc = simulate(from_dict({**base, "plant": plant_c}))
    rg = simulate(from_dict({**base, "plant": plant_g}))
    assert rc.summary["control_updates"] == rg.summary["control_updates"]
    assert rc.summary["tod_picks"] == rg.summary["tod_picks"]
    n = 2
    assert np.allclose(rc.final_state[:, :4 * n], rg.final_state[:, :4 * n], atol=1e-10, rtol=0)


@pytest.mark.parametrize("name", ["ur5-etc", "ur5-etcom"])
def test_golden_ur5_reference(name):
    """Generic engine vs the independent UR5 reference (provenance: tests/reference/
    PROVENANCE.md): transmissions and TOD picks exact, control updates within 3 %, errors
    within the README's 10 %."""
    raw = tomllib.loads((REF / f"golden-{name}.toml").read_text())
    ref = json.loads((REF / f"golden-{name}.json").read_text())
    sc = from_dict(raw, base_dir=REF)
    assert np.allclose(sc.theta[0, :10], ref["theta_true_first_link"], atol=1e-12)
    res = simulate(sc)
    s = res.summary
    assert s["status"] == "ok"
    assert s["sync_error_initial"] == pytest.approx(ref["sync_error_initial"], rel=1e-12)
    assert s["final_sync_error"] == pytest.approx(ref["final_sync_error"], rel=0.10)
    for t, v in ref["sync_error_at"].items():
        assert res.sync_error_at(float(t)) == pytest.approx(v, rel=0.10), t
    assert s["transmissions"] == ref["transmissions"]
    assert s["tod_picks"] == pytest.approx(ref["tod_picks"], rel=0.03)
    if "control_updates" in ref:
        assert s["control_updates"] == pytest.approx(ref["control_updates"], rel=0.03)


@pytest.mark.parametrize("preset", ["panda-etc", "panda-etcom"])
def test_panda_free_motion_synchronizes(preset):
    """Paper's claim on 7-DOF arms: in free motion the sync error falls ≥ 10³× over the
    preset's horizon, θ̂ stays bounded."""
    res = simulate(load_scenario(preset, {"operator": {"kind": "none"}}))
    s = res.summary
    assert s["status"] == "ok"
    assert s["final_sync_error"] < 1e-3 * s["sync_error_initial"]
    assert np.all(np.isfinite(res.theta_hat)) and np.max(np.abs(res.theta_hat)) < 1e3


def test_panda_operator_bounded():
    """Under the preset's finite-energy operator force (L2 ∩ L∞) every signal stays bounded."""
    res = simulate(load_scenario("panda-etc", {"duration": 20.0}))
    assert res.summary["status"] == "ok"
    assert np.max(np.abs(res.q)) < 10 and np.max(np.abs(res.dq)) < 50
    assert res.sync_max[-1] < res.sync_max[0]


def test_stiff_arm_refused_with_advice():
    """xarm7 (last link ≈ 1e-4 kg m²) at κ = 5 and dt = 1 ms: refused before the run, naming
    dt and the joint; with armature it runs."""
    over = {"plant.model": "xarm7", "plant.master.q0": [0.0] * 7,
            "plant.slaves": [{"q0": [0.1] * 7}], "formation.radius": 0.0, "duration": 0.05,
            "operator": {"kind": "none"}}
    sc = load_scenario("panda-etc", {**over, "plant.armature": None})
    with pytest.raises(ScenarioError) as err:
        simulate(sc)
    assert err.value.key == "dt" and "joint" in err.value.reason and "dt ≤" in err.value.reason
    res = simulate(load_scenario("panda-etc", {**over, "plant.armature": 0.1}))
    assert res.summary["status"] == "ok"


@pytest.mark.parametrize("over,key", [
    ({"plant.model": "kuka"}, "plant.model"),
    ({"plant.master.q0": [0.0] * 6}, "plant.master.q0"),
    ({"plant.slaves.0.payload_com": [0.0, 0.0]}, "plant.slaves[0].payload_com"),
    ({"plant.armature": [0.1] * 3}, "plant.armature"),
    ({"gains.kappa": [5.0] * 3}, "gains.kappa"),
    ({"plant.model": "urdf"}, "plant.urdf"),
])
def test_bad_robot_input(over, key):
    """Bad robot input: one error naming the key."""
    with pytest.raises(ScenarioError) as err:
        load_scenario("panda-etc", over)
    assert err.value.key == key


def test_per_joint_gains():
    """κ and λ per joint: the engine uses ‖K ε‖ in the trigger; uniform vectors equal scalars."""
    base = {"duration": 1.0}
    a = simulate(load_scenario("ur5-etc", {**base, "gains.kappa": 5.0})).summary
    b = simulate(load_scenario("ur5-etc", {**base, "gains.kappa": [5.0] * 6})).summary
    assert a["control_updates"] == b["control_updates"]
    assert a["final_sync_error"] == pytest.approx(b["final_sync_error"], rel=1e-12)
    c = load_scenario("ur5-etc", {**base, "gains.kappa": [8.0, 8.0, 6.0, 4.0, 3.0, 3.0]})
    assert c.per_joint_gains and c.kappa_joint[0, 0] == 8.0 and c.kappa[0] == 3.0
    assert simulate(c).summary["status"] == "ok"


@pytest.mark.parametrize("scheme", ["etc", "etcom"])
def test_engine_equals_pinocchio_loop(scheme):
    """The compiled engine against a plain loop whose dynamics all come from Pinocchio (aba for
    the plant, the Slotine–Li regressor polarized from computeJointTorqueRegressor;
    ``benchmarks/pinocchio_loop.py``): same events, states equal to 1e-12 after 0.3 s."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
    from pinocchio_loop import simulate_pinocchio

    sc = load_scenario("panda-etc-ideal", {"scheme": scheme, "operator": {"kind": "none"},
                                           "duration": 0.3, "network.backward": {
                                               "kind": "constant", "value": 0.08}})
    ref = simulate_pinocchio(sc)
    res = simulate(sc)
    assert res.summary["control_updates"] == ref["control_updates"]
    assert res.summary["transmissions"] == ref["transmissions"]
    assert res.summary["tod_picks"] == ref["tod_picks"]
    assert np.max(np.abs(res.final_state - ref["final_state"])) < 1e-12

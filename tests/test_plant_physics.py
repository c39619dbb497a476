"""The plant's unmodelled physics (``smms.plants.physics``): effort limits, friction, joint
stops, limit books, the sensor model, and the step-size check that knows friction.

Cross-checks: the two engines (planar2's closed-form lanes and the robot-generic chain engine
on the same arm written as a DH table) implement friction and saturation separately and must
agree (the same loop the ideal-plant test ``test_chain.test_planar2_closed_loop_through_
generic_engine`` compares); MuJoCo's own joint damping against the smms plant's viscous
friction is in ``tests/test_mujoco_plant.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from smms.scenario import ScenarioError, apply_overrides, from_dict, load_scenario, parse_override
from smms.simulate import simulate

G = 9.81
SHORT = {"duration": 0.3, "operator": {"kind": "none"}}


def _planar2_pair(extra: dict, scheme: str = "etc"):
    """paper-etc (θ̂ = θ, Γ = 0) on the closed-form engine and as a DH chain, both with the
    ``[plant]`` keys ``extra``."""
    from test_chain import _planar2_dh

    sc = load_scenario("paper-etc", {"duration": 1.0, "gains.theta0": "true", "scheme": scheme,
                                     "gains.Gamma": 0.0, "formation.radius": 0.0})
    raw = sc.data
    arms = [raw["plant"]["master"], *raw["plant"]["slaves"]]
    keep = ("q0", "dq0")
    dh = _planar2_dh(l1=arms[0]["l1"], l2=0.25,
                     **{k: arms[0][k] for k in ("m1", "m2", "lc1", "lc2", "I1", "I2")})
    plant_c = {"model": "planar2", "gravity": G, "master": arms[0],
               "slaves": [{**arms[0], **{k: a[k] for k in keep}} for a in arms[1:]], **extra}
    plant_g = {"model": "dh", "gravity": G, "dh": {**dh, "gravity_dir": [0.0, -1.0, 0.0]},
               "master": {k: arms[0][k] for k in keep},
               "slaves": [{k: a[k] for k in keep} for a in arms[1:]], **extra}
    base = {k: v for k, v in raw.items() if k != "plant"}
    return simulate(from_dict({**base, "plant": plant_c})), \
        simulate(from_dict({**base, "plant": plant_g}))


@pytest.mark.parametrize("extra,scheme", [
    ({"friction": {"viscous": [0.3, 0.1], "coulomb": 0.2, "smoothing": 0.05}}, "etc"),
    # saturation: periodic updates, since under etc a saturated loop flips events on rounding
    # differences (1e-15 at t = 0.1 s grew to 3e-10 at 0.2 s and an event apart by 0.3 s)
    ({"effort_limit": [2.0, 0.5]}, "periodic"),
])
def test_friction_and_saturation_agree_across_engines(extra, scheme):
    """Friction and per-joint saturation, implemented once per engine, give the same closed
    loop (events exactly, states to 1e-9) — and change it (they are not ignored)."""
    rc, rg = _planar2_pair(extra, scheme)
    assert rc.summary["control_updates"] == rg.summary["control_updates"]
    assert np.allclose(rc.final_state[:, :8], rg.final_state[:, :8], atol=1e-9, rtol=0)
    ideal, _ = _planar2_pair({}, scheme)
    assert np.max(np.abs(ideal.final_state[:, :8] - rc.final_state[:, :8])) > 1e-6
    if "effort_limit" in extra:
        assert np.all(np.abs(rg.tau[:, :, 1]) <= 0.5 + 1e-15)
        assert np.all(np.abs(rc.tau[:, :, 1]) <= 0.5 + 1e-15)
        assert np.max(np.abs(rg.tau_cmd[:, :, 1])) > 0.5  # the controller asked for more
        sat = rg.summary["plant"]["limits"]
        assert any("saturated" in j for a in sat.values() for j in a.values())


def test_off_is_bit_identical():
    """Zero friction tables and an effort limit that never binds leave the run bit-identical."""
    base = load_scenario("ur5-etc", SHORT)
    ref = simulate(base)
    for over in ({"plant.friction": {"viscous": 0.0, "coulomb": 0.0}},
                 {"plant.effort_limit": 1e9}, {"plant.sensor": {"noise": 0.0}}):
        res = simulate(load_scenario("ur5-etc", {**SHORT, **over}))
        assert np.array_equal(res.final_state, ref.final_state), over
        assert res.summary["control_updates"] == ref.summary["control_updates"]


def test_effort_limit_urdf_and_per_arm_friction():
    """effort_limit = "urdf" reads the Panda's <limit effort> (87 N m joints 1–4, 12 N m
    joints 5–7); a [[plant.slaves]] table overrides the plant's friction for that arm only."""
    sc = load_scenario("panda-etc", {"duration": 0.01, "plant.effort_limit": "urdf",
                                     "plant.friction": {"coulomb": 0.1},
                                     "plant.slaves.1.friction": {"viscous": [0.5] * 7}})
    from smms.sim.build import build_chain_state

    pl = build_chain_state(sc).agp.plant
    np.testing.assert_array_equal(pl.effort[0], [87.0] * 4 + [12.0] * 3)
    assert np.all(pl.fric[:, :, 1] == 0.1)
    assert np.all(pl.fric[2, :, 0] == 0.5) and np.all(pl.fric[[0, 1, 3], :, 0] == 0.0)
    assert pl.friction == 1


def test_inline_table_override():
    """--set 'plant.friction={coulomb = 0.1}' is an inline TOML table."""
    key, value = parse_override("plant.friction={coulomb = 0.1, smoothing = 0.02}")
    assert key == "plant.friction" and value == {"coulomb": 0.1, "smoothing": 0.02}
    raw = apply_overrides({"plant": {}}, [f"{key}={{coulomb = 0.1, smoothing = 0.02}}"])
    assert raw["plant"]["friction"] == {"coulomb": 0.1, "smoothing": 0.02}


@pytest.mark.parametrize("over,key", [
    ({"plant.master.q0": [3.5, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8]}, "plant.master.q0[0]"),
    ({"plant.friction": {"coulomb": -1.0}}, "plant.friction.coulomb"),
    ({"plant.friction": {"smoothing": 0.0}}, "plant.friction.smoothing"),
    ({"plant.friction": {"stiction": 1.0}}, "plant.friction.stiction"),
    ({"plant.sensor": {"counts_per_rev": 1.5}}, "plant.sensor.counts_per_rev"),
    ({"plant.effort_limit": [1.0] * 3}, "plant.effort_limit"),
    ({"plant.slaves.0.effort_limit": "lots"}, "plant.slaves[0].effort_limit"),
    ({"plant.joint_stops": "yes"}, "plant.joint_stops"),
])
def test_bad_physics_input(over, key):
    with pytest.raises(ScenarioError) as err:
        load_scenario("panda-etc", over)
    assert err.value.key == key


def test_q0_outside_limits_names_the_joint():
    with pytest.raises(ScenarioError, match=r"outside joint 'panda_joint4'") as err:
        load_scenario("panda-etc", {"plant.slaves.1.q0": [0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0]})
    assert err.value.key == "plant.slaves[1].q0[3]"


def test_planar2_refusals():
    for over, key in (({"plant.sensor": {"noise": 1e-3}}, "plant.sensor"),
                      ({"plant.effort_limit": "urdf"}, "plant.effort_limit"),
                      ({"plant.joint_stops": True}, "plant.joint_stops")):
        with pytest.raises(ScenarioError) as err:
            load_scenario("paper-etc", over)
        assert err.value.key == key


def test_limit_books_and_joint_stops(tmp_path):
    """The operator pushes the UR5 master's first joint through an upper limit of 0.55 rad
    (the URDF's is 2π): the summary counts the steps beyond it with the first time after the
    push starts; with stiff joint stops the arm stays within 0.01 rad of the limit."""
    import re

    from smms.robots.library import data_path

    text = open(data_path("ur5")).read()
    text, count = re.subn(r'lower="-6.28318530718" upper="6.28318530718"',
                          'lower="-1.0" upper="0.55"', text, count=1)
    assert count == 1
    path = tmp_path / "ur5_narrow.urdf"
    path.write_text(text)
    over = {"duration": 1.0, "plant.model": "urdf", "plant.urdf": str(path),
            "operator": {"kind": "pulse", "amplitude": [20.0, 0, 0, 0, 0, 0], "t_on": 0.1,
                         "width": 0.5}}
    free = simulate(load_scenario("ur5-etc", over))
    books = free.summary["plant"]["limits"]
    entry = books["m"]["shoulder_pan_joint"]["position"]
    assert entry["steps"] > 10 and 0.1 < entry["first"] < 0.6
    assert np.max(free.q[:, 0, 0]) > 0.6
    stops = {"stiffness": 1e4, "damping": 50.0}
    stopped = simulate(load_scenario("ur5-etc", {**over, "plant.joint_stops": stops}))
    assert stopped.summary["status"] == "ok"
    assert np.max(stopped.q[:, :, 0]) < 0.56


def test_sensor_quantizes_and_is_reproducible():
    """The controller reads an encoder's q: quantized to 2π/n_c and noisy, the same for the
    same seed, different for another; the plant's own state is not quantized."""
    from smms.sim.build import build_chain_state
    from smms.simulate import run_state

    counts = 2**12
    over = {**SHORT, "plant.sensor": {"counts_per_rev": counts}}
    sc = load_scenario("ur5-etc", over)
    st = build_chain_state(sc)
    run_state(st, sc.n_steps)
    qm = st.agp.plant.qm
    quantum = 2 * math.pi / counts
    assert np.allclose(qm / quantum, np.round(qm / quantum), atol=1e-9, rtol=0)
    q = st.ags.S[:, :sc.n]
    assert not np.allclose(q / quantum, np.round(q / quantum), atol=1e-6, rtol=0)
    assert np.max(np.abs(qm - q)) <= 0.5 * quantum + 1e-12
    noisy = {**SHORT, "plant.sensor": {"noise": 1e-4, "seed": 3}}
    a = simulate(load_scenario("ur5-etc", noisy))
    b = simulate(load_scenario("ur5-etc", noisy))
    c = simulate(load_scenario("ur5-etc", {**SHORT, "plant.sensor": {"noise": 1e-4,
                                                                      "seed": 4}}))
    ideal = simulate(load_scenario("ur5-etc", SHORT))
    assert np.array_equal(a.final_state, b.final_state)
    assert not np.array_equal(a.final_state, c.final_state)
    assert a.summary["control_updates"] != ideal.summary["control_updates"]


def test_noise_is_standard_normal():
    """The counter-based normal numbers have mean 0 and variance 1 (10⁵ draws, 5 σ bounds)."""
    from smms.plants.physics import gauss

    x = np.array([gauss(7, s, 1, 2) for s in range(100_000)])
    assert abs(x.mean()) < 5 / math.sqrt(x.size)
    assert abs(x.var() - 1.0) < 5 * math.sqrt(2 / x.size)


def test_step_size_check_knows_friction():
    """A Coulomb term smoothed over 1e-4 rad/s on the Panda's light last joint (slope
    c/s = 1000) is refused at dt = 1 ms, naming the smoothing that works; with it, it runs."""
    over = {"duration": 0.05, "operator": {"kind": "none"},
            "plant.friction": {"coulomb": 0.1, "smoothing": 1e-4}}
    with pytest.raises(ScenarioError, match=r"friction on joint \d.*smoothing ≥ ([0-9.e-]+)") \
            as err:
        simulate(load_scenario("panda-etc", over))
    assert err.value.key == "dt"
    import re

    s_ok = float(re.search(r"smoothing ≥ ([0-9.e+-]+)", err.value.reason).group(1))
    res = simulate(load_scenario("panda-etc", {**over, "plant.friction": {
        "coulomb": 0.1, "smoothing": 1.2 * s_ok}}))
    assert res.summary["status"] == "ok"

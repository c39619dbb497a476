"""The paper's claims, checked on the shipped presets.

References
----------
Theorem 1 (1)-(3) and Theorem 2 (1)-(3): free motion synchronizes, all signals stay bounded
with L2 ∩ L∞ forces, Zeno behaviour is excluded; and the point of Algorithms 1-2: fewer
controller updates / transmissions than periodic operation.
"""

from __future__ import annotations

import numpy as np
import pytest

from smms.scenario import load_scenario
from smms.simulate import simulate


@pytest.fixture(scope="module")
def runs():
    return {name: simulate(load_scenario(name))
            for name in ("paper-etc", "paper-etcom", "paper-periodic")}


@pytest.mark.parametrize("name", ["paper-etc", "paper-etcom"])
def test_free_motion_synchronizes_1000x(runs, name):
    """Theorems 1(1)/2(1): q_m − (q_si − γ_i) → 0 in free motion: ≥ 1000× over the run."""
    s = runs[name].summary
    assert s["status"] == "ok"
    assert s["sync_error_initial"] / s["final_sync_error"] >= 1000.0
    # the observers track their robots too: e_z = q_z − x_z → 0
    r = runs[name]
    e = np.linalg.norm(r.q[-1] - r.x[-1], axis=1)
    assert np.all(e < 1e-3 * np.linalg.norm(r.q[0] - r.q[0, :1], axis=1).max())


def test_etc_updates_controllers_far_less_than_periodic(runs):
    """Algorithm 1's point: controller updates on far fewer steps than periodic (every step)."""
    etc = runs["paper-etc"].summary["control_updates"]
    per = runs["paper-periodic"].summary["control_updates"]
    assert all(e < 0.5 * p for e, p in zip(etc, per, strict=True))
    assert runs["paper-etc"].summary["final_sync_error"] == pytest.approx(
        runs["paper-periodic"].summary["final_sync_error"], rel=0.5)


def test_etcom_transmits_far_less_than_periodic(runs):
    """Algorithm 2's point: the master's event-triggered channel sends far fewer packets."""
    etcom = runs["paper-etcom"].summary["transmissions"]
    per = runs["paper-periodic"].summary["transmissions"]
    assert etcom["forward"] < 0.2 * per["forward"]
    assert etcom["backward"] <= per["backward"]


@pytest.mark.parametrize("name", ["paper-etc", "paper-etcom"])
def test_inter_event_times_reported_and_positive(runs, name):
    """Theorem 1(3)/2(3): no Zeno behaviour — every reported inter-event time is > 0."""
    s = runs[name].summary
    mins = s["min_inter_event"]
    for v in mins["control"] + [mins["forward"], mins["backward"]]:
        assert v is not None and v > 0
    for d in s["inter_event"]["control"]:
        assert d["mean"] >= d["min"] > 0


@pytest.mark.parametrize("scheme", ["etc", "etcom"])
def test_bounded_signals_with_finite_energy_operator_force(scheme):
    """Theorems 1(2)/2(2): with f_m ∈ L2 ∩ L∞ all signals stay bounded and sync resumes."""
    sc = load_scenario("paper-etc", {
        "scheme": scheme, "duration": 30.0,
        "operator": {"kind": "spring", "stiffness": 15.0, "damping": 1.5, "amplitude": 0.4,
                     "frequency": 0.25, "t_on": 0.0, "t_off": 8.0},
        "disturbance": {"amplitude": 0.5, "frequency": 2.0, "decay": 0.5}})
    res = simulate(sc)
    s = res.summary
    assert s["status"] == "ok"
    for arr in (res.q, res.dq, res.x, res.dx, res.theta_hat, res.tau):
        assert np.all(np.isfinite(arr))
    assert np.nanmax(np.abs(res.dq)) < 20.0
    assert np.nanmax(np.abs(res.tau)) < 200.0
    # once the operator lets go, the error decays again
    assert s["final_sync_error"] < 0.01 * res.sync_error_at(8.0)


def test_model_hold_quiet_at_rest(runs):
    """Issue 20's done-criterion: ``trigger.hold = "model"`` (only Y θ̂(t_k) held, −κ r every
    step) gives ≥ 10× fewer controller updates at rest than the paper's held torque, at the
    same final error (docs/semantics.md measured 310.1 vs 7.15 per second and agent, 4.39e-5
    vs 4.41e-5 rad). At rest = after the run's settling time (2 % of the initial error) plus
    5 s, to the end of the 30 s run; the run is certified by Theorem 1 with a note."""
    from smms.analysis.metrics import window_rate
    from smms.result import settling_time

    paper = runs["paper-etc"]
    model = simulate(load_scenario("paper-etc", {"trigger.hold": "model"}))
    out = {}
    for name, r in (("torque", paper), ("model", model)):
        s = r.summary
        assert s["status"] == "ok"
        ts = settling_time(r.t, r.sync_max)
        assert ts is not None and ts < 20.0
        out[name] = (window_rate(r, "control", ts + 5.0, s["t_end"]), s["final_sync_error"])
    assert out["model"][0] > 0.0  # the trigger still fires (ι_z's ε e^{−νt} term decays)
    assert out["torque"][0] >= 10.0 * out["model"][0]
    assert out["model"][1] == pytest.approx(out["torque"][1], rel=0.05)
    from smms.certify.certificates import certified_status

    cert = certified_status(load_scenario("paper-etc", {"trigger.hold": "model"}))
    assert cert["certified"] and "ε_z ≡ 0" in cert["note"]

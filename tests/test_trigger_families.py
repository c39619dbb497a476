"""Trigger families (``trigger.kind``, ``trigger.comm_kind``; smms.laws.triggers.family_event).

The engine's event decisions are checked from the logged signals: the control trigger's ι is
recomputed in NumPy from the logged states (planar2's explicit regressor, not the engine's
fused kernel) and every step is classified as event / no event by the family's inequality.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from smms.laws.triggers import (
    TK_DYNAMIC,
    TK_MIXED,
    TK_PAPER,
    TK_REGULARIZED,
    TRIGGER_KINDS,
    family_event,
)
from smms.robots.planar2 import Planar2
from smms.scenario import ScenarioError, load_scenario
from smms.simulate import simulate

PAR = np.array([0.3, 0.004, 2.0, 0.5])  # floor, τ_min, λ_η, θ_η
finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(iota=finite, t=st.floats(0, 10), dt_last=st.floats(0, 1), eta=st.floats(0, 10))
def test_family_event_definitions(iota, t, dt_last, eta):
    """Each family's event condition as documented; η stays ≥ 0."""
    t_last = t - dt_last
    assert family_event(TK_PAPER, iota, t, t_last, eta, PAR, 1e-3) == (iota >= 0.0, eta)
    assert family_event(TK_MIXED, iota, t, t_last, eta, PAR, 1e-3)[0] == (iota >= PAR[0])
    ev, _ = family_event(TK_REGULARIZED, iota, t, t_last, eta, PAR, 1e-3)
    assert ev == (iota >= 0.0 and dt_last >= PAR[1] - 1e-12)
    ev, nxt = family_event(TK_DYNAMIC, iota, t, t_last, eta, PAR, 1e-3)
    assert ev == (eta - PAR[3] * iota <= 0.0)
    assert nxt >= 0.0
    assert nxt == pytest.approx(max(eta + 1e-3 * (-PAR[2] * eta - iota), 0.0))


def _iota_from_log(res):
    """ι_z = |ρ| + κ|ε| − (σ/2)|r| − ε e^{−νt} per log row and agent, from the logged states
    and the logged control events (t_k), with planar2's explicit regressor."""
    sc = res.scenario
    model = Planar2()
    lam, kappa = sc.lam, sc.kappa
    q, dq, x, dx, th = res.q, res.dq, res.x, res.dx, res.theta_hat
    L, A, _ = q.shape
    iota = np.zeros((L, A))
    events = np.zeros((L, A), dtype=bool)
    ev = res.events
    step = np.rint(res.t / sc.dt).astype(int)
    for k in range(A):
        tk = np.rint(ev["t"][(ev["kind"] == 0) & (ev["agent"] == k)] / sc.dt).astype(int)
        events[np.isin(step, tk), k] = True
        b = lam[k] * (q[:, k] - x[:, k])
        a = lam[k] * (dq[:, k] - dx[:, k])
        r = dq[:, k] + b
        Y = model.regressor(q[:, k], dq[:, k], a, b, sc.gravity)
        y = np.einsum("lij,lj->li", Y, th[:, k])
        last = 0
        for row in range(L):
            if row > 0:
                rho = np.linalg.norm(y[row] - y[last])
                eps = np.linalg.norm(r[row] - r[last])
                iota[row, k] = (rho + kappa[k] * eps - 0.5 * sc.sigma[k] * np.linalg.norm(r[row])
                                - sc.epsilon[k] * math.exp(-sc.nu[k] * res.t[row]))
            if events[row, k]:
                last = row
    return iota, events, step


@pytest.mark.parametrize("kind", TRIGGER_KINDS)
def test_control_families_decide_by_their_inequality(kind):
    """At every step (logged every dt), an event happened exactly when the family's condition
    held, recomputed from the logged signals (tolerance 1e-9 at the threshold)."""
    sc = load_scenario("paper-etc", {"duration": 0.6, "log_dt": 0.001, "trigger.kind": kind,
                                     "trigger.floor": 0.05, "trigger.tau_min": 0.002,
                                     "trigger.lambda_eta": 5.0, "trigger.theta_eta": 0.2})
    res = simulate(sc)
    iota, events, step = _iota_from_log(res)
    tr = sc.data["trigger"]
    tol = 1e-9
    for k in range(sc.N + 1):
        last_t, eta = 0.0, 0.0
        for row in range(1, len(step)):
            t = res.t[row]
            i = iota[row, k]
            if kind == "paper":
                margin = i
            elif kind == "mixed":
                margin = i - tr["floor"]
            elif kind == "regularized":
                margin = i if t - last_t >= tr["tau_min"] - 1e-12 else -np.inf
            else:
                margin = -(eta - tr["theta_eta"] * i)
                eta = max(eta + sc.dt * (-tr["lambda_eta"] * eta - i), 0.0)
            if events[row, k]:
                assert margin >= -tol, (kind, k, t, margin)
                last_t = t
            else:
                assert margin < tol, (kind, k, t, margin)


def test_regularized_minimum_inter_event_time():
    """The guaranteed lower bound: every inter-event time ≥ τ_min (control, etc) and every
    master transmission interval ≥ τ_min_c (etcom; the slave side keeps its heartbeat)."""
    s = simulate(load_scenario("paper-etc", {"duration": 3.0, "trigger.kind": "regularized",
                                             "trigger.tau_min": 0.002})).summary
    assert min(s["min_inter_event"]["control"]) >= 0.002 - 1e-12
    s = simulate(load_scenario("paper-etcom", {
        "duration": 3.0, "trigger.comm_kind": "regularized", "trigger.tau_min_c": 0.1,
        "trigger.epsilon_c": 0.0})).summary
    assert s["min_inter_event"]["forward"] is None or s["min_inter_event"]["forward"] >= 0.1


@pytest.mark.parametrize("preset,key", [("paper-etc", "trigger.kind"),
                                        ("paper-etcom", "trigger.comm_kind")])
@pytest.mark.parametrize("kind", ["dynamic", "mixed"])
def test_families_synchronize(preset, key, kind):
    """dynamic and mixed synchronize on the presets (error falls ≥ 100× in 20 s)."""
    s = simulate(load_scenario(preset, {key: kind, "duration": 20.0})).summary
    assert s["status"] == "ok"
    assert s["final_sync_error"] < 1e-2 * s["sync_error_initial"]


def test_paper_kind_is_the_default():
    a = simulate(load_scenario("paper-etc", {"duration": 1.0})).summary
    b = simulate(load_scenario("paper-etc", {"duration": 1.0, "trigger.kind": "paper"})).summary
    assert a["control_updates"] == b["control_updates"]
    assert a["final_sync_error"] == b["final_sync_error"]


@pytest.mark.parametrize("over,key", [({"trigger.kind": "quiet"}, "trigger.kind"),
                                      ({"trigger.comm_kind": "mixed"}, "trigger.comm_kind"),
                                      ({"trigger.tau_min": -1.0}, "trigger.tau_min"),
                                      ({"trigger.theta_eta": 0.0}, "trigger.theta_eta")])
def test_bad_family_input(over, key):
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper-etc", over)
    assert err.value.key == key

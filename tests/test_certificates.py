"""Scenario ↔ certificate integration: `smms certify`, `certified` in runs, Q = "certificate".

Reference values: ``tests/reference/certify-golden.json`` (an independent full-matrix
implementation, see PROVENANCE.md) — its first case re-expressed as a scenario.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smms.certify.certificates import certified_status, certify_scenario, design_from_scenario
from smms.scenario import ScenarioError, load_scenario
from smms.simulate import simulate

REF = Path(__file__).parent / "reference"


def _golden_case_as_scenario():
    """certify-golden.json case 1 (Theorem 1, N = 2) as overrides of the default preset."""
    case = json.loads((REF / "certify-golden.json").read_text())["cases"][0]
    raw = load_scenario("paper-etc").data
    raw["plant"]["slaves"] = raw["plant"]["slaves"][:2]
    over = {"plant": raw["plant"], "formation": {"radius": 0.2},
            "gains.alpha_m": case["alpha_m"], "gains.alpha_s": case["alpha_s"],
            "gains.beta_m": case["beta_m"], "gains.beta_s": case["beta_s"],
            "network.forward": {"kind": "constant", "value": case["d_m"]},
            "network.backward": {"kind": "random", "bound": case["d_s"], "rate": case["p_s"]}}
    return load_scenario("paper-etc", over), case


def test_design_from_scenario_reads_bounds_and_rates():
    sc = load_scenario("paper-etc")
    d = design_from_scenario(sc)
    assert d.N == 3 and d.h == sc.h
    assert d.d_m == pytest.approx(0.05) and d.d_s == pytest.approx(0.08)
    assert d.p_m == pytest.approx(np.pi * 0.05 / 2.0) and d.p_s == pytest.approx(np.pi * 0.08 / 3)
    np.testing.assert_allclose(d.kappa, sc.kappa)


def test_cli_certify_reproduces_golden_max_h(tmp_path):
    """`smms certify FILE --max h --json` on certify-golden.json case 1 (Theorem 1, N = 2)."""
    sc, case = _golden_case_as_scenario()
    path = sc.save(tmp_path / "golden-case-1.toml")
    cp = subprocess.run([sys.executable, "-m", "smms.cli", "certify", str(path), "--max", "h",
                         "--json"], capture_output=True, text=True, timeout=120)
    assert cp.returncode == 0, cp.stderr
    d = json.loads(cp.stdout)
    for key in ("lemma1", "theorem", "feasible", "status", "margin", "method", "solve_time_s",
                "max_h"):
        assert key in d
    assert d["theorem"] == 1 and d["feasible"] and d["margin"] < 0
    assert d["max_h"]["value"] == pytest.approx(case["max_h"], rel=1e-5)
    human = subprocess.run([sys.executable, "-m", "smms.cli", "certify", str(path), "--set",
                            "network.h=1.0"], capture_output=True, text=True, timeout=120)
    assert "INFEASIBLE" in human.stdout and "why:" in human.stdout


def test_run_marks_certified_false_with_reason_when_h_too_large():
    sc = load_scenario("paper-etc", {"network.h": 0.6, "duration": 0.5})
    st = certified_status(sc)
    assert st["certified"] is False and st["theorem"] == 1 and st["reason"]
    ok = certified_status(load_scenario("paper-etc", {"duration": 0.5}))
    assert ok["certified"] is True and ok["margin"] < 0


def test_kappa_not_above_sigma_is_named():
    sc = load_scenario("paper-etc", {"trigger.sigma": 6.0, "duration": 0.5})
    st = certified_status(sc)
    assert st["certified"] is False and "kappa" in st["reason"]


def test_etcom_without_heartbeat_is_not_certified():
    st = certified_status(load_scenario("paper-etcom", {"network.heartbeat": False}))
    assert st["certified"] is False and "Assumption 2" in st["reason"]


def test_certificate_is_cached_per_design():
    sc = load_scenario("paper-etc", {"duration": 0.5})
    a = certify_scenario(sc)
    b = certify_scenario(sc.with_overrides({"seed": 7, "duration": 1.0}))  # same design
    assert a is b
    c = certify_scenario(sc.with_overrides({"network.h": 0.04}))
    assert c is not a


def test_q_certificate_runs_tod_with_certificate_weights():
    base = load_scenario("paper-etc", {"duration": 2.0, "gains.alpha_s": [8.0, 10.0, 12.0],
                                       "gains.beta_s": [4.0, 3.0, 5.0]})
    sc = base.with_overrides({"network.Q": "certificate"})
    cert = certify_scenario(sc)
    assert cert.feasible and cert.Q is not None
    res = simulate(sc)
    np.testing.assert_allclose(res.summary["Q"], cert.Q)
    assert res.summary["certificate"]["status"] == "feasible"
    # same as passing the weights explicitly
    explicit = simulate(base.with_overrides({"network.Q": list(map(float, cert.Q))}))
    assert explicit.summary["tod_picks"] == res.summary["tod_picks"]


def test_q_certificate_on_uncertified_design_is_an_error():
    sc = load_scenario("paper-etc", {"network.h": 0.6, "network.Q": "certificate"})
    with pytest.raises(ScenarioError, match="network.Q"):
        simulate(sc)


def test_presets_certify_fast():
    import time

    for name in ("paper-etc", "paper-etcom", "paper-etc-rr", "paper-periodic"):
        sc = load_scenario(name)
        t0 = time.perf_counter()
        cert = certify_scenario(sc.with_overrides({"seed": 123}))
        assert cert.status == "feasible", (name, cert.reason)
        assert time.perf_counter() - t0 < 5.0  # generous: cvxpy import on first use


def test_periodic_scheme_is_not_held_to_kappa_above_sigma():
    """σ belongs to Algorithm 1's trigger; the periodic baseline has none."""
    st = certified_status(load_scenario("paper-periodic", {"trigger.sigma": 6.0}))
    assert st["certified"] is True


# ---------------------------------------------------------------- per-joint gains


class _NoJointGains:
    """A scenario as it was before per-joint gains: no ``kappa_joint`` attribute."""

    def __init__(self, sc):
        self._sc = sc

    def __getattr__(self, name):
        if name in ("kappa_joint", "lam_joint"):
            raise AttributeError(name)
        return getattr(self._sc, name)


class _JointGains:
    """A scenario with per-joint controller gains ``kappa_joint`` (A, n) (``kappa``: the min
    over joints, as Scenario defines it), independent of which models the validator allows."""

    def __init__(self, sc, per_joint):
        self._sc = sc
        self.kappa_joint = np.tile(np.asarray(per_joint, dtype=float), (sc.N + 1, 1))
        self.kappa = self.kappa_joint.min(axis=1)

    def __getattr__(self, name):
        return getattr(self._sc, name)


def test_per_joint_gains_all_joints_certified(monkeypatch):
    """kappa differs across joints, all above sigma: certified, max h as with uniform gains
    (kappa enters only kappa > sigma, so the two joints share one search), every joint named."""
    from smms.certify import search
    from smms.certify.certificates import joint_designs, search_scenario

    calls = []
    real_max_h = search.max_h

    def counting(*a, **k):
        calls.append(a[0])
        return real_max_h(*a, **k)

    monkeypatch.setattr(search, "max_h", counting)

    sc = _JointGains(load_scenario("paper-etc", {"duration": 0.5}), [5.0, 3.0])
    groups = joint_designs(sc)
    assert [js for js, _ in groups] == [(0,), (1,)]
    assert all(d.n == 1 for _, d in groups)
    np.testing.assert_allclose(groups[1][1].kappa, 3.0)
    cert = certify_scenario(sc)
    assert cert.feasible and "joint 1: feasible; joint 2: feasible" in cert.notes[-1]
    uniform = load_scenario("paper-etc", {"duration": 0.5})
    a = search_scenario(sc, "h", rtol=1e-5)
    assert len(calls) == 1
    b = search_scenario(uniform, "h", rtol=1e-5)
    assert a.value == pytest.approx(b.value, rel=1e-12) and "binding: joints 1, 2" in a.notes[-1]


def test_per_joint_gains_failing_joint_binds():
    """Joint 2 has kappa <= sigma (0.5 < 0.8): not certified, and the reason names joint 2."""
    from smms.certify.certificates import search_scenario

    sc = _JointGains(load_scenario("paper-etc", {"duration": 0.5}), [5.0, 0.5])
    cert = certify_scenario(sc)
    assert cert.status == "infeasible" and cert.reason.startswith("joint 2: kappa <= sigma")
    r = search_scenario(sc, "h", rtol=1e-4)
    assert r.status == "certified nowhere" and np.isnan(r.value)
    assert "binding: joint 2" in r.notes[-1]
    # the one combined design (kappa = min over joints) gives the same verdict
    assert not certify_scenario(sc).feasible and design_from_scenario(sc).kappa.min() == 0.5


def test_scenarios_without_per_joint_field_still_certify():
    sc = load_scenario("paper-etc", {"duration": 0.5})
    old = _NoJointGains(sc)
    c = certify_scenario(old)
    assert c.feasible and c is certify_scenario(sc)


def test_cli_certify_max_h_at_N_1000():
    """`smms certify --max h` answers at N = 1000 (issue 12): below the old lower end 1e-4."""
    cp = subprocess.run([sys.executable, "-m", "smms.cli", "certify", "e7-many-slaves", "--max",
                         "h", "--set", "plant.slave.count=1000", "--json"],
                        capture_output=True, text=True, timeout=300)
    assert cp.returncode == 0, cp.stderr
    d = json.loads(cp.stdout)["max_h"]
    assert d["status"] == "found" and 1e-5 < d["value"] < 1e-4
    assert d["certificate"]["feasible"]

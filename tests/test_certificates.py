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

from smms.certificates import certified_status, certify_scenario, design_from_scenario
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

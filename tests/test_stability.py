"""Tests of the LMI certificates (Lemma 1, Theorems 1-2) in ``smms.certify.stability``.

Reference values: ``/work/shared/reference/certify-golden.json`` (independent full-matrix cvxpy
implementation, absolute margin 1e-6, bisection on [1e-4, 2]; our margin is relative, 1e-6,
which moves max h by ~1e-6 relative at these magnitudes) and closed forms derived by hand in
``docs/certificates.md`` (section "Hand-derived cases"), also at N = 1e3..1e5.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import brentq, minimize

from smms.certify import search
from smms.certify import stability as st
from smms.certify.search import max_c, max_delay, max_h
from smms.certify.stability import Design, certify, lemma1_theta, lmi_margin

GOLDEN = Path("/work/shared/reference/certify-golden.json")
CASE1 = dict(N=2, alpha_m=6.0, alpha_s=6.0, beta_m=3.0, beta_s=3.0, d_m=0.05, d_s=0.05,
             p_m=0.0, p_s=0.1, h=0.5)


def case1(**kw) -> Design:
    args = {**CASE1, **kw}
    return Design.identical(**args)


def hetero3(**kw) -> Design:
    base = dict(N=3, alpha_m=15.0, beta_m=2.0, alpha_s=[10.0, 12.0, 14.0], beta_s=[2.0, 3.0, 2.5],
                d_m=0.02, d_s=0.04, p_m=0.0, p_s=0.2, h=1.0)
    return Design(**{**base, **kw})


# ---------------------------------------------------------------- hand-derived references


@pytest.mark.parametrize("N", [2, 3, 7, 50])
def test_lemma1_theta_is_exact(N):
    """Omega_i < 0 for some q > 0 iff u < theta_N p (p = 1): check just inside and outside."""
    th = lemma1_theta(N)
    if N == 2:
        assert th == pytest.approx(3 - 2 * math.sqrt(2), rel=1e-14)
    a = 1.0 / (N - 1)
    qs = np.linspace(1e-9, 1.0, 200_001)

    def best(u):  # max over q of lambda_max(Omega), Omega = [[-a q + u, q], [q, -1 + q]]
        return float(st._eig2max(-a * qs + u, qs, -1 + qs).min())

    assert best(th * (1 - 1e-3)) < 0
    assert best(th * (1 + 1e-3)) > 0


def _hand_max_h(alpha_m, A_s, beta_m, d_m, d_s, p_s, N, theorem=1, c=0.0, lo=1e-6):
    """Margin-free max h for identical slaves (docs/certificates.md): the LMIs reduce to
    X(r) Y(r) > K h^2 with K = beta_m^2 (N-1) / (4 (1-p_s) theta_N)."""
    K = beta_m**2 * (N - 1) / (4 * (1 - p_s) * lemma1_theta(N))

    def g(h):
        tm, ts = (h + d_m, h + d_s) if theorem == 1 else (d_m, d_s)
        off = 0.0 if theorem == 1 else beta_m / 2 + c

        def negxy(lr):
            rm, rs = np.exp(lr)
            X = A_s - off - ts * rs - beta_m**2 * tm / (4 * rm)
            Y = alpha_m - off - tm * rm - beta_m**2 * ts / (4 * rs)
            return -min(X, 0) * 1e6 - X * Y if X > 0 and Y > 0 else 1e6 - min(X, Y)

        res = minimize(negxy, np.log([beta_m / 2, beta_m / 2]), method="Nelder-Mead",
                       options={"xatol": 1e-12, "fatol": 1e-14, "maxiter": 4000})
        return -res.fun - K * h * h

    return brentq(g, lo, 5.0, xtol=1e-14 * lo / 1e-6, rtol=1e-12)


def test_golden_case1_closed_form():
    """Golden case 1 by hand: h* = (alpha - 3 beta d/... ) -> 5.85 / (3 + sqrt(K))."""
    K = 9 / (4 * 0.9 * (3 - 2 * math.sqrt(2)))
    h_hand = 5.85 / (3 + math.sqrt(K))
    assert h_hand == pytest.approx(0.8581210330367088, rel=1e-5)
    assert _hand_max_h(6, 6, 3, 0.05, 0.05, 0.1, 2) == pytest.approx(h_hand, rel=1e-8)


@pytest.mark.parametrize("N,theorem", [(2, 1), (3, 1), (5, 2), (10, 1)])
def test_max_h_matches_hand_derivation(N, theorem):
    d = Design.identical(N, 8.0, 7.0, 2.5, 2.0, 0.03, 0.06, 0.0, 0.3, 0.1, c_m=0.4, c_s=0.4)
    A_s = 2.5 * 7.0 / 2.0
    ref = _hand_max_h(8.0, A_s, 2.5, 0.03, 0.06, 0.3, N, theorem, 0.4)
    res = max_h(d, theorem, rtol=1e-7)
    assert res.value == pytest.approx(ref, rel=2e-4)  # margin 1e-6 shifts the maximum slightly


def test_n1_no_tod():
    """N = 1: no TOD (eta terms and Lemma 1 vanish); conditions 6 - 3(h + d) > 0 by hand."""
    d = Design.identical(1, 6.0, 6.0, 3.0, 3.0, 0.05, 0.05, 0.0, 0.1, 1.0)
    c = certify(d)
    assert c.feasible and c.lemma1 == "not needed"
    assert np.array_equal(c.Q, [1.0]) and set(c.unknowns) == {"R_m", "R_s"}
    res = max_h(d)
    assert res.value == pytest.approx(1.95, rel=1e-5)
    for m in ("reduced", "scalar", "full"):
        assert certify(d.replace(h=1.949), method=m).feasible
        assert certify(d.replace(h=1.951), method=m).status == "infeasible"


def test_max_c_hand():
    """Theorem 2, golden case 1 gains, h = 0.5: c* = 4.35 - h sqrt(K) by hand."""
    K = 9 / (4 * 0.9 * (3 - 2 * math.sqrt(2)))
    res = max_c(case1(h=0.5))
    assert res.value == pytest.approx(4.35 - 0.5 * math.sqrt(K), rel=1e-5)
    assert res.certificate.feasible
    assert not certify(case1(h=0.5, c_m=res.bracket[1], c_s=res.bracket[1]), 2).feasible
    assert res.bracket[1] - res.bracket[0] == pytest.approx(res.tol)
    res_r = max_c(hetero3(h=0.5), method="reduced")
    res_s = max_c(hetero3(h=0.5), method="scalar")
    assert res_r.value == pytest.approx(res_s.value, rel=1e-5)


# ---------------------------------------------------------------- golden reference


def _golden():
    return json.loads(GOLDEN.read_text())["cases"]


@pytest.mark.parametrize("k", [0, 1, 2])
def test_golden_max_h(k):
    """Reproduce certify-golden.json (provenance: /work/shared/reference/README.md)."""
    case = _golden()[k]
    d = Design(N=case["N"], alpha_m=case["alpha_m"], beta_m=case["beta_m"],
               alpha_s=case["alpha_s"], beta_s=case["beta_s"], d_m=case["d_m"], d_s=case["d_s"],
               p_m=0.0, p_s=case["p_s"], h=0.1, c_m=case.get("c_m", 0.0),
               c_s=case.get("c_s", 0.0))
    res = max_h(d, case["theorem"], lo=1e-4, hi=2.0, margin=1e-6)
    assert res.value == pytest.approx(case["max_h"], rel=1e-5)
    # the full-matrix form agrees on both sides of the reference value
    hstar = case["max_h"]
    assert certify(d.replace(h=hstar * (1 - 1e-4)), case["theorem"], "full").feasible
    assert not certify(d.replace(h=hstar * (1 + 1e-4)), case["theorem"], "full").feasible


# ---------------------------------------------------------------- must-fail cases


def test_infeasible_alpha_too_small_for_delay():
    d = case1(alpha_m=0.5, alpha_s=0.5, d_m=1.0, d_s=1.0, h=1e-3)
    for th in (1, 2):
        c = certify(d, th)
        assert c.status == "infeasible" and not c.feasible and c.Q is None
        assert ("Xi_i" if th == 1 else "Pi_i") in c.reason


def test_infeasible_h_too_large():
    c = certify(case1(h=1.0))
    assert c.status == "infeasible"
    assert "Lemma 1 (Omega_i)" in c.reason and c.lemma1 == "feasible"


def test_theorem2_zero_delay_is_infeasible():
    c = certify(case1(d_m=0.0, h=0.1), 2)
    assert c.status == "infeasible" and "d_m = 0" in c.reason


def test_kappa_sigma():
    d = case1(h=0.3)
    ok = certify(d.replace(kappa=[5, 5, 5], sigma=[1, 2, 3]))
    assert ok.feasible and not any("not checked" in n for n in ok.notes)
    bad = certify(d.replace(kappa=[5, 5, 5], sigma=[1, 6, 1]))
    assert bad.status == "infeasible" and bad.reason == "kappa <= sigma for agent s1"
    bad_m = certify(d.replace(kappa=[2, 5, 5], sigma=[2, 1, 1]))
    assert bad_m.reason == "kappa <= sigma for agent m"
    assert any("not checked" in n for n in certify(d).notes)
    assert certify(d.replace(kappa=[5, 5, 5], sigma=[9, 9, 9]), 2).feasible  # Theorem 2: no


def test_design_validation():
    with pytest.raises(ValueError, match="p_s"):
        case1(p_s=1.0)
    with pytest.raises(ValueError, match="alpha_s"):
        Design(N=2, alpha_m=1, beta_m=1, alpha_s=[1, 2, 3], beta_s=1, d_m=0, d_s=0, p_m=0,
               p_s=0, h=0.1)
    with pytest.raises(ValueError, match="h"):
        case1(h=0.0)
    with pytest.raises(ValueError, match="method"):
        certify(case1(), method="bogus")
    with pytest.raises(ValueError, match="symmetric"):
        certify(hetero3(), method="symmetric")


# ---------------------------------------------------------------- agreement of the forms


def _random_design(rng, N, identical):
    k = 1 if identical else N
    beta_m = rng.uniform(1, 4)
    return Design(N=N, alpha_m=rng.uniform(4, 15), beta_m=beta_m,
                  alpha_s=np.repeat(rng.uniform(4, 15, k), N // k),
                  beta_s=np.repeat(rng.uniform(1, 4, k), N // k),
                  d_m=rng.uniform(0.01, 0.1), d_s=rng.uniform(0.01, 0.1), p_m=0.0,
                  p_s=rng.uniform(0, 0.5), h=0.1, c_m=rng.uniform(0, 0.5),
                  c_s=np.repeat(rng.uniform(0, 0.5, k), N // k))


@pytest.mark.parametrize("seed", range(4))
def test_methods_agree_near_boundary(seed):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, 4))
    d = _random_design(rng, N, identical=seed % 2 == 0)
    theorem = 1 + seed % 2
    hstar = max_h(d, theorem, rtol=1e-5).value
    assert np.isfinite(hstar)
    methods = ["reduced", "scalar", "full"] + (["symmetric"] if d.homogeneous else [])
    for factor, expect in ((0.5, True), (1 - 2e-3, True), (1 + 2e-3, False), (1.5, False)):
        dd = d.replace(h=hstar * factor)
        got = {m: certify(dd, theorem, m, diagnose=False).status for m in methods}
        assert set(got.values()) == {"feasible" if expect else "infeasible"}, got


@pytest.mark.parametrize("seed", range(6))
def test_clarabel_and_scs_agree(seed):
    rng = np.random.default_rng(100 + seed)
    d = _random_design(rng, int(rng.integers(2, 6)), identical=seed % 3 == 0)
    hstar = max_h(d, rtol=1e-4).value
    for factor in (0.8, 1.2):
        dd = d.replace(h=hstar * factor)
        a = certify(dd, solver="clarabel", fallback=None, diagnose=False)
        b = certify(dd, solver="scs", fallback=None, diagnose=False)
        assert a.status == ("feasible" if factor < 1 else "infeasible")
        assert b.status == a.status, (b.status, b.reason)


def test_structured_margin_equals_dense():
    rng = np.random.default_rng(7)
    d = hetero3(N=4, alpha_s=rng.uniform(5, 9, 4), beta_s=rng.uniform(1, 3, 4), c_s=0.1)
    for theorem in (1, 2):
        unk = {"R_m": 1.3, "R_s": rng.uniform(0.5, 2, 4), "P": rng.uniform(1, 3, 4),
               "U": rng.uniform(0.01, 0.1, 4), "Z": rng.uniform(0.001, 0.05, 4),
               "Q": rng.uniform(0.1, 0.5, 4)}
        a, b = lmi_margin(d, unk, theorem), lmi_margin(d, unk, theorem, dense=True)
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12)
    ds = case1(N=5)
    unk = {"R_m": 1.3, "R_s": 1.1, "P": 2.0, "U": 0.03, "Z": 0.01, "Q": 0.2}
    a, b = lmi_margin(ds, unk), lmi_margin(ds, unk, dense=True)
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12)


def test_certificate_content_and_json():
    c = certify(hetero3(h=0.8))
    assert c.feasible and c.method == "reduced" and c.solver == "clarabel"
    assert c.Q.shape == (3,) and c.Q.max() == 1.0 and c.margin < 0
    mats = st.assemble_lmis(hetero3(h=0.8), c.unknowns, 1)
    assert max(np.linalg.eigvalsh(M)[-1] for M in mats["Xi"] + mats["Omega"]) < 0
    json.dumps(c.to_dict())
    json.dumps(max_h(case1(), rtol=1e-3).to_dict())
    full = certify(hetero3(h=0.8), method="full")
    assert full.feasible and full.unknowns["R_s"].shape == (3, 2, 2) and full.Q.shape == (3,)


# ---------------------------------------------------------------- kept (parametrized) forms


@pytest.mark.parametrize("method", ["reduced", "symmetric", "scalar", "full"])
@pytest.mark.parametrize("theorem", [1, 2])
def test_a_kept_form_answers_as_a_fresh_one(method, theorem):
    """Every number that h, d and p_s change is a parameter of the kept form: solved after
    four other designs, it gives bit for bit the certificate of a form built for this one."""
    from smms.certify import conic

    base = case1(n=2, c_m=0.2, c_s=0.2) if method != "reduced" else hetero3(h=0.3, c_s=0.1)
    others = [base.replace(h=0.05), base.replace(h=2.0), base.replace(d_m=0.2, d_s=0.01),
              base.replace(p_s=0.45, h=0.2)]
    target = base.replace(h=0.31, d_m=0.03, d_s=0.07, p_s=0.15)
    conic.clear_forms()
    fresh = certify(target, theorem, method, diagnose=False)
    assert fresh.feasible, fresh.reason
    conic.clear_forms()
    for d in others:
        certify(d, theorem, method, diagnose=False)
    assert len(conic._local.forms) == 1  # one structure, built once
    kept = certify(target, theorem, method, diagnose=False)
    assert kept.status == fresh.status and kept.margin == fresh.margin
    for k, v in fresh.unknowns.items():
        assert np.array_equal(kept.unknowns[k], v), k
    # other gains are another structure (a0, b0 are built in), never a stale form
    other_gains = target.replace(alpha_m=target.alpha_m * 1.5)
    conic.clear_forms()
    fresh_g = certify(other_gains, theorem, method, diagnose=False)
    certify(target, theorem, method, diagnose=False)
    kept_g = certify(other_gains, theorem, method, diagnose=False)
    assert len(conic._local.forms) == 2
    assert kept_g.margin == fresh_g.margin


@pytest.mark.parametrize("method", ["reduced", "symmetric", "scalar"])
def test_parametrized_data_equals_direct_canonicalisation(method):
    """The solver data of a kept (DPP) form, after other designs, is bit for bit the data
    cvxpy builds when it canonicalises the same problem with the numbers as constants."""
    from smms.certify import conic

    base = case1(c_m=0.2, c_s=0.2) if method == "symmetric" else hetero3(c_s=0.1)
    conic.clear_forms()
    for theorem, c_var, with_omega in ((1, False, True), (2, False, False), (2, True, True)):
        for h in (0.05, 0.7, 1.9):
            form = conic.conic_form(base.replace(h=h, d_s=0.1 * h), theorem, method, 1e-6,
                                    c_var, with_omega, "clarabel")
            assert form.dpp
            kept = form.problem.get_problem_data(cp.CLARABEL)[0]
            direct = form.problem.get_problem_data(cp.CLARABEL, ignore_dpp=True)[0]
            for k in ("A", "b", "c"):
                a, b = kept[k], direct[k]
                a, b = (a.toarray(), b.toarray()) if hasattr(a, "toarray") else (a, b)
                assert np.array_equal(a, b), (theorem, c_var, h, k)


def test_max_c_on_a_kept_form_equals_a_fresh_one():
    from smms.certify import conic

    conic.clear_forms()
    fresh = max_c(hetero3(h=0.4), method="reduced")
    max_c(hetero3(h=0.9), method="reduced")
    kept = max_c(hetero3(h=0.4), method="reduced")
    assert kept.value == fresh.value and kept.certificate.margin == fresh.certificate.margin


# ---------------------------------------------------------------- solver failures


def test_solver_error_gives_unknown(monkeypatch):
    def boom(self, *a, **k):
        raise cp.SolverError("injected failure")

    monkeypatch.setattr(cp.Problem, "solve", boom)
    c = certify(case1(h=0.3))
    assert c.status == "unknown" and not c.feasible and "injected failure" in c.reason
    assert c.solver == "clarabel+scs"


def test_inaccurate_status_gives_unknown(monkeypatch):
    real = cp.Problem.solve

    def inaccurate(self, *a, **k):
        out = real(self, *a, **k)
        self._status = cp.OPTIMAL_INACCURATE
        return out

    monkeypatch.setattr(cp.Problem, "solve", inaccurate)
    c = certify(case1(h=0.3))
    assert c.status == "unknown" and "optimal_inaccurate" in c.reason


def test_fallback_used_when_primary_fails(monkeypatch):
    real = cp.Problem.solve

    def clarabel_fails(self, *a, solver=None, **k):
        if solver == cp.CLARABEL:
            raise cp.SolverError("clarabel down")
        return real(self, *a, solver=solver, **k)

    monkeypatch.setattr(cp.Problem, "solve", clarabel_fails)
    c = certify(case1(h=0.3))
    assert c.status == "feasible" and c.solver == "clarabel+scs" and c.margin < 0


def test_disagreement_gives_unknown(monkeypatch):
    """Primary near-feasible (inaccurate) but fallback claims infeasible -> unknown."""
    real = cp.Problem.solve

    def fake(self, *a, solver=None, **k):
        out = real(self, *a, solver=cp.CLARABEL, **{})
        self._status = cp.OPTIMAL_INACCURATE if solver == cp.CLARABEL else cp.INFEASIBLE
        return out

    monkeypatch.setattr(cp.Problem, "solve", fake)
    c = certify(case1(h=0.3))
    assert c.status == "unknown" and "disagree" in c.reason


# ---------------------------------------------------------------- searches and monotonicity


@pytest.mark.parametrize("seed", range(3))
def test_monotone_in_h_and_d(seed):
    rng = np.random.default_rng(200 + seed)
    d = _random_design(rng, int(rng.integers(2, 5)), identical=False)
    theorem = 1 + seed % 2
    hs = np.geomspace(1e-3, 2.0, 25)
    fe = [certify(d.replace(h=h), theorem, diagnose=False).feasible for h in hs]
    assert fe == sorted(fe, reverse=True) and fe[0], fe
    ds = np.geomspace(1e-3, 3.0, 25)
    dh = d.replace(h=0.3 * max_h(d, theorem, rtol=1e-3).value)
    fe = [certify(dh.replace(d_m=x, d_s=x), theorem, diagnose=False).feasible for x in ds]
    assert fe == sorted(fe, reverse=True) and fe[0], fe


@pytest.mark.parametrize("search", ["h", "delay"])
def test_maximum_certified_below_not_above(search):
    d = hetero3(h=0.5)
    res = max_h(d) if search == "h" else max_delay(d, hi=5.0)
    assert res.certificate.feasible and res.tol <= 1e-7 * res.bracket[1] * 1.0001
    key = {"h": ("h",), "delay": ("d_m", "d_s")}[search]
    lo, hi = res.bracket
    assert certify(d.replace(**{k: lo for k in key})).feasible
    assert not certify(d.replace(**{k: hi for k in key})).feasible
    assert res.value == lo


def test_search_edges():
    """No boundary in the search limits: certified nowhere / everywhere (status says which)."""
    low = max_h(case1(alpha_m=0.1, alpha_s=0.1))
    assert math.isnan(low.value) and not low.certificate.feasible
    assert low.status == "certified nowhere" and not low.found
    assert low.bracket[1] <= 1e-12 * 1.0001  # widened all the way down to lo_limit
    # N = 1, Theorem 1: hi = 1 is certified, the bracket widens up to the true 2 - d = 1.95
    up = max_h(case1(N=1), hi=1.0)
    assert up.found and up.value == pytest.approx(1.95, rel=1e-5)
    assert any("widened up" in n for n in up.notes)


# ---------------------------------------------------------------- certificates at any N

# the paper-etc preset's design (src/smms/presets/paper-etc.toml): alpha = 8, beta = 4,
# sine delays with bounds 0.05 / 0.08 s and periods 2 / 3 s, so p_s = pi 0.08 / 3
PAPER_ETC = dict(alpha_m=8.0, alpha_s=8.0, beta_m=4.0, beta_s=4.0, d_m=0.05, d_s=0.08,
                 p_m=math.pi * 0.05 / 2, p_s=math.pi * 0.08 / 3, h=0.02)


def _g(N):
    """(N-1)(sqrt(N) + sqrt(N-1))/2: K_N = beta_m^2 g(N)^2 / (1 - p_s) (docs/certificates.md)."""
    return (N - 1) * (math.sqrt(N) + math.sqrt(N - 1)) / 2


@pytest.mark.parametrize("N", [10**3, 10**4, 10**5])
def test_large_identical_teams_certify_at_the_hand_derived_max_h(N):
    """Identical slaves at N = 1e3..1e5 certify at their true largest h: the margin-free closed
    form max_r X Y = K_N h^2 (hand-derived, docs/certificates.md), to the relative margin."""
    d = Design.identical(N, **PAPER_ETC)
    res = max_h(d, rtol=1e-7)
    assert res.found and res.value > 0 and res.certificate.feasible
    assert res.value < 1e-4  # below the old fixed lower end: the bracket widened down
    assert any("widened down" in n for n in res.notes)
    ref = _hand_max_h(8.0, 8.0, 4.0, 0.05, 0.08, PAPER_ETC["p_s"], N, lo=1e-12)
    assert res.value == pytest.approx(ref, rel=1e-4)
    assert res.value < ref  # the margin only ever removes points
    # the search's own configuration (no SCS fallback) rejects the top of the bracket
    assert not certify(d.replace(h=res.bracket[1]), fallback=None).feasible
    assert not certify(d.replace(h=res.bracket[1] * (1 + 1e-4))).feasible


def test_growth_law_at_large_N():
    """h* g(N) is constant for large N (h << d makes X Y independent of h): fitted b = -1."""
    from smms.certify.search import fit_growth_law

    Ns = [10**3, 10**4, 10**5]
    hs = [max_h(Design.identical(N, **PAPER_ETC), rtol=1e-7).value for N in Ns]
    prod = [h * _g(N) for h, N in zip(hs, Ns, strict=True)]
    assert max(prod) / min(prod) - 1 < 2e-3
    law = next(x for x in fit_growth_law(Ns, hs)["laws"] if x["law"] == "a*g(N)^b")
    assert law["b"] == pytest.approx(-1.0, abs=1e-3) and law["max_rel_residual"] < 1e-3
    power = next(x for x in fit_growth_law(Ns, hs)["laws"] if x["law"] == "a*N^b")
    assert power["b"] == pytest.approx(-1.5, abs=2e-3)


def test_max_h_versus_N_and_figure():
    """max_h_versus_N over 2..1e5: a result with both fits, JSON-safe, and its figure."""
    from smms.analysis.cert_scaling import plot_max_h_vs_N

    r = search.max_h_versus_N(Design.identical(3, **PAPER_ETC), [2, 10, 100, 1000, 10**5],
                          rtol=1e-5)
    assert r.status == ["found"] * 5 and np.all(np.diff(r.max_h) < 0)
    assert r.fit["best"]["law"] in ("a*N^b", "a*g(N)^b") and r.fit_large["N_range"] == [100, 10**5]
    big = next(x for x in r.fit_large["laws"] if x["law"] == "a*g(N)^b")
    assert big["b"] == pytest.approx(-1.0, abs=2e-3)
    json.dumps(r.to_dict())
    fig = plot_max_h_vs_N(r)
    assert len(fig.axes) == 2 and fig.axes[0].get_xscale() == "log"
    with pytest.raises(ValueError, match="identical"):
        search.max_h_versus_N(hetero3(), [2, 3])


def test_boundary_below_the_old_lower_end_is_bracketed():
    """A case whose max h is ~1.7e-5, far below lo = 1e-4: found, bracket certified/not."""
    d = Design.identical(3000, **PAPER_ETC)
    res = max_h(d, lo=1e-4, rtol=1e-6)
    assert res.found and 1e-6 < res.value < 1e-4
    assert certify(d.replace(h=res.bracket[0]), fallback=None).feasible
    assert not certify(d.replace(h=res.bracket[1]), fallback=None).feasible
    assert res.tol <= 1e-6 * res.bracket[1] * 1.0001


def test_no_boundary_certified_everywhere():
    """Theorem 2 with N = 1: h enters no condition (tau = d, no TOD terms): certified for
    every h, so the widened search reports no boundary up to hi_limit."""
    d = Design.identical(1, 6.0, 6.0, 3.0, 3.0, 0.05, 0.05, 0.0, 0.1, 0.5)
    res = max_h(d, theorem=2, hi_limit=200.0)
    assert res.status == "certified everywhere" and res.value == 200.0
    assert res.bracket == (200.0, 200.0) and res.certificate.feasible
    assert "no boundary" in res.notes[0]


def test_no_boundary_kappa_not_above_sigma():
    """kappa <= sigma fails Theorem 1 for every h and d: reported at once, without a search."""
    d = case1(kappa=[5, 5, 5], sigma=[1, 6, 1])
    for res in (max_h(d), max_delay(d)):
        assert res.status == "certified nowhere" and res.evaluations == 1
        assert "kappa <= sigma" in res.notes[0]


def test_symmetric_and_reduced_agree_at_N_1000():
    """The reduced SOCP (linear in N) and the symmetric one agree near the boundary."""
    d = Design.identical(1000, **PAPER_ETC)
    hstar = max_h(d, rtol=1e-6).value
    for f, expect in ((1 - 1e-3, True), (1 + 1e-3, False)):
        dd = d.replace(h=hstar * f)
        assert certify(dd, method="reduced", diagnose=False).feasible is expect
        assert certify(dd, method="symmetric", diagnose=False).feasible is expect


def test_answer_does_not_depend_on_n():
    """Every block is (scalar) (x) I_n: n = 2 and n = 7 full-matrix forms agree with the
    scalar form on both sides of max h, and a scalar point has the same re-check margins
    assembled with n = 1 and n = 7."""
    for theorem in (1, 2):
        d = case1(c_m=0.2, c_s=0.2)
        hstar = max_h(d, theorem, method="scalar", rtol=1e-6).value
        for f, expect in ((1 - 1e-3, True), (1 + 1e-3, False)):
            for n in (2, 7):
                c = certify(d.replace(h=hstar * f, n=n), theorem, "full", diagnose=False)
                assert c.feasible is expect, (theorem, n, f, c.status)
                if expect:
                    assert c.unknowns["R_s"].shape == (2, n, n)
    unk = certify(case1(h=0.5)).unknowns
    eye7 = np.eye(7)
    mats = {k: (np.asarray(v) * eye7 if np.ndim(v) == 0 else np.asarray(v)[:, None, None] * eye7)
            for k, v in unk.items()}
    a, b = lmi_margin(case1(h=0.5), unk), lmi_margin(case1(h=0.5), mats)
    for k in ("Xi", "Omega"):
        assert a[k] == pytest.approx(b[k], rel=1e-9)


"""Design searches over the certificates of :mod:`smms.certify.stability`.

* :func:`max_h`, :func:`max_delay` — largest certified ``h`` / common delay bound ``d`` by a
  bracket that *widens* (geometrically down from ``lo``, up from ``hi``) until it holds the
  boundary, then bisection; or a report that no boundary exists within the search limits;
* :func:`max_c` — largest certified communication-trigger constant (one conic program);
* :func:`max_h_versus_N` — certified max h for ``N`` identical slaves over a range of ``N``,
  with the fitted growth law (:func:`fit_growth_law`).

Every search relies on monotonicity (docs/certificates.md, "Searches and monotonicity"): if the
conditions hold at a value they hold at every smaller one. A point that is not certified
("infeasible" or "unknown") counts as failing.

References
----------
Assumptions 1-2; Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from smms.certify.lmis import Design, _jsonable
from smms.certify.stability import (
    Certificate,
    SearchResult,
    _kappa_check,
    _resolve_method,
    _solve,
    certify,
)

__all__ = ["ScalingResult", "fit_growth_law", "max_c", "max_delay", "max_h", "max_h_versus_N"]

LO_LIMIT = 1e-12
HI_LIMIT = 1e4
WIDEN = 10.0


def _widen_bisect(fn: Callable[[float], Certificate], lo: float, hi: float, rtol: float,
                  lo_limit: float, hi_limit: float, what: str) -> SearchResult:
    """Bracket the boundary (widening by factors of 10 within the limits), then bisect.

    Midpoints are geometric while the bracket spans more than a factor 4, then arithmetic; the
    search stops when ``b - a <= rtol * b``.
    """
    if not (0 <= lo < hi and rtol > 0):
        raise ValueError(f"need 0 <= lo < hi and rtol > 0, got lo={lo}, hi={hi}, rtol={rtol}")
    if not (0 < lo_limit <= max(lo, lo_limit) and hi_limit >= hi):
        raise ValueError(f"need 0 < lo_limit <= lo and hi_limit >= hi, got "
                         f"lo_limit={lo_limit}, hi_limit={hi_limit}")
    evals = 1
    c_lo = fn(lo)
    notes: list[str] = []
    if c_lo.feasible:
        a, best = lo, c_lo
        b = hi
        c_b = fn(b)
        evals += 1
        while c_b.feasible:
            a, best = b, c_b
            if b >= hi_limit:
                return SearchResult(b, c_b, 0.0, (b, b), evals,
                                    [f"{what}: certified up to the search limit {hi_limit:g}: "
                                     "no boundary in the search range"],
                                    status="certified everywhere")
            b = min(b * WIDEN, hi_limit)
            c_b = fn(b)
            evals += 1
        if b > hi:
            notes.append(f"{what}: bracket widened up from {hi:g} to {b:g}")
    else:
        b, c_b, a = lo, c_lo, lo / WIDEN
        while True:
            if b <= lo_limit or lo == 0:
                return SearchResult(math.nan, c_b, math.nan, (math.nan, b), evals,
                                    [f"{what}: not certified down to {b:g} (search limit "
                                     f"{lo_limit:g}): no boundary in the search range"],
                                    status="certified nowhere")
            a = max(a, lo_limit)
            c_a = fn(a)
            evals += 1
            if c_a.feasible:
                best = c_a
                break
            b, c_b, a = a, c_a, a / WIDEN
        notes.append(f"{what}: bracket widened down from {lo:g} to {a:g}")
    while b - a > rtol * b:
        mid = math.sqrt(a * b) if b > 4 * a > 0 else 0.5 * (a + b)
        c = fn(mid)
        evals += 1
        if c.feasible:
            a, best = mid, c
        else:
            b = mid
    return SearchResult(a, best, b - a, (a, b), evals, notes)


def _nowhere_if_kappa(design: Design, theorem: int, fn: Callable[[float], Certificate],
                      lo: float, what: str) -> SearchResult | None:
    """``kappa <= sigma`` fails Theorem 1 at every h and d: no search needed."""
    if theorem != 1:
        return None
    bad, _ = _kappa_check(design)
    if not bad:
        return None
    return SearchResult(math.nan, fn(lo), math.nan, (math.nan, lo), 1,
                        [f"{what}: {bad}: Theorem 1 fails for every value"],
                        status="certified nowhere")


def max_h(design: Design, theorem: int = 1, method: str = "auto", lo: float = 1e-4,
          hi: float = 2.0, rtol: float = 1e-7, margin: float = 1e-6, solver: str = "clarabel",
          fallback: str | None = None, *, lo_limit: float = LO_LIMIT,
          hi_limit: float = HI_LIMIT) -> SearchResult:
    """Largest certified maximum transmission interval ``h``.

    Starts from ``[lo, hi]``; if ``lo`` is not certified the lower end moves down by factors of
    10 (to ``lo_limit`` at most), if ``hi`` is certified the upper end moves up (to
    ``hi_limit``); then bisection until ``bracket[1] - bracket[0] <= rtol * bracket[1]``.
    ``SearchResult.status`` says whether a boundary was found. Points that are not certified
    ("infeasible" or "unknown") count as failing; the SCS fallback is therefore off by default
    (``fallback``). ``margin`` is the relative margin of :func:`~smms.certify.stability.certify`.

    References
    ----------
    Assumption 1; Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """
    m = _resolve_method(design, method)

    def fn(v: float) -> Certificate:
        return certify(design.replace(h=v), theorem, m, margin, solver, fallback=fallback,
                       diagnose=False)

    return _nowhere_if_kappa(design, theorem, fn, lo, "h") or \
        _widen_bisect(fn, lo, hi, rtol, lo_limit, hi_limit, "h")


def max_delay(design: Design, theorem: int = 1, method: str = "auto", lo: float = 1e-4,
              hi: float = 2.0, rtol: float = 1e-7, margin: float = 1e-6,
              solver: str = "clarabel", fallback: str | None = None, *,
              lo_limit: float = LO_LIMIT, hi_limit: float = HI_LIMIT) -> SearchResult:
    """Largest certified common delay bound ``d = d_m = d_s`` (rates ``p_m, p_s`` fixed).

    Monotone because ``d`` enters only through ``h_M^j = h + d_j`` (Theorem 1) or ``d_j``
    (Theorem 2) in Schur complements that grow with it (docs/certificates.md). The bracket
    widens as in :func:`max_h`.

    References
    ----------
    Assumption 2; Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """
    m = _resolve_method(design, method)

    def fn(v: float) -> Certificate:
        return certify(design.replace(d_m=v, d_s=v), theorem, m, margin, solver,
                       fallback=fallback, diagnose=False)

    return _nowhere_if_kappa(design, theorem, fn, lo, "delay") or \
        _widen_bisect(fn, lo, hi, rtol, lo_limit, hi_limit, "delay")


def max_c(design: Design, method: str = "auto", rtol: float = 1e-7, margin: float = 1e-6,
          solver: str = "clarabel") -> SearchResult:
    """Largest certified common communication-trigger constant ``c = c_m = c_si`` (Theorem 2).

    ``c`` enters ``Pi_i^{11}`` and ``Pi_i^{22}`` linearly, so it is maximised directly as the
    objective of one conic program (no bracket to widen; it is bounded because
    ``Pi^{11} < 0`` needs ``c < alpha_m - beta_m/2``); then ``c* - tol`` is certified by
    :func:`~smms.certify.stability.certify` (backing off by factors of 10 if needed) and ``c* +
    tol`` is
    checked not to be.

    References
    ----------
    Theorem 2 eq. (lmi_e); trigger eq. (triggering condition).
    """
    m = _resolve_method(design, method)
    st, att, label, notes = _solve(design, 2, m, float(margin), solver, "scs", c_var=True)
    if st != "feasible":
        cert = certify(design, 2, m, margin, solver)
        return SearchResult(math.nan, cert, math.nan, (math.nan, math.nan), 1,
                            notes + [f"maximising c: {st}"], status="certified nowhere")
    cstar = att.objective
    tol = max(rtol * abs(cstar), 1e-12)
    evals = 1
    for _ in range(8):
        cert = certify(design.replace(c_m=cstar - tol, c_s=cstar - tol), 2, m, margin, solver,
                       diagnose=False)
        evals += 1
        if cert.feasible:
            break
        tol *= 10
    else:
        return SearchResult(math.nan, cert, math.nan, (math.nan, cstar), evals,
                            notes + ["could not certify below the optimum"], status="unknown")
    above = certify(design.replace(c_m=cstar + tol, c_s=cstar + tol), 2, m, margin, solver,
                    diagnose=False)
    evals += 1
    out_notes = list(notes)
    if above.feasible:
        out_notes.append("certified above the optimum: the optimum is not accurate")
    if cstar - tol <= 0:
        out_notes.append("no positive c is certified (the paper needs c_z > 0)")
    return SearchResult(cstar - tol, cert, 2 * tol, (cstar - tol, cstar + tol), evals, out_notes)


# --------------------------------------------------------------------------------------------
# max h against N


def fit_growth_law(Ns: Sequence[float], hs: Sequence[float], N_min: int = 2) -> dict:
    """Least-squares fits of certified max h against N, in log space.

    Fits ``h ~ a N^b`` (``log h = log a + b log N``) and ``h ~ a g(N)^b`` with
    ``g(N) = (N-1)(sqrt(N) + sqrt(N-1))/2`` (~ ``N^{3/2}``), the form the closed-form bound
    suggests: margin-free, ``h* = sqrt(XY/K_N)`` with
    ``K_N = beta_m^2 (N-1)/(4 (1-p_s) theta_N) = beta_m^2 g(N)^2/(1-p_s)`` exactly
    (docs/certificates.md), so ``b = -1`` whenever ``XY`` is constant (``h << d``). Only points
    with a finite positive h and ``N >= max(N_min, 2)`` are used.

    Returns
    -------
    dict
        ``{"laws": [{"law", "a", "b", "rms_log10_residual", "max_rel_residual"}, ...],
        "best": the law with the smallest RMS residual}``. ``rms_log10_residual`` is the RMS of
        ``log10(h / fit)`` (decades), ``max_rel_residual`` the largest ``|h/fit - 1|``;
        ``"N_range"``: the smallest and largest N used.
    """
    N = np.asarray(Ns, dtype=float)
    h = np.asarray(hs, dtype=float)
    ok = np.isfinite(h) & (h > 0) & (N >= max(N_min, 2))
    if ok.sum() < 2:
        raise ValueError(f"fit_growth_law: need at least two points with N >= {max(N_min, 2)} "
                         "and h > 0")
    N, h = N[ok], h[ok]
    laws = []
    g = (N - 1) * (np.sqrt(N) + np.sqrt(N - 1)) / 2
    for name, x in (("a*N^b", N), ("a*g(N)^b", g)):
        A = np.column_stack([np.ones_like(x), np.log(x)])
        coef, *_ = np.linalg.lstsq(A, np.log(h), rcond=None)
        fit = np.exp(A @ coef)
        r = np.log10(h / fit)
        laws.append({"law": name, "a": float(np.exp(coef[0])), "b": float(coef[1]),
                     "rms_log10_residual": float(np.sqrt(np.mean(r * r))),
                     "max_rel_residual": float(np.max(np.abs(h / fit - 1)))})
    best = min(laws, key=lambda d: d["rms_log10_residual"])
    return {"laws": laws, "best": best, "N_range": [int(N.min()), int(N.max())]}


@dataclass
class ScalingResult:
    """Outcome of :func:`max_h_versus_N`: certified max h for N identical slaves.

    Attributes
    ----------
    N : ndarray of int
    max_h, tol : ndarray
        Certified max h (NaN where none) and its bracket width, per N.
    status : list of str
        :attr:`SearchResult.status` per N.
    time_s : ndarray
        Wall time of each search.
    evaluations : ndarray of int
        Certificates solved per search.
    fit : dict
        :func:`fit_growth_law` of all points (N >= 2).
    fit_large : dict
        :func:`fit_growth_law` of the points with ``N >= N_large`` (the asymptotic law).
    theorem : int
    design : dict
        The base design (:meth:`Design.to_dict`).
    """

    N: np.ndarray
    max_h: np.ndarray
    tol: np.ndarray
    status: list[str]
    time_s: np.ndarray
    evaluations: np.ndarray
    fit: dict
    fit_large: dict
    theorem: int
    design: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-safe dictionary."""
        return {k: _jsonable(getattr(self, k)) for k in
                ("N", "max_h", "tol", "status", "time_s", "evaluations", "fit", "fit_large",
                 "theorem", "design")}


def _with_N(design: Design, N: int) -> Design:
    if not design.homogeneous:
        raise ValueError("max_h_versus_N: design must have identical slaves "
                         "(alpha_s, beta_s, c_s equal)")
    kw = {}
    for name in ("kappa", "sigma"):
        v = getattr(design, name)
        if v is not None:
            if not np.all(v[1:] == v[1]):
                raise ValueError(f"max_h_versus_N: {name} must be equal for all slaves")
            kw[name] = np.r_[v[0], np.full(N, v[1])]
    return Design(N=int(N), alpha_m=design.alpha_m, beta_m=design.beta_m,
                  alpha_s=float(design.alpha_s[0]), beta_s=float(design.beta_s[0]),
                  d_m=design.d_m, d_s=design.d_s, p_m=design.p_m, p_s=design.p_s,
                  h=design.h, c_m=design.c_m, c_s=float(design.c_s[0]), n=design.n, **kw)


def max_h_versus_N(design: Design, Ns: Sequence[int], theorem: int = 1, rtol: float = 1e-6,
                   margin: float = 1e-6, N_large: int = 100) -> ScalingResult:
    """Certified max h for ``N`` identical slaves (the slaves of ``design``), for each ``N``.

    Each point is a :func:`max_h` search (method "symmetric", widening bracket, relative
    tolerance ``rtol``); the result carries the fitted growth laws (:func:`fit_growth_law`) of
    all points and of those with ``N >= N_large``. Margin-free, the largest h solves
    ``max_r X(r, h) Y(r, h) = K_N h^2`` with ``K_N = beta_m^2 (N-1)/(4 (1-p_s) theta_N)``
    (docs/certificates.md), and ``theta_N ~ 1/(4 (N-1)^2)``, so ``h* ~ N^{-3/2}`` for large N.

    References
    ----------
    Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """
    Ns = [int(N) for N in Ns]
    if not Ns or min(Ns) < 1:
        raise ValueError(f"Ns: need positive integers, got {Ns!r}")
    hs, tols, sts, ts, ev = [], [], [], [], []
    for N in Ns:
        t0 = time.perf_counter()
        r = max_h(_with_N(design, N), theorem, "symmetric", rtol=rtol, margin=margin)
        ts.append(time.perf_counter() - t0)
        hs.append(r.value)
        tols.append(r.tol)
        sts.append(r.status)
        ev.append(r.evaluations)
    def fit(N_min: int) -> dict:
        try:
            return fit_growth_law(Ns, hs, N_min)
        except ValueError:  # fewer than two usable points
            return {}

    return ScalingResult(N=np.asarray(Ns), max_h=np.asarray(hs, dtype=float),
                         tol=np.asarray(tols, dtype=float), status=sts,
                         time_s=np.asarray(ts), evaluations=np.asarray(ev), fit=fit(2),
                         fit_large=fit(N_large),
                         theorem=theorem, design=design.to_dict())

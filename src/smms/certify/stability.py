"""Certificates of Lemma 1, Theorem 1 and Theorem 2: solving with status discipline.

The paper's stability conditions are checked for a master and ``N`` (possibly different) slaves:

* Lemma 1, eq. (LMI_v): ``Omega_i < 0`` (TOD weights ``Q_i``; needed for ``N >= 2`` only);
* Theorem 1, eq. (lmi_c): ``Xi_i < 0`` and ``kappa_z > sigma_z`` (event-triggered control);
* Theorem 2, eq. (lmi_e): ``Pi_i < 0`` (event-triggered communication).

All LMIs share the unknowns ``R_m, R_si, P_i, U_i, Z_i, Q_i`` (``Xi_i`` and ``Pi_i`` also contain
``U_j, Z_j`` of every other slave ``j != i``). Strict inequalities ``M < 0`` are imposed with a
*relative* margin ``eps`` (``margin``): ``M + eps D <= 0`` with ``D`` the magnitude matrix of
``M`` (:mod:`smms.certify.lmis`), so the same margin serves every N. Every certificate is
re-checked by
the eigenvalues of the assembled numeric matrices, normalized by ``D`` (``Certificate.margin``
is the largest of them; negative when certified); a failed or inaccurate solve is never
"feasible". The module is split along its concepts:

* :mod:`smms.certify.lmis` — :class:`Design`, the matrices, their assembly, the re-check;
* :mod:`smms.certify.conic` — the cvxpy forms (SOCPs and SDPs) of the margined conditions;
* :mod:`smms.certify.stability` (here) — :func:`certify`, :class:`Certificate`, the solver
  discipline;
* :mod:`smms.certify.search` — :func:`max_h`, :func:`max_delay`, :func:`max_c` (widening brackets)
  and
  :func:`max_h_versus_N` (growth law of max h with N); importable from here as well.

``docs/certificates.md`` gives the arguments for the exact reductions (``method``):

* ``"full"``: ``n x n`` matrix unknowns, the paper's block matrices literally;
* ``"scalar"``: scalar unknowns ``X = x I`` (exact: the constant blocks are multiples of ``I``, so
  averaging a solution over the orthogonal group gives a scalar one), literal block matrices of
  size ``2(N-1) + 4`` per ``i``; the answer does not depend on ``n`` (every matrix is a scalar
  matrix ``(x) I_n``);
* ``"reduced"``: scalar unknowns with the diagonal blocks 3, 4, 6 eliminated by Schur complements
  and one epigraph scalar per slave: every constraint is a 2x2 LMI (a 3-dimensional
  second-order cone), linear in ``N`` (an SOCP);
* ``"symmetric"``: identical slaves, permutation-symmetric solution: five 2x2 LMIs, independent
  of ``N``.

References
----------
Li, Li, Liu, Dong & Johansson, "Event-triggered control and communication for single-master
multi-slave teleoperation systems with Try-Once-Discard protocol": Lemma 1 eq. (LMI_v),
Theorem 1 eqs. (lmi_c), (eq:lmi_control_2), Theorem 2 eq. (lmi_e).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from smms.certify.conic import conic_form
from smms.certify.lmis import (
    Design,
    _coef,
    _eig2max,
    _jsonable,
    assemble_lmis,
    degenerate_reason,
    lemma1_theta,
    lmi_margin,
    lmi_scales,
)

__all__ = [
    "METHODS",
    "Certificate",
    "Design",
    "SearchResult",
    "assemble_lmis",
    "certify",
    "lemma1_theta",
    "lmi_margin",
    "lmi_scales",
    "max_c",  # noqa: F822 - lazily from smms.certify.search (__getattr__)
    "max_delay",  # noqa: F822 - lazily from smms.certify.search (__getattr__)
    "max_h",  # noqa: F822 - lazily from smms.certify.search (__getattr__)
    "max_h_versus_N",  # noqa: F822 - lazily from smms.certify.search (__getattr__)
]

METHODS = ("auto", "symmetric", "reduced", "scalar", "full")
_SOLVERS = {"clarabel": cp.CLARABEL, "scs": cp.SCS}
_SOLVER_OPTS: dict[str, dict[str, Any]] = {
    "clarabel": {},
    "scs": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 50_000},
}


# --------------------------------------------------------------------------------------------
# results


@dataclass
class Certificate:
    """Outcome of :func:`certify`.

    Attributes
    ----------
    theorem : int
        1 (eq. (lmi_c)) or 2 (eq. (lmi_e)); Lemma 1 eq. (LMI_v) is always included for N >= 2.
    feasible : bool
        True only when ``status == "feasible"``.
    status : str
        ``"feasible"`` (solver optimal and eigenvalue re-check passed), ``"infeasible"`` (a solver
        returned an infeasibility certificate, or ``kappa <= sigma``) or ``"unknown"``.
    lemma1 : str
        Status of Lemma 1 alone; ``"not needed"`` for N = 1.
    margin : float
        Largest eigenvalue of the normalized assembled matrices ``D^{-1/2} M D^{-1/2}``
        (``M`` = ``Omega_i``, ``Xi_i``/``Pi_i``; :func:`~smms.certify.lmis.lmi_margin`):
        dimensionless,
        negative when certified, about ``-eps`` when a constraint is active; NaN without a
        candidate point.
    method, solver : str
        Formulation and solver(s) actually used.
    solve_time_s : float
        Wall time of the whole call.
    Q : ndarray or None
        Scalar TOD weights ``Q_i = q_i I`` (``tr(Q_i)/n`` for the full method), max = 1.
    unknowns : dict
        Solved unknowns: scalars (symmetric), arrays (N,) (scalar, reduced) or matrices (full).
    reason : str
        Explanation when not feasible.
    notes : list of str
        Further remarks (e.g. ``kappa > sigma`` not checked).
    """

    theorem: int
    feasible: bool
    status: str
    lemma1: str
    margin: float
    method: str
    solver: str
    solve_time_s: float
    Q: np.ndarray | None
    unknowns: dict
    reason: str
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-safe dictionary (arrays as lists, NaN as None)."""
        return {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}


@dataclass
class SearchResult:
    """Outcome of a design search (:func:`max_h`, :func:`max_delay`, :func:`max_c`).

    ``status`` is ``"found"`` when a boundary was bracketed: ``value = bracket[0]`` is
    certified (``certificate`` is the certificate at it), ``bracket[1]`` is not and
    ``tol = bracket[1] - bracket[0]``. ``"certified nowhere"``: not certified even at the
    smallest value tried (``bracket = (nan, lo)``, ``value`` NaN); ``"certified everywhere"``:
    certified at the largest value tried (``bracket = (hi, hi)``, ``value = hi``); in both cases
    no boundary exists within the search limits (``notes`` says which).
    """

    value: float
    certificate: Certificate
    tol: float
    bracket: tuple[float, float]
    evaluations: int
    notes: list[str] = field(default_factory=list)
    status: str = "found"

    @property
    def found(self) -> bool:
        """True when a boundary was bracketed."""
        return self.status == "found"

    def to_dict(self) -> dict:
        """JSON-safe dictionary."""
        return {
            "value": _jsonable(self.value),
            "status": self.status,
            "certificate": self.certificate.to_dict(),
            "tol": _jsonable(self.tol),
            "bracket": _jsonable(list(self.bracket)),
            "evaluations": self.evaluations,
            "notes": list(self.notes),
        }


def _resolve_method(design: Design, method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if method == "auto":
        return "symmetric" if design.homogeneous else "reduced"
    if method == "symmetric" and not design.homogeneous:
        raise ValueError("method 'symmetric' needs identical slaves (alpha_s, beta_s, c_s equal)")
    return method


# --------------------------------------------------------------------------------------------
# solving with status discipline


@dataclass
class _Attempt:
    kind: str  # feasible | infeasible | lean_feasible | lean_infeasible | error
    solver: str
    detail: str
    unknowns: dict | None = None
    parts: dict | None = None
    objective: float = math.nan


def _attempt(design: Design, theorem: int, method: str, eps: float, solver: str, c_var: bool,
             with_omega: bool) -> _Attempt:
    try:
        with warnings.catch_warnings():  # inaccurate solutions are handled via the status;
            warnings.simplefilter("ignore", UserWarning)  # and cvxpy's compile-speed hints
            form = conic_form(design, theorem, method, eps, c_var, with_omega, solver)
            prob, extract, cv = form.problem, form.extract, form.c
            # a kept form is solved cold: no solver state from an earlier design (an updated
            # Clarabel or a warm-started SCS would make the answer depend on the history)
            prob.solve(solver=_SOLVERS[solver], warm_start=False, ignore_dpp=not form.dpp,
                       **_SOLVER_OPTS[solver])
    except cp.SolverError as exc:
        return _Attempt("error", solver, f"{solver}: solver error ({exc})")
    st = prob.status
    if st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        try:
            unk = extract()
        except (TypeError, ValueError) as exc:
            return _Attempt("error", solver, f"{solver}: status {st} but no values ({exc})")
        obj = float(cv.value) if cv is not None else math.nan
        d = design
        if c_var:
            d = design.replace(c_m=obj, c_s=obj)
        parts = lmi_margin(d, unk, theorem)
        if not with_omega:
            parts.pop("Omega", None)
        lmax = max(parts.values())
        ok = st == cp.OPTIMAL and math.isfinite(lmax) and lmax < 0
        detail = f"{solver}: status {st}, re-check max eigenvalue {lmax:.3g}"
        return _Attempt("feasible" if ok else "lean_feasible", solver, detail, unk, parts, obj)
    if st == cp.INFEASIBLE:
        return _Attempt("infeasible", solver, f"{solver}: infeasibility certificate")
    if st == cp.INFEASIBLE_INACCURATE:
        return _Attempt("lean_infeasible", solver, f"{solver}: status {st}")
    return _Attempt("error", solver, f"{solver}: status {st}")


def _solve(design: Design, theorem: int, method: str, eps: float, solver: str,
           fallback: str | None, c_var: bool = False, with_omega: bool = True
           ) -> tuple[str, _Attempt, str, list[str]]:
    """Run the primary solver, then the fallback if the primary is not conclusive.

    Returns ``(status, decisive attempt, solver label, notes)``. "feasible": an attempt was
    optimal and passed the eigenvalue re-check. "infeasible": an attempt returned an
    infeasibility certificate and no attempt found a (near-)feasible point. Else "unknown".
    """
    if solver not in _SOLVERS:
        raise ValueError(f"solver: expected one of {tuple(_SOLVERS)}, got {solver!r}")
    r1 = _attempt(design, theorem, method, eps, solver, c_var, with_omega)
    if r1.kind in ("feasible", "infeasible"):
        return r1.kind, r1, solver, []
    notes = [r1.detail]
    if fallback is None or fallback == solver:
        return "unknown", r1, solver, notes
    r2 = _attempt(design, theorem, method, eps, fallback, c_var, with_omega)
    notes.append(r2.detail)
    label = f"{solver}+{fallback}"
    if r2.kind == "feasible":
        if r1.kind == "lean_infeasible":
            notes.append("solvers disagree; the fallback point passed the eigenvalue re-check")
        return "feasible", r2, label, notes
    if r2.kind == "infeasible" and r1.kind != "lean_feasible":
        return "infeasible", r2, label, notes
    if r2.kind == "infeasible":
        notes.append("solvers disagree (primary: near-feasible point, fallback: infeasible)")
    return "unknown", r2 if r2.kind != "error" else r1, label, notes


def _lemma1_alone(N: int, eps: float) -> str:
    """Lemma 1 alone (relative margin eps): an explicit point verified by eigenvalues of the
    normalized ``Omega_i`` (``D = diag(Q/(N-1) + U, P + Q)``)."""
    if N < 2:
        return "not needed"
    a = 1.0 / (N - 1)
    p0, u0 = 1.0, 0.5 * lemma1_theta(N)
    q0 = (a * p0 + u0) / (2 * (a + 1))  # maximiser of det(-Omega) over q
    d1, d2 = a * q0 + u0, p0 + q0
    lam = float(_eig2max((-a * q0 + u0) / d1, q0 / math.sqrt(d1 * d2), (-p0 + q0) / d2))
    return "feasible" if lam <= -eps else "unknown"


def _kappa_check(design: Design) -> tuple[str | None, str | None]:
    if design.kappa is None or design.sigma is None:
        return None, "kappa > sigma (eq. (eq:lmi_control_2)) not checked: kappa/sigma not given"
    bad = np.nonzero(design.kappa <= design.sigma)[0]
    if bad.size:
        names = ", ".join("m" if k == 0 else f"s{k}" for k in bad)
        return f"kappa <= sigma for agent {names}", None
    return None, None


def _diagnose(design: Design, theorem: int, eps: float, solver: str) -> str:
    """Name the part of the conditions that fails (called for infeasible certificates)."""
    lmi = "Xi_i (Theorem 1, eq. (lmi_c))" if theorem == 1 else "Pi_i (Theorem 2, eq. (lmi_e))"
    co = _coef(design, theorem)
    hints = []
    if co.a0 >= 0:
        hints.append("block (1,1) constant >= 0 (alpha_m <= beta_m/2 + c_m)")
    bad = np.nonzero(co.b0 >= 0)[0]
    if bad.size:
        hints.append("block (2,2) constant >= 0 for slave " + ", ".join(f"s{k + 1}" for k in bad))
    if theorem == 2 and (design.d_m == 0 or design.d_s == 0):
        hints.append("d_m = 0 or d_s = 0 makes Pi_i^{33}/Pi_i^{44} zero")
    method = "symmetric" if design.homogeneous else "reduced"
    if design.N >= 2:
        st, _, _, _ = _solve(design, theorem, method, eps, solver, None, with_omega=False)
    else:
        st = "infeasible"
    if st == "feasible":
        return (f"Lemma 1 (Omega_i) jointly with {lmi}: each holds alone, not together "
                f"(Omega_i forces U_i < theta_N P_i, theta_N = {lemma1_theta(design.N):.3g}; "
                "Xi^{55} forces Z_j < h U_j; the TOD terms then need a large h P_i)")
    msg = f"{lmi} infeasible on its own" if st == "infeasible" else f"{lmi} (diagnosis: {st})"
    return msg + (": " + "; ".join(hints) if hints else "")


def _tod_weights(unk: dict, N: int) -> np.ndarray:  # noqa: N803
    """The TOD weights Q_i of a feasible certificate (Definition 1), scaled to max 1: the
    solved scalars (or the traces of matrix unknowns, per dimension); 1 for N = 1."""
    if N < 2:
        return np.ones(1)
    qs = np.asarray(unk["Q"], dtype=float)
    if qs.ndim == 0:
        qs = np.full(N, float(qs))
    elif qs.ndim == 3:
        qs = np.trace(qs, axis1=1, axis2=2) / qs.shape[1]
    return qs / qs.max()


def _failure_reason(design: Design, theorem: int, eps: float, solver: str, st: str,
                    att: _Attempt, notes: list[str], degenerate: str | None,
                    diagnose: bool) -> str:
    """Why a design is not certified: its structural reason, the failing part of the LMIs
    (``diagnose``: one more solve), or the solvers' notes when they were inconclusive."""
    if degenerate:
        return degenerate
    if st == "infeasible":
        return _diagnose(design, theorem, eps, solver) if diagnose \
            else "infeasible (" + att.detail + ")"
    return "solver inconclusive: " + "; ".join(notes)


def certify(design: Design, theorem: int = 1, method: str = "auto", margin: float = 1e-6,
            solver: str = "clarabel", *, fallback: str | None = "scs", diagnose: bool = True
            ) -> Certificate:
    """Check Lemma 1 with Theorem 1 or Theorem 2 for a design.

    Parameters
    ----------
    design : Design
    theorem : {1, 2}
        1: ``Xi_i < 0`` and ``kappa_z > sigma_z``; 2: ``Pi_i < 0``. Lemma 1 always (N >= 2).
    method : {"auto", "symmetric", "reduced", "scalar", "full"}
        "auto": "symmetric" for identical slaves, else "reduced". All are exact reformulations
        of the same margined conditions (docs/certificates.md).
    margin : float
        Relative margin ``eps`` in (0, 1) of every strict inequality: ``M + eps D <= 0`` with
        ``D`` the magnitude matrix of ``M`` (the sum of the absolute values of the terms of
        each diagonal block; :mod:`smms.certify.lmis`, docs/certificates.md). Dimensionless:
        the same value serves every N, h and scaling of the design.
    solver : {"clarabel", "scs"}
        Primary solver; ``fallback`` (default "scs") is tried when the primary is inconclusive.
    diagnose : bool
        When infeasible, find the failing part (one more solve) for ``reason``.

    Returns
    -------
    Certificate

    References
    ----------
    Lemma 1 eq. (LMI_v); Theorem 1 eqs. (lmi_c), (eq:lmi_control_2); Theorem 2 eq. (lmi_e).
    """
    t0 = time.perf_counter()
    if theorem not in (1, 2):
        raise ValueError(f"theorem: expected 1 or 2, got {theorem!r}")
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and 0 < margin < 1):
        raise ValueError(f"margin: must be a number in (0, 1) (relative), got {margin!r}")
    m = _resolve_method(design, method)
    degenerate = degenerate_reason(design, theorem)
    if degenerate:
        st, att, label, notes = "infeasible", _Attempt("infeasible", "none", degenerate), \
            "none (structural)", []
    else:
        st, att, label, notes = _solve(design, theorem, m, float(margin), solver, fallback)
    lemma1 = _lemma1_alone(design.N, float(margin))
    reason = ""
    if theorem == 1:
        bad, note = _kappa_check(design)
        if note:
            notes.append(note)
        if bad and st != "unknown":
            st, reason = "infeasible", bad
        elif bad:
            reason = bad + "; LMIs: " + "; ".join(notes)
    if design.N == 1:
        notes.append("N = 1: no TOD contention, Lemma 1 and the eta terms vanish (no P, U, Z, Q)")
    parts = att.parts or {}
    lmax = max(parts.values()) if parts else math.nan
    if st == "feasible":
        unk = att.unknowns or {}
        Q = _tod_weights(unk, design.N)
    else:
        unk, Q = {}, None
        if not reason:
            reason = _failure_reason(design, theorem, float(margin), solver, st, att, notes,
                                     degenerate, diagnose)
    return Certificate(theorem=theorem, feasible=st == "feasible", status=st, lemma1=lemma1,
                       margin=float(lmax), method=m, solver=label,
                       solve_time_s=time.perf_counter() - t0, Q=Q, unknowns=unk, reason=reason,
                       notes=notes)

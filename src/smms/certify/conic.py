"""The conic (cvxpy) forms of the margined LMIs of :mod:`smms.certify.lmis`.

* ``"reduced"`` (an SOCP linear in N) and ``"symmetric"`` (identical slaves, independent of N):
  Schur complements of the blocks 3, 4, 6 and one epigraph scalar per slave, every constraint a
  2x2 LMI (a 3-dimensional second-order cone) — :func:`build_fast`;
* ``"scalar"`` (n = 1) and ``"full"`` (``n x n`` unknowns): the paper's block matrices
  literally — :func:`build_literal`.

Every strict inequality ``M < 0`` is imposed as ``M + eps D <= 0`` (relative margin, the
magnitude matrix ``D`` of :mod:`smms.certify.lmis`).

A form is built once per *structure* (method, N, n, theorem, margin, solver, ...) with the
design's numbers (:class:`smms.certify.lmis._Coef`) as cvxpy parameters, and kept (per thread,
:func:`conic_form`): a search that solves the same form at 30 values of h or d re-uses cvxpy's
compiled map from parameters to solver data (its "disciplined parametrized programming", DPP)
instead of canonicalising 30 new problems. Every coefficient enters affinely (a parameter times
an unknown, or a parameter alone), so each form is DPP. The constants fixed by the gains
(``a0``, ``b0``) are part of the structure, not parameters.

References
----------
Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e); derivations in
docs/certificates.md ("The forms").
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import cvxpy as cp
import numpy as np

from smms.certify.lmis import Design, _Coef, _coef, lemma1_theta

__all__ = ["ConicForm", "FormKey", "build_fast", "build_literal", "clear_forms", "conic_form"]

#: forms kept per thread (least recently used dropped first)
CACHE_SIZE = 16


class FormKey(NamedTuple):
    """What fixes a form's structure (its numbers are parameters)."""

    method: str  # "symmetric" | "reduced" | "scalar" | "full"
    N: int
    n: int  # size of each unknown (1 except in "full")
    theorem: int
    eps: float
    c_var: bool
    with_omega: bool
    solver: str  # a cvxpy Problem keeps the compiled data of one solver
    a0: float  # constants of the blocks (1,1) and (2,2): fixed by the gains, not h or d;
    b0: bytes  # kept out of the parameters (a vector parameter makes cvxpy's map O(N^2))


@dataclass
class ConicForm:
    """A built form: ``problem``, its ``params`` (set by :meth:`assign`), the variable ``c`` of
    ``max_c`` (or None) and :meth:`extract`, which returns the solved unknowns as
    :func:`smms.certify.lmis.assemble_lmis` takes them (scalars, arrays (N,) or matrices)."""

    problem: cp.Problem
    params: dict[str, cp.Parameter]
    c: Any
    values: Callable[[_Coef], dict[str, Any]]
    read: Callable[[_Coef], dict]
    dpp: bool = True  # False: cvxpy canonicalises anew at each solve (parameters as constants)
    coef: _Coef | None = None

    def assign(self, co: _Coef) -> None:
        """Set every parameter from the design's numbers ``co``."""
        for name, value in self.values(co).items():
            self.params[name].value = value
        self.coef = co

    def extract(self) -> dict:
        """The solved unknowns (in the units of the design last assigned)."""
        assert self.coef is not None, "assign() before extract()"
        return self.read(self.coef)


_local = threading.local()


def conic_form(design: Design, theorem: int, method: str, eps: float, c_var: bool,
               with_omega: bool, solver: str) -> ConicForm:
    """The form of ``method`` for ``design``, its parameters set to the design's numbers.

    Built at the first call for its :class:`FormKey` and kept (per thread: a cvxpy problem is
    not safe to solve from two threads at once); later calls only set the parameters.
    """
    n = design.n if method == "full" else 1
    co = _coef(design, theorem, with_c=not c_var)
    key = FormKey(method, design.N, n, theorem, float(eps), c_var, with_omega, solver,
                  float(co.a0), co.b0.tobytes())
    cache: OrderedDict[FormKey, ConicForm] | None = getattr(_local, "forms", None)
    if cache is None:
        cache = _local.forms = OrderedDict()
    form = cache.get(key)
    if form is None:
        if method in ("symmetric", "reduced"):
            form = build_fast(co, theorem, eps, method == "symmetric", c_var, with_omega)
        else:
            form = build_literal(co, theorem, eps, n, c_var, with_omega)
        cache[key] = form
        while len(cache) > CACHE_SIZE:
            cache.popitem(last=False)
    cache.move_to_end(key)
    form.assign(co)
    return form


def clear_forms() -> None:
    """Drop this thread's kept forms (the next :func:`conic_form` builds afresh)."""
    _local.forms = OrderedDict()


def _nsd2(m11: Any, m12: Any, m22: Any, K: int) -> cp.Constraint:
    """Vectorised ``[[m11, m12], [m12, m22]] <= 0`` (K blocks) as second-order cones."""
    z = np.zeros(K)
    m11, m12, m22 = m11 + z, m12 + z, m22 + z
    return cp.SOC(-(m11 + m22), cp.vstack([2 * m12, m11 - m22]), axis=0)


def _psd2(a: Any, b: Any, c: Any, K: int) -> cp.Constraint:
    """Vectorised ``[[a, b], [b, c]] >= 0`` as second-order cones."""
    z = np.zeros(K)
    a, b, c = a + z, b + z, c + z
    return cp.SOC(a + c, cp.vstack([2 * b, a - c]), axis=0)


def _param(params: dict[str, cp.Parameter], name: str, shape: tuple = ()) -> cp.Parameter:
    params[name] = cp.Parameter(shape, name=name)
    return params[name]


def _box(co: _Coef) -> float:
    """Bound on every unknown when Lemma 1 is left out (diagnosis only)."""
    return 1e6 * (1.0 + abs(co.a0) + float(np.abs(co.b0).max()))


def build_fast(co: _Coef, theorem: int, eps: float, symmetric: bool, c_var: bool,
               with_omega: bool = True) -> ConicForm:
    """Reduced (linear in N) or symmetric (independent of N) SOCP, relative margin ``eps``.

    Unknowns are scaled for conditioning (a change of variables with the same feasible set; the
    relative margin is invariant under it): ``P = p~/h``, ``U = theta_N u~/h``,
    ``Z = theta_N z~``, ``Q = q~/((N-1) h)``, and the rows of ``Omega_i`` by the congruence
    ``diag((N-1) sqrt(h), sqrt(h))``; near the largest h all scaled unknowns are of order one.
    See docs/certificates.md ("The forms") for the Schur complements and the epigraph.
    ``co``'s constants ``a0``, ``b0`` are built in; its other numbers are parameters.
    """
    N = co.N
    K = 1 if symmetric else N
    e1, e2 = 1.0 - eps, 1.0 + eps
    prm: dict[str, cp.Parameter] = {}
    c = cp.Variable(name="c") if c_var else None
    b0c = co.b0[:1] if symmetric else co.b0
    tau_m, tau_s = _param(prm, "tau_m"), _param(prm, "tau_s")
    k14, k23 = _param(prm, "k14"), _param(prm, "k23")
    rm = cp.Variable(name="R_m", nonneg=True)
    rs = cp.Variable(K, name="R_s", nonneg=True)
    names: dict[str, Any] = {"R_m": rm, "R_s": rs}
    cons: list[Any] = []
    if c_var:  # |a0 + c| = -(a0 + c) on the feasible set (the (1,1) entry must be < 0)
        a0: Any = e1 * (co.a0 + c)
        b0: Any = e1 * (b0c + c)
        cons += [co.a0 + c <= 0, b0c + c <= 0]
    else:
        a0 = co.a0 + eps * abs(co.a0)
        b0 = b0c + eps * np.abs(b0c)
    m11 = a0 + e2 * tau_m * rm
    hp: Any = 0.0
    th, n1 = (lemma1_theta(N), float(N - 1)) if N >= 2 else (math.nan, 0.0)
    if N >= 2:
        b16s, omp = _param(prm, "b16s"), _param(prm, "omp")
        p, u, z, q = (cp.Variable(K, name=s, nonneg=True) for s in ("P", "U", "Z", "Q"))
        w = cp.Variable(K, name="w")
        names.update({"P": p, "U": u, "Z": z, "Q": q})
        if with_omega:  # Omega_i + eps D <= 0, eq. (LMI_v), rows scaled by congruence
            cons.append(_nsd2(-e1 * q + e2 * n1 * n1 * th * u, q, -e1 * p + e2 * q / n1, K))
        cons.append(e2 * z <= e1 * u)  # block 55: -(h U_j - Z_j) + eps (h U_j + Z_j) <= 0
        # epigraph w_j >= (N-1) b16^2 / ((1-eps)(1-p_s) Z_j), Z_j = theta z~_j
        cons.append(_psd2(w, b16s, e1 * omp * z, K))
        if symmetric:
            others: Any = w
        else:  # one shared sum keeps the constraint matrix sparse (O(N) nonzeros)
            S = cp.Variable(name="S")
            cons.append(S == cp.sum(w))
            others = (S - w) / n1
        m11 = m11 + others
        hp = p  # h P = p~
    if not with_omega:  # diagnosis only: a box keeps the (unbounded) set away from infinity
        cons += [v <= _box(co) for v in names.values()]
    cons.append(_nsd2(m11, k14, -e1 * tau_s * rs, K))  # Schur complement of {1,4,6}
    cons.append(_nsd2(b0 + e2 * (tau_s * rs + hp), k23, -e1 * tau_m * rm, K))  # {2,3}
    prob = cp.Problem(cp.Maximize(c) if c_var else cp.Minimize(0), cons)

    def values(co: _Coef) -> dict[str, Any]:
        v: dict[str, Any] = {"tau_m": co.tau_m, "tau_s": co.tau_s, "k14": co.k14, "k23": co.k23}
        if N >= 2:
            v.update(b16s=co.b16 * math.sqrt(n1 / th), omp=co.omp)
        return v

    def read(co: _Coef) -> dict:
        h = co.h
        scale = {"P": 1.0 / h, "U": th / h, "Z": th, "Q": 1.0 / (n1 * h)} if N >= 2 else {}
        out: dict[str, Any] = {}
        for k, var in names.items():
            val = np.asarray(var.value, dtype=float) * scale.get(k, 1.0)
            out[k] = float(val.reshape(-1)[0]) if symmetric or k == "R_m" else val.copy()
        return out

    return ConicForm(prob, prm, c, values, read)


def _blkdiag(blocks: list[Any], n: int) -> Any:
    k = len(blocks)
    zero = np.zeros((n, n))
    return cp.bmat([[blocks[a] if a == b else zero for b in range(k)] for a in range(k)])


def build_literal(co: _Coef, theorem: int, eps: float, n: int, c_var: bool,
                  with_omega: bool = True) -> ConicForm:
    """The paper's block matrices with ``n x n`` unknowns (``n = 1``: method "scalar"),
    each imposed as ``M + eps D <= 0`` (relative margin, module docstring). ``co``'s
    constants ``a0``, ``b0`` are built in; its other numbers are parameters."""
    N = co.N
    eye = np.eye(n)
    prm: dict[str, cp.Parameter] = {}
    c = cp.Variable(name="c") if c_var else None
    for name in ("tau_m", "tau_s", "k14", "k23", "b16", "omp", "tau_m_D", "tau_s_D", "h_D",
                 "h_55"):
        _param(prm, name)

    def sym(name: str) -> cp.Variable:
        return cp.Variable((n, n), symmetric=True, name=name)

    Rm = sym("R_m")
    Rs = [sym(f"R_s{i + 1}") for i in range(N)]
    allv: dict[str, Any] = {"R_m": Rm, "R_s": Rs}
    if N >= 2:
        for k in ("P", "U", "Z", "Q"):
            allv[k] = [sym(f"{k}{i + 1}") for i in range(N)]
    cons = [v >> 0 for v in [Rm, *Rs] + sum((allv[k] for k in ("P", "U", "Z", "Q")
                                               if k in allv), [])]
    if c_var:
        a0, abs_a0 = (co.a0 + c) * eye, -(co.a0 + c) * eye
        cons.append(co.a0 + c <= 0)
    else:
        a0, abs_a0 = co.a0 * eye, abs(co.a0) * eye
    for i in range(N):
        if c_var:
            b0, abs_b0 = (co.b0[i] + c) * eye, -(co.b0[i] + c) * eye
            cons.append(co.b0[i] + c <= 0)
        else:
            b0, abs_b0 = co.b0[i] * eye, abs(co.b0[i]) * eye
        cons.append(_slave_block(N, prm, allv, i, a0, abs_a0, b0, abs_b0, eps, n) << 0)
        if N >= 2 and with_omega:
            Q, U_, P = allv["Q"][i], allv["U"][i], allv["P"][i]
            Om = cp.bmat([[-(1 - eps) * Q / (N - 1) + (1 + eps) * U_, Q],
                          [Q, -(1 - eps) * P + (1 + eps) * Q]])
            cons.append(Om << 0)
    if not with_omega:
        big = _box(co)
        cons += [v << big * eye for v in [Rm, *Rs] + sum((allv[k] for k in ("P", "U", "Z")
                                                          if k in allv), [])]
    prob = cp.Problem(cp.Maximize(c) if c_var else cp.Minimize(0), cons)

    def values(co: _Coef) -> dict[str, Any]:
        # a coefficient that is a sum (an entry of M plus its margin eps D) is one parameter
        # holding the sum: cvxpy would otherwise merge e.g. (1 + eps) before multiplying
        # by tau_m, a rounding the solver notices near the boundary
        return {"tau_m": co.tau_m, "tau_s": co.tau_s, "k14": co.k14, "k23": co.k23,
                "b16": co.b16, "omp": co.omp, "tau_m_D": co.tau_m + eps * co.tau_m,
                "tau_s_D": co.tau_s + eps * co.tau_s, "h_D": co.h + eps * co.h,
                "h_55": -co.h + eps * co.h}

    extract = _extractor(allv, n)
    # n > 1: cvxpy's parametrized map sums the halves of each symmetric unknown's entries in
    # another order than its direct canonicalisation (1-ulp differences in the data, seen to
    # turn Clarabel's infeasibility certificates near the boundary into numerical errors):
    # those forms are canonicalised anew at each solve, as the scalar forms' data is
    # bit-identical either way
    return ConicForm(prob, prm, c, values, lambda co: extract(), dpp=n == 1)


def _slave_block(N: int, prm: dict[str, cp.Parameter], allv: dict[str, Any], i: int, a0,
                 abs_a0, b0, abs_b0, eps: float, n: int):
    """Slave i's block matrix (Ξ_i or Π_i, eqs. (lmi_c), (lmi_e)) with the margin on its
    diagonal blocks, ``M + eps D`` (symmetric by construction: symmetric blocks, mirrored)."""
    eye = np.eye(n)
    zero = np.zeros((n, n))
    tau_m, tau_s = prm["tau_m"], prm["tau_s"]
    Rm, Rs = allv["R_m"], allv["R_s"]
    others = [j for j in range(N) if j != i]
    M = len(others)
    hp = prm["h_D"] * allv["P"][i] if N >= 2 else zero  # (h + eps h) P_i
    # diagonal blocks with the margin: M_kk + eps D_kk
    g11 = a0 + prm["tau_m_D"] * Rm + eps * abs_a0
    g22 = b0 + prm["tau_s_D"] * Rs[i] + hp + eps * abs_b0
    rows = [
        [g11, zero, zero, prm["k14"] * eye],
        [zero, g22, prm["k23"] * eye, zero],
        [zero, prm["k23"] * eye, -(1 - eps) * tau_m * Rm, zero],
        [prm["k14"] * eye, zero, zero, -(1 - eps) * tau_s * Rs[i]],
    ]
    if M:
        b16 = prm["b16"] * np.kron(np.ones((1, M)), eye)
        zr = np.zeros((n, M * n))
        rows[0] += [zr, b16]
        for r in rows[1:]:
            r += [zr, zr]
        U, Z = allv["U"], allv["Z"]
        # -(h U_j - Z_j) + eps (h U_j + Z_j)
        d5 = _blkdiag([prm["h_55"] * U[j] + Z[j] + eps * Z[j] for j in others], n)
        d6 = _blkdiag([-(1 - eps) * prm["omp"] * Z[j] for j in others], n)
        zz = np.zeros((M * n, M * n))
        rows.append([zr.T, zr.T, zr.T, zr.T, d5, zz])
        rows.append([b16.T, zr.T, zr.T, zr.T, zz, d6])
    return cp.bmat(rows)


def _extractor(allv: dict[str, Any], n: int):
    """A function that reads the solved unknowns (symmetrized; scalars when ``n = 1``)."""

    def extract() -> dict:
        out: dict[str, Any] = {}
        for k, v in allv.items():
            vals = [np.asarray(x.value, dtype=float) for x in (v if isinstance(v, list) else [v])]
            vals = [0.5 * (x + x.T) for x in vals]
            arr = np.array(vals)
            if n == 1:
                arr = arr.reshape(-1)
                out[k] = float(arr[0]) if k == "R_m" else arr
            else:
                out[k] = arr[0] if k == "R_m" else arr
        return out

    return extract

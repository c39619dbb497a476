"""The conic (cvxpy) forms of the margined LMIs of :mod:`smms.certify.lmis`.

* :func:`build_fast` — ``"reduced"`` (an SOCP linear in N) and ``"symmetric"`` (identical
  slaves, independent of N): Schur complements of the blocks 3, 4, 6 and one epigraph scalar
  per slave, every constraint a 2x2 LMI (a 3-dimensional second-order cone);
* :func:`build_literal` — ``"scalar"`` (n = 1) and ``"full"`` (``n x n`` unknowns): the paper's
  block matrices literally.

Every strict inequality ``M < 0`` is imposed as ``M + eps D <= 0`` (relative margin, the
magnitude matrix ``D`` of :mod:`smms.certify.lmis`). Each builder returns ``(problem, extract, c)``:
the cvxpy problem, a function returning the solved unknowns (scalars, arrays (N,) or matrices,
as :func:`smms.certify.lmis.assemble_lmis` takes them) and the variable ``c`` of ``max_c`` (or
None).

References
----------
Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e); derivations in
docs/certificates.md ("The forms").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import cvxpy as cp
import numpy as np

from smms.certify.lmis import Design, _coef, lemma1_theta

__all__ = ["build_fast", "build_literal"]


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


_Built = tuple[cp.Problem, Callable[[], dict], Any]


def build_fast(design: Design, theorem: int, eps: float, symmetric: bool, c_var: bool,
               with_omega: bool = True) -> _Built:
    """Reduced (linear in N) or symmetric (independent of N) SOCP, relative margin ``eps``.

    Unknowns are scaled for conditioning (a change of variables with the same feasible set; the
    relative margin is invariant under it): ``P = p~/h``, ``U = theta_N u~/h``,
    ``Z = theta_N z~``, ``Q = q~/((N-1) h)``, and the rows of ``Omega_i`` by the congruence
    ``diag((N-1) sqrt(h), sqrt(h))``; near the largest h all scaled unknowns are of order one.
    See docs/certificates.md ("The forms") for the Schur complements and the epigraph.
    """
    N = design.N
    K = 1 if symmetric else N
    co = _coef(design, theorem, with_c=not c_var)
    e1, e2 = 1.0 - eps, 1.0 + eps
    c = cp.Variable(name="c") if c_var else None
    b0c = co.b0[:1] if symmetric else co.b0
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
    m11 = a0 + e2 * co.tau_m * rm
    hp: Any = 0.0
    scale: dict[str, float] = {}
    if N >= 2:
        th, n1, h = lemma1_theta(N), float(N - 1), co.h
        scale = {"P": 1.0 / h, "U": th / h, "Z": th, "Q": 1.0 / (n1 * h)}
        p, u, z, q = (cp.Variable(K, name=s, nonneg=True) for s in ("P", "U", "Z", "Q"))
        w = cp.Variable(K, name="w")
        names.update({"P": p, "U": u, "Z": z, "Q": q})
        if with_omega:  # Omega_i + eps D <= 0, eq. (LMI_v), rows scaled by congruence
            cons.append(_nsd2(-e1 * q + e2 * n1 * n1 * th * u, q, -e1 * p + e2 * q / n1, K))
        cons.append(e2 * z <= e1 * u)  # block 55: -(h U_j - Z_j) + eps (h U_j + Z_j) <= 0
        # epigraph w_j >= (N-1) b16^2 / ((1-eps)(1-p_s) Z_j), Z_j = theta z~_j
        cons.append(_psd2(w, co.b16 * math.sqrt(n1 / th), e1 * co.omp * z, K))
        if symmetric:
            others: Any = w
        else:  # one shared sum keeps the constraint matrix sparse (O(N) nonzeros)
            S = cp.Variable(name="S")
            cons.append(S == cp.sum(w))
            others = (S - w) / n1
        m11 = m11 + others
        hp = p  # h P = p~
    if not with_omega:  # diagnosis only: a box keeps the (unbounded) set away from infinity
        big = 1e6 * (1.0 + abs(co.a0) + float(np.abs(co.b0).max()))
        cons += [v <= big for v in names.values()]
    cons.append(_nsd2(m11, co.k14, -e1 * co.tau_s * rs, K))  # Schur complement of {1,4,6}
    cons.append(_nsd2(b0 + e2 * (co.tau_s * rs + hp), co.k23, -e1 * co.tau_m * rm, K))  # {2,3}
    prob = cp.Problem(cp.Maximize(c) if c_var else cp.Minimize(0), cons)

    def extract() -> dict:
        out: dict[str, Any] = {}
        for k, v in names.items():
            val = np.asarray(v.value, dtype=float) * scale.get(k, 1.0)
            out[k] = float(val.reshape(-1)[0]) if symmetric or k == "R_m" else val.copy()
        return out

    return prob, extract, c


def _blkdiag(blocks: list[Any], n: int) -> Any:
    k = len(blocks)
    zero = np.zeros((n, n))
    return cp.bmat([[blocks[a] if a == b else zero for b in range(k)] for a in range(k)])


def build_literal(design: Design, theorem: int, eps: float, n: int, c_var: bool,
                  with_omega: bool = True) -> _Built:
    """The paper's block matrices with ``n x n`` unknowns (``n = 1``: method "scalar"),
    each imposed as ``M + eps D <= 0`` (relative margin, module docstring)."""
    N = design.N
    co = _coef(design, theorem, with_c=not c_var)
    eye = np.eye(n)
    c = cp.Variable(name="c") if c_var else None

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
        cons.append(_slave_block(design, co, allv, i, a0, abs_a0, b0, abs_b0, eps, n) << 0)
        if N >= 2 and with_omega:
            Q, U_, P = allv["Q"][i], allv["U"][i], allv["P"][i]
            Om = cp.bmat([[-(1 - eps) * Q / (N - 1) + (1 + eps) * U_, Q],
                          [Q, -(1 - eps) * P + (1 + eps) * Q]])
            cons.append(Om << 0)
    if not with_omega:
        big = 1e6 * (1.0 + abs(co.a0) + float(np.abs(co.b0).max()))
        cons += [v << big * eye for v in [Rm, *Rs] + sum((allv[k] for k in ("P", "U", "Z")
                                                          if k in allv), [])]
    prob = cp.Problem(cp.Maximize(c) if c_var else cp.Minimize(0), cons)
    return prob, _extractor(allv, n), c


def _slave_block(design: Design, co, allv: dict[str, Any], i: int, a0, abs_a0, b0, abs_b0,
                 eps: float, n: int):
    """Slave i's block matrix (Ξ_i or Π_i, eqs. (lmi_c), (lmi_e)) with the margin on its
    diagonal blocks, ``M + eps D`` (symmetric by construction: symmetric blocks, mirrored)."""
    N = design.N
    eye = np.eye(n)
    zero = np.zeros((n, n))
    Rm, Rs = allv["R_m"], allv["R_s"]
    others = [j for j in range(N) if j != i]
    M = len(others)
    hp = design.h * allv["P"][i] if N >= 2 else zero
    # diagonal blocks with the margin: M_kk + eps D_kk
    g11 = a0 + co.tau_m * Rm + eps * (abs_a0 + co.tau_m * Rm)
    g22 = b0 + co.tau_s * Rs[i] + hp + eps * (abs_b0 + co.tau_s * Rs[i] + hp)
    rows = [
        [g11, zero, zero, co.k14 * eye],
        [zero, g22, co.k23 * eye, zero],
        [zero, co.k23 * eye, -(1 - eps) * co.tau_m * Rm, zero],
        [co.k14 * eye, zero, zero, -(1 - eps) * co.tau_s * Rs[i]],
    ]
    if M:
        b16 = np.kron(np.ones((1, M)), co.b16 * eye)
        zr = np.zeros((n, M * n))
        rows[0] += [zr, b16]
        for r in rows[1:]:
            r += [zr, zr]
        U, Z = allv["U"], allv["Z"]
        d5 = _blkdiag([-(co.h * U[j] - Z[j]) + eps * (co.h * U[j] + Z[j]) for j in others], n)
        d6 = _blkdiag([-(1 - eps) * co.omp * Z[j] for j in others], n)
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


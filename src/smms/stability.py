"""LMI certificates of Lemma 1, Theorem 1 and Theorem 2, exact reductions and design searches.

The paper's stability conditions are checked for a master and ``N`` (possibly different) slaves:

* Lemma 1, eq. (LMI_v): ``Omega_i < 0`` (TOD weights ``Q_i``; needed for ``N >= 2`` only);
* Theorem 1, eq. (lmi_c): ``Xi_i < 0`` and ``kappa_z > sigma_z`` (event-triggered control);
* Theorem 2, eq. (lmi_e): ``Pi_i < 0`` (event-triggered communication).

All LMIs share the unknowns ``R_m, R_si, P_i, U_i, Z_i, Q_i`` (``Xi_i`` and ``Pi_i`` also contain
``U_j, Z_j`` of every other slave ``j != i``).  Strict inequalities are imposed with an explicit
margin ``eps`` (``margin``): ``Omega_i + eps I <= 0``, ``Xi_i + eps I <= 0`` (``Pi_i`` alike) and
``X - eps I >= 0`` for every unknown ``X``.  Every certificate is re-checked by the eigenvalues of
the assembled numeric matrices (``Certificate.margin`` is the largest of them; negative when
certified).  ``docs/certificates.md`` gives the arguments for the exact reductions:

* ``"full"``: ``n x n`` matrix unknowns, the paper's block matrices literally;
* ``"scalar"``: scalar unknowns ``X = x I`` (exact: the constant blocks are multiples of ``I``, so
  averaging a solution over the orthogonal group gives a scalar one), literal block matrices of
  size ``2(N-1) + 4`` per ``i``;
* ``"reduced"``: scalar unknowns with the diagonal blocks 3, 4, 6 eliminated by Schur complements;
  the sums ``sum_{j != i} (beta_m h/2)^2 / ((1-p_s) z_j - eps)`` are written with one epigraph
  scalar per slave, so every constraint is a 2x2 LMI (a 3-dimensional second-order cone) and the
  problem is linear in ``N`` (an SOCP);
* ``"symmetric"``: identical slaves, permutation-symmetric solution: five 2x2 LMIs, independent
  of ``N``.

Notation
--------
=====================  ===========================  ============================================
paper                  code                         meaning
=====================  ===========================  ============================================
N                      ``N``                        number of slaves
alpha_m, alpha_si      ``alpha_m``, ``alpha_s``     virtual-system damping
beta_m, beta_si        ``beta_m``, ``beta_s``       virtual-system coupling
d_j, p_j (j = m, s)    ``d_m, d_s``, ``p_m, p_s``   delay bound, delay-rate bound (< 1)
h                      ``h``                        maximum transmission interval (Assumption 1)
h_M^j = h + d_j        ``tau_m, tau_s`` (Thm 1)     bound of D_j, eq. (D); Thm 2 uses ``d_j``
c_m, c_si              ``c_m``, ``c_s``             communication-trigger constants (Thm 2)
kappa_z, gamma_z       ``kappa``, ``sigma``         controller gain, control-trigger constant
R_m, R_si, P_i, ...    ``R_m, R_s, P, U, Z, Q``     LMI unknowns (scalar forms: ``X = x I``)
epsilon (strictness)   ``margin``, ``eps``          explicit margin of every strict inequality
=====================  ===========================  ============================================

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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

__all__ = [
    "METHODS",
    "Certificate",
    "Design",
    "SearchResult",
    "assemble_lmis",
    "certify",
    "lemma1_theta",
    "lmi_margin",
    "max_c",
    "max_delay",
    "max_h",
]

METHODS = ("auto", "symmetric", "reduced", "scalar", "full")
_SOLVERS = {"clarabel": cp.CLARABEL, "scs": cp.SCS}
_SOLVER_OPTS: dict[str, dict[str, Any]] = {
    "clarabel": {},
    "scs": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 50_000},
}


# --------------------------------------------------------------------------------------------
# input


def _vec(name: str, value: Any, length: int, *, positive: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(length, float(arr))
    if arr.shape != (length,):
        raise ValueError(f"{name}: expected a scalar or shape ({length},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: values must be finite")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name}: values must be > 0")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Design:
    """Everything the LMIs need; per-slave arrays have length ``N``.

    Parameters
    ----------
    N : int
        Number of slaves (>= 1).
    alpha_m, beta_m : float
        Master virtual-system damping and coupling (> 0).
    alpha_s, beta_s : array_like, shape (N,)
        Slave damping and coupling (> 0); scalars are broadcast.
    d_m, d_s : float
        Forward / backward delay bounds (>= 0), Assumption 2.
    p_m, p_s : float
        Delay-rate bounds in [0, 1). ``p_m`` does not enter the LMIs (only ``p_s`` does).
    h : float
        Maximum transmission interval (> 0), Assumption 1.
    c_m : float, optional
        Master communication-trigger constant (Theorem 2).
    c_s : array_like, shape (N,), optional
        Slave communication-trigger constants (Theorem 2); default 0.
    kappa, sigma : array_like, shape (N+1,), optional
        Controller gains and control-trigger constants (master first) for ``kappa > sigma`` in
        Theorem 1. When omitted that condition is reported as not checked.
    n : int, optional
        Number of joints; only the ``"full"`` method uses it.

    References
    ----------
    Assumptions 1-2; Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """

    N: int
    alpha_m: float
    beta_m: float
    alpha_s: np.ndarray
    beta_s: np.ndarray
    d_m: float
    d_s: float
    p_m: float
    p_s: float
    h: float
    c_m: float = 0.0
    c_s: np.ndarray | None = None
    kappa: np.ndarray | None = None
    sigma: np.ndarray | None = None
    n: int = 2

    def __post_init__(self) -> None:
        N = self.N
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
            raise ValueError(f"N: must be a positive integer, got {N!r}")
        set_ = object.__setattr__
        set_(self, "N", int(N))
        for name in ("alpha_m", "beta_m", "d_m", "d_s", "p_m", "p_s", "h", "c_m"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"{name}: must be finite, got {v!r}")
            set_(self, name, v)
        for name in ("alpha_m", "beta_m", "h"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("d_m", "d_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: delay bound must be >= 0, got {getattr(self, name)!r}")
        for name in ("p_m", "p_s"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name}: delay-rate bound must be in [0, 1), "
                                 f"got {getattr(self, name)!r}")
        set_(self, "alpha_s", _vec("alpha_s", self.alpha_s, N, positive=True))
        set_(self, "beta_s", _vec("beta_s", self.beta_s, N, positive=True))
        set_(self, "c_s", _vec("c_s", 0.0 if self.c_s is None else self.c_s, N))
        for name in ("kappa", "sigma"):
            v = getattr(self, name)
            if v is not None:
                set_(self, name, _vec(name, v, N + 1, positive=True))
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"n: must be a positive integer, got {self.n!r}")
        set_(self, "n", int(self.n))

    @classmethod
    def identical(
        cls, N: int, alpha_m: float, alpha_s: float, beta_m: float, beta_s: float,
        d_m: float, d_s: float, p_m: float, p_s: float, h: float, c_m: float = 0.0,
        c_s: float = 0.0, kappa: float | None = None, sigma: float | None = None, n: int = 2,
    ) -> Design:
        """Design with ``N`` identical slaves (scalars broadcast to per-slave arrays)."""
        return cls(N=N, alpha_m=alpha_m, beta_m=beta_m, alpha_s=alpha_s, beta_s=beta_s,
                   d_m=d_m, d_s=d_s, p_m=p_m, p_s=p_s, h=h, c_m=c_m, c_s=c_s,
                   kappa=kappa, sigma=sigma, n=n)

    def replace(self, **kw: Any) -> Design:
        """Copy with some fields replaced (validated again; scalars broadcast)."""
        return dataclasses.replace(self, **kw)

    @property
    def homogeneous(self) -> bool:
        """True when all slaves have the same ``alpha_s``, ``beta_s`` and ``c_s``."""
        return all(bool(np.all(a == a[0])) for a in (self.alpha_s, self.beta_s, self.c_s))

    def to_dict(self) -> dict:
        """JSON-safe dictionary."""
        return {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}


# --------------------------------------------------------------------------------------------
# results


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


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
        Largest eigenvalue of the assembled numeric matrices ``Omega_i``, ``Xi_i``/``Pi_i`` and
        ``-X`` for every unknown ``X`` (negative when certified; NaN without a candidate point).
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

    ``value`` is certified (``certificate`` is the certificate at it), ``bracket[1]`` is not
    certified and ``tol = bracket[1] - bracket[0]``. ``value`` is NaN when even the lower end of
    the search interval is not certified; ``bracket == (hi, hi)`` when the upper end is.
    """

    value: float
    certificate: Certificate
    tol: float
    bracket: tuple[float, float]
    evaluations: int
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-safe dictionary."""
        return {
            "value": _jsonable(self.value),
            "certificate": self.certificate.to_dict(),
            "tol": _jsonable(self.tol),
            "bracket": _jsonable(list(self.bracket)),
            "evaluations": self.evaluations,
            "notes": list(self.notes),
        }


# --------------------------------------------------------------------------------------------
# numeric data of the LMIs


@dataclass(frozen=True)
class _Coef:
    """Numbers of Xi_i / Pi_i for scalar unknowns (see the module docstring)."""

    N: int
    tau_m: float  # coefficient of R_m in (1,1) and -(3,3): h_M^m (Thm 1) or d_m (Thm 2)
    tau_s: float  # coefficient of R_si in (2,2) and -(4,4): h_M^s or d_s
    a0: float  # constant of (1,1)
    b0: np.ndarray  # constant of (2,2), per slave
    k14: float
    k23: float
    b16: float  # entries of Xi^{16}
    h: float
    omp: float  # 1 - p_s


def _coef(design: Design, theorem: int, with_c: bool = True) -> _Coef:
    """Coefficients of eq. (lmi_c) (theorem 1) or eq. (lmi_e) (theorem 2)."""
    bm = design.beta_m
    ratio = bm * design.alpha_s / design.beta_s
    if theorem == 1:
        tau_m, tau_s = design.h + design.d_m, design.h + design.d_s
        a0 = -design.alpha_m
        b0 = -ratio
    else:
        tau_m, tau_s = design.d_m, design.d_s
        a0 = -design.alpha_m + bm / 2 + (design.c_m if with_c else 0.0)
        b0 = -ratio + bm / 2 + (design.c_s if with_c else 0.0)
    return _Coef(N=design.N, tau_m=tau_m, tau_s=tau_s, a0=a0, b0=np.asarray(b0, dtype=float),
                 k14=-bm * tau_s / 2, k23=-bm * tau_m / 2, b16=bm * design.h / 2,
                 h=design.h, omp=1.0 - design.p_s)


def lemma1_theta(N: int) -> float:
    """Exact bound of Lemma 1 for scalar unknowns: ``Omega_i < 0`` for some ``q_i > 0`` iff
    ``0 < u_i < theta_N p_i`` with ``theta_N = (sqrt(N/(N-1)) - 1)^2`` (margin-free).

    References
    ----------
    Lemma 1, eq. (LMI_v); derivation in docs/certificates.md.
    """
    if N < 2:
        raise ValueError("Lemma 1 needs N >= 2")
    a = 1.0 / (N - 1)
    return (a / (math.sqrt(1.0 + a) + 1.0)) ** 2  # = (sqrt(1+a) - 1)^2, without cancellation


# --------------------------------------------------------------------------------------------
# literal numeric matrices and the eigenvalue re-check


def _as_matrices(unknowns: dict, N: int) -> tuple[dict[str, np.ndarray], int]:
    """Unknowns as matrices: ``R_m`` (n,n), the others (N,n,n); scalars become 1x1."""
    Rm = np.asarray(unknowns["R_m"], dtype=float)
    n = 1 if Rm.ndim == 0 else Rm.shape[0]
    out = {"R_m": Rm.reshape(n, n)}
    for k in ("R_s", "P", "U", "Z", "Q"):
        if k not in unknowns:
            continue
        v = np.asarray(unknowns[k], dtype=float)
        if n == 1:
            v = np.broadcast_to(v.reshape(-1), (N,)).reshape(N, 1, 1)
        elif v.ndim == 2:
            v = np.broadcast_to(v, (N, n, n))
        out[k] = v
    return out, n


def assemble_lmis(design: Design, unknowns: dict, theorem: int = 1) -> dict[str, list[np.ndarray]]:
    """Assemble the literal numeric matrices of the paper for given unknowns.

    Parameters
    ----------
    design : Design
    unknowns : dict
        ``R_m, R_s, P, U, Z, Q`` as scalars/arrays (N,) (scalar unknowns ``X = x I``, assembled
        with ``n = 1``: the eigenvalues of ``X (x) I_n`` are the same) or as matrices.
    theorem : {1, 2}

    Returns
    -------
    dict
        ``"Omega"`` (N matrices, empty for N = 1), ``"Xi"`` (theorem 1) or ``"Pi"`` (theorem 2)
        (N matrices of size ``n(2(N-1)+4)``), ``"unknowns"`` (every unknown, as matrices).

    References
    ----------
    Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """
    co = _coef(design, theorem)
    N = design.N
    U_, n = _as_matrices(unknowns, N)
    eye = np.eye(n)
    Rm, Rs = U_["R_m"], U_["R_s"]
    omegas, xis = [], []
    for i in range(N):
        others = [j for j in range(N) if j != i]
        m = 4 + 2 * len(others)
        X = np.zeros((m * n, m * n))

        def put(a: int, b: int, blk: np.ndarray, X: np.ndarray = X) -> None:
            X[a * n:(a + 1) * n, b * n:(b + 1) * n] = blk
            if a != b:
                X[b * n:(b + 1) * n, a * n:(a + 1) * n] = blk.T

        hp = design.h * U_["P"][i] if N >= 2 else 0.0
        put(0, 0, co.a0 * eye + co.tau_m * Rm)
        put(0, 3, co.k14 * eye)
        put(1, 1, co.b0[i] * eye + co.tau_s * Rs[i] + hp)
        put(1, 2, co.k23 * eye)
        put(2, 2, -co.tau_m * Rm)
        put(3, 3, -co.tau_s * Rs[i])
        for k, j in enumerate(others):
            put(0, 4 + len(others) + k, co.b16 * eye)
            put(4 + k, 4 + k, -(co.h * U_["U"][j] - U_["Z"][j]))
            put(4 + len(others) + k, 4 + len(others) + k, -co.omp * U_["Z"][j])
        xis.append(X)
        if N >= 2:
            Q, Ui, P = U_["Q"][i], U_["U"][i], U_["P"][i]
            omegas.append(np.block([[-Q / (N - 1) + Ui, Q], [Q.T, -P + Q]]))
    pos = [Rm] + list(Rs)
    if N >= 2:
        for k in ("P", "U", "Z", "Q"):
            pos += list(U_[k])
    return {"Omega": omegas, ("Xi" if theorem == 1 else "Pi"): xis, "unknowns": pos}


def _dense_margin(design: Design, unknowns: dict, theorem: int) -> dict[str, float]:
    mats = assemble_lmis(design, unknowns, theorem)
    out = {}
    for key, lst in mats.items():
        if not lst:
            continue
        vals = [np.linalg.eigvalsh(0.5 * (A + A.T))[-1 if key != "unknowns" else 0] for A in lst]
        out[key] = float(max(vals)) if key != "unknowns" else -float(min(vals))
    return out


def _eig2max(m11: np.ndarray, m12: np.ndarray, m22: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of symmetric 2x2 matrices, computed without cancellation."""
    m11, m12, m22 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (m11, m12, m22)))
    half_tr = 0.5 * (m11 + m22)
    rad = np.hypot(0.5 * (m11 - m22), m12)
    big = half_tr + rad
    small = half_tr - rad
    det = m11 * m22 - m12 * m12
    with np.errstate(divide="ignore", invalid="ignore"):
        alt = np.where(small != 0, det / small, big)
    return np.where(half_tr < 0, alt, big)


def _arrow_lmax(a: np.ndarray, k14: float, d4: np.ndarray, b16: float, d6: np.ndarray
                ) -> np.ndarray:
    """Largest eigenvalue of each arrowhead block {1, 4, 6} of ``Xi_i`` (scalar unknowns).

    Block i: diagonal ``(a_i, d4_i, d6_j for j != i)``, first row ``(., k14, b16, ..., b16)``.
    The largest eigenvalue is the root of the secular equation
    ``f(l) = l - a_i - k14^2/(l - d4_i) - b16^2 sum_{j != i} 1/(l - d6_j)`` right of every pole;
    found by bisection (f is increasing there), vectorised over i, in chunks.
    """
    N = d4.shape[0]
    a = np.broadcast_to(np.asarray(a, dtype=float), (N,))
    if N >= 2:
        order = np.argsort(d6)
        top1, top2 = d6[order[-1]], d6[order[-2]]
        d6max_other = np.full(N, top1)
        d6max_other[order[-1]] = top2
    else:
        d6max_other = np.full(N, -np.inf)
    lo = np.maximum(np.maximum(a, d4), d6max_other)
    hi = lo + math.sqrt(k14 * k14 + (N - 1) * b16 * b16) + 1e-300
    chunk = max(1, int(4e6 // max(N, 1)))
    out = np.empty(N)
    for s in range(0, N, chunk):
        sl = slice(s, min(N, s + chunk))
        idx = np.arange(sl.start, sl.stop)
        L, H = lo[sl].copy(), hi[sl].copy()
        for _ in range(200):
            mid = 0.5 * (L + H)
            with np.errstate(divide="ignore", invalid="ignore"):
                f = mid - a[sl] - k14 * k14 / (mid - d4[sl])
                if N >= 2:
                    inv = 1.0 / (mid[:, None] - d6[None, :])
                    inv[np.arange(idx.size), idx] = 0.0
                    f = f - b16 * b16 * inv.sum(axis=1)
            pos = f > 0
            H = np.where(pos, mid, H)
            L = np.where(pos, L, mid)
            if np.all(H - L <= 4 * np.finfo(float).eps * np.maximum(1.0, np.abs(H))):
                break
        out[sl] = H
    return out


def lmi_margin(design: Design, unknowns: dict, theorem: int = 1, *, dense: bool | None = None
               ) -> dict[str, float]:
    """Largest eigenvalue of each family of assembled numeric matrices.

    For scalar unknowns the eigenvalues are computed exactly from the structure (``Xi_i`` is,
    after a permutation, ``blockdiag(B23_i, diag(z_j - h u_j), arrowhead_i)``); for identical
    unknowns the arrowhead reduces to a 3x3 matrix plus the eigenvalue ``-(1-p_s) z`` (multiplicity
    N-2). Matrix unknowns, or ``dense=True``, use the dense matrices of :func:`assemble_lmis`.

    Returns
    -------
    dict
        ``{"unknowns": -min eig of the unknowns, "Omega": ..., "Xi" or "Pi": ...}``; the
        certificate holds when every value is negative.

    References
    ----------
    Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """
    N = design.N
    scalar = np.ndim(unknowns["R_m"]) == 0
    if dense or not scalar:
        return _dense_margin(design, unknowns, theorem)
    co = _coef(design, theorem)
    rm = float(unknowns["R_m"])
    rs = np.broadcast_to(np.asarray(unknowns["R_s"], dtype=float), (N,))
    key = "Xi" if theorem == 1 else "Pi"
    sym = all(np.ndim(unknowns[k]) == 0 for k in unknowns) and np.all(co.b0 == co.b0[0])
    vals: list[float] = [rm, float(rs.min())]
    if N >= 2:
        p, u, z, q = (np.broadcast_to(np.asarray(unknowns[k], dtype=float), (N,))
                      for k in ("P", "U", "Z", "Q"))
        vals += [float(x.min()) for x in (p, u, z, q)]
        omega = float(_eig2max(-q / (N - 1) + u, q, -p + q).max())
        hp = co.h * p
    else:
        hp = 0.0
    b23 = _eig2max(co.b0 + co.tau_s * rs + hp, co.k23, -co.tau_m * rm)
    parts = [float(b23.max())]
    a = co.a0 + co.tau_m * rm
    if N == 1:
        parts.append(float(_eig2max(a, co.k14, -co.tau_s * rs).max()))
    else:
        parts.append(float((z - co.h * u).max()))  # block 5 (every j appears for some i)
        d6 = -co.omp * z
        if sym:
            c = co.b16 * math.sqrt(N - 1)
            M = np.array([[a, co.k14, c], [co.k14, -co.tau_s * rs[0], 0.0], [c, 0.0, d6[0]]])
            lm = float(np.linalg.eigvalsh(M)[-1])
            if N > 2:
                lm = max(lm, float(d6[0]))
            parts.append(lm)
        else:
            parts.append(float(_arrow_lmax(np.full(N, a), co.k14, -co.tau_s * rs, co.b16,
                                           d6).max()))
    out = {"unknowns": -min(vals), key: max(parts)}
    if N >= 2:
        out["Omega"] = omega
    return out


# --------------------------------------------------------------------------------------------
# cvxpy formulations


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


def _build_fast(design: Design, theorem: int, eps: float, symmetric: bool, c_var: bool,
                with_omega: bool = True) -> _Built:
    """Reduced (linear in N) or symmetric (independent of N) SOCP; see docs/certificates.md."""
    N = design.N
    K = 1 if symmetric else N
    co = _coef(design, theorem, with_c=not c_var)
    c = cp.Variable(name="c") if c_var else None
    a0 = co.a0 + c if c_var else co.a0
    b0 = (co.b0[:1] if symmetric else co.b0)
    b0 = b0 + c if c_var else b0
    rm = cp.Variable(name="R_m")
    rs = cp.Variable(K, name="R_s")
    cons = [rm >= eps, rs >= eps]
    names = {"R_m": rm, "R_s": rs}
    m11 = a0 + co.tau_m * rm + eps
    hp: Any = 0.0
    scale: dict[str, float] = {}
    if N >= 2:
        # Scaled unknowns (same feasible set, better conditioning for large N, h small):
        # U = theta ut, Z = h theta zt, Q = qt/(N-1); rows scaled by congruence.
        th = lemma1_theta(N)
        scale = {"U": th, "Z": co.h * th, "Q": 1.0 / (N - 1)}
        p, u, z, q, w = (cp.Variable(K, name=s) for s in ("P", "U", "Z", "Q", "w"))
        names.update({"P": p, "U": u, "Z": z, "Q": q})
        cons += [p >= eps, u >= eps / th, z >= eps / (co.h * th), q >= (N - 1) * eps]
        if with_omega:  # Omega_i + eps I <= 0, eq. (LMI_v); first row/column times (N-1)
            n1 = float(N - 1)
            cons.append(_nsd2(-q + n1 * n1 * th * u + n1 * n1 * eps, q, -p + q / n1 + eps, K))
        cons.append(z - u + eps / (co.h * th) <= 0)  # block 55: -(h U_j - Z_j) + eps <= 0
        # epigraph w_j >= (N-1) b16^2 / ((1-p_s) Z_j - eps); second row / sqrt(h theta)
        cons.append(_psd2(w, co.b16 * math.sqrt((N - 1) / (co.h * th)),
                          co.omp * z - eps / (co.h * th), K))
        if symmetric:
            others = w
        else:  # one shared sum keeps the constraint matrix sparse (O(N) nonzeros)
            S = cp.Variable(name="S")
            cons.append(S == cp.sum(w))
            others = (S - w) / (N - 1)
        m11 = m11 + others
        hp = co.h * p
    else:
        q = None
    if not with_omega:  # diagnosis only: a box keeps the (unbounded) set away from infinity
        cons += [v <= 1e6 / scale.get(k, 1.0) for k, v in names.items() if k != "Q"]
    cons.append(_nsd2(m11, co.k14, -co.tau_s * rs + eps, K))  # Schur of {1,4,6}
    cons.append(_nsd2(b0 + co.tau_s * rs + hp + eps, co.k23, -co.tau_m * rm + eps, K))  # {2,3}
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


def _build_literal(design: Design, theorem: int, eps: float, n: int, c_var: bool,
                   with_omega: bool = True) -> _Built:
    """The paper's block matrices with ``n x n`` unknowns (``n = 1``: method "scalar")."""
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
    cons = []
    for v in [Rm, *Rs] + sum((allv[k] for k in ("P", "U", "Z", "Q") if k in allv), []):
        cons.append(v - eps * eye >> 0)
    a0 = co.a0 * eye + (c * eye if c_var else 0)
    for i in range(N):
        others = [j for j in range(N) if j != i]
        M = len(others)
        b0 = co.b0[i] * eye + (c * eye if c_var else 0)
        hp = design.h * allv["P"][i] if N >= 2 else 0
        Z = np.zeros
        rows = [
            [a0 + co.tau_m * Rm, Z((n, n)), Z((n, n)), co.k14 * eye],
            [Z((n, n)), b0 + co.tau_s * Rs[i] + hp, co.k23 * eye, Z((n, n))],
            [Z((n, n)), co.k23 * eye, -co.tau_m * Rm, Z((n, n))],
            [co.k14 * eye, Z((n, n)), Z((n, n)), -co.tau_s * Rs[i]],
        ]
        if M:
            b16 = np.kron(np.ones((1, M)), co.b16 * eye)
            zr = Z((n, M * n))
            rows[0] += [zr, b16]
            for r in rows[1:]:
                r += [zr, zr]
            d5 = _blkdiag([-(co.h * allv["U"][j] - allv["Z"][j]) for j in others], n)
            d6 = _blkdiag([-co.omp * allv["Z"][j] for j in others], n)
            zz = Z((M * n, M * n))
            rows.append([zr.T, zr.T, zr.T, zr.T, d5, zz])
            rows.append([b16.T, zr.T, zr.T, zr.T, zz, d6])
        X = cp.bmat(rows)
        cons.append(X + eps * np.eye(X.shape[0]) << 0)
        if N >= 2 and with_omega:
            Q, U, P = allv["Q"][i], allv["U"][i], allv["P"][i]
            Om = cp.bmat([[-Q / (N - 1) + U, Q], [Q, -P + Q]])
            cons.append(Om + eps * np.eye(2 * n) << 0)
    prob = cp.Problem(cp.Maximize(c) if c_var else cp.Minimize(0), cons)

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

    return prob, extract, c


def _resolve_method(design: Design, method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if method == "auto":
        return "symmetric" if design.homogeneous else "reduced"
    if method == "symmetric" and not design.homogeneous:
        raise ValueError("method 'symmetric' needs identical slaves (alpha_s, beta_s, c_s equal)")
    return method


def _build(design: Design, theorem: int, method: str, eps: float, c_var: bool = False,
           with_omega: bool = True) -> _Built:
    if method in ("symmetric", "reduced"):
        return _build_fast(design, theorem, eps, method == "symmetric", c_var, with_omega)
    return _build_literal(design, theorem, eps, design.n if method == "full" else 1, c_var,
                          with_omega)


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
        prob, extract, cv = _build(design, theorem, method, eps, c_var, with_omega)
        with warnings.catch_warnings():  # inaccurate solutions are handled via the status
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=_SOLVERS[solver], **_SOLVER_OPTS[solver])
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
    """Lemma 1 alone (margin eps): explicit point, scaled, verified by eigenvalues."""
    if N < 2:
        return "not needed"
    a = 1.0 / (N - 1)
    p0, u0 = 1.0, 0.5 * lemma1_theta(N)
    q0 = (a * p0 + u0) / (2 * (a + 1))  # maximiser of det(-Omega) over q
    mu = float(_eig2max(-a * q0 + u0, q0, -p0 + q0))
    if not mu < 0:
        return "unknown"
    t = 2.0 * max(eps / -mu, eps / min(p0, u0, q0))
    lam = float(_eig2max(t * (-a * q0 + u0) + eps, t * q0, t * (-p0 + q0) + eps))
    return "feasible" if lam <= 0 else "unknown"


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
        ``eps`` of every strict inequality: ``LMI + eps I <= 0``, ``X - eps I >= 0``.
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
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin > 0):
        raise ValueError(f"margin: must be a finite number > 0, got {margin!r}")
    m = _resolve_method(design, method)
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
        if design.N >= 2:
            qs = np.asarray(unk["Q"], dtype=float)
            if qs.ndim == 0:
                qs = np.full(design.N, float(qs))
            elif qs.ndim == 3:
                qs = np.trace(qs, axis1=1, axis2=2) / qs.shape[1]
            Q = qs / qs.max()
        else:
            Q = np.ones(1)
    else:
        unk, Q = {}, None
        if not reason:
            if st == "infeasible":
                reason = _diagnose(design, theorem, float(margin), solver) if diagnose \
                    else "infeasible (" + att.detail + ")"
            else:
                reason = "solver inconclusive: " + "; ".join(notes)
    return Certificate(theorem=theorem, feasible=st == "feasible", status=st, lemma1=lemma1,
                       margin=float(lmax), method=m, solver=label,
                       solve_time_s=time.perf_counter() - t0, Q=Q, unknowns=unk, reason=reason,
                       notes=notes)


# --------------------------------------------------------------------------------------------
# design searches


def _bisect(fn: Callable[[float], Certificate], lo: float, hi: float, rtol: float
            ) -> SearchResult:
    if not (0 <= lo < hi and rtol > 0):
        raise ValueError(f"need 0 <= lo < hi and rtol > 0, got lo={lo}, hi={hi}, rtol={rtol}")
    evals = 1
    c_lo = fn(lo)
    if not c_lo.feasible:
        return SearchResult(math.nan, c_lo, math.nan, (math.nan, lo), evals,
                            [f"not certified at the lower end {lo:g}"])
    evals += 1
    c_hi = fn(hi)
    if c_hi.feasible:
        return SearchResult(hi, c_hi, 0.0, (hi, hi), evals,
                            [f"certified at the upper end {hi:g}; the maximum may be larger"])
    a, b, best = lo, hi, c_lo
    while b - a > rtol * b:
        mid = 0.5 * (a + b)
        c = fn(mid)
        evals += 1
        if c.feasible:
            a, best = mid, c
        else:
            b = mid
    return SearchResult(a, best, b - a, (a, b), evals)


def max_h(design: Design, theorem: int = 1, method: str = "auto", lo: float = 1e-4,
          hi: float = 2.0, rtol: float = 1e-7, margin: float = 1e-6, solver: str = "clarabel",
          fallback: str | None = None) -> SearchResult:
    """Largest certified maximum transmission interval ``h`` (bisection on [lo, hi]).

    Relies on monotonicity: if the conditions hold at ``h`` they hold at every ``h' < h``
    (proof for the strict, margin-free LMIs in docs/certificates.md; checked on random
    instances with the margin). A point that is not certified ("infeasible" or "unknown") counts
    as failing; the SCS fallback is therefore off by default in searches (``fallback``). The
    search stops when ``bracket[1] - bracket[0] <= rtol * bracket[1]``.

    References
    ----------
    Assumption 1; Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """
    m = _resolve_method(design, method)
    return _bisect(lambda v: certify(design.replace(h=v), theorem, m, margin, solver,
                                     fallback=fallback, diagnose=False), lo, hi, rtol)


def max_delay(design: Design, theorem: int = 1, method: str = "auto", lo: float = 1e-4,
              hi: float = 2.0, rtol: float = 1e-7, margin: float = 1e-6,
              solver: str = "clarabel", fallback: str | None = None) -> SearchResult:
    """Largest certified common delay bound ``d = d_m = d_s`` (rates ``p_m, p_s`` fixed).

    Monotone because ``d`` enters only through ``h_M^j = h + d_j`` (Theorem 1) or ``d_j``
    (Theorem 2) in Schur complements that grow with it (docs/certificates.md).

    References
    ----------
    Assumption 2; Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
    """
    m = _resolve_method(design, method)
    return _bisect(lambda v: certify(design.replace(d_m=v, d_s=v), theorem, m, margin, solver,
                                     fallback=fallback, diagnose=False), lo, hi, rtol)


def max_c(design: Design, method: str = "auto", rtol: float = 1e-7, margin: float = 1e-6,
          solver: str = "clarabel") -> SearchResult:
    """Largest certified common communication-trigger constant ``c = c_m = c_si`` (Theorem 2).

    ``c`` enters ``Pi_i^{11}`` and ``Pi_i^{22}`` linearly, so it is maximised directly as the
    objective of one conic program; then ``c* - tol`` is certified by :func:`certify` (backing
    off by factors of 10 if needed) and ``c* + tol`` is checked not to be.

    References
    ----------
    Theorem 2 eq. (lmi_e); trigger eq. (triggering condition).
    """
    m = _resolve_method(design, method)
    st, att, label, notes = _solve(design, 2, m, float(margin), solver, "scs", c_var=True)
    if st != "feasible":
        cert = certify(design, 2, m, margin, solver)
        return SearchResult(math.nan, cert, math.nan, (math.nan, math.nan), 1,
                            notes + [f"maximising c: {st}"])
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
                            notes + ["could not certify below the optimum"])
    above = certify(design.replace(c_m=cstar + tol, c_s=cstar + tol), 2, m, margin, solver,
                    diagnose=False)
    evals += 1
    out_notes = list(notes)
    if above.feasible:
        out_notes.append("certified above the optimum: the optimum is not accurate")
    if cstar - tol <= 0:
        out_notes.append("no positive c is certified (the paper needs c_z > 0)")
    return SearchResult(cstar - tol, cert, 2 * tol, (cstar - tol, cstar + tol), evals, out_notes)

"""The LMIs of Lemma 1, Theorem 1 and Theorem 2: data, assembly, re-check and conic forms.

This module holds everything about the matrices themselves; :mod:`smms.certify.stability` solves
them
(status discipline, :func:`~smms.certify.stability.certify`) and :mod:`smms.certify.search`
searches designs.

* :class:`Design` — the numbers the LMIs need (gains, delay bounds and rates, h, c);
* :func:`assemble_lmis` — the paper's literal numeric block matrices for given unknowns, and
  :func:`lmi_scales` — their *magnitude matrices* ``D`` (below);
* :func:`lmi_margin` — the eigenvalue re-check: the largest eigenvalue of every normalized
  matrix ``D^{-1/2} M D^{-1/2}`` (exact structured formulas for scalar unknowns, dense
  eigenvalues otherwise);
* the cvxpy forms ``"symmetric"``, ``"reduced"`` (SOCPs) and ``"scalar"``, ``"full"`` (SDPs)
  are in :mod:`smms.certify.conic`.

The relative margin
-------------------
Every strict inequality ``M(x) < 0`` (``M`` one of ``Omega_i``, ``Xi_i``, ``Pi_i``) is imposed as
``M(x) + eps D_M(x) <= 0`` where ``D_M(x)`` is block diagonal and each of its diagonal blocks is
the sum of the absolute values of the terms of the matching diagonal block of ``M`` (each term
has a known sign: constants, and unknowns that are positive definite):

    Xi_i:  D = blockdiag(|a0| I + tau_m R_m,  |b0_i| I + tau_s R_si + h P_i,  tau_m R_m,
                         tau_s R_si,  diag_j(h U_j + Z_j),  diag_j((1 - p_s) Z_j))
    Omega_i:  D = blockdiag(Q_i/(N-1) + U_i,  P_i + Q_i)

``D`` is linear in the unknowns, so the margined conditions are still LMIs. Since ``D > 0`` at
every feasible point, ``M + eps D <= 0`` is the same as ``D^{-1/2} M D^{-1/2} <= -eps I`` (a
congruence), and ``M < 0`` by Sylvester's law of inertia. ``eps`` is therefore dimensionless and
invariant under every rescaling of the unknowns and every diagonal congruence of the rows: it
costs a relative ``O(eps)`` of max h at every N, where an absolute ``eps I`` made the conditions
infeasible for ``N >~ 1000`` (``U_i < theta_N P_i`` with ``theta_N ~ 1/(4 N^2)``). Positivity of
the unknowns is implied (principal blocks ``-tau_m R_m``, ``-tau_s R_si``, ``-(1-p_s) Z_j``,
``-(h U_j - Z_j)``, ``-P_i + Q_i``, ``-Q_i/(N-1) + U_i`` of a negative definite matrix), and
imposed only as ``X >= 0``.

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
(strictness)           ``eps``, ``D``               relative margin, magnitude matrix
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
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Design", "assemble_lmis", "lemma1_theta", "lmi_margin", "lmi_scales"]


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



# --------------------------------------------------------------------------------------------
# numeric data of the LMIs


@dataclass(frozen=True)
class _Coef:
    """Numbers of Xi_i / Pi_i for scalar unknowns (see docs/certificates.md, Notation)."""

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


def degenerate_reason(design: Design, theorem: int) -> str | None:
    """Why ``Xi_i``/``Pi_i`` cannot be negative definite whatever the unknowns, or None.

    Theorem 2 with ``d_m = 0`` (``d_s = 0``): ``Pi^{33}`` (``Pi^{44}``) and the off-diagonal
    ``Pi^{23}`` (``Pi^{14}``) vanish, so ``Pi_i`` has a zero row.
    """
    if theorem == 2 and (design.d_m == 0 or design.d_s == 0):
        return "d_m = 0 or d_s = 0 makes Pi_i^{33}/Pi_i^{44} zero (Pi_i has a zero row)"
    return None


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
# literal numeric matrices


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


def _blocks(design: Design, unknowns: dict, theorem: int, scales: bool
            ) -> tuple[list[list[np.ndarray]], list[list[np.ndarray]], list[np.ndarray], int]:
    """Per slave: the diagonal blocks of Xi_i/Pi_i (``scales``: of D) and Omega_i."""
    co = _coef(design, theorem)
    N = design.N
    U_, n = _as_matrices(unknowns, N)
    eye = np.eye(n)
    Rm, Rs = U_["R_m"], U_["R_s"]
    xis, oms = [], []
    for i in range(N):
        others = [j for j in range(N) if j != i]
        hp = design.h * U_["P"][i] if N >= 2 else 0.0
        if scales:
            d = [abs(co.a0) * eye + co.tau_m * Rm, abs(co.b0[i]) * eye + co.tau_s * Rs[i] + hp,
                 co.tau_m * Rm, co.tau_s * Rs[i]]
            d += [co.h * U_["U"][j] + U_["Z"][j] for j in others]
            d += [co.omp * U_["Z"][j] for j in others]
        else:
            d = [co.a0 * eye + co.tau_m * Rm, co.b0[i] * eye + co.tau_s * Rs[i] + hp,
                 -co.tau_m * Rm, -co.tau_s * Rs[i]]
            d += [-(co.h * U_["U"][j] - U_["Z"][j]) for j in others]
            d += [-co.omp * U_["Z"][j] for j in others]
        xis.append(d)
        if N >= 2:
            Q, Ui, P = U_["Q"][i], U_["U"][i], U_["P"][i]
            oms.append([Q / (N - 1) + Ui, P + Q] if scales else [-Q / (N - 1) + Ui, -P + Q])
    pos = [Rm] + list(Rs)
    if N >= 2:
        for k in ("P", "U", "Z", "Q"):
            pos += list(U_[k])
    return xis, oms, pos, n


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
    diag, om_diag, pos, n = _blocks(design, unknowns, theorem, scales=False)
    eye = np.eye(n)
    omegas, xis = [], []
    for i in range(N):
        M = N - 1
        m = 4 + 2 * M
        X = np.zeros((m * n, m * n))

        def put(a: int, b: int, blk: np.ndarray, X: np.ndarray = X) -> None:
            X[a * n:(a + 1) * n, b * n:(b + 1) * n] = blk
            if a != b:
                X[b * n:(b + 1) * n, a * n:(a + 1) * n] = blk.T

        for k, blk in enumerate(diag[i]):
            put(k, k, blk)
        put(0, 3, co.k14 * eye)
        put(1, 2, co.k23 * eye)
        for k in range(M):
            put(0, 4 + M + k, co.b16 * eye)
        xis.append(X)
        if N >= 2:
            Q = _as_matrices(unknowns, N)[0]["Q"][i]
            omegas.append(np.block([[om_diag[i][0], Q], [Q.T, om_diag[i][1]]]))
    return {"Omega": omegas, ("Xi" if theorem == 1 else "Pi"): xis, "unknowns": pos}


def lmi_scales(design: Design, unknowns: dict, theorem: int = 1) -> dict[str, list[np.ndarray]]:
    """Magnitude matrices ``D`` of the relative margin, block diagonal like :func:`assemble_lmis`.

    Each diagonal block of ``D`` is the sum of the absolute values of the terms of the matching
    diagonal block of ``Omega_i`` / ``Xi_i`` / ``Pi_i`` (module docstring); the margined
    condition is ``M + eps D <= 0``.

    Returns
    -------
    dict
        ``"Omega"`` and ``"Xi"``/``"Pi"``: lists (one per slave) of lists of diagonal blocks.
    """
    diag, om, _, _ = _blocks(design, unknowns, theorem, scales=True)
    return {"Omega": om, ("Xi" if theorem == 1 else "Pi"): diag}


# --------------------------------------------------------------------------------------------
# the eigenvalue re-check


def _inv_sqrt_blocks(blocks: list[np.ndarray]) -> np.ndarray | None:
    """``blockdiag(B_k)^{-1/2}``; None when a block is not positive definite."""
    n = blocks[0].shape[0]
    out = np.zeros((n * len(blocks), n * len(blocks)))
    for k, B in enumerate(blocks):
        w, V = np.linalg.eigh(0.5 * (B + B.T))
        if not w[0] > 0:
            return None
        out[k * n:(k + 1) * n, k * n:(k + 1) * n] = (V / np.sqrt(w)) @ V.T
    return out


def _unknowns_part(pos: list[np.ndarray]) -> float:
    """``max_X -lambda_min(X)/max|lambda(X)|``: -1 for positive scalars, > 0 if one is not."""
    worst = -math.inf
    for X in pos:
        w = np.linalg.eigvalsh(0.5 * (X + X.T))
        top = float(np.max(np.abs(w)))
        worst = max(worst, -float(w[0]) / top if top > 0 else 0.0)
    return worst


def _dense_margin(design: Design, unknowns: dict, theorem: int) -> dict[str, float]:
    mats = assemble_lmis(design, unknowns, theorem)
    scl = lmi_scales(design, unknowns, theorem)
    out = {"unknowns": _unknowns_part(mats["unknowns"])}
    for key in mats:
        if key == "unknowns" or not mats[key]:
            continue
        vals = []
        for A, D in zip(mats[key], scl[key], strict=True):
            S = _inv_sqrt_blocks(D)
            if S is None:
                vals.append(math.inf)
                continue
            B = S @ A @ S
            vals.append(float(np.linalg.eigvalsh(0.5 * (B + B.T))[-1]))
        out[key] = max(vals)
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


def lmi_margin(design: Design, unknowns: dict, theorem: int = 1, *, dense: bool | None = None
               ) -> dict[str, float]:
    """Largest eigenvalue of every normalized matrix ``D^{-1/2} M D^{-1/2}`` (the re-check).

    ``M`` runs over the assembled ``Omega_i`` and ``Xi_i``/``Pi_i`` and ``D`` over their
    magnitude matrices (:func:`lmi_scales`); by Sylvester's law of inertia ``M < 0`` iff the
    normalized matrix is, and its entries are of order one at every N, so its eigenvalues are
    accurate to rounding (the certificate needs every value negative; ``<= -eps`` up to solver
    tolerance at a margined solution). A ``D`` that is not positive definite gives ``inf``.

    For scalar unknowns the eigenvalues come exactly from the structure: after a permutation
    the normalized ``Xi_i`` is ``blockdiag(B23_i, D5_i, A_i)``; the diagonal of the normalized
    arrowhead ``A_i`` (rows 1, 4, 6) is ``(a~, -1, ..., -1)``, so its largest eigenvalue is
    that of ``[[a~, sqrt(s_i)], [sqrt(s_i), -1]]`` with ``s_i`` the sum of its squared
    off-diagonal entries (the other eigenvalues are -1). ``O(N)`` for any N. Matrix unknowns,
    or ``dense=True``, use the dense matrices.

    Returns
    -------
    dict
        ``{"unknowns": max_X -lambda_min(X)/max|lambda(X)| (-1 for positive scalars),
        "Omega": ..., "Xi" or "Pi": ...}``; the certificate holds when every value is < 0.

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
    vals = [rm, float(rs.min())]
    if N >= 2:
        p, u, z, q = (np.broadcast_to(np.asarray(unknowns[k], dtype=float), (N,))
                      for k in ("P", "U", "Z", "Q"))
        vals += [float(x.min()) for x in (p, u, z, q)]
    out: dict[str, float] = {"unknowns": -1.0 if min(vals) > 0 else 1.0}
    if not min(vals) > 0 or co.tau_m <= 0 or co.tau_s <= 0:
        out[key] = math.inf
        if N >= 2:
            out["Omega"] = math.inf
        return out
    hp = co.h * p if N >= 2 else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        if N >= 2:
            d1, d2 = q / (N - 1) + u, p + q
            out["Omega"] = float(_eig2max((-q / (N - 1) + u) / d1, q / np.sqrt(d1 * d2),
                                          (-p + q) / d2).max())
        d22 = np.abs(co.b0) + co.tau_s * rs + hp
        d33 = co.tau_m * rm
        parts = [float(_eig2max((co.b0 + co.tau_s * rs + hp) / d22, co.k23 / np.sqrt(d22 * d33),
                                -1.0).max())]
        da = abs(co.a0) + co.tau_m * rm
        at = (co.a0 + co.tau_m * rm) / da
        s = co.k14 ** 2 / (da * co.tau_s * rs)
        if N >= 2:
            parts.append(float(((z - co.h * u) / (z + co.h * u)).max()))  # block 5
            inv = 1.0 / z
            s = s + co.b16 ** 2 / (da * co.omp) * np.maximum(inv.sum() - inv, 0.0)
            parts.append(-1.0)  # the remaining eigenvalues of A_i (N >= 2)
        parts.append(float(_eig2max(at, np.sqrt(s), -1.0).max()))
    out[key] = max(parts)
    return out

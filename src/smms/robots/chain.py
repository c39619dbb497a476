r"""Serial chains of any length n: compiled, allocation-free recursive dynamics.

The robot is data, not code (DESIGN §2): a :class:`~smms.robots.description.ChainDescription`
becomes the flat arrays of a :class:`Chain`, and one set of Numba kernels serves every serial
arm. Spatial vectors follow Featherstone: a motion ``m = (ω, v)``, a force ``f = (n, f)``,
both in the coordinates of a link frame; the link frame of joint i is its URDF child frame.

===================  ==========================  ============================================
paper / literature   code                        meaning
===================  ==========================  ============================================
θ_i (10 per link)    ``theta[10 i : 10 i + 10]`` m, m c (3), Ī about the link origin (xx, xy,
                                                 yy, xz, yz, zz) — Pinocchio's order
armature             ``theta[10 n + j]``         reflected rotor inertia of joint j (p = 11 n)
X_i                  ``E[i]``, ``r[i]``          parent → link i: ω' = E ω, v' = E (v − r × ω)
S_i                  ``axis[i]``, ``jtype[i]``   (u, 0) revolute, (0, u) prismatic
v_i, v_r,i, a_r,i    ``v``, ``vr``, ``ar``       J q̇, J b, J a + J̇ b (+ base acceleration)
ψ_i                  ``psi``                     J r (the adaptation law's weights)
B(I, v)              :func:`christoffel_force`  ½ (v ×* I + (I v) ×̄ − I v ×)
===================  ==========================  ============================================

Sign convention (as :mod:`smms.robots.planar2`, DESIGN §1, property P6 of the paper)::

    Y(q, q̇, a, b) θ = M(q) a + C(q, q̇) b − G(q)

with C the **Christoffel** matrix (Ṁ − 2C skew, property P2) and G the gravity torque of
``M q̈ + C q̇ + G = τ``. One modified recursive Newton–Euler pass (Slotine & Li) returns
``M a + C b + (gravity term)``: with the base accelerating at +g (the gravity vector) it gives
``Y θ``; at −g it gives the plant's ``C q̇ + G`` (b = q̇). The body-level factorization
``B(I, v)`` is the one of Echeandia & Wensing (2021) that assembles to the Christoffel C
(``tests/test_chain.py`` checks C against Pinocchio's ``computeCoriolisMatrix`` and the
skew-symmetry of Ṁ − 2C by finite differences).

``Yᵀ r`` needs no Y: link i's block is the gradient of ψ_iᵀ f_i(θ_i) in θ_i, and f_i is linear
in θ_i, so it is a handful of bilinear forms of the link's motion vectors (:func:`grad_bilinear`).

References
----------
J.-J. E. Slotine and W. Li, "On the adaptive control of robot manipulators", IJRR 1987;
G. Niemeyer and J.-J. E. Slotine, "Performance in adaptive manipulator control", IJRR 1991;
S. Echeandia and P. M. Wensing, "Numerical methods to compute the Coriolis matrix and
Christoffel symbols for rigid-body systems", J. Comput. Nonlinear Dyn. 2021;
R. Featherstone, *Rigid Body Dynamics Algorithms*, 2008 (RNEA, CRBA).
"""

from __future__ import annotations

import math
from collections import namedtuple
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from smms.numerics import NO_REFCOUNT
from smms.robots.spatial import (
    christoffel_force,
    grad_bilinear,
    inertia_times,
    mcross,
    tup6,
    xforce,
    xforce_add,
    xmotion,
)

NPL = 10  #: dynamic parameters per link
REVOLUTE, PRISMATIC = 0, 1

#: The robot as flat arrays (constant over a run): joint types (n,), axes (n, 3), the fixed
#: placement of each joint frame in its parent (rotation (n, 3, 3), translation (n, 3)), and
#: whether θ carries an armature block (0/1).
Chain = namedtuple("Chain", ["jtype", "axis", "Rp", "pp", "armature"])

#: Scratch of one agent (all (n, ·) float64): motion transforms E (n, 3, 3) and r (n, 3);
#: spatial vectors v, vr, ar, psi, arp (plant), fc, fp (forces) (n, 6); composite inertia
#: (n, 10); mass matrix and its Cholesky factor (n, n); vectors (n,): y (a torque), the
#: controller's regressor arguments a = λ(q̇ − ẋ), b = λ e and r = q̇ + λ e, the applied
#: torque u, the joint acceleration qdd, and zero.
Work = namedtuple("Work", ["E", "r", "v", "vr", "ar", "psi", "arp", "fc", "fp", "Ic", "M",
                           "L", "y", "a", "b", "rr", "u", "qdd", "zero"])

#: the keys of the ``[plant.dh]`` table (its ``links`` rows: :mod:`smms.robots.dh`)
DH_TABLE_KEYS = ("convention", "links", "name", "gravity_dir")


def make_chain(desc) -> Chain:
    """The kernels' :class:`Chain` from a ChainDescription (armature flag from the
    description: θ has 11 n entries when any armature is non-zero)."""
    return Chain(np.ascontiguousarray(desc.joint_type, dtype=np.int64),
                 np.ascontiguousarray(desc.axis, dtype=float),
                 np.ascontiguousarray(desc.rotation, dtype=float),
                 np.ascontiguousarray(desc.translation, dtype=float),
                 np.int64(1 if np.any(np.asarray(desc.armature) != 0) else 0))


def make_work(n: int) -> Work:
    """A fresh :class:`Work` for n joints."""
    z6 = lambda: np.zeros((n, 6))  # noqa: E731
    return Work(np.zeros((n, 3, 3)), np.zeros((n, 3)), z6(), z6(), z6(), z6(), z6(), z6(),
                z6(), np.zeros((n, NPL)), np.zeros((n, n)), np.zeros((n, n)),
                *(np.zeros(n) for _ in range(7)))


def n_params(n: int, armature: bool) -> int:
    """p = 10 n, or 11 n with an armature per joint."""
    return (NPL + 1) * n if armature else NPL * n


def theta_of(desc) -> np.ndarray:
    """θ of a description: 10 per link (Pinocchio's order), then the armature (if any)."""
    th = np.asarray(desc.inertia, dtype=float).reshape(-1)
    arm = np.asarray(desc.armature, dtype=float)
    return np.concatenate([th, arm]) if np.any(arm != 0) else th.copy()


# --------------------------------------------------------------------------- kinematics
@njit(**NO_REFCOUNT)
def kinematics(ch, q, w):
    """Fill the motion transforms ``w.E``, ``w.r`` (parent → link i) at joint positions q."""
    n = q.shape[0]
    for i in range(n):
        u0, u1, u2 = ch.axis[i, 0], ch.axis[i, 1], ch.axis[i, 2]
        if ch.jtype[i] == REVOLUTE:
            c = math.cos(q[i])
            s = math.sin(q[i])
            k = 1.0 - c
            # Rodrigues: R_J = c I + s [u×] + (1 − c) u uᵀ; link pose R = Rp R_J, E = Rᵀ
            j00 = c + k * u0 * u0
            j01 = k * u0 * u1 - s * u2
            j02 = k * u0 * u2 + s * u1
            j10 = k * u1 * u0 + s * u2
            j11 = c + k * u1 * u1
            j12 = k * u1 * u2 - s * u0
            j20 = k * u2 * u0 - s * u1
            j21 = k * u2 * u1 + s * u0
            j22 = c + k * u2 * u2
            for a in range(3):
                p0, p1, p2 = ch.Rp[i, a, 0], ch.Rp[i, a, 1], ch.Rp[i, a, 2]
                w.E[i, 0, a] = p0 * j00 + p1 * j10 + p2 * j20
                w.E[i, 1, a] = p0 * j01 + p1 * j11 + p2 * j21
                w.E[i, 2, a] = p0 * j02 + p1 * j12 + p2 * j22
                w.r[i, a] = ch.pp[i, a]
        else:
            for a in range(3):
                for b in range(3):
                    w.E[i, a, b] = ch.Rp[i, b, a]
                w.r[i, a] = ch.pp[i, a] + q[i] * (
                    ch.Rp[i, a, 0] * u0 + ch.Rp[i, a, 1] * u1 + ch.Rp[i, a, 2] * u2)


@njit(cache=True, inline="always")
def _add_joint(ch, i, out, k, s):
    """out[k] += S_i s."""
    off = 0 if ch.jtype[i] == REVOLUTE else 3
    out[k, off] += ch.axis[i, 0] * s
    out[k, off + 1] += ch.axis[i, 1] * s
    out[k, off + 2] += ch.axis[i, 2] * s


@njit(cache=True, inline="always")
def _project(ch, i, f):
    """S_iᵀ f of a 6-tuple."""
    off = 0 if ch.jtype[i] == REVOLUTE else 3
    return ch.axis[i, 0] * f[off] + ch.axis[i, 1] * f[off + 1] + ch.axis[i, 2] * f[off + 2]


@njit(cache=True, inline="always")
def _joint_motion(ch, i, s):
    """S_i s as a 6-tuple."""
    u0, u1, u2 = ch.axis[i, 0] * s, ch.axis[i, 1] * s, ch.axis[i, 2] * s
    if ch.jtype[i] == REVOLUTE:
        return u0, u1, u2, 0.0, 0.0, 0.0
    return 0.0, 0.0, 0.0, u0, u1, u2


@njit(cache=True, inline="always")
def _add_sx(ch, i, v, out, k, s):
    """out[k] += v_i × (S_i s)."""
    c = mcross(tup6(v, i), _joint_motion(ch, i, s))
    for a in range(6):
        out[k, a] += c[a]


# --------------------------------------------------------------------------- passes
@njit(**NO_REFCOUNT)
def forward_pass(ch, w, dq, a, b, r, g0, plant_g0, with_plant):
    """Velocities and reference accelerations of every link (``w.E``, ``w.r`` filled):
    v = J q̇, v_r = J b, a_r = J a + J̇ b with the base at linear acceleration g0, ψ = J r,
    and (``with_plant``) the plant's a_p = J̇ q̇ with the base at plant_g0."""
    n = dq.shape[0]
    zero = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    base = (0.0, 0.0, 0.0, g0[0], g0[1], g0[2])
    basep = (0.0, 0.0, 0.0, plant_g0[0], plant_g0[1], plant_g0[2])
    for i in range(n):
        if i == 0:
            xmotion(w.E, w.r, i, zero, w.v, i)
            xmotion(w.E, w.r, i, zero, w.vr, i)
            xmotion(w.E, w.r, i, base, w.ar, i)
            xmotion(w.E, w.r, i, zero, w.psi, i)
            if with_plant:
                xmotion(w.E, w.r, i, basep, w.arp, i)
        else:
            xmotion(w.E, w.r, i, tup6(w.v, i - 1), w.v, i)
            xmotion(w.E, w.r, i, tup6(w.vr, i - 1), w.vr, i)
            xmotion(w.E, w.r, i, tup6(w.ar, i - 1), w.ar, i)
            xmotion(w.E, w.r, i, tup6(w.psi, i - 1), w.psi, i)
            if with_plant:
                xmotion(w.E, w.r, i, tup6(w.arp, i - 1), w.arp, i)
        _add_joint(ch, i, w.v, i, dq[i])
        _add_joint(ch, i, w.vr, i, b[i])
        _add_joint(ch, i, w.psi, i, r[i])
        _add_joint(ch, i, w.ar, i, a[i])
        _add_sx(ch, i, w.v, w.ar, i, b[i])
        if with_plant:
            _add_sx(ch, i, w.v, w.arp, i, dq[i])


@njit(**NO_REFCOUNT)
def backward_pass(ch, w, th, ar, vr, f, a, out):
    """out = Σ Jᵀ (I a_r + B(I, v) v_r) for parameters ``th`` (+ armature · a): the
    Slotine–Li torque M a + C b (+ gravity term) after :func:`forward_pass`."""
    n = out.shape[0]
    for i in range(n):
        fi = christoffel_force(th, NPL * i, tup6(ar, i), tup6(w.v, i), tup6(vr, i))
        for c in range(6):
            f[i, c] = fi[c]
    for i in range(n - 1, -1, -1):
        out[i] = _project(ch, i, tup6(f, i))
        if i > 0:
            xforce_add(w.E, w.r, i, tup6(f, i), f, i - 1)
    if ch.armature != 0:
        for j in range(n):
            out[j] += th[NPL * n + j] * a[j]


@njit(**NO_REFCOUNT)
def regressor_transpose(ch, w, a, r, out):
    """out = Yᵀ r (p,) after :func:`forward_pass` with (a, b, r): link i's block is
    ∂(ψ_iᵀ f_i)/∂θ_i = grad(ψ, a_r) − ½ [grad(v × ψ, v_r) + grad(v_r × ψ, v) + grad(ψ, v × v_r)],
    no Y formed (the adaptation law's direction, paper eq. (tol_c))."""
    n = r.shape[0]
    for k in range(out.shape[0]):
        out[k] = 0.0
    for i in range(n):
        o = NPL * i
        psi = tup6(w.psi, i)
        v = tup6(w.v, i)
        vr = tup6(w.vr, i)
        grad_bilinear(psi, tup6(w.ar, i), 1.0, out, o)
        grad_bilinear(mcross(v, psi), vr, -0.5, out, o)
        grad_bilinear(mcross(vr, psi), v, -0.5, out, o)
        grad_bilinear(psi, mcross(v, vr), -0.5, out, o)
    if ch.armature != 0:
        for j in range(n):
            out[NPL * n + j] = r[j] * a[j]


@njit(**NO_REFCOUNT)
def mass_matrix(ch, w, th, M):  # noqa: N803
    """M(q) (n, n) by the composite-rigid-body algorithm (``w.E``, ``w.r`` filled), armature
    on the diagonal."""
    n = M.shape[0]
    Ic = w.Ic
    for i in range(n):
        for c in range(NPL):
            Ic[i, c] = th[NPL * i + c]
    for i in range(n - 1, 0, -1):
        _inertia_to_parent(w.E, w.r, i, Ic, i, i - 1)
    for i in range(n):
        sv = _joint_motion(ch, i, 1.0)
        F = inertia_times(Ic[i], 0, sv[0], sv[1], sv[2], sv[3], sv[4], sv[5])
        M[i, i] = _project(ch, i, F)
        j = i
        while j > 0:
            F = xforce(w.E, w.r, j, F)
            j -= 1
            M[i, j] = M[j, i] = _project(ch, j, F)
    if ch.armature != 0:
        for j in range(n):
            M[j, j] += th[NPL * n + j]


@njit(cache=True, inline="always")
def _inertia_to_parent(E, r, i, Ic, src, dst):  # noqa: N803
    """Ic[dst] += link-i-frame inertia Ic[src] expressed in the parent frame (R = E_iᵀ,
    origin r_i): m, R h + m r, R Ī Rᵀ + (2 (R h)·r I − R h rᵀ − r (R h)ᵀ) + m (|r|² I − r rᵀ)."""
    m = Ic[src, 0]
    h = (Ic[src, 1], Ic[src, 2], Ic[src, 3])
    ib = ((Ic[src, 4], Ic[src, 5], Ic[src, 7]),
          (Ic[src, 5], Ic[src, 6], Ic[src, 8]),
          (Ic[src, 7], Ic[src, 8], Ic[src, 9]))
    hr = (E[i, 0, 0] * h[0] + E[i, 1, 0] * h[1] + E[i, 2, 0] * h[2],
          E[i, 0, 1] * h[0] + E[i, 1, 1] * h[1] + E[i, 2, 1] * h[2],
          E[i, 0, 2] * h[0] + E[i, 1, 2] * h[1] + E[i, 2, 2] * h[2])
    rr = (r[i, 0], r[i, 1], r[i, 2])
    hdr = hr[0] * rr[0] + hr[1] * rr[1] + hr[2] * rr[2]
    r2 = rr[0] * rr[0] + rr[1] * rr[1] + rr[2] * rr[2]
    Ic[dst, 0] += m
    for a in range(3):
        Ic[dst, 1 + a] += hr[a] + m * rr[a]
    # the six entries (xx, xy, yy, xz, yz, zz) of the rotated, shifted rotational inertia
    for e, (a, b) in enumerate(((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))):
        acc = 0.0
        for c in range(3):
            for d in range(3):
                acc += E[i, c, a] * ib[c][d] * E[i, d, b]
        acc += -hr[a] * rr[b] - rr[a] * hr[b] - m * rr[a] * rr[b]
        if a == b:
            acc += 2.0 * hdr + m * r2
        Ic[dst, 4 + e] += acc


@njit(**NO_REFCOUNT)
def cholesky_solve(M, L, rhs, out):  # noqa: N803
    """out = M⁻¹ rhs by Cholesky (M = L Lᵀ, L written into ``L``); a non-positive pivot gives
    NaN (caught by the engine's divergence check)."""
    n = M.shape[0]
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        d = math.sqrt(s) if s > 0.0 else math.nan
        L[j, j] = d
        for i in range(j + 1, n):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    for i in range(n):
        t = rhs[i]
        for k in range(i):
            t -= L[i, k] * out[k]
        out[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = out[i]
        for k in range(i + 1, n):
            t -= L[k, i] * out[k]
        out[i] = t / L[i, i]


# --------------------------------------------------------------------------- one-shot API
@njit(cache=True)
def slotine_li(ch, th, q, dq, a, b, g0, w, out):
    """out = M(q) a + C(q, q̇) b + (base at linear acceleration g0) for parameters th.

    With ``g0 = +g`` (the gravity vector) this is Y(q, q̇, a, b) θ = M a + C b − G (P6); with
    ``g0 = −g`` and b = q̇, a = q̈ it is the inverse dynamics M q̈ + C q̇ + G."""
    n = q.shape[0]
    kinematics(ch, q, w)
    forward_pass(ch, w, dq, a, b, np.zeros(n), g0, g0, False)
    backward_pass(ch, w, th, w.ar, w.vr, w.fc, a, out)


@njit(cache=True)
def regressor_t(ch, q, dq, a, b, r, g0, w, out):
    """out = Yᵀ(q, q̇, a, b) r (p,), O(n), Y never formed."""
    kinematics(ch, q, w)
    forward_pass(ch, w, dq, a, b, r, g0, g0, False)
    regressor_transpose(ch, w, a, r, out)


@njit(cache=True)
def forward_dynamics(ch, th, q, dq, u, g0p, w, out):
    """q̈ = M⁻¹ (u − C q̇ − G) (CRBA + Cholesky); ``g0p = −g`` (the base accelerates up)."""
    n = q.shape[0]
    kinematics(ch, q, w)
    forward_pass(ch, w, dq, np.zeros(n), dq, np.zeros(n), g0p, g0p, False)
    backward_pass(ch, w, th, w.ar, w.vr, w.fc, np.zeros(n), w.y)
    mass_matrix(ch, w, th, w.M)
    for j in range(n):
        w.y[j] = u[j] - w.y[j]
    cholesky_solve(w.M, w.L, w.y, out)


class ChainModel:
    """A serial chain as a :class:`~smms.robots.base.RobotModel`: batched kernels for tests,
    analysis and live nodes, over arrays with a leading agent axis.

    Parameters
    ----------
    desc : ChainDescription
        The robot (joints, placements, link inertias, armature, gravity direction).
    name : str
        ``plant.model`` (``urdf``, ``dh`` or a shipped robot's name).
    """

    physical_keys: tuple[str, ...] = ()

    def __init__(self, desc, name: str | None = None):
        self.desc = desc
        self.name = name or desc.name
        self.chain = make_chain(desc)
        self.n = int(desc.joint_type.shape[0])
        self.armature = bool(self.chain.armature)
        self.p = n_params(self.n, self.armature)
        self.gravity_dir = np.asarray(desc.gravity_dir, dtype=float)
        self._w = make_work(self.n)

    # -- parameters
    def theta(self, params: dict[str, Any]) -> np.ndarray:
        """θ (p,) of one arm: the description plus the arm's payload (``payload_mass`` at
        ``payload_com`` in the frame of link ``payload_frame``, default the last link's)."""
        desc = self.desc
        mass = float(params.get("payload_mass", 0.0))
        if mass > 0:
            desc = desc.with_payload(mass, np.asarray(params["payload_com"], dtype=float),
                                     frame=params.get("payload_frame"))
        th = np.asarray(desc.inertia, dtype=float).reshape(-1)
        if self.armature:
            th = np.concatenate([th, np.asarray(desc.armature, dtype=float)])
        return th

    def g0(self, g: float) -> np.ndarray:
        """The gravity vector g · gravity_dir (base frame)."""
        return g * self.gravity_dir

    # -- batched kernels (RobotModel protocol)
    def _each(self, fn, A):
        return [fn(k) for k in range(A)]

    def mass(self, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        theta, q = np.atleast_2d(theta), np.atleast_2d(q)
        out = np.zeros((q.shape[0], self.n, self.n))
        for k in range(q.shape[0]):
            kinematics(self.chain, q[k], self._w)
            mass_matrix(self.chain, self._w, theta[k], out[k])
        return out

    def rnea(self, theta, q, dq, a, b, g0) -> np.ndarray:
        """M a + C b + (gravity term for base acceleration g0), batched."""
        theta, q, dq, a, b = map(np.atleast_2d, (theta, q, dq, a, b))
        out = np.zeros(q.shape)
        for k in range(q.shape[0]):
            slotine_li(self.chain, theta[k], q[k], dq[k], a[k], b[k], np.asarray(g0, float),
                       self._w, out[k])
        return out

    def coriolis(self, theta: np.ndarray, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The Christoffel C(q, q̇), column by column from the Slotine–Li pass."""
        theta, q, dq = map(np.atleast_2d, (theta, q, dq))
        A, n = q.shape
        out = np.zeros((A, n, n))
        z = np.zeros(n)
        for k in range(A):
            for j in range(n):
                e = np.zeros(n)
                e[j] = 1.0
                col = np.zeros(n)
                slotine_li(self.chain, theta[k], q[k], dq[k], z, e, np.zeros(3), self._w, col)
                out[k, :, j] = col
        return out

    def gravity(self, theta: np.ndarray, q: np.ndarray, g: float) -> np.ndarray:
        """G(q) of M q̈ + C q̇ + G = τ."""
        theta, q = map(np.atleast_2d, (theta, q))
        z = np.zeros_like(q)
        return self.rnea(theta, q, z, z, z, -self.g0(g))

    def regressor(self, q, dq, a, b, g: float) -> np.ndarray:
        """The explicit Y(q, q̇, a, b) (A, n, p) with M a + C b − G = Y θ, row j = Yᵀ e_j."""
        q, dq, a, b = map(np.atleast_2d, (q, dq, a, b))
        A, n = q.shape
        out = np.zeros((A, n, self.p))
        for k in range(A):
            for j in range(n):
                e = np.zeros(n)
                e[j] = 1.0
                regressor_t(self.chain, q[k], dq[k], a[k], b[k], e, self.g0(g), self._w,
                            out[k, j])
        return out

    def regressor_transpose(self, q, dq, a, b, r, g: float) -> np.ndarray:
        """Yᵀ r (A, p) in O(n) per agent."""
        q, dq, a, b, r = map(np.atleast_2d, (q, dq, a, b, r))
        out = np.zeros((q.shape[0], self.p))
        for k in range(q.shape[0]):
            regressor_t(self.chain, q[k], dq[k], a[k], b[k], r[k], self.g0(g), self._w, out[k])
        return out

    def regressor_theta(self, theta, q, dq, a, b, g: float) -> np.ndarray:
        """Y(q, q̇, a, b) θ (A, n) without forming Y."""
        return self.rnea(theta, q, dq, a, b, self.g0(g))

    def forward_dynamics(self, theta, q, dq, u, g: float) -> np.ndarray:
        """q̈ = M⁻¹ (u − C q̇ − G), batched."""
        theta, q, dq, u = map(np.atleast_2d, (theta, q, dq, u))
        out = np.zeros(q.shape)
        for k in range(q.shape[0]):
            forward_dynamics(self.chain, theta[k], q[k], dq[k], u[k], -self.g0(g), self._w,
                             out[k])
        return out


# --------------------------------------------------------------------------- from a scenario
def load_description(model: str, plant: dict, base_dir: Path | None):
    """The ChainDescription named by ``plant.model`` (``urdf`` + ``plant.urdf``, ``dh`` +
    ``plant.dh``, or a shipped robot), with ``plant.lock``, ``plant.tip`` (URDF models: the
    chain from the root to that link, every other joint locked) and ``plant.armature``
    applied.

    Raises
    ------
    ScenarioError
        Naming the key (``plant.urdf``, ``plant.dh``, ``plant.lock``, ``plant.tip``,
        ``plant.armature``).
    """
    from smms.errors import ScenarioError
    from smms.robots.description import RobotError

    lock = plant.get("lock")
    if lock is not None and (not isinstance(lock, dict) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in lock.values())):
        raise ScenarioError("plant.lock", "must be a table of joint name = position")
    tip = plant.get("tip")
    if tip is not None and (not isinstance(tip, str) or model == "dh"):
        raise ScenarioError("plant.tip", "the name of a link of the URDF (model = 'urdf' or a "
                            f"shipped robot), the chain's end (got {tip!r} for model {model!r})")
    try:
        if model == "urdf":
            if "urdf" not in plant:
                raise ScenarioError("plant.urdf", "required for model = 'urdf': the path of "
                                    "a URDF file (relative to the scenario file)")
            if not isinstance(plant["urdf"], str):
                raise ScenarioError("plant.urdf", f"must be a path string, e.g. "
                                    f"\"robots/arm.urdf\" (got {plant['urdf']!r}, a TOML "
                                    f"{type(plant['urdf']).__name__})")
            from smms.robots.urdf import load_urdf

            path = Path(plant["urdf"])
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            desc = load_urdf(path, lock=lock, tip=tip)
        elif model == "dh":
            if not isinstance(plant.get("dh"), dict):
                raise ScenarioError("plant.dh", "required for model = 'dh': a table with "
                                    "convention and links")
            from smms.robots.dh import from_dh

            dh = plant["dh"]
            unknown = sorted(set(dh) - set(DH_TABLE_KEYS))
            if unknown:
                raise ScenarioError(f"plant.dh.{unknown[0]}", f"unknown key (known: "
                                    f"{', '.join(DH_TABLE_KEYS)})")
            gd = dh.get("gravity_dir", (0.0, 0.0, -1.0))
            if not (isinstance(gd, (list, tuple)) and len(gd) == 3 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in gd)):
                raise ScenarioError("plant.dh.gravity_dir", f"must be 3 numbers, a unit vector "
                                    f"in the base frame such as [0, 0, -1] (got {gd!r})")
            desc = from_dh(dh.get("links"), convention=dh.get("convention", "standard"),
                           name=dh.get("name", "dh"),
                           gravity_dir=dh.get("gravity_dir", (0.0, 0.0, -1.0)))
        else:
            for k in ("urdf", "dh"):
                if k in plant:
                    raise ScenarioError(f"plant.{k}", f"not used by the shipped robot "
                                        f"{model!r} (use model = '{k}')")
            from smms.robots.library import shipped

            desc = shipped(model, lock=lock, tip=tip) if lock or tip else shipped(model)
    except RobotError as exc:
        key = {"urdf": "plant.urdf", "dh": "plant.dh"}.get(model, "plant.model")
        if tip is not None and "tip" in str(exc):
            key = "plant.tip"
        raise ScenarioError(key, str(exc)) from exc
    n = desc.joint_type.shape[0]
    if plant.get("armature") is not None:
        arm = plant["armature"]
        vals = arm if isinstance(arm, list) else [arm] * n
        if len(vals) != n or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                     and math.isfinite(v) and v >= 0 for v in vals):
            raise ScenarioError("plant.armature", f"must be a number ≥ 0 or n = {n} numbers "
                                f"≥ 0 (reflected rotor inertia per joint; got {arm!r})")
        desc = desc.with_armature(np.asarray(vals, dtype=float))
    return desc


def model_from_plant(model: str, plant: dict, base_dir: Path | None
                     ) -> tuple[ChainModel, dict[str, Any]]:
    """(:class:`ChainModel`, the resolved robot keys of ``[plant]``) for a scenario."""
    desc = load_description(model, plant, base_dir)
    out: dict[str, Any] = {}
    for k in ("urdf", "dh", "lock", "tip", "armature"):
        if plant.get(k) is not None:
            out[k] = plant[k]
    if "urdf" in out and base_dir is not None and not Path(out["urdf"]).is_absolute():
        out["urdf"] = str((base_dir / out["urdf"]).resolve())
    return ChainModel(desc, name=model), out

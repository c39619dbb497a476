r"""Spatial algebra for the recursive kernels of :mod:`smms.robots.chain` (Featherstone).

A motion ``m = (ω, v)`` and a force ``f = (n, f)`` are 6-tuples in the coordinates of a link
frame; a link's motion transform from its parent is ``X_i = (E_i, r_i)`` with
``ω' = E ω``, ``v' = E (v − r × ω)``; a link's 10 inertial parameters θ (Pinocchio's order:
m, m c, Ī about the link origin) give ``I(θ) m = (Ī ω + h × v, m v − h × ω)``, h = m c.

References
----------
R. Featherstone, *Rigid Body Dynamics Algorithms*, Springer 2008, ch. 2 (spatial vectors);
S. Echeandia and P. M. Wensing, J. Comput. Nonlinear Dyn. 16(9), 2021 (the Christoffel-consistent
body factorization B(I, v)).
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def cross3(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, inline="always")
def xmotion(E, r, i, m, out, k):  # noqa: N803
    """out[k] = X_i m (m a 6-tuple in the parent's coordinates)."""
    w0, w1, w2 = m[0], m[1], m[2]
    c0, c1, c2 = cross3(r[i, 0], r[i, 1], r[i, 2], w0, w1, w2)
    u0 = m[3] - c0
    u1 = m[4] - c1
    u2 = m[5] - c2
    for a in range(3):
        out[k, a] = E[i, a, 0] * w0 + E[i, a, 1] * w1 + E[i, a, 2] * w2
        out[k, 3 + a] = E[i, a, 0] * u0 + E[i, a, 1] * u1 + E[i, a, 2] * u2


@njit(cache=True, inline="always")
def xforce(E, r, i, f):  # noqa: N803
    """X_iᵀ f as a 6-tuple (f a force 6-tuple in link i's coordinates → its parent's)."""
    g0 = E[i, 0, 0] * f[3] + E[i, 1, 0] * f[4] + E[i, 2, 0] * f[5]
    g1 = E[i, 0, 1] * f[3] + E[i, 1, 1] * f[4] + E[i, 2, 1] * f[5]
    g2 = E[i, 0, 2] * f[3] + E[i, 1, 2] * f[4] + E[i, 2, 2] * f[5]
    n0 = E[i, 0, 0] * f[0] + E[i, 1, 0] * f[1] + E[i, 2, 0] * f[2]
    n1 = E[i, 0, 1] * f[0] + E[i, 1, 1] * f[1] + E[i, 2, 1] * f[2]
    n2 = E[i, 0, 2] * f[0] + E[i, 1, 2] * f[1] + E[i, 2, 2] * f[2]
    c0, c1, c2 = cross3(r[i, 0], r[i, 1], r[i, 2], g0, g1, g2)
    return n0 + c0, n1 + c1, n2 + c2, g0, g1, g2


@njit(cache=True, inline="always")
def xforce_add(E, r, i, f, out, k):  # noqa: N803
    """out[k] += X_iᵀ f (f a force 6-tuple in link i's coordinates, the sum in its parent's)."""
    g = xforce(E, r, i, f)
    for c in range(6):
        out[k, c] += g[c]


@njit(cache=True, inline="always")
def inertia_times(th, o, m0, m1, m2, m3, m4, m5):
    """I(θ_link) m for the link whose 10 parameters start at th[o]: (Ī ω + h × v, m v − h × ω)."""
    ms = th[o]
    h0, h1, h2 = th[o + 1], th[o + 2], th[o + 3]
    ixx, ixy, iyy, ixz, iyz, izz = th[o + 4], th[o + 5], th[o + 6], th[o + 7], th[o + 8], th[o + 9]
    a0, a1, a2 = cross3(h0, h1, h2, m3, m4, m5)
    b0, b1, b2 = cross3(h0, h1, h2, m0, m1, m2)
    return (ixx * m0 + ixy * m1 + ixz * m2 + a0,
            ixy * m0 + iyy * m1 + iyz * m2 + a1,
            ixz * m0 + iyz * m1 + izz * m2 + a2,
            ms * m3 - b0, ms * m4 - b1, ms * m5 - b2)


@njit(cache=True, inline="always")
def mcross(a, b):
    """Motion cross product a × b of two 6-tuples."""
    c0, c1, c2 = cross3(a[0], a[1], a[2], b[0], b[1], b[2])
    d0, d1, d2 = cross3(a[0], a[1], a[2], b[3], b[4], b[5])
    e0, e1, e2 = cross3(a[3], a[4], a[5], b[0], b[1], b[2])
    return c0, c1, c2, d0 + e0, d1 + e1, d2 + e2


@njit(cache=True, inline="always")
def fcross(v, f):
    """Force cross product v ×* f of 6-tuples: (ω × n + v × f, ω × f)."""
    c0, c1, c2 = cross3(v[0], v[1], v[2], f[0], f[1], f[2])
    d0, d1, d2 = cross3(v[3], v[4], v[5], f[3], f[4], f[5])
    e0, e1, e2 = cross3(v[0], v[1], v[2], f[3], f[4], f[5])
    return c0 + d0, c1 + d1, c2 + d2, e0, e1, e2


@njit(cache=True, inline="always")
def tup6(a, k):
    return a[k, 0], a[k, 1], a[k, 2], a[k, 3], a[k, 4], a[k, 5]


@njit(cache=True, inline="always")
def christoffel_force(th, o, ar, v, vr):
    """f = I a_r + B(I, v) v_r with the Christoffel-consistent body factorization
    B(I, v) = ½ (v ×* I + (I v) ×̄ − I v ×), where (f ×̄) w = w ×* f (Echeandia & Wensing
    2021, eq. for the Christoffel factorization); B(I, v) v = v ×* I v."""
    ia = inertia_times(th, o, ar[0], ar[1], ar[2], ar[3], ar[4], ar[5])
    ivr = inertia_times(th, o, vr[0], vr[1], vr[2], vr[3], vr[4], vr[5])
    iv = inertia_times(th, o, v[0], v[1], v[2], v[3], v[4], v[5])
    vxvr = mcross(v, vr)
    ivxvr = inertia_times(th, o, vxvr[0], vxvr[1], vxvr[2], vxvr[3], vxvr[4], vxvr[5])
    t1 = fcross(v, ivr)
    t2 = fcross(vr, iv)
    return (ia[0] + 0.5 * (t1[0] + t2[0] - ivxvr[0]), ia[1] + 0.5 * (t1[1] + t2[1] - ivxvr[1]),
            ia[2] + 0.5 * (t1[2] + t2[2] - ivxvr[2]), ia[3] + 0.5 * (t1[3] + t2[3] - ivxvr[3]),
            ia[4] + 0.5 * (t1[4] + t2[4] - ivxvr[4]), ia[5] + 0.5 * (t1[5] + t2[5] - ivxvr[5]))


@njit(cache=True, inline="always")
def grad_bilinear(a, b, s, out, o):
    """out[o:o+10] += s · ∂(aᵀ I(θ) b)/∂θ for one link (a, b motion 6-tuples)."""
    out[o] += s * (a[3] * b[3] + a[4] * b[4] + a[5] * b[5])
    c0, c1, c2 = cross3(b[3], b[4], b[5], a[0], a[1], a[2])
    d0, d1, d2 = cross3(a[3], a[4], a[5], b[0], b[1], b[2])
    out[o + 1] += s * (c0 + d0)
    out[o + 2] += s * (c1 + d1)
    out[o + 3] += s * (c2 + d2)
    out[o + 4] += s * (a[0] * b[0])
    out[o + 5] += s * (a[0] * b[1] + a[1] * b[0])
    out[o + 6] += s * (a[1] * b[1])
    out[o + 7] += s * (a[0] * b[2] + a[2] * b[0])
    out[o + 8] += s * (a[1] * b[2] + a[2] * b[1])
    out[o + 9] += s * (a[2] * b[2])

r"""Stick figures of the agents for the console: joint positions in the base frame.

=============  ==================================================================================
model          points of one agent at configuration q
=============  ==================================================================================
``planar2``    base (0, 0, 0), elbow l1·(cos q1, sin q1, 0), tip = elbow + l2·(cos(q1 + q2),
               sin(q1 + q2), 0) with **l2 = 2·lc2** (planar2 has no second link length: its
               centre of mass lc2 drawn at mid-link)
serial chain   base (0, 0, 0) and the origin of every joint frame of
               ``model.desc.forward_kinematics(q)`` (n + 1 points; the tool flange beyond the
               last joint is not drawn)
=============  ==================================================================================
"""

from __future__ import annotations

from typing import Any

import numpy as np


def is_planar(sc: Any) -> bool:
    """True for the closed-form planar 2-link model (2D view), False for serial chains (3D)."""
    return str(sc.data["plant"]["model"]) == "planar2"


def planar_links(sc: Any) -> np.ndarray:
    """(A, 2) drawn link lengths [l1, 2·lc2] of every agent (master first) of a planar2 run."""
    plant = sc.data["plant"]
    rows = [plant["master"]]
    if plant.get("slaves"):
        rows += list(plant["slaves"])
    else:
        rows += [plant["slave"]] * sc.N
    return np.array([[float(r["l1"]), 2.0 * float(r["lc2"])] for r in rows[: sc.N + 1]])


def points(sc: Any, agents: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Joint positions of ``agents`` at configurations ``q``.

    Parameters
    ----------
    sc : Scenario
    agents : ndarray of int, (a,)
        Agent indices (0 = master) of the columns of ``q``.
    q : ndarray, (L, a, n)
        Configurations (joint positions, or virtual-system states read as configurations).

    Returns
    -------
    ndarray, (L, a, P, 3)
        P = 3 for planar2, n + 1 for a chain (module table).
    """
    q = np.asarray(q, dtype=float)
    L, a, n = q.shape
    agents = np.asarray(agents, dtype=int)
    if is_planar(sc):
        links = planar_links(sc)[agents]  # (a, 2)
        out = np.zeros((L, a, 3, 3))
        a1 = q[..., 0]
        a12 = q[..., 0] + q[..., 1]
        out[:, :, 1, 0] = links[:, 0] * np.cos(a1)
        out[:, :, 1, 1] = links[:, 0] * np.sin(a1)
        out[:, :, 2, 0] = out[:, :, 1, 0] + links[:, 1] * np.cos(a12)
        out[:, :, 2, 1] = out[:, :, 1, 1] + links[:, 1] * np.sin(a12)
        return out
    desc = sc.model.desc
    out = np.zeros((L, a, n + 1, 3))
    for li in range(L):
        for ai in range(a):
            qi = q[li, ai]
            if np.all(np.isfinite(qi)):
                out[li, ai, 1:] = desc.forward_kinematics(qi)[:, :3, 3]
            else:
                out[li, ai] = np.nan
    return out


def reach(sc: Any) -> float:
    """A radius that holds every agent's figure (for the view's scale)."""
    if is_planar(sc):
        return float(planar_links(sc).sum(axis=1).max())
    p = points(sc, np.array([0]), np.zeros((1, 1, sc.n)))[0, 0]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    return float(max(seg, 1e-3))

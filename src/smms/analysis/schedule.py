r"""The slave-to-master schedule of a run, reconstructed from its result: which slave the
protocol picked at every slave-side instant, and every slave's network-induced error
η_i(t) = x̂_i(t) − x_si(t) (what TOD weighs, eq. (greatest_error)) on the log's time grid.

The engines log x of every logged agent and the event log holds every slave-side instant with
its pick; x̂_i is piecewise constant, reset to x_si(s_k) when slave i is picked at s_k (eq.
(updating_x_sk)). Exact when the instants lie on the log grid (h a multiple of ``log_dt``, as
in every shipped preset) and every slave is logged; :func:`schedule` says why otherwise.

==============  ========================================================================
name            meaning
==============  ========================================================================
``t``           the log's times (L,)
``eta``         \|η_i(t)\| per slave (L, N) — the sender-side error, before the delay
``pick_t``      the slave-side instants s_k (K,)
``pick``        the picked slave i*_k, 1-based (K,); 0 for ``all``
``eta_at_pick`` \|η_{i*}(s_k)\| just before the reset (K,): the value TOD compared
``eta_max_at_pick`` max_i \|η_i(s_k)\| just before the reset (K,)
==============  ========================================================================

References
----------
Paper eqs. (updating_x_sk), (weighting_matrices), (greatest_error); Definition 1 (the zero
initial hold).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smms.result import EVENT_KINDS


def schedule(res) -> dict[str, Any]:
    """``{"t", "eta", "pick_t", "pick"}`` of a run (module docstring), or ``{"error": why}``."""
    sc = res.scenario
    N = sc.N  # noqa: N806
    la = list(np.asarray(res.log_agents))
    if any(i not in la for i in range(1, N + 1)):
        return {"error": "not every slave is logged ([log] agents)"}
    ev = res.events
    back = ev["kind"] == EVENT_KINDS.index("backward")
    pick_t = np.asarray(ev["t"][back], dtype=float)
    pick = np.asarray(ev["slave"][back], dtype=int)
    t = np.asarray(res.t, dtype=float)
    if t.size < 2:
        return {"error": "the log has fewer than two rows"}
    log_dt = float(t[1] - t[0])
    rows = np.rint(pick_t / log_dt).astype(int)
    if np.any(np.abs(rows * log_dt - pick_t) > 1e-9) or np.any(rows >= t.size):
        return {"error": "slave-side instants are not on the log grid (h not a multiple of "
                "log_dt)"}
    cols = [la.index(i) for i in range(1, N + 1)]
    x = np.asarray(res.x, dtype=float)[:, cols, :]  # (L, N, n)
    init = sc.data["network"]["hold_init"] == "initial"
    xhat = np.array(sc.q0[1:], dtype=float) if init else np.zeros((N, sc.n))
    eta = np.empty((t.size, N))
    at_pick = np.zeros(rows.size)  # |η_{i*}(s_k)| just before the reset: what TOD compared
    max_at = np.zeros(rows.size)  # max_i |η_i(s_k)| just before the reset
    j = 0
    for row in range(t.size):
        while j < rows.size and rows[j] <= row:  # the picks at or before this log time
            i = pick[j]
            max_at[j] = np.linalg.norm(xhat - x[rows[j]], axis=1).max()
            if i > 0:
                at_pick[j] = np.linalg.norm(xhat[i - 1] - x[rows[j], i - 1])
                xhat[i - 1] = x[rows[j], i - 1]
            elif i == 0 or i == -2:  # protocol "all": every slave
                xhat[:] = x[rows[j]]
            j += 1
        eta[row] = np.linalg.norm(xhat - x[row], axis=1)
    return {"t": t, "eta": eta, "pick_t": pick_t, "pick": np.where(pick > 0, pick, 0),
            "eta_at_pick": at_pick, "eta_max_at_pick": max_at}


def plot_schedule(ax_eta, ax_raster, res, label: str, t_max: float | None = None) -> bool:
    """|η_i(t)| of every slave on ``ax_eta`` with the picked slave marked at each instant, and
    the event raster (instant, picked slave) on ``ax_raster``; False (axes annotated) when the
    schedule cannot be reconstructed."""
    s = schedule(res)
    if "error" in s:
        for ax in (ax_eta, ax_raster):
            ax.text(0.5, 0.5, s["error"], ha="center", va="center", transform=ax.transAxes,
                    fontsize=7)
        return False
    t, eta = s["t"], s["eta"]
    keep = t <= (t_max if t_max is not None else t[-1])
    N = eta.shape[1]  # noqa: N806
    for i in range(N):
        line, = ax_eta.semilogy(t[keep], np.maximum(eta[keep, i], 1e-9), lw=0.7,
                                label=f"|η_{i + 1}|")
        sel = (s["pick"] == i + 1) & (s["pick_t"] <= t[keep][-1])
        ax_eta.scatter(s["pick_t"][sel], np.maximum(s["eta_at_pick"][sel], 1e-9), s=4,
                       color=line.get_color(), zorder=3)  # the error each pick removed
    top = float(np.nanmax(eta[keep])) if np.any(keep) else 1.0
    ax_eta.set_ylim(max(top * 1e-4, 1e-12), top * 2)  # resets drop to 0: show 4 decades
    ax_eta.set_title(label, fontsize=8)
    ax_eta.set_ylabel("|x̂_i − x_si| [rad]", fontsize=7)
    ax_eta.grid(alpha=0.3, which="both")
    ax_eta.legend(fontsize=6, ncol=min(N, 4))
    selr = s["pick_t"] <= t[keep][-1]
    ax_raster.scatter(s["pick_t"][selr], s["pick"][selr], s=40, marker="|", lw=1.0)
    ax_raster.set_ylabel("picked slave i*", fontsize=7)
    ax_raster.set_yticks(range(1, N + 1))
    ax_raster.grid(alpha=0.3)
    return True

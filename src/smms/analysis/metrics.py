"""Scalar and time-series metrics of one :class:`~smms.result.Result` (no re-simulation).

Every function takes a result (and window arguments) and returns numbers or arrays; the
experiments (:mod:`smms.experiments`) build their tables from :func:`run_metrics` and the
specialised functions below, so a table cell can always be recomputed from ``simulate`` on the
recorded scenario.

Conventions
-----------
* Errors are in rad (joint space); times in s; rates in events/s.
* "Sync error" is the position error of the real arms, ``max_i |q_m - (q_si - gamma_i)|``
  (``Result.sync_max``); "virtual sync error" is the same for the virtual systems,
  ``max_i |x_m - (x_si - gamma_i)|`` over the logged slaves; "observer error" is ``|q_z - x_z|``.
* Inter-event statistics come from the event log (``Result.events``); an interval equal to one
  base step ``dt`` is the smallest the discrete-time loop can produce (DESIGN §1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "boundedness",
    "contact_intervals",
    "event_stats",
    "iet_by_window",
    "network_error_metrics",
    "observer_error",
    "per_slave_sync_error",
    "rate_by_window",
    "refresh_intervals",
    "recovery_time",
    "run_metrics",
    "theta_error",
    "virtual_sync_error",
    "wall_force",
    "window_max",
    "window_rms",
    "window_rate",
]


def _finite_or_none(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def virtual_sync_error(res) -> np.ndarray:
    """``max_i |x_m - (x_si - gamma_i)|`` over the logged slaves, shape (L,).

    Parameters
    ----------
    res : Result

    Returns
    -------
    ndarray
        NaN rows where the master is not logged or no slave is logged.
    """
    la = np.asarray(res.log_agents)
    if la.size < 2 or la[0] != 0:
        return np.full(res.t.size, np.nan)
    off = res.offsets[la]
    xs = res.x[:, 1:, :] - off[None, 1:, :]
    return np.linalg.norm(res.x[:, :1, :] - xs, axis=2).max(axis=1)


def observer_error(res) -> np.ndarray:
    """``|q_z - x_z|`` of every logged agent, shape (L, a) (columns as ``res.log_agents``)."""
    return np.linalg.norm(res.q - res.x, axis=2)


def theta_error(res) -> np.ndarray:
    """``|theta_hat_z - theta_z|`` of every logged agent over time, shape (L, a)."""
    th = res.theta[np.asarray(res.log_agents)]
    return np.linalg.norm(res.theta_hat - th[None, :, :], axis=2)


def window_rms(t: np.ndarray, y: np.ndarray, t0: float = -np.inf, t1: float = np.inf
               ) -> float | None:
    """Root mean square of ``y`` over the samples with ``t0 <= t <= t1`` (None if none)."""
    m = (t >= t0) & (t <= t1) & np.isfinite(y)
    if not m.any():
        return None
    return float(np.sqrt(np.mean(np.asarray(y)[m] ** 2)))


def window_max(t: np.ndarray, y: np.ndarray, t0: float = -np.inf, t1: float = np.inf
               ) -> float | None:
    """Maximum of ``y`` over the samples with ``t0 <= t <= t1`` (None if none)."""
    m = (t >= t0) & (t <= t1) & np.isfinite(y)
    if not m.any():
        return None
    return float(np.max(np.asarray(y)[m]))


def event_stats(res, kind: str, agent: int | None = None) -> dict[str, Any]:
    """Counts, rate and inter-event statistics of one event stream, with a Zeno check.

    Parameters
    ----------
    res : Result
    kind : {"control", "forward", "backward"}
    agent : int, optional
        Agent index for ``kind = "control"`` (0 = master).

    Returns
    -------
    dict
        ``count`` (from the summary counters, exact even if the log was truncated), ``rate``
        [1/s], ``min``, ``mean``, ``p1``, ``p5``, ``p50``, ``p95`` [s] of the logged intervals,
        ``frac_dt`` (fraction of intervals equal to one step ``dt``), ``frac_le_2dt``,
        ``zeno_free`` (min interval > 0, i.e. no two events of the stream in one step).
    """
    dt = res.summary["dt"]
    T = max(res.summary["t_end"], dt)
    if kind == "control":
        count = int(res.summary["control_updates"][agent])
    else:
        count = int(res.summary["transmissions"][kind])
    t = res.event_times(kind, agent if kind == "control" else None)
    out: dict[str, Any] = {"count": count, "rate": count / T}
    if t.size < 2:
        out.update(min=None, mean=None, p1=None, p5=None, p50=None, p95=None, frac_dt=None,
                   frac_le_2dt=None, zeno_free=True)
        return out
    d = np.diff(t)
    out.update(
        min=float(d.min()), mean=float(d.mean()),
        p1=float(np.percentile(d, 1)), p5=float(np.percentile(d, 5)),
        p50=float(np.percentile(d, 50)), p95=float(np.percentile(d, 95)),
        frac_dt=float(np.mean(d < 1.5 * dt)), frac_le_2dt=float(np.mean(d < 2.5 * dt)),
        zeno_free=bool(d.min() > 0.5 * dt),
    )
    return out


def iet_by_window(res, kind: str, agent: int | None = None, window: float = 5.0
                  ) -> dict[str, np.ndarray]:
    """Minimum and mean inter-event interval in consecutive time windows.

    Shows Remark (min IET): for ``etc`` the minimum inter-event time shrinks as ``t`` grows.

    Returns
    -------
    dict
        ``t`` (window centres), ``min``, ``mean`` (NaN in windows with < 2 events), ``count``.
    """
    t = res.event_times(kind, agent if kind == "control" else None)
    T = res.summary["t_end"]
    nw = max(1, int(math.ceil(T / window - 1e-9)))
    edges = np.arange(nw + 1) * window
    cen = 0.5 * (edges[1:] + edges[:-1])
    mn = np.full(nw, np.nan)
    me = np.full(nw, np.nan)
    cnt = np.zeros(nw, dtype=int)
    if t.size >= 2:
        d = np.diff(t)
        tt = t[1:]
        idx = np.minimum((tt / window).astype(int), nw - 1)
        for w in range(nw):
            sel = d[idx == w]
            cnt[w] = sel.size
            if sel.size:
                mn[w] = sel.min()
                me[w] = sel.mean()
    return {"t": cen, "min": mn, "mean": me, "count": cnt}


def rate_by_window(res, kind: str, agent: int | None = None, window: float = 5.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Events per second in consecutive windows: ``(centres, rates)``."""
    t = res.event_times(kind, agent if kind == "control" else None)
    T = res.summary["t_end"]
    nw = max(1, int(math.ceil(T / window - 1e-9)))
    edges = np.arange(nw + 1) * window
    cnt, _ = np.histogram(t, bins=edges)
    return 0.5 * (edges[1:] + edges[:-1]), cnt / window


def window_rate(res, kind: str, t0: float, t1: float, agent: int | None = None) -> float | None:
    """Events per second of one stream in the window ``(t0, t1]`` (from the event log).

    Parameters
    ----------
    res : Result
    kind : {"control", "forward", "backward"}
    t0, t1 : float
        Window [s], clipped to the run's horizon; events at ``t = 0`` count when ``t0 = 0``.
    agent : int, optional
        For ``kind = "control"``: one agent (0 = master); None averages over all agents
        (events per second and agent).

    Returns
    -------
    float or None
        None when the clipped window is empty.
    """
    t0, t1 = max(float(t0), 0.0), min(float(t1), float(res.summary["t_end"]))
    if t1 <= t0:
        return None
    t = res.event_times(kind, agent if kind == "control" else None)
    lo = t >= t0 if t0 == 0.0 else t > t0  # a window starting at 0 counts the events at t = 0
    c = int(np.count_nonzero(lo & (t <= t1)))
    per = len(res.summary["control_updates"]) if kind == "control" and agent is None else 1
    return c / (t1 - t0) / per


def per_slave_sync_error(res) -> np.ndarray:
    """``|q_m - (q_si - gamma_i)|`` of every logged slave over time, shape (L, logged slaves).

    Empty (L, 0) when the master or no slave is logged.
    """
    la = np.asarray(res.log_agents)
    if la.size < 2 or la[0] != 0:
        return np.zeros((res.t.size, 0))
    off = res.offsets[la]
    return np.linalg.norm(res.q[:, :1, :] - (res.q[:, 1:, :] - off[None, 1:, :]), axis=2)


def network_error_metrics(res, t_skip: float = 1.0) -> dict[str, float | None]:
    """The network-induced error ``|x̂_i − x_si|`` (what TOD weighs and the proofs bound).

    Parameters
    ----------
    res : Result
        Needs ``net_err_max`` and ``net_err_mean`` (logged by both engines).
    t_skip : float
        Samples with ``t < t_skip`` are left out of the ``*_late`` values (at t = 0 the held
        value is the zero initial hold, Definition 1, not a network effect).

    Returns
    -------
    dict
        ``net_err_rms_of_max`` (RMS over time of the max over slaves), ``net_err_mean`` (mean over
        slaves and time), ``net_err_rms_of_max_late`` (the same RMS over t ≥ t_skip),
        ``net_err_max_late`` (max over slaves and t ≥ t_skip), ``net_err_mean_late`` (mean over
        slaves and t ≥ t_skip); None without the logs.
    """
    keys = ("net_err_rms_of_max", "net_err_mean", "net_err_rms_of_max_late", "net_err_max_late",
            "net_err_mean_late")
    mx, me = getattr(res, "net_err_max", None), getattr(res, "net_err_mean", None)
    if mx is None or me is None or np.size(mx) == 0:
        return dict.fromkeys(keys)
    mx, me = np.asarray(mx, dtype=float), np.asarray(me, dtype=float)
    late = res.t >= t_skip
    return {
        "net_err_rms_of_max": window_rms(res.t, mx),
        "net_err_mean": _finite_or_none(np.nanmean(me)),
        "net_err_rms_of_max_late": window_rms(res.t, mx, t_skip),
        "net_err_max_late": window_max(res.t, mx, t_skip),
        "net_err_mean_late": _finite_or_none(np.nanmean(me[late])) if late.any() else None,
    }


def refresh_intervals(res) -> dict[int, np.ndarray]:
    """Intervals between consecutive slave-to-master transmissions of each slave [s].

    From the event log (``backward`` events carry the transmitting slave); the first interval
    of each slave starts at its first logged transmission.

    Returns
    -------
    dict
        slave index (1-based) → array of intervals (empty with fewer than two transmissions).
    """
    from smms.result import EVENT_KINDS

    ev = res.events
    m = ev["kind"] == EVENT_KINDS.index("backward")
    t, s = ev["t"][m], ev["slave"][m]
    return {int(i): np.diff(t[s == i]) for i in np.unique(s) if i > 0}


def boundedness(res) -> dict[str, Any]:
    """Peaks of the logged signals and whether they are all finite.

    Returns
    -------
    dict
        ``max_abs_q`` [rad], ``max_abs_dq`` [rad/s], ``max_abs_tau`` [N m], ``max_abs_theta_hat``,
        ``all_finite`` (bool), ``status`` (the run's status).
    """
    vals = {"max_abs_q": res.q, "max_abs_dq": res.dq, "max_abs_tau": res.tau,
            "max_abs_theta_hat": res.theta_hat}
    out: dict[str, Any] = {}
    finite = True
    for k, v in vals.items():
        finite &= bool(np.all(np.isfinite(v)))
        out[k] = float(np.nanmax(np.abs(v))) if v.size else None
    out["all_finite"] = finite
    out["status"] = res.summary["status"]
    return out


def _wall_column(res, wall: dict) -> int | None:
    la = list(np.asarray(res.log_agents).tolist())
    return la.index(wall["slave"]) if wall["slave"] in la else None


def wall_force(res, wall: dict) -> np.ndarray:
    """Environment torque of one wall (``[[environment.walls]]`` table) at the log times [N m].

    Same law as the engine: push-back only, ``f = -K pen - B dq`` clipped to push out.
    """
    a = _wall_column(res, wall)
    if a is None:
        return np.full(res.t.size, np.nan)
    j = wall["joint"] - 1
    side = 1.0 if wall.get("side", "upper") == "upper" else -1.0
    pen = (res.q[:, a, j] - wall["position"]) * side
    f = -wall.get("stiffness", 500.0) * pen - wall.get("damping", 5.0) * res.dq[:, a, j] * side
    f = np.minimum(f, 0.0) * side
    return np.where(pen > 0, f, 0.0)


def contact_intervals(res, wall: dict) -> list[tuple[float, float]]:
    """Time intervals ``(start, end)`` during which the wall's slave penetrates it."""
    a = _wall_column(res, wall)
    if a is None:
        return []
    side = 1.0 if wall.get("side", "upper") == "upper" else -1.0
    pen = (res.q[:, a, wall["joint"] - 1] - wall["position"]) * side > 0
    out = []
    i = 0
    n = pen.size
    while i < n:
        if pen[i]:
            j = i
            while j + 1 < n and pen[j + 1]:
                j += 1
            out.append((float(res.t[i]), float(res.t[j])))
            i = j + 1
        else:
            i += 1
    return out


def recovery_time(t: np.ndarray, err: np.ndarray, t_release: float, threshold: float
                  ) -> float | None:
    """Time after ``t_release`` until ``err`` falls below ``threshold`` and stays there.

    Returns None when it never settles below the threshold within the horizon.
    """
    m = t >= t_release
    if not m.any():
        return None
    tt, ee = t[m], err[m]
    above = np.nonzero(~(ee < threshold))[0]
    if above.size == 0:
        return 0.0
    last = above[-1]
    if last + 1 >= tt.size:
        return None
    return float(tt[last + 1] - t_release)


def run_metrics(res) -> dict[str, Any]:
    """The standard scalar metrics of a run (summary fields plus derived errors).

    Every experiment table is built from these keys (or from the summary directly), so a test
    can recompute any cell with ``run_metrics(simulate(load_scenario(toml)))``.

    Returns
    -------
    dict
        ``status``, ``final_sync_error``, ``sync_error_rms``, ``sync_error_max``,
        ``settling_time``, ``sync_error_tail`` (max over the last 10 % of the horizon),
        ``virtual_sync_final``, ``virtual_sync_rms``,
        ``observer_error_final`` (max over logged agents), ``observer_error_rms``,
        ``theta_error_final_master``, ``theta_error_final_slaves`` (max), ``control_updates_total``,
        ``control_updates_saved_pct``, ``forward``, ``backward``, ``backward_messages``
        (slave messages: ``sum(tod_picks)``; ``N`` per instant for ``all``),
        ``forward_saved_pct``, ``backward_saved_pct``, ``periodic_transmissions``,
        ``min_iet_control`` (min over agents), ``min_iet_forward``, ``min_iet_backward``;
        the network-induced error of :func:`network_error_metrics` (``net_err_*``); the worst
        slave (``worst_slave``, 1-based, largest sync-error RMS over time) and its RMS
        (``worst_slave_sync_rms``); ``slave_wait_max``, the longest interval between two
        transmissions of one slave (:func:`refresh_intervals`, max over slaves).
    """
    s = res.summary
    vs = virtual_sync_error(res)
    oe = observer_error(res)
    oe_max = oe.max(axis=1) if oe.size else np.full(res.t.size, np.nan)
    the = s["theta_error_final"]
    ctrl_min = [v for v in s["min_inter_event"]["control"] if v is not None]
    ps = per_slave_sync_error(res)
    if ps.shape[1]:
        ps_rms = np.sqrt(np.nanmean(ps ** 2, axis=0))
        worst = int(np.nanargmax(ps_rms)) if np.isfinite(ps_rms).any() else 0
        worst_slave = int(np.asarray(res.log_agents)[1 + worst])
        worst_rms = _finite_or_none(ps_rms[worst])
    else:
        worst_slave, worst_rms = None, None
    waits = [float(d.max()) for d in refresh_intervals(res).values() if d.size]
    return {
        "status": s["status"],
        "final_sync_error": s["final_sync_error"],
        "sync_error_rms": s["sync_error_rms"],
        "sync_error_max": s["sync_error_max"],
        "settling_time": s["settling_time"],
        "sync_error_tail": window_max(res.t, res.sync_max, 0.9 * float(res.t[-1]))
        if res.t.size else None,
        "virtual_sync_final": _finite_or_none(vs[-1]) if vs.size else None,
        "virtual_sync_rms": window_rms(res.t, vs),
        "observer_error_final": _finite_or_none(oe_max[-1]) if oe_max.size else None,
        "observer_error_rms": window_rms(res.t, oe_max),
        "theta_error_final_master": float(the[0]),
        "theta_error_final_slaves": float(max(the[1:])) if len(the) > 1 else None,
        "control_updates_total": s["control_updates_total"],
        "control_updates_saved_pct": s["control_updates_saved_pct"],
        "forward": s["transmissions"]["forward"],
        "backward": s["transmissions"]["backward"],
        "backward_messages": int(sum(s["tod_picks"])),
        "forward_saved_pct": s["transmissions_saved_pct"]["forward"],
        "backward_saved_pct": s["transmissions_saved_pct"]["backward"],
        "periodic_transmissions": s["periodic_transmissions"],
        "min_iet_control": min(ctrl_min) if ctrl_min else None,
        "min_iet_forward": s["min_inter_event"]["forward"],
        "min_iet_backward": s["min_inter_event"]["backward"],
        **network_error_metrics(res),
        "worst_slave": worst_slave,
        "worst_slave_sync_rms": worst_rms,
        "slave_wait_max": max(waits) if waits else None,
    }

r"""Where the console's data comes from: a :class:`Feed`. :class:`ReplayFeed` serves a finished
run (a :class:`smms.result.Result`); :class:`smms.console.live.LiveFeed` a running ``smms live``.

A feed answers three questions (all JSON-safe dicts):

=============  ===================================================================================
method         returns
=============  ===================================================================================
``meta()``     the static description: run name, scheme, protocol, N, n, view (``2d``/``3d``),
               the agents shown, formation offsets γ_i, h, dt, duration, notes
``series()``   a replay's whole time line (the page plays it locally), None for a live feed
``snapshot()`` a live feed's latest state (streamed by the server as Server-Sent Events),
               None for a replay
=============  ===================================================================================

The replay's ghost x̂_si — what the master last received from slave i — is not logged by the
engine; :func:`ghosts` rebuilds it from the event log (backward transmissions with the picked
slave, kind 2), the backward delay model and the logged x_si: at log time t the master holds
x_si(s) of the latest pick s of slave i with s ≤ t − T_s(t) (the delayed zero-order hold of
DESIGN §1), x_si(s) interpolated linearly between log samples (exact when every instant is a
log time, e.g. ``log_dt`` = h), and the initial hold (zero or x_si(0), ``hold_init``) before
the first arrival.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from smms.console import geometry
from smms.result import json_safe

#: the agent figures a page draws at most (master + this many slaves)
MAX_SLAVES_SHOWN = 16
#: decimals kept in the JSON series (positions in metres, errors in rad)
DECIMALS = 6
#: log samples a replay sends at most (longer logs are strided, the last sample kept)
MAX_FRAMES = 2500


class Feed:
    """A console data source (see the module table). Subclasses override the three methods."""

    mode = "feed"

    def meta(self) -> dict[str, Any]:
        """Static description of the run (JSON-safe)."""
        raise NotImplementedError

    def series(self) -> dict[str, Any] | None:
        """A replay's time line, or None."""
        return None

    def snapshot(self) -> dict[str, Any] | None:
        """A live run's latest state, or None."""
        return None

    def close(self) -> None:
        """Release resources (subscriptions); idempotent."""


def scenario_meta(sc: Any, agents: list[int], mode: str) -> dict[str, Any]:
    """The part of ``meta()`` that depends only on the scenario and the shown agents."""
    planar = geometry.is_planar(sc)
    return {
        "mode": mode, "name": sc.name, "scheme": sc.scheme, "protocol": sc.protocol,
        "N": int(sc.N), "n": int(sc.n), "model": str(sc.data["plant"]["model"]),
        "view": "2d" if planar else "3d", "agents": agents,
        "labels": ["m" if k == 0 else f"s{k}" for k in agents],
        "offsets": np.asarray(sc.offsets)[agents].tolist(), "h": sc.h, "dt": sc.dt,
        "duration": sc.duration, "reach": geometry.reach(sc),
        "links": geometry.planar_links(sc)[agents].tolist() if planar else None,
        "q0": np.asarray(sc.q0)[0].tolist(),
        "trigger": {k: sc.data["trigger"][k] for k in ("sigma", "c_m", "c_s")},
        "delay_bound": {"forward": sc.forward.bound, "backward": sc.backward.bound},
        "hold_init": str(sc.data["network"]["hold_init"]),
    }


def _interp_rows(t: np.ndarray, y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``y`` (L, n) sampled at ``t`` (L,), linearly interpolated at times ``s`` (K,)."""
    return np.stack([np.interp(s, t, y[:, j]) for j in range(y.shape[1])], axis=1)


def ghosts(res: Any, slaves: list[int]) -> np.ndarray:
    """What the master last received from each of ``slaves`` at every log time (module notes).

    Parameters
    ----------
    res : Result
    slaves : list of int
        1-based slave indices, each logged (in ``res.log_agents``).

    Returns
    -------
    ndarray, (L, len(slaves), n)
        x̂_si^recv(t) = x̂_si(t − T_s(t)).

    References
    ----------
    DESIGN §1 (received values are the delayed zero-order hold of what was sent); eq. (2).
    """
    sc = res.scenario
    t = np.asarray(res.t, dtype=float)
    col = {int(a): j for j, a in enumerate(res.log_agents)}
    ev = res.events
    back = ev["kind"] == 2
    cutoff = t - np.asarray(sc.backward(t), dtype=float)
    tol = 1e-9 * sc.dt
    zero_hold = str(sc.data["network"]["hold_init"]) == "zero"
    out = np.zeros((t.size, len(slaves), sc.n))
    for j, i in enumerate(slaves):
        x_i = res.x[:, col[i], :]
        m = back & ((ev["slave"] == i) | (ev["slave"] == -2))
        s = np.sort(ev["t"][m].astype(float))
        sent = _interp_rows(t, x_i, s) if s.size else np.zeros((0, sc.n))
        k = np.searchsorted(s, cutoff + tol, side="right") - 1
        init = np.zeros(sc.n) if zero_hold else x_i[0]
        out[:, j, :] = np.where((k >= 0)[:, None], sent[np.maximum(k, 0)] if s.size else 0.0,
                                init[None, :])
    return out


def rates(res: Any, width: float) -> dict[str, Any]:
    """Event rates in Hz over windows of ``width`` seconds: control updates of the master and
    of the slaves (mean per slave), forward and backward transmissions."""
    ev = res.events
    end = max(float(res.t[-1]) if res.t.size else 0.0, width)
    nb = max(1, int(math.ceil(end / width - 1e-9)))
    edges = np.arange(nb + 1) * width
    N = max(int(res.scenario.N), 1)

    def hist(mask: np.ndarray, scale: float = 1.0) -> list[float]:
        c, _ = np.histogram(ev["t"][mask], bins=edges)
        return (c / width / scale).tolist()

    return {"t": (edges[1:]).tolist(), "width": width,
            "control_m": hist((ev["kind"] == 0) & (ev["agent"] == 0)),
            "control_s": hist((ev["kind"] == 0) & (ev["agent"] > 0), N),
            "forward": hist(ev["kind"] == 1), "backward": hist(ev["kind"] == 2)}


def frame_rows(L: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Indices of the log samples a replay sends: every one up to ``max_frames``, else a
    stride that keeps at most ``max_frames`` and the last sample."""
    if L <= max_frames:
        return np.arange(L)
    stride = int(math.ceil(L / (max_frames - 1)))
    rows = np.arange(0, L, stride)
    return rows if rows[-1] == L - 1 else np.append(rows, L - 1)


def _cumulative(ev_t: np.ndarray, t: np.ndarray) -> list[int]:
    """Number of events at or before every log time."""
    return np.searchsorted(np.sort(ev_t), t + 1e-12, side="right").astype(int).tolist()


class ReplayFeed(Feed):
    """A finished run as a console feed (module notes).

    Parameters
    ----------
    res : Result
        From :func:`smms.simulate.simulate` or :meth:`smms.result.Result.load`.
    max_slaves : int
        Slave figures drawn at most (the plots still cover the first 64 slaves of ``sync``).
    """

    mode = "replay"

    def __init__(self, res: Any, max_slaves: int = MAX_SLAVES_SHOWN) -> None:
        self.res = res
        sc = res.scenario
        logged = [int(a) for a in res.log_agents]
        self.slaves = [a for a in logged if a > 0][: int(max_slaves)]
        self.agents = [0] + self.slaves
        self._series: dict[str, Any] | None = None
        self.notes: list[str] = [
            "x̂ (ghost, dashed) rebuilt from the event log, the backward delay model and the "
            "logged x_si (the engine does not log it)",
            "drops: none offline (the simulator has no faults); deadline misses: n/a offline"]
        if len(self.slaves) < sc.N:
            self.notes.append(f"figures of {len(self.slaves)} of {sc.N} slaves (logged agents "
                              f"{logged[:5]}…)")
        if res.summary.get("events_truncated"):
            self.notes.append("event log truncated: rates, picks and ghosts end early")

    def meta(self) -> dict[str, Any]:
        m = scenario_meta(self.res.scenario, self.agents, "replay")
        s = self.res.summary
        m.update(notes=self.notes, status=s.get("status"),
                 summary={k: s.get(k) for k in (
                     "transmissions", "periodic_transmissions", "transmissions_saved_pct",
                     "control_updates", "control_updates_saved_pct", "tod_picks",
                     "final_sync_error", "sync_error_rms", "network_error", "t_end")})
        return json_safe(m)

    def series(self) -> dict[str, Any]:
        if self._series is None:
            self._series = self._build()
        return self._series

    def _build(self) -> dict[str, Any]:
        res, sc = self.res, self.res.scenario
        col = {int(a): j for j, a in enumerate(res.log_agents)}
        cols = [col[a] for a in self.agents]
        ag = np.array(self.agents)
        off = np.asarray(sc.offsets)[ag]  # (a, n)
        q = res.q[:, cols, :]
        x = res.x[:, cols, :]
        gh = ghosts(res, self.slaves)
        gh_full = np.concatenate([x[:, :1, :], gh], axis=1)  # master: its own x (no ghost)
        r = DECIMALS

        def pts(v: np.ndarray) -> list:
            return np.round(geometry.points(sc, ag, v), r).tolist()

        t_all = np.asarray(res.t, dtype=float)
        rows = frame_rows(t_all.size)
        t = t_all[rows]
        q, x, gh_full = q[rows], x[rows], gh_full[rows]
        ev = res.events
        width = max(10 * sc.h, sc.dt, float(t_all[-1]) / 60.0)
        width = round(width / sc.dt) * sc.dt
        picks = ev["kind"] == 2
        ns = res.sync.shape[1]
        out = {
            "t": np.round(t, 9).tolist(),
            "pose": {"q": pts(q), "x": pts(x), "ghost": pts(gh_full),
                     "aligned": pts(q - off[None]), "ghost_aligned": pts(gh_full - off[None])},
            "sync": np.round(res.sync[rows], r + 3).T.tolist(),
            "sync_slaves": list(range(1, ns + 1)),
            "sync_max": np.round(res.sync_max[rows], r + 3).tolist(),
            "net_err_max": None if res.net_err_max is None
            else np.round(res.net_err_max[rows], r + 3).tolist(),
            "net_err_mean": None if res.net_err_mean is None
            else np.round(res.net_err_mean[rows], r + 3).tolist(),
            "stride": int(rows[1] - rows[0]) if rows.size > 1 else 1,
            "rates": rates(res, width),
            "picks": {"t": np.round(ev["t"][picks], 9).tolist(),
                      "slave": ev["slave"][picks].astype(int).tolist()},
            "counts": {
                "forward": _cumulative(ev["t"][ev["kind"] == 1], t),
                "backward": _cumulative(ev["t"][ev["kind"] == 2], t),
                "control": [_cumulative(ev["t"][(ev["kind"] == 0) & (ev["agent"] == a)], t)
                            for a in self.agents],
                "periodic": (np.floor(t / sc.h + 1e-9).astype(int) + 1).tolist()},
        }
        return json_safe(out)

"""The result of one simulation: decimated time series, the event log and the summary.

================  ===============  ==============================================================
field             shape            meaning
================  ===============  ==============================================================
``t``             (L,)             log times (every ``log_dt``, t = 0 included)
``q dq x dx tau`` (L, a, n)        logged agents' joints, virtual systems, torques
``theta_hat``     (L, a, p)        logged agents' parameter estimates
``log_agents``    (a,)             which agents are logged (0 = master)
``sync``          (L, min(N, 64))  |q_m − (q_si − γ_i)| of the first slaves
``sync_max``      (L,)             max over all slaves of the same
``sync_ms``       (L,)             mean over all slaves of its square
``net_err_max``   (L,)             network-induced error max_i |x̂_i − x_si| (what TOD weighs)
``net_err_mean``  (L,)             mean over slaves of the same
``events``        dict of (E,)     ``t``, ``agent``, ``kind`` (0 control, 1 forward,
                                   2 backward), ``slave`` (picked slave, −2 all, −1 n/a)
================  ===============  ==============================================================

The summary holds every field of DESIGN's ``--json`` contract.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smms.naming import EVENT_KINDS, agent_name  # noqa: F401 - re-exported


@dataclass
class Result:
    """One run's logged data, events and summary (see module docstring)."""

    scenario: Any
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    theta_hat: np.ndarray
    tau: np.ndarray
    log_agents: np.ndarray
    sync: np.ndarray
    sync_max: np.ndarray
    sync_ms: np.ndarray
    events: dict[str, np.ndarray]
    summary: dict[str, Any]
    theta: np.ndarray  # true parameters (A, p)
    offsets: np.ndarray  # (A, n)
    final_state: np.ndarray = field(repr=False, default=None)
    net_err_max: np.ndarray = field(repr=False, default=None)
    net_err_mean: np.ndarray = field(repr=False, default=None)
    #: the controller's τ at the log rows, where the engine logs it apart from the applied
    #: sat(τ) of ``tau`` (serial chains; None for planar2)
    tau_cmd: np.ndarray | None = field(repr=False, default=None)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_state(cls, sc, st, wall_time: float, Q_used=None, certificate=None) -> Result:
        """Build a result from a finished (or stopped) engine state: planar2's
        :class:`~smms.sim.planar_state.EngineState` or a chain's
        :class:`~smms.sim.chain_state.ChainState` (the same fields)."""
        from smms.sim import books as B

        rows = int(st.ist[B.S_LOGROW])
        nev = int(st.ist[B.S_NEV])
        kept = min(nev, st.ev_t.size)
        S = st.agent_state()
        events = {"t": st.ev_t[:kept].copy(), "agent": st.ev_agent[:kept].copy(),
                  "kind": st.ev_kind[:kept].copy(), "slave": st.ev_slave[:kept].copy()}
        ok_rows = slice(0, rows)
        summary = _summary(sc, st, S, rows, wall_time, Q_used)
        if certificate is not None:
            summary["certificate"] = certificate
        if hasattr(st, "plant_summary"):
            summary["plant"] = st.plant_summary(agent_name)
        divergence = _divergence(sc, st)
        if divergence is not None:
            summary["divergence"] = divergence
        return cls(
            scenario=sc, t=st.log_t[ok_rows].copy(), q=st.log_q[ok_rows].copy(),
            dq=st.log_dq[ok_rows].copy(), x=st.log_x[ok_rows].copy(),
            dx=st.log_dx[ok_rows].copy(), theta_hat=st.log_th[ok_rows].copy(),
            tau=st.log_tau[ok_rows].copy(), log_agents=st.log_idx.copy(),
            sync=st.log_sync[ok_rows].copy(), sync_max=st.log_sync_stats[ok_rows, 0].copy(),
            sync_ms=st.log_sync_stats[ok_rows, 1].copy(), events=events, summary=summary,
            theta=sc.theta.copy(), offsets=sc.offsets.copy(), final_state=S,
            net_err_max=st.log_sync_stats[ok_rows, 2].copy(),
            net_err_mean=st.log_sync_stats[ok_rows, 3].copy(),
            tau_cmd=st.tau_cmd[ok_rows].copy() if hasattr(st, "tau_cmd") else None,
        )

    # ------------------------------------------------------------------ views
    @property
    def ok(self) -> bool:
        return self.summary["status"] == "ok"

    def event_times(self, kind: str, agent: int | None = None) -> np.ndarray:
        """Logged event times of ``kind`` (``control``/``forward``/``backward``)."""
        m = self.events["kind"] == EVENT_KINDS.index(kind)
        if agent is not None:
            m &= self.events["agent"] == agent
        return self.events["t"][m]

    def inter_event_percentiles(self, kind: str, agent: int | None = None,
                                pct=(1, 5, 50, 95)) -> dict[str, float] | None:
        """Percentiles of inter-event intervals from the event log (None if < 2 events)."""
        t = self.event_times(kind, agent)
        if t.size < 2:
            return None
        d = np.diff(t)
        return {f"p{p}": float(np.percentile(d, p)) for p in pct}

    def sync_error_at(self, t: float) -> float:
        """Max-over-slaves sync error at the log sample nearest ``t``."""
        return float(self.sync_max[int(np.argmin(np.abs(self.t - t)))])

    # ------------------------------------------------------------------ I/O
    def save(self, out: str | Path, plots: bool = True) -> Path:
        """Write ``summary.json``, ``result.npz``, the resolved ``scenario.toml`` and
        (unless ``plots=False``) the figures into directory ``out``.

        The directory is self-contained: the files the scenario names (``plant.urdf``, a
        ``trace`` delay's ``file``) are copied into ``out/files/`` and ``scenario.toml``
        refers to the copies. One random fingerprint is written into all three files
        (``summary.json``'s ``fingerprint``, ``result.npz``'s ``fingerprint``, the first line
        of ``scenario.toml``); :meth:`load` refuses files whose fingerprints differ."""
        import dataclasses
        import secrets

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        fp = secrets.token_hex(8)
        data = _bundle_files(self.scenario.data, out)
        (out / "summary.json").write_text(json.dumps(json_safe({**self.summary,
                                                                "fingerprint": fp}), indent=1,
                                                     allow_nan=False))
        np.savez_compressed(
            out / "result.npz", t=self.t, q=self.q, dq=self.dq, x=self.x, dx=self.dx,
            theta_hat=self.theta_hat, tau=self.tau, log_agents=self.log_agents, sync=self.sync,
            sync_max=self.sync_max, sync_ms=self.sync_ms, theta=self.theta, offsets=self.offsets,
            final_state=self.final_state, net_err_max=self.net_err_max,
            net_err_mean=self.net_err_mean, fingerprint=np.array(fp),
            **{f"events_{k}": v for k, v in self.events.items()})
        toml = dataclasses.replace(self.scenario, data=data).to_toml()
        (out / "scenario.toml").write_text(f"{FINGERPRINT_LINE}{fp}\n{toml}")
        if plots:
            from smms.analysis.plots import save_figures

            save_figures(self, out)
        return out

    @classmethod
    def load(cls, out: str | Path) -> Result:
        """Read a result written by :meth:`save` (scenario re-validated from its TOML).

        Raises
        ------
        ValueError
            Naming the file: ``result.npz`` not a NumPy archive of a result, ``summary.json``
            not a JSON object, or the three files' fingerprints differ (files of different
            runs put together).
        """
        import zipfile

        from smms.scenario import load_scenario

        out = Path(out)
        try:
            with open(out / "result.npz", "rb") as fh, np.load(fh) as npz:  # no pickles
                z = {k: npz[k] for k in npz.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, AttributeError,
                TypeError) as exc:
            raise ValueError(f"{out / 'result.npz'}: not a result archive written by smms "
                             f"({type(exc).__name__})") from None
        missing = sorted({"t", "q", "dq", "x", "dx", "theta_hat", "tau", "log_agents", "sync",
                          "sync_max", "sync_ms", "theta", "offsets", "final_state"} - set(z))
        if missing:
            raise ValueError(f"{out / 'result.npz'}: not a result archive written by smms "
                             f"(no {', '.join(missing)})")
        summary = json.loads((out / "summary.json").read_text())
        if not isinstance(summary, dict):
            raise ValueError(f"{out / 'summary.json'}: not a JSON object (a summary written "
                             "by smms)")
        text = (out / "scenario.toml").read_text()
        fps = {"summary.json": summary.get("fingerprint"),
               "result.npz": str(z["fingerprint"]) if "fingerprint" in z else None,
               "scenario.toml": text.split("\n", 1)[0][len(FINGERPRINT_LINE):]
               if text.startswith(FINGERPRINT_LINE) else None}
        if any(v is not None for v in fps.values()) and len(set(fps.values())) != 1:
            raise ValueError(f"{out}: summary.json, result.npz and scenario.toml are not of one "
                             "run (fingerprints " + ", ".join(f"{k} {v or 'none'}"
                                                              for k, v in fps.items()) + ")")
        sc = load_scenario(out / "scenario.toml")
        events = {k[len("events_"):]: z[k] for k in z if k.startswith("events_")}
        return cls(scenario=sc, t=z["t"], q=z["q"], dq=z["dq"], x=z["x"], dx=z["dx"],
                   theta_hat=z["theta_hat"], tau=z["tau"], log_agents=z["log_agents"],
                   sync=z["sync"], sync_max=z["sync_max"], sync_ms=z["sync_ms"], events=events,
                   summary=summary, theta=z["theta"], offsets=z["offsets"],
                   final_state=z["final_state"], net_err_max=z.get("net_err_max"),
                   net_err_mean=z.get("net_err_mean"))


FINGERPRINT_LINE = "# smms result fingerprint "


def _bundle_files(data: dict, out: Path) -> dict:
    """A copy of the scenario's ``data`` whose file references (``plant.urdf``, a trace
    delay's ``file``) name copies in ``out/files/`` (copied now), so the directory replays
    after the originals move."""
    import copy
    import shutil

    data = copy.deepcopy(data)
    used: dict[str, Path] = {}

    def bundle(path: str) -> str:
        src = Path(path)
        if not src.is_file():
            return path  # nothing to copy (a shipped robot, a removed file): keep as it was
        name = src.name
        k = 1
        while name in used and used[name] != src.resolve():
            name, k = f"{src.stem}-{k}{src.suffix}", k + 1
        used[name] = src.resolve()
        (out / "files").mkdir(exist_ok=True)
        shutil.copyfile(src, out / "files" / name)
        return f"files/{name}"

    plant = data.get("plant")
    if isinstance(plant, dict) and isinstance(plant.get("urdf"), str):
        plant["urdf"] = bundle(plant["urdf"])
    for table in (data.get("network") or {}).values():
        if isinstance(table, dict) and table.get("kind") == "trace" and \
                isinstance(table.get("file"), str):
            table["file"] = bundle(table["file"])
    return data


def final_sync_errors(S: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """|q_m − (q_si − γ_i)| for every slave from an engine state array ``S`` (A, ≥ n) whose
    first n columns are q (n = ``offsets.shape[1]``)."""
    n = offsets.shape[1]
    return np.linalg.norm(S[0, 0:n] - (S[1:, 0:n] - offsets[1:]), axis=1)


def settling_time(t: np.ndarray, err: np.ndarray, frac: float = 0.02) -> float | None:
    """First time after which ``err`` stays below ``frac`` of its initial value (None if never)."""
    if err.size == 0 or not np.isfinite(err[0]) or err[0] == 0:
        return None
    above = np.nonzero(~(err < frac * err[0]))[0]
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    return float(t[last + 1]) if last + 1 < t.size else None


def json_safe(obj):
    """A copy of ``obj`` that strict JSON accepts: numpy types to Python, non-finite floats
    (a diverged run's NaN or inf) to ``None``."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# ---------------------------------------------------------------------- summary of a state
def _inter_event(stats_row) -> dict:
    """Inter-event statistics of one agent or channel (count, min, mean, max; None below 2)."""
    from smms.sim import books as B

    c = stats_row[B.ST_COUNT]
    if c < 2:
        return {"count": int(c), "min": None, "mean": None, "max": None}
    return {"count": int(c), "min": float(stats_row[B.ST_MIN]),
            "mean": float(stats_row[B.ST_SUM] / (c - 1)), "max": float(stats_row[B.ST_MAX])}


def _summary(sc, st, S: np.ndarray, rows: int, wall_time: float, Q_used) -> dict[str, Any]:
    """The summary of a finished (or stopped) engine state: errors, events, transmissions,
    inter-event times, θ̂ errors, speed (the ``--json`` fields of DESIGN §3)."""
    from smms.sim import books as B

    nev = int(st.ist[B.S_NEV])
    kept = min(nev, st.ev_t.size)
    steps = int(st.ist[B.S_STEP])
    status = int(st.ist[B.S_STATUS])
    A = S.shape[0]
    N = A - 1
    err = final_sync_errors(S, sc.offsets)
    stats = st.log_sync_stats[:rows]
    sync_max, sync_ms, net_max, net_mean = (stats[:, c] for c in range(4))
    t = st.log_t[:rows]
    periodic = steps // sc.h_steps + 1
    ctrl = st.st_ctrl[:, B.ST_COUNT].astype(int).tolist()
    fwd = int(st.st_f[0, B.ST_COUNT])
    bwd = int(st.st_b[0, B.ST_COUNT])
    ctrl_ie = [_inter_event(st.st_ctrl[k]) for k in range(A)]
    return {
        "name": sc.name, "scheme": sc.scheme, "protocol": sc.protocol, "N": N,
        "triggers": {"control": sc.data["trigger"]["kind"],
                     "communication": sc.data["trigger"]["comm_kind"]},
        "duration": sc.duration, "dt": sc.dt, "h": sc.h, "seed": sc.seed,
        "log_dt_effective": sc.log_every * sc.dt,
        "status": ("ok", "diverged", "overflow")[status],
        "t_end": steps * sc.dt, "steps": steps,
        "final_sync_error": float(err.max()) if N else 0.0,
        "sync_error_rms": float(math.sqrt(np.nanmean(sync_ms))) if rows else None,
        "sync_error_max": float(np.nanmax(sync_max)) if rows else None,
        "sync_error_initial": float(sync_max[0]) if rows else None,
        "settling_time": settling_time(t, sync_max),
        "network_error": {
            "max": float(np.nanmax(net_max)) if rows else None,
            "mean": float(np.nanmean(net_mean)) if rows else None,
            "rms_of_max": float(math.sqrt(np.nanmean(net_max ** 2))) if rows else None,
            "final_max": float(net_max[-1]) if rows else None},
        "control_updates": ctrl,
        "control_updates_total": int(sum(ctrl)),
        "transmissions": {"forward": fwd, "backward": bwd},
        "periodic_transmissions": periodic,
        "transmissions_saved_pct": {
            "forward": 100.0 * (1 - fwd / periodic),
            "backward": 100.0 * (1 - bwd / periodic)},
        "control_updates_saved_pct": 100.0 * (1 - sum(ctrl) / (A * (steps + 1))),
        "tod_picks": st.picks.astype(int).tolist(),
        "min_inter_event": {
            "control": [d["min"] for d in ctrl_ie],
            "forward": _inter_event(st.st_f[0])["min"],
            "backward": _inter_event(st.st_b[0])["min"]},
        "inter_event": {"control": ctrl_ie, "forward": _inter_event(st.st_f[0]),
                        "backward": _inter_event(st.st_b[0])},
        "theta_error_final": np.linalg.norm(S[:, 4 * sc.n:] - sc.theta, axis=1).tolist(),
        "Q": None if Q_used is None else np.asarray(Q_used).tolist(),
        "events_logged": kept, "events_total": nev, "events_truncated": nev > kept,
        "wall_time_s": wall_time,
        "robot_steps_per_s": A * steps / wall_time if wall_time > 0 else None,
    }


def _divergence(sc, st) -> dict | None:
    """Where a run stopped early: time, agent and quantity (diverged) or the overflowing
    buffer; None for a run that ended normally."""
    from smms.sim import books as B
    from smms.sim import engine as E

    status = int(st.ist[B.S_STATUS])
    if status == B.STATUS_DIVERGED:
        k = int(st.ist[B.S_BADAGENT])
        col = int(st.ist[B.S_BADQTY])
        qty = st.quantity_name(col) if hasattr(st, "quantity_name") else E.QUANTITIES[col]
        t = int(st.ist[B.S_BADSTEP]) * sc.dt
        return {"time": t, "agent": agent_name(k), "quantity": qty,
                "message": (f"diverged at t = {t:.4f} s: agent {agent_name(k)}, quantity "
                            f"{qty} non-finite or beyond limits.divergence")}
    if status == B.STATUS_OVERFLOW:
        return {"time": int(st.ist[B.S_STEP]) * sc.dt, "agent": None,
                "quantity": "network buffer", "message": "a channel ring buffer overflowed"}
    return None

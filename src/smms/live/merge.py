"""Node reports → one :class:`smms.result.Result` (the outputs of ``smms run``, plus the live
part of the summary): what ``smms live`` writes at the end of a run.

Each node writes ``<node>.json`` (:meth:`smms.live.node.Node.report`); :func:`merge_reports`
rebuilds from them what :meth:`smms.result.Result.from_state` builds from the engine — the
logged states, events, counts, inter-event statistics, the summary — and :func:`live_stats`
the timing and network part (``summary["live"]``). In lockstep the result equals ``smms run``
bit for bit (tests/test_live_nodes.py).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smms.live.operator import merge_command_reports


def _ie(times: Sequence[float]) -> dict[str, Any]:
    """Inter-event statistics as the engine accumulates them (sequential sum of t − last)."""
    c = len(times)
    if c < 2:
        return {"count": c, "min": None, "mean": None, "max": None}
    lo, hi, total = math.inf, -math.inf, 0.0
    last = float(times[0])
    for t in times[1:]:
        d = float(t) - last
        lo, hi, total, last = min(lo, d), max(hi, d), total + d, float(t)
    return {"count": c, "min": lo, "mean": total / (c - 1), "max": hi}


def _rows_by_step(rep: dict, k: int) -> dict[int, list[float]]:
    out: dict[int, list[float]] = {}
    for r in [*rep.get("incarnations", []), rep]:
        steps = r.get("log_steps", [])
        rows = r.get("log_rows", {}).get(str(k), [])
        out.update(zip(steps, rows, strict=False))
    return out


def _agent_logs(sc, reports: dict[str, dict[str, Any]]):
    """(report per agent, final states (A, ·), log steps, logged rows (L, A, · + n)).

    The log steps are those of every robot report (a master lost mid-run does not cut the
    slaves' rows); an agent whose node left no final report (lost mid-run) has its rows up
    to its last checkpoint and a NaN final state (its state at the end is unknown)."""
    A, n = sc.N + 1, sc.n
    width = 4 * n + sc.p
    agent_rep: dict[int, dict] = {}
    for rep in reports.values():
        for k in rep.get("agents", []):
            agent_rep[int(k)] = rep
    S = np.full((A, width), np.nan)  # noqa: N806
    for k, rep in agent_rep.items():
        if not rep.get("running"):
            S[k] = rep["final_state"][str(k)]
    steps: set[int] = set()
    for rep in agent_rep.values():
        for r in [*rep.get("incarnations", []), rep]:
            steps.update(int(st) for st in r.get("log_steps", []))
    log_steps = sorted(steps)
    full = np.full((len(log_steps), A, width + n), np.nan)
    for k, rep in agent_rep.items():
        rows = _rows_by_step(rep, k)
        for r, st in enumerate(log_steps):
            if st in rows:
                full[r, k] = rows[st]
    return agent_rep, S, log_steps, full


def _events(sc, agent_rep: dict[int, dict], master: dict, gw: dict):
    """(event arrays as the engine logs them, control updates per agent, control
    inter-event statistics, forward send times, the gateway's instants)."""
    A = sc.N + 1
    ctrl = [int(agent_rep[k]["control_updates"][str(k)]) if k in agent_rep else 0
            for k in range(A)]
    ev: list[tuple[float, int, int, int]] = []
    ctrl_ie = []
    for k in range(A):
        times = agent_rep[k]["control_times"][str(k)] if k in agent_rep else []
        if sc.scheme == "etc":
            ev += [(tt, k, 0, -1) for tt in times]
            ctrl_ie.append(_ie(times))
        else:  # an update at every step end (t = n·dt, as the engine's clock)
            ctrl_ie.append(_ie([j * sc.dt for j in range(ctrl[k])]))
    fwd_t = master.get("forward_times", [])
    ev += [(tt, 0, 1, -1) for tt in fwd_t]
    inst = gw.get("instants", [])
    for tt, _step, picked in inst:
        p = picked[0] + 1 if len(picked) == 1 else -2
        ev += [(tt, p if p > 0 else -1, 2, p)]
    # the engine's order at one time: at t = 0 the controllers' first updates, then the
    # transmissions; at t > 0 forward, backward, then control (smms.sim.engine.run_steps)
    ev.sort(key=lambda e: (e[0], e[2] if e[0] == 0.0 else (e[2] + 2) % 3))
    events = {"t": np.array([e[0] for e in ev], dtype=float),
              "agent": np.array([e[1] for e in ev], dtype=np.int64),
              "kind": np.array([e[2] for e in ev], dtype=np.int64),
              "slave": np.array([e[3] for e in ev], dtype=np.int64)}
    return events, ctrl, ctrl_ie, fwd_t, inst


def _run_status(reports: dict[str, dict[str, Any]], interrupted: bool,
                health: list[dict[str, Any]]) -> str:
    """diverged > failed > interrupted > degraded > ok (:mod:`smms.live.health`)."""
    from smms.live.health import status_of

    statuses = {r.get("status") for r in reports.values()}
    if "diverged" in statuses:
        return "diverged"
    h = status_of(health)
    if h == "failed":
        return "failed"
    if interrupted or "interrupted" in statuses:
        return "interrupted"
    return h


def _network_error(sc, gw: dict, log_steps: list[int], full: np.ndarray):
    """The network-induced error |x̂_i − x_si| at the log rows the gateway logged (x̂ after
    the instant): (max and mean over slaves per row, NaN where not logged; summary)."""
    N, n, L = sc.N, sc.n, len(log_steps)  # noqa: N806
    xh = dict((int(st), v) for st, v in gw.get("xhat_log", []))
    net = np.full((L, N), np.nan)
    for r, st in enumerate(log_steps):
        if st in xh:
            d = np.asarray(xh[st]).reshape(N, n) - full[r, 1:, 2 * n:3 * n]
            net[r] = np.linalg.norm(d, axis=1)
    seen = ~np.all(np.isnan(net), axis=1)  # rows the gateway logged (absent: NaN)
    nmax = np.full(L, np.nan)
    nmean = np.full(L, np.nan)
    nmax[seen] = np.nanmax(net[seen], axis=1)
    nmean[seen] = np.nanmean(net[seen], axis=1)
    ok = nmax[seen]
    summary = {"max": float(ok.max()) if ok.size else None,
               "mean": float(nmean[seen].mean()) if ok.size else None,
               "rms_of_max": float(math.sqrt(np.mean(ok ** 2))) if ok.size else None,
               "final_max": float(nmax[-1]) if L and seen[-1] else None,
               "rows_without_gateway_log": int(L - int(seen.sum()))}
    return nmax, nmean, summary


def merge_reports(sc, reports: dict[str, dict[str, Any]], *, mode: str, wall_time: float,
                  interrupted: bool = False, key_fingerprint: str | None = None,
                  nodes_dir: Path | None = None, health: list[dict[str, Any]] | None = None,
                  max_miss: float = 0.01, expected: Sequence[str] | None = None):
    """A :class:`smms.result.Result` with every field of ``smms run --json`` built from the
    node reports as :meth:`smms.result.Result.from_state` builds it from the engine, plus
    ``summary["live"]`` (:func:`live_stats`): mode, per-node loop timing (p50/p99/max,
    deadline misses), per channel packets sent/received/rejected and one-way latency, netem
    link counters, per kind totals; ``summary["health"]``
    (:func:`smms.live.health.derive_health` after the coordinator's ``health`` entries) and
    the status it gives (ok, degraded, failed; diverged and interrupted as before).

    Raises
    ------
    ValueError
        If the master's report is missing (the run produced nothing to merge).
    """
    if "master" not in reports:
        raise ValueError("live run: no report from the master node (see its log)")
    import warnings

    with warnings.catch_warnings():  # a lost agent's NaN rows: the statistics skip them
        warnings.simplefilter("ignore", RuntimeWarning)
        return _merge(sc, reports, mode=mode, wall_time=wall_time, interrupted=interrupted,
                      key_fingerprint=key_fingerprint, nodes_dir=nodes_dir, health=health,
                      max_miss=max_miss, expected=expected)


def _merge(sc, reports, *, mode, wall_time, interrupted, key_fingerprint, nodes_dir, health,
           max_miss, expected):
    """:func:`merge_reports` (its body)."""
    from smms.result import EVENT_KINDS, Result, final_sync_errors, settling_time

    assert EVENT_KINDS == ("control", "forward", "backward")
    N, n, A = sc.N, sc.n, sc.N + 1  # noqa: N806
    width = 4 * n + sc.p
    from smms.live.health import derive_health

    master, gw = reports["master"], reports.get("gateway", {})
    agent_rep, S, log_steps, full = _agent_logs(sc, reports)  # noqa: N806
    steps = max(int(r["steps"]) for r in agent_rep.values()) if agent_rep else 0
    L = len(log_steps)  # noqa: N806
    health = derive_health(sc, reports, max_miss=max_miss, known=health,
                           expected=list(expected) if expected is not None else None,
                           lockstep=mode == "lockstep")
    t = np.asarray(log_steps, dtype=float) * sc.dt
    q = full[:, :, :n]
    e2 = ((q[:, :1, :] - (q[:, 1:, :] - sc.offsets[None, 1:, :])) ** 2).sum(axis=2)
    err = np.sqrt(e2)  # as the engine's log: sqrt of the summed squares, mean of e2 / N
    sync_max = np.sqrt(np.nanmax(e2, axis=1)) if L else np.zeros(0)
    sync_ms = np.nansum(e2, axis=1) / np.sum(np.isfinite(e2), axis=1) if L else np.zeros(0)
    la = np.asarray(sc.log_agents, dtype=np.int64)
    sel = full[:, la, :]
    events, ctrl, ctrl_ie, fwd_t, inst = _events(sc, agent_rep, master, gw)
    fwd, bwd = len(fwd_t), len(inst)
    periodic = steps // sc.h_steps + 1
    errs = final_sync_errors(S, sc.offsets)
    status = _run_status(reports, interrupted, health)
    n_ev = int(events["t"].shape[0])
    summary: dict[str, Any] = {
        "name": sc.name, "scheme": sc.scheme, "protocol": sc.protocol, "N": N,
        "duration": sc.duration, "dt": sc.dt, "h": sc.h, "seed": sc.seed,
        "log_dt_effective": sc.log_every * sc.dt,
        "status": status, "health": health, "t_end": steps * sc.dt, "steps": steps,
        "final_sync_error": float(np.nanmax(errs)) if N else 0.0,
        "sync_error_rms": float(math.sqrt(np.nanmean(sync_ms))) if L else None,
        "sync_error_max": float(np.nanmax(sync_max)) if L else None,
        "sync_error_initial": float(sync_max[0]) if L else None,
        "settling_time": settling_time(t, sync_max),
        "control_updates": ctrl, "control_updates_total": int(sum(ctrl)),
        "transmissions": {"forward": fwd, "backward": bwd},
        "periodic_transmissions": periodic,
        "transmissions_saved_pct": {"forward": 100.0 * (1 - fwd / periodic),
                                    "backward": 100.0 * (1 - bwd / periodic)},
        "control_updates_saved_pct": 100.0 * (1 - sum(ctrl) / (A * (steps + 1))),
        "tod_picks": [int(v) for v in gw.get("picks", [0] * N)],
        "min_inter_event": {"control": [d["min"] for d in ctrl_ie],
                            "forward": _ie(fwd_t)["min"],
                            "backward": _ie([i[0] for i in inst])["min"]},
        "inter_event": {"control": ctrl_ie, "forward": _ie(fwd_t),
                        "backward": _ie([i[0] for i in inst])},
        "theta_error_final": np.linalg.norm(S[:, 4 * n:] - sc.theta, axis=1).tolist(),
        "Q": gw.get("Q"), "events_logged": n_ev, "events_total": n_ev,
        "events_truncated": False, "wall_time_s": wall_time,
        "robot_steps_per_s": A * steps / wall_time if wall_time > 0 else None,
    }
    trig = sc.data["trigger"]
    if "kind" in trig:  # the trigger families (the nodes run every family)
        summary["triggers"] = {"control": trig["kind"],
                               "communication": trig.get("comm_kind", "paper")}
    if gw.get("certificate") is not None:
        summary["certificate"] = gw["certificate"]
    errors = {name: r["error"] for name, r in reports.items() if r.get("error")}
    if status == "diverged":
        msg = next(v for name, v in errors.items() if reports[name].get("status") == "diverged")
        summary["divergence"] = {"time": steps * sc.dt, "agent": None, "quantity": None,
                                 "message": msg}
    if N and not np.all(np.isfinite(errs)):  # a lost node: the final error is over the rest
        summary["final_sync_error_slaves"] = [i + 1 for i in range(N) if np.isfinite(errs[i])]
    summary["live"] = live_stats(reports, mode=mode, key_fingerprint=key_fingerprint,
                                 nodes_dir=nodes_dir, errors=errors)
    extra = {}
    if {"net_err_max", "net_err_mean"} <= {f.name for f in dataclasses.fields(Result)}:
        nmax, nmean, summary["network_error"] = _network_error(sc, gw, log_steps, full)
        extra = {"net_err_max": nmax, "net_err_mean": nmean}
    return Result(scenario=sc, t=t, q=sel[:, :, :n].copy(), dq=sel[:, :, n:2 * n].copy(),
                  x=sel[:, :, 2 * n:3 * n].copy(), dx=sel[:, :, 3 * n:4 * n].copy(),
                  theta_hat=sel[:, :, 4 * n:width].copy(), tau=sel[:, :, width:].copy(),
                  log_agents=la, sync=err[:, :min(N, 64)].copy(), sync_max=sync_max,
                  sync_ms=sync_ms, events=events, summary=summary, theta=sc.theta.copy(),
                  offsets=sc.offsets.copy(), final_state=S, **extra)


def live_stats(reports: dict[str, dict[str, Any]], *, mode: str,
               key_fingerprint: str | None = None, nodes_dir: Path | None = None,
               errors: dict[str, str] | None = None) -> dict[str, Any]:
    """The timing and network part of a live summary (see :func:`merge_reports`)."""
    nodes = {}
    channels: dict[str, dict[str, Any]] = {}
    rejected_total: dict[str, int] = {}
    for name, r in sorted(reports.items()):
        loop = r.get("loop")
        nodes[name] = {"role": r["role"], "status": r["status"], "steps": r["steps"],
                       "start_step": r.get("start_step", 0),
                       "incarnations": 1 + len(r.get("incarnations", [])),
                       "loop": loop, "receiver": r.get("receiver"),
                       "mcap": r.get("mcap"), "mcap_counts": r.get("mcap_counts"),
                       "clock": r.get("clock"), "running": bool(r.get("running"))}
        if "operator_targets" in r:  # the console's haptic-device commands (master)
            nodes[name]["operator_targets"] = r["operator_targets"]
        nodes[name]["commands"] = r.get("commands")  # the console's commands it consumed
        for extra in ("trigger", "protocol", "links_final", "network_changes"):
            if extra in r:
                nodes[name][extra] = r[extra]
        for key, c in r.get("channels", {}).items():
            ch = channels.setdefault(key, {"sent": 0, "received": 0, "rejected": {},
                                           "latency": None, "receivers": []})
            ch["sent"] += c["sent"]
            ch["received"] += c["received"]
            for why, v in c["rejected"].items():
                ch["rejected"][why] = ch["rejected"].get(why, 0) + v
                rejected_total[why] = rejected_total.get(why, 0) + v
            if c["received"]:
                ch["receivers"].append({"node": name, **c["latency"]})
    for ch in channels.values():  # the worst receiver's latency is the channel's
        lat = [x for x in ch["receivers"] if x["count"] and x["p50"] is not None]
        if lat:
            ch["latency"] = {"p50": max(x["p50"] for x in lat),
                             "p99": max(x["p99"] for x in lat),
                             "max": max(x["max"] for x in lat)}
    robots = [v["loop"] for v in nodes.values() if v["loop"] and not v["loop"].get("running")]
    netem = reports.get("netem", {})
    kinds: dict[str, dict[str, Any]] = {}
    for key, ch in channels.items():  # one message kind per key (see smms.live.transport)
        tail = key.split("/", 2)[-1]
        kind = "master" if tail.endswith("m/x") else "pick" if tail.endswith("gw/pick") \
            else "slave"
        kd = kinds.setdefault(kind, {"sent": 0, "received": 0, "rejected": 0, "lost": 0})
        if not tail.startswith("net/"):  # the original publication, not the netem's copy
            kd["sent"] += ch["sent"]
        if tail.startswith("net/") or kind == "slave":  # accepted at the route's end
            kd["received"] += ch["received"]
        kd["rejected"] += sum(ch["rejected"].values())
    for kind, d in (("master", "forward"), ("pick", "backward")):
        if netem.get("links") and kind in kinds:
            kinds[kind]["lost"] = netem["links"][d]["lost"]
    node_cmds = {name: v["commands"] for name, v in nodes.items() if v.get("commands")}
    out: dict[str, Any] = {
        "commands": {"nodes": node_cmds, "total": merge_command_reports(node_cmds.values())},
        "mode": mode, "nodes": nodes, "channels": channels, "kinds": kinds,
        "rejected": rejected_total, "links": netem.get("links"), "faults": netem.get("faults"),
        "deadline_misses": sum(v["deadline_misses"] for v in robots) if robots else None,
        "loop_p99_max": max(v["work_p99"] for v in robots) if robots else None,
        "key_fingerprint": key_fingerprint,
        "recordings": str(nodes_dir) if nodes_dir is not None else None,
    }
    if errors:
        out["errors"] = errors
    return out

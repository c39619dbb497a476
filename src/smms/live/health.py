r"""A live run's health: the entries that make its status ``ok``, ``degraded`` or ``failed``
(docs/live.md, "Faults and safety").

Each entry is ``{"kind", "node", "t", "severity", "detail"}`` (``t``: run time in seconds,
``None`` before the start; ``severity``: ``failed``, ``degraded`` or ``info``). Some come from
the coordinator while the run goes on (a node process lost, a refused HELLO), some from the
nodes themselves (a watchdog hold, an e-stop, a clock offset), and the rest are derived here
from the node reports at the end (:func:`derive_health`):

==================  =========  ==============================================================
kind                severity   when
==================  =========  ==============================================================
``node_lost``       failed /   a node's process ended before the run did (master, gateway,
                    degraded   netem, or any node in lockstep or before the start: failed;
                               a slave in real time: degraded, the run goes on); a slave
                               process's entry lists every slave it ran (``slaves``)
``node_error``      failed     a node reported an error
``no_report``       failed /   a node of the run left no report at all
                    degraded
``deadline_misses`` degraded   a loop's miss fraction above ``max_miss`` (default 1 %)
``slave_absent``    degraded   the gateway saw no report of a slave for ``absent_after``
                               (one entry per absent interval, ``until`` its rejoin or None)
``rejected``        degraded   a key's rejected share above the faults' own (corrupt +
                               duplicate) plus :data:`REJECT_MARGIN`
``stale``           degraded   a key's ``stale`` share above :data:`STALE_SHARE`
``picks_lost``      degraded   the master accepted fewer than :data:`PICK_SHARE` of the
                               picks sent in time (one backward delay bound before the end)
                               × (1 − loss)
``netem_lag``       degraded   more than :data:`LATE_SHARE` of a link's releases later than
                               the delay model by more than 50 ms (a starved netem)
``clock_offset``    degraded   a node's clock offset to the coordinator above the staleness
                               bound (the node names itself)
``safe_hold``       degraded   a robot node entered safe hold (watchdog or e-stop)
==================  =========  ==============================================================
"""

from __future__ import annotations

from typing import Any

REJECT_MARGIN = 0.05  #: rejected share tolerated beyond the configured corrupt + duplicate
STALE_SHARE = 0.01  #: stale share of a key above which the run is degraded
PICK_SHARE = 0.8  #: accepted share of the expected picks below which the run is degraded
LATE_SHARE = 0.01  #: share of netem releases later than their bound that degrades a run
CORE = ("master", "gateway", "netem")  #: nodes without which a run cannot go on
SEVERITIES = ("failed", "degraded", "info")


def entry(kind: str, node: str, t: float | None, detail: str, severity: str = "degraded",
          **extra: Any) -> dict[str, Any]:
    """One health entry."""
    if severity not in SEVERITIES:
        raise ValueError(f"health severity {severity!r}: must be one of {SEVERITIES}")
    return {"kind": kind, "node": node, "t": t, "severity": severity, "detail": detail,
            **extra}


def status_of(health: list[dict[str, Any]]) -> str:
    """``failed`` if any entry is, else ``degraded`` if any is, else ``ok``."""
    sev = {h.get("severity") for h in health}
    return "failed" if "failed" in sev else "degraded" if "degraded" in sev else "ok"


def _absences(gw: dict[str, Any]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    open_: dict[int, dict[str, Any]] = {}
    for t, i, kind in gw.get("events", []):
        if kind == "absent":
            e = entry("slave_absent", f"slave{int(i) + 1}", float(t),
                      "no report for longer than --absent-after", until=None)
            open_[int(i)] = e
            out.append(e)
        elif kind == "rejoin" and int(i) in open_:
            e = open_.pop(int(i))
            e["until"] = float(t)
            e["detail"] = f"absent from {e['t']:.3f} to {float(t):.3f} s"
    return out


def derive_health(sc, reports: dict[str, dict[str, Any]], *, max_miss: float = 0.01,
                  expected: list[str] | None = None,
                  known: list[dict[str, Any]] | None = None,
                  lockstep: bool = False) -> list[dict[str, Any]]:
    """The health entries of a run from its node reports (module table), after ``known``
    (the coordinator's own entries, which win over a derived one of the same kind and node).

    Parameters
    ----------
    sc : Scenario
    reports : dict
        :func:`smms.live.node.read_reports`.
    max_miss : float
        Loop miss fraction above which a node is ``deadline_misses``.
    expected : list of str, optional
        The node names of the run (a missing report is ``no_report``).
    known : list of dict, optional
        Entries already recorded (kept first, in order).
    lockstep : bool
        Every lost node is ``failed`` (the virtual clock cannot go on without it).
    """
    out = list(known or [])
    seen = {(h["kind"], h["node"]) for h in out}

    def add(e: dict[str, Any]) -> None:
        if (e["kind"], e["node"]) not in seen or e["kind"] == "slave_absent":
            out.append(e)
            seen.add((e["kind"], e["node"]))

    for name in expected or []:
        if name not in reports:
            add(entry("no_report", name, None, "the node left no report (see its log)",
                      "failed" if name in CORE or lockstep else "degraded"))
    for name, r in reports.items():
        for inc in [*r.get("incarnations", []), r]:
            out.extend(inc.get("health", []))  # the node's own entries, every one
            for e in _incarnation_entries(name, r, inc, seen, lockstep):
                add(e)
        for e in _loop_entries(name, r, max_miss):
            add(e)
    for e in _absences(reports.get("gateway", {})):
        add(e)
    faults = (sc.data["network"].get("faults") or {})
    for e in _channel_entries(reports, faults):
        add(e)
    for e in _pick_entries(sc, reports, faults):
        add(e)
    return out


def _incarnation_entries(name: str, r: dict[str, Any], inc: dict[str, Any], seen: set,
                         lockstep: bool):
    """``node_lost`` (a process that ended without its final report) and ``node_error``
    entries of one incarnation ``inc`` of node ``name`` (report ``r``)."""
    stem = name + (f".{inc['tag']}" if inc.get("tag") else "")
    if inc.get("running") and ("node_lost", name) not in seen and \
            ("node_lost", stem) not in seen:
        sl = list(inc.get("slaves") or r.get("slaves") or [])
        yield entry("node_lost", stem, inc.get("checkpoint_t"),
                    "no final report: the process ended during the run; its records end at "
                    f"its last checkpoint (t = {inc.get('checkpoint_t') or 0:.3f} s)",
                    "failed" if name in CORE or lockstep else "degraded",
                    **({"slaves": sl} if sl else {}))
    if inc.get("status") == "error":
        yield entry("node_error", stem, None, str(inc.get("error")), "failed")


def _loop_entries(name: str, r: dict[str, Any], max_miss: float):
    """``deadline_misses``: node ``name``'s real-time loop missed more than ``max_miss``."""
    loop = r.get("loop") or {}
    mf = loop.get("miss_fraction")
    if mf is not None and mf > max_miss:
        yield entry("deadline_misses", name, None,
                    f"{loop['deadline_misses']} deadline misses and {loop.get('skipped', 0)}"
                    f" skipped of {loop['steps']} steps ({100 * mf:.2f} % > --max-miss "
                    f"{100 * max_miss:g} %)")


def _channel_entries(reports: dict[str, dict[str, Any]], faults: dict[str, Any]):
    """``stale`` and ``rejected`` entries per receiving channel (more than the shares the
    scenario's injected faults explain), and ``netem_lag`` for a late-releasing link."""
    allowed = float(faults.get("corrupt", 0.0)) + float(faults.get("duplicate", 0.0))
    for name, r in reports.items():
        for key, c in r.get("channels", {}).items():
            rej = sum(c["rejected"].values())
            total = rej + c["received"]
            if not total:
                continue
            stale = c["rejected"].get("stale", 0)
            if stale / total > STALE_SHARE:
                yield entry("stale", name, None, f"{key}: {stale} of {total} packets stale "
                            f"({100 * stale / total:.1f} % > {100 * STALE_SHARE:g} %)")
            if rej / total > allowed + REJECT_MARGIN:
                yield entry("rejected", name, None, f"{key}: {rej} of {total} packets "
                            f"rejected {dict(c['rejected'])}")
    for d, lag in (reports.get("netem", {}).get("release_lag") or {}).items():
        if lag["count"] and lag["over"] / lag["count"] > LATE_SHARE:
            yield entry("netem_lag", "netem", None,
                        f"{d} link: {lag['over']} of {lag['count']} packets released more "
                        f"than {lag['bound'] * 1e3:g} ms late (max {lag['max']:.3f} s)")


def _pick_entries(sc, reports: dict[str, dict[str, Any]], faults: dict[str, Any]):
    """``picks_lost``: the master accepted fewer of the gateway's picks than the loss rate
    explains (once both finished)."""
    master, gw = reports.get("master"), reports.get("gateway")
    if not (master and gw and not master.get("running") and not gw.get("running")):
        return
    # the picks that had time to arrive: sent at least one backward delay bound before the
    # end (the later ones are still in flight when the run stops)
    t_end = float(master.get("steps", 0)) * float(sc.dt)
    sent = sum(len(p) for t, _, p in gw.get("instants", [])
               if t <= t_end - float(sc.backward.bound))
    got = sum(c["received"] for k, c in master.get("channels", {}).items()
              if k.endswith("gw/pick"))
    want = PICK_SHARE * (1.0 - float(faults.get("loss", 0.0))) * sent
    if sent and got < want:
        yield entry("picks_lost", "master", None,
                    f"accepted {got} of the {sent} picks the gateway sent in time (< "
                    f"{PICK_SHARE:g} × (1 − loss))")


__all__ = ["CORE", "PICK_SHARE", "REJECT_MARGIN", "STALE_SHARE", "derive_health", "entry",
           "status_of"]

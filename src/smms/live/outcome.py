r"""How a live run ended, for the command line: exit codes by status, the one line saying
what was kept, ``certified`` in the summary, the health lines, and ``smms merge`` (docs/live.md,
"Faults and safety")."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from smms.exitcodes import (  # noqa: F401 - re-exported (their first home)
    EXIT_DEGRADED,
    EXIT_DIVERGED,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    STATUS_EXIT,
)


class Terminated(KeyboardInterrupt):
    """SIGTERM to ``smms live``: handled as Ctrl-C, with exit code 143."""


def on_sigterm(signum, frame) -> None:
    """The SIGTERM handler of ``smms live``: raise :class:`Terminated`."""
    raise Terminated()


def _err(msg: str) -> int:
    sys.stderr.write(f"smms: error: {msg}\n")
    return EXIT_ERROR


def certify_summary(res) -> None:
    """``certified`` in the summary, as ``smms run`` gives it (Theorem 1 or 2 for the
    scenario's constants; a solver failure is reported, never raised)."""
    try:
        from smms.certify.certificates import certified_status

        res.summary["certified"] = certified_status(res.scenario)
    except Exception as exc:  # noqa: BLE001 - the run's result must not be lost to it
        res.summary["certified"] = {"certified": False, "theorem": None, "status": "unknown",
                                    "margin": None, "reason": f"certificate failed: {exc}"}


def kept_line(live, out: Path | None, status: str) -> str:
    """One line: how the run ended and which files were kept."""
    if live is None:
        return f"smms live: {status} before the run was set up; nothing was written"
    d = live.nodes_dir
    reps = sorted(d.glob("*.json")) if d.is_dir() else []
    mcaps = sorted(d.glob("*.mcap")) if d.is_dir() else []
    where = f"{out} (nodes in {d})" if out is not None and (out / "summary.json").exists() \
        else str(d)
    why = f" ({live.failed})" if live.failed else ""
    if not reps and not mcaps:
        if d.is_dir() and out is None and not any(d.iterdir()):
            d.rmdir()
        return f"smms live: {status}{why}; no node had written anything yet, nothing was kept"
    return (f"smms live: {status}{why}; kept {len(reps)} node reports and {len(mcaps)} MCAP "
            f"recordings in {where}")


def ended(live, out: Path | None, stop: KeyboardInterrupt | None) -> int:
    """A run stopped (Ctrl-C, SIGTERM, a lost node) before a result could be merged: the
    kept files in one line, the exit code."""
    status = "failed" if live is not None and live.failed else "interrupted"
    if live is not None and out is not None and live.nodes_dir.is_dir():
        from smms.result import json_safe

        out.mkdir(parents=True, exist_ok=True)  # a summary of what is known, for the record
        summary = {"name": live.sc.name, "status": status, "health": live.health,
                   "steps": 0, "live": {"recordings": str(live.nodes_dir)}}
        (out / "summary.json").write_text(json.dumps(json_safe(summary), allow_nan=False))
    sys.stderr.write(kept_line(live, out, status) + "\n")
    if status == "failed":
        return EXIT_ERROR
    return EXIT_TERMINATED if isinstance(stop, Terminated) else EXIT_INTERRUPTED


def health_lines(health: list | None) -> list[str]:
    """One line per health entry (docs/live.md, "Faults and safety")."""
    out = []
    for h in health or []:
        t = "-" if h.get("t") is None else f"{h['t']:.3f} s"
        out.append(f"health     {h['severity']:<8} {h['kind']:<16} {h['node']:<10} {t:>9}  "
                   f"{h['detail']}")
    return out


def cmd_merge(args) -> int:
    """``smms merge NODES_DIR --out DIR``: the summary and result of a live run rebuilt from
    whatever node files exist (a crashed run's checkpoints included)."""
    from smms.live.merge import merge_reports
    from smms.live.nodes import read_reports
    from smms.result import json_safe
    from smms.scenario import ScenarioError, load_scenario

    nodes = Path(args.nodes_dir)
    out = Path(args.out)
    if not nodes.is_dir():
        return _err(f"NODES_DIR {nodes}: not a directory")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        return _err(f"--out {out}: exists and is not an empty directory")
    try:
        reps = read_reports(nodes)
    except (OSError, ValueError, KeyError) as exc:
        return _err(f"NODES_DIR {nodes}: cannot read the node reports: {exc}")
    if not reps:
        return _err(f"NODES_DIR {nodes}: no node report (<node>.json) in it")
    first = reps.get("master") or next(iter(reps.values()))
    if "scenario" not in first:
        return _err(f"NODES_DIR {nodes}: the reports do not name their scenario (written by "
                    f"an older smms)")
    try:
        sc = load_scenario(first["scenario"], list(first.get("overrides", [])))
        res = merge_reports(sc, reps, mode="lockstep" if first.get("lockstep") else "realtime",
                            wall_time=0.0, nodes_dir=nodes, max_miss=args.max_miss,
                            key_fingerprint=first.get("key_fingerprint"))
    except (ValueError, ScenarioError) as exc:
        return _err(f"smms merge {nodes}: {exc}")
    certify_summary(res)
    res.save(out, plots=not args.no_plots)
    if args.json:
        sys.stdout.write(json.dumps(json_safe(res.summary), allow_nan=False) + "\n")
    else:
        print(human_summary(res.summary))
        print(f"wrote      {out}")
    return STATUS_EXIT.get(res.summary["status"], EXIT_ERROR)


def _f(v, spec: str = ".4g") -> str:
    return "-" if v is None else format(v, spec)


def human_summary(s: dict) -> str:
    """A few lines: the run's outcome, then per node timing and per channel traffic."""
    lv = s["live"]
    lines = [
        f"{s['name']}: {s['scheme']}/{s['protocol']}, N = {s['N']}, {lv['mode']}, "
        f"status {s['status']}, {s['steps']} steps",
        f"sync error initial {_f(s['sync_error_initial'])}, final {_f(s['final_sync_error'])} "
        f"rad; RMS {_f(s['sync_error_rms'])}",
        f"controller updates {s['control_updates']}; transmissions forward "
        f"{s['transmissions']['forward']}, backward {s['transmissions']['backward']}; "
        f"TOD picks {s['tod_picks']}",
        "node        steps  work p50/p99/max (µs)     late p99 (µs)  misses",
    ]
    for name, nd in lv["nodes"].items():
        lp = nd["loop"]
        if lp and lp.get("running"):  # a lost node's last checkpoint
            lines.append(f"{name:<11} {nd['steps']:>5}  (lost: {lp['steps']} steps, "
                         f"{lp['deadline_misses']} misses at its last checkpoint)")
        elif lp:
            lines.append(f"{name:<11} {nd['steps']:>5}  {lp['work_p50'] * 1e6:7.0f} "
                         f"{lp['work_p99'] * 1e6:7.0f} {lp['work_max'] * 1e6:8.0f}   "
                         f"{lp['late_p99'] * 1e6:10.0f}  {lp['deadline_misses']} "
                         f"({100 * lp['miss_fraction']:.2f} %)")
        else:
            lines.append(f"{name:<11} {nd['steps']:>5}  (event-driven or lockstep)")
    lines += scheduling_lines(lv["nodes"])
    lines.append("channel                         sent  recv  rejected  latency p50/p99 (ms)")
    for key, ch in sorted(lv["channels"].items()):
        lat = ch["latency"]
        rej = sum(ch["rejected"].values())
        short = key.split("/", 2)[-1]
        lines.append(f"{short:<30} {ch['sent']:>5} {ch['received']:>5} {rej:>9}  "
                     + (f"{lat['p50'] * 1e3:.3f} / {lat['p99'] * 1e3:.3f}" if lat else "-"))
    if lv.get("links"):
        lines.append("netem " + "; ".join(f"{d}: {v}" for d, v in lv["links"].items()))
    if lv.get("ros2"):
        r = lv["ros2"]
        js = sum(v for k, v in r["counts"].items() if k.endswith("/joint_states"))
        bad = sum(sum(v.values()) for v in r["rejected"].values())
        lines.append(f"ros2 bridge: DDS domain {r['domain']}, {js} joint states published, "
                     f"{r['counts'].get('operator_forwarded', 0)} operator forces forwarded, "
                     f"{bad} refused")
    lines += command_lines(lv.get("commands"))
    lines += health_lines(s.get("health"))
    if s.get("certified"):
        c = s["certified"]
        lines.append(f"certified  {'not covered' if c['certified'] is None else c['certified']}"
                     f" (Theorem {c['theorem']}, {c['status']})")
    return "\n".join(lines)


def scheduling_lines(nodes: dict) -> list[str]:
    """What real-time measures the loops ran with (RealtimeLoop's ``measures``), once when
    every node had the same, else per node; refusals always named."""
    seen = {}
    for name, nd in nodes.items():
        m = (nd.get("loop") or {}).get("measures")
        if m:
            sched = (f"SCHED_FIFO {m['priority']}" if m.get("sched") == "fifo" else
                     "normal scheduling")
            if m.get("others_priority"):
                sched += f", other threads FIFO {m['others_priority']}"
            sched += f", GC {m.get('gc')}, spin {m.get('spin_us', 0):g} µs, catch-up " \
                f"{m.get('catch_up', 'burst')}"
            if m.get("refused"):
                sched += f" (refused: {'; '.join(map(str, m['refused']))})"
            seen[name] = sched
    if not seen:
        return []
    if len(set(seen.values())) == 1:
        return [f"loops      {next(iter(seen.values()))} (docs/realtime.md)"]
    return [f"loop {name:<6} {v}" for name, v in seen.items()]


def command_lines(cmds: dict | None) -> list[str]:
    """The console's commands of the run: applied and refused (by reason) per process."""
    if not cmds:
        return []
    per = dict(cmds.get("nodes") or {})
    if cmds.get("coordinator"):
        per["coordinator"] = cmds["coordinator"]
    out = []
    for name, r in per.items():
        if not (r.get("applied") or r.get("refused")):
            continue
        app = ", ".join(f"{c} {v}" for c, v in sorted(r.get("applied", {}).items())) or "-"
        ref = ", ".join(f"{c} {why} {v}" for c, rs in sorted(r.get("refused", {}).items())
                        for why, v in sorted(rs.items())) or "-"
        out.append(f"console commands {name}: applied {app}; refused {ref}")
    return out

"""Command line: ``smms run | certify | presets | sweep | reproduce``.

Thin: parses arguments, calls the public API, prints. Errors in the input are reported as one
line naming the key and the reason, with exit code 2; a diverged run exits with code 3 after
saving what it computed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3


def _print_json(obj: Any) -> None:
    from smms.result import json_safe

    sys.stdout.write(json.dumps(json_safe(obj), allow_nan=False) + "\n")


def _fmt(v, spec=".4g"):
    return "—" if v is None else format(v, spec)


def _human_summary(s: dict) -> str:
    lines = [
        f"scenario   {s['name']}  (scheme {s['scheme']}, protocol {s['protocol']}, "
        f"N = {s['N']}, {s['duration']:g} s at dt = {s['dt']:g} s, h = {s['h']:g} s)",
        f"status     {s['status']}" + (f" — {s['divergence']['message']}"
                                       if "divergence" in s else ""),
    ]
    if "certified" in s:
        c = s["certified"]
        lines.append(f"certified  {c['certified']} (Theorem {c['theorem']}, {c['status']}"
                     + (f", margin {_fmt(c['margin'], '.3g')}" if c.get("margin") is not None
                        else "") + (f"; {c['reason']}" if c.get("reason") else "") + ")")
    ratio = (s["sync_error_initial"] / s["final_sync_error"]
             if s.get("final_sync_error") and s.get("sync_error_initial") else None)
    lines += [
        f"sync error initial {_fmt(s['sync_error_initial'])} rad, final "
        f"{_fmt(s['final_sync_error'])} rad (reduced {_fmt(ratio, '.3g')}×), "
        f"RMS {_fmt(s['sync_error_rms'])} rad, settles (2 %) at {_fmt(s['settling_time'])} s",
        f"controller updates {s['control_updates'][:8]}{' …' if s['N'] > 7 else ''} "
        f"({s['control_updates_saved_pct']:.1f} % fewer than every step)",
        f"transmissions forward {s['transmissions']['forward']}, backward "
        f"{s['transmissions']['backward']} (periodic would send {s['periodic_transmissions']} "
        f"each: saved {s['transmissions_saved_pct']['forward']:.1f} % / "
        f"{s['transmissions_saved_pct']['backward']:.1f} %)",
        f"TOD picks  {s['tod_picks'][:10]}{' …' if s['N'] > 10 else ''}",
        f"min inter-event  control {[_fmt(v, '.3g') for v in s['min_inter_event']['control'][:8]]}"
        f", forward {_fmt(s['min_inter_event']['forward'], '.3g')}, backward "
        f"{_fmt(s['min_inter_event']['backward'], '.3g')} s",
        f"speed      {s['wall_time_s']:.3f} s wall, {_fmt(s['robot_steps_per_s'], '.3g')} "
        "robot-steps/s",
    ]
    return "\n".join(lines)


def cmd_run(args) -> int:
    from smms.certificates import certified_status
    from smms.scenario import load_scenario
    from smms.simulate import simulate

    sc = load_scenario(args.scenario, args.set)
    res = simulate(sc, progress=None if not args.json else False)
    if not args.no_certify:
        res.summary["certified"] = certified_status(sc)
    out = args.out
    if out is not None:
        res.save(out, plots=not args.no_plots)
    if args.json:
        _print_json(res.summary)
    else:
        print(_human_summary(res.summary))
        if out is not None:
            print(f"wrote      {Path(out).resolve()} (summary.json, result.npz, scenario.toml"
                  + ("" if args.no_plots else ", figures") + ")")
    return 0 if res.ok else EXIT_DIVERGED


def _human_cert(d: dict) -> str:
    lines = [f"Theorem {d['theorem']} ({'Lemma 1 + ' if d['lemma1'] != 'not needed' else ''}"
             f"{'Xi_i < 0, kappa > sigma' if d['theorem'] == 1 else 'Pi_i < 0'}): "
             f"{d['status'].upper()}",
             f"  Lemma 1: {d['lemma1']}; margin (largest eigenvalue) {_fmt(d['margin'], '.3e')}; "
             f"method {d['method']}, solver {d['solver']}, {d['solve_time_s'] * 1e3:.1f} ms"]
    if d.get("reason"):
        lines.append(f"  why: {d['reason']}")
    if d.get("Q") is not None:
        q = d["Q"]
        lines.append(f"  TOD weights Q_i: {[round(v, 4) for v in q[:10]]}"
                     f"{' …' if len(q) > 10 else ''}")
    for key, label in (("max_h", "largest certified h"), ("max_delay", "largest certified d"),
                       ("max_c", "largest certified c")):
        if key in d:
            m = d[key]
            lines.append(f"  {label}: {m['value']:.6g} (tolerance {m['tol']:.2g}, "
                         f"{m['evaluations']} solves)")
    return "\n".join(lines)


def cmd_certify(args) -> int:
    from smms.certificates import design_from_scenario, theorem_for
    from smms.scenario import load_scenario
    from smms.stability import certify, max_c, max_delay, max_h

    sc = load_scenario(args.scenario, args.set)
    theorem = args.theorem or theorem_for(sc.scheme)
    design = design_from_scenario(sc)
    cert = certify(design, theorem=theorem, method=args.method)
    d = cert.to_dict()
    for what in args.max or []:
        if what == "h":
            d["max_h"] = max_h(design, theorem=theorem, method=args.method).to_dict()
        elif what == "delay":
            d["max_delay"] = max_delay(design, theorem=theorem, method=args.method).to_dict()
        elif what == "c":
            if theorem != 2:
                raise ValueError("--max c: the threshold c enters Theorem 2 only (use "
                                 "--theorem 2)")
            d["max_c"] = max_c(design, method=args.method).to_dict()
    d["scenario"] = sc.name
    if args.json:
        _print_json(d)
    else:
        print(f"scenario {sc.name}: N = {sc.N}, h = {sc.h:g} s, d_m = {sc.forward.bound:g} s, "
              f"d_s = {sc.backward.bound:g} s, p_m = {sc.forward.rate:.3g}, "
              f"p_s = {sc.backward.rate:.3g}")
        print(_human_cert(d))
    return 0 if cert.status != "unknown" else 1


def cmd_presets(args) -> int:
    import tomllib

    from smms.scenario import DEFAULT_PRESET, preset_names, preset_path

    rows = []
    for name in preset_names():
        data = tomllib.loads(preset_path(name).read_text())
        rows.append((name, data.get("description", "")))
    if args.json:
        _print_json([{"name": n, "description": d} for n, d in rows])
        return 0
    width = max(len(n) for n, _ in rows)
    for n, d in rows:
        mark = " (default)" if n == DEFAULT_PRESET else ""
        print(f"{n:<{width}}  {d}{mark}")
    return 0


def cmd_sweep(args) -> int:
    from smms.sweep import run_sweep

    table = run_sweep(args.sweep, out=args.out, scheduler=args.scheduler, workers=args.workers,
                      progress=not args.json)
    if args.json:
        _print_json({"runs": len(table), "out": str(args.out)})
    return 0


def cmd_reproduce(args) -> int:
    from smms.experiments import reproduce

    only = [s.strip() for s in args.only.split(",")] if args.only else None
    path = reproduce(out=args.out, quick=args.quick, only=only)
    print(f"report: {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="smms", description="Single-master multi-slave "
                                "teleoperation: simulate, certify, compare.")
    from smms import __version__

    p.add_argument("--version", action="version", version=f"smms {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="simulate a scenario (default: the paper-etc preset)")
    r.add_argument("scenario", nargs="?", default=None, help="preset name or TOML path")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted key, e.g. network.h=0.01 (repeatable)")
    r.add_argument("--out", type=Path, default=None, help="write results and figures here")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.add_argument("--no-plots", action="store_true", help="do not write figures with --out")
    r.add_argument("--no-certify", action="store_true",
                   help="skip the certificate check of the scenario")
    r.set_defaults(func=cmd_run)

    c = sub.add_parser("certify", help="check the paper's LMIs for a scenario's design")
    c.add_argument("scenario", help="preset name or TOML path")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    c.add_argument("--theorem", type=int, choices=(1, 2), default=None,
                   help="default: 1 for etc/periodic, 2 for etcom")
    c.add_argument("--max", action="append", choices=("h", "delay", "c"),
                   help="also search the largest certified h, delay bound or threshold c")
    c.add_argument("--method", choices=("auto", "symmetric", "reduced", "scalar", "full"),
                   default="auto")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_certify)

    ps = sub.add_parser("presets", help="list the shipped scenarios")
    ps.add_argument("--json", action="store_true")
    ps.set_defaults(func=cmd_presets)

    sw = sub.add_parser("sweep", help="run a parameter sweep (Dask)")
    sw.add_argument("sweep", type=Path, help="sweep TOML file")
    sw.add_argument("--out", type=Path, default=Path("sweep-out"))
    sw.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    sw.add_argument("--workers", type=int, default=None, help="local cluster workers")
    sw.add_argument("--json", action="store_true")
    sw.set_defaults(func=cmd_sweep)

    rp = sub.add_parser("reproduce", help="run the experiments and write the report")
    rp.add_argument("--out", type=Path, default=Path("report"))
    rp.add_argument("--quick", action="store_true", help="short runs, few seeds (CI)")
    rp.add_argument("--only", default=None, help="comma-separated experiment ids, e.g. E3,E4")
    rp.set_defaults(func=cmd_reproduce)
    return p


def main(argv: list[str] | None = None) -> int:
    from smms.scenario import ScenarioError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as exc:
        print(f"smms: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ValueError, FileNotFoundError) as exc:
        print(f"smms: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())

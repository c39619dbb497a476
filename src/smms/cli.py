"""Command line: ``smms run | certify | presets | sweep | reproduce``.

Thin: parses arguments, calls the public API, prints. Whatever the input, the CLI ends with one
of these exit codes and never a Python traceback:

====  ========================================================================================
code  meaning
====  ========================================================================================
0     done
1     ``certify``: the solver was inconclusive; a missing optional extra; an internal error
      (one line; ``SMMS_DEBUG=1`` shows the traceback)
2     bad input: one line naming the key, flag or path and the reason, before any work starts
      (scenario and sweep contents, output paths, size/time guards of :mod:`smms.scenario.guards`)
3     a diverged run (its results are saved)
130   interrupted (Ctrl-C): one line saying what was kept
====  ========================================================================================

Outputs are written atomically (:mod:`smms.outputs`): a results directory is complete or
absent, and an existing one is never overwritten without ``--force``. With ``--json`` stdout
holds only the JSON object: anything else written to file descriptor 1 while working (solver
chatter from C libraries) goes to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from smms.exitcodes import (  # noqa: F401 - the CLI's exit codes (re-exported)
    EXIT_BAD_INPUT,
    EXIT_DIVERGED,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    exit_if_interrupted_while_starting,
)

#: bisection solves of one ``--max`` search (for the certify time estimate)
SEARCH_SOLVES = 30


def _print_json(obj: Any, stream=None) -> None:
    from smms.result import json_safe

    stream = stream or sys.stdout
    stream.write(json.dumps(json_safe(obj), allow_nan=False) + "\n")
    stream.flush()


@contextlib.contextmanager
def _stdout_to_stderr(active: bool) -> Iterator[Any]:
    """While working, send everything written to file descriptor 1 (C solvers included) to
    stderr; yield a stream on the real stdout for the one JSON object."""
    if not active:
        yield sys.stdout
        return
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no usable fd 1 (embedded use): nothing to protect
        yield sys.stdout
        return
    os.dup2(2, 1)
    real = os.fdopen(os.dup(saved), "w", encoding="utf-8", closefd=True)
    try:
        yield real
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        with contextlib.suppress(Exception):
            real.flush()
            real.close()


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
        verdict = "not covered" if c["certified"] is None else c["certified"]
        lines.append(f"certified  {verdict} (Theorem {c['theorem']}, {c['status']}"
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


# --------------------------------------------------------------------------- loading
def _budget(args):
    from smms.scenario.guards import DEFAULT_MAX_TIME, Budget

    return Budget(max_memory=getattr(args, "max_memory", None),
                  max_time=getattr(args, "max_time", None) or DEFAULT_MAX_TIME)


def _load(args, budget):
    """Read, override, guard and validate the scenario of ``args`` (before any work)."""
    from smms.scenario import apply_overrides, from_dict, guards, read_toml, scenario_path

    path = scenario_path(args.scenario)
    data = apply_overrides(read_toml(path, "scenario"), args.set)
    guards.check_raw(data, budget)
    sc = from_dict(data, source=str(path), base_dir=path.parent)
    guards.check_horizon(sc)
    return sc


# --------------------------------------------------------------------------- commands
def cmd_run(args) -> int:
    from smms.certify.certificates import certified_status
    from smms.outputs import RUN_FILES, AtomicDir, AtomicFile
    from smms.scenario import guards
    from smms.simulate import simulate

    budget = _budget(args)
    target = mcap = None
    if args.out is not None:  # the path is checked before anything is loaded or run
        target = AtomicDir(args.out, "--out", force=args.force, owned=RUN_FILES)
    if args.mcap:
        mcap = AtomicFile(args.mcap, "--mcap", force=args.force, within=target)
    sc = _load(args, budget)
    est = guards.check_run(sc, budget)
    try:
        if target is not None:
            target.need_bytes = est.output_bytes
            target.check()
            args.kept = f"nothing was written to {target.final} (an earlier directory there " \
                        "is unchanged)"
        if mcap is not None:
            mcap.check()
        with _stdout_to_stderr(args.json) as stdout:
            res = simulate(sc, progress=None if not args.json else False)
            if not args.no_certify:
                res.summary["certified"] = certified_status(sc)
            if args.mcap:  # the run in the live runtime's MCAP layout (docs/live.md)
                from smms.live.recording import write_result_mcap

                mcap.write(lambda tmp: write_result_mcap(res, tmp))
            out = None
            if target is not None:
                out = target.write(lambda tmp: res.save(tmp, plots=not args.no_plots))
                args.kept = f"the results are complete in {out}"
            if args.json:
                _print_json(res.summary, stdout)
    except BaseException:
        if mcap is not None:
            mcap.discard()
        if target is not None:
            target.discard()
        raise
    if not args.json:
        print(_human_summary(res.summary))
        if out is not None:
            print(f"wrote      {out} (summary.json, result.npz, scenario.toml"
                  + ("" if args.no_plots else ", figures") + ")")
    return EXIT_OK if res.ok else EXIT_DIVERGED


def _human_search(label: str, m: dict) -> list[str]:
    value = m.get("value")
    notes = list(m.get("notes") or [])
    if value is None or value <= 0:
        lo = m.get("bracket", [None, None])[1]
        why = "; ".join(notes) or (f"not certified at the lower end {lo:g}" if lo else "")
        return [f"  {label}: none certified" + (f" — {why}" if why else "")
                + f" ({m['evaluations']} solves)"]
    line = f"  {label}: {value:.6g} (tolerance {_fmt(m.get('tol'), '.2g')}, " \
           f"{m['evaluations']} solves)"
    return [line] + [f"    note: {n}" for n in notes]


def _human_cert(d: dict) -> str:
    lines = [f"Theorem {d['theorem']} ({'Lemma 1 + ' if d['lemma1'] != 'not needed' else ''}"
             f"{'Xi_i < 0, kappa > sigma' if d['theorem'] == 1 else 'Pi_i < 0'}): "
             f"{d['status'].upper()}",
             f"  Lemma 1: {d['lemma1']}; margin (largest eigenvalue) {_fmt(d['margin'], '.3e')}; "
             f"method {d['method']}, solver {d['solver']}, "
             f"{_fmt((d.get('solve_time_s') or 0) * 1e3, '.1f')} ms"]
    if d.get("reason"):
        lines.append(f"  why: {d['reason']}")
    if isinstance(d.get("Q"), dict):
        lines.append(f"  TOD weights Q_i: all {d['Q']['uniform']:.4g} ({d['Q']['count']} slaves)")
    elif d.get("Q") is not None:
        q = d["Q"]
        lines.append(f"  TOD weights Q_i: {[round(v, 4) for v in q[:10]]}"
                     f"{' …' if len(q) > 10 else ''}")
    for key, label in (("max_h", "largest certified h"), ("max_delay", "largest certified d"),
                       ("max_c", "largest certified c")):
        if key in d:
            lines += _human_search(label, d[key])
    if d.get("note"):
        lines.append(f"  note: {d['note']}")
    return "\n".join(lines)


def cmd_certify(args) -> int:
    from smms.certify.certificates import (
        PD_NOTE,
        certify_scenario,
        design_from_scenario,
        hold_note,
        search_scenario,
        theorem_for,
    )
    from smms.scenario import guards

    budget = _budget(args)
    sc = _load(args, budget)
    theorem = args.theorem or theorem_for(sc.scheme)
    if "c" in (args.max or []) and theorem != 2:
        raise _Usage("--max c", "the threshold c enters Theorem 2 only (use --theorem 2, or "
                     "an etcom scenario)")
    design = design_from_scenario(sc)
    method = args.method
    if method == "auto":
        method = "symmetric" if design.homogeneous else "reduced"
    _, seconds = guards.check_certify(sc.N, sc.n, method, budget,
                                      solves=1 + SEARCH_SOLVES * len(set(args.max or [])))
    if seconds > 10:
        sys.stderr.write(f"smms certify: --method {method} at N = {sc.N}: about "
                         f"{seconds / 60:.1f} min of solver time (estimate)\n")
    with _stdout_to_stderr(args.json) as stdout:
        # every distinct joint design is certified (per-joint gains), the binding one reported
        cert = certify_scenario(sc, theorem, method=args.method)
        d = cert.to_dict()
        for what in dict.fromkeys(args.max or []):
            d[f"max_{what}"] = search_scenario(sc, what, theorem, method=args.method).to_dict()
        d["scenario"] = sc.name
        q = d.get("Q")
        if isinstance(q, list) and len(q) > 16 and not args.full_q and len(set(q)) == 1:
            d["Q"] = {"uniform": q[0], "count": len(q)}  # --full-q: the list
        tr = sc.data["trigger"]
        kind = tr["comm_kind"] if sc.scheme == "etcom" else tr["kind"]
        if sc.scheme != "periodic" and kind != "paper":
            d["note"] = (f"the scenario's trigger family '{kind}' is not covered by Theorem "
                         f"{theorem}: this certifies its gains with the paper's trigger")
        d["hold"] = tr["hold"]
        d["controller"] = sc.data["controller"]["kind"]
        extra = hold_note(sc) or (PD_NOTE + "; this certifies the virtual-system design of "
                                  "the same gains" if d["controller"] == "pd" else None)
        if extra is not None:
            d["note"] = "; ".join(v for v in (d.get("note"), extra) if v)
        if args.json:
            _print_json(d, stdout)
    if not args.json:
        print(f"scenario {sc.name}: N = {sc.N}, h = {sc.h:g} s, d_m = {sc.forward.bound:g} s, "
              f"d_s = {sc.backward.bound:g} s, p_m = {sc.forward.rate:.3g}, "
              f"p_s = {sc.backward.rate:.3g}")
        print(_human_cert(d))
    return EXIT_OK if cert.status != "unknown" else EXIT_FAILED


def cmd_presets(args) -> int:
    from smms.scenario import DEFAULT_PRESET, preset_names, preset_path, read_toml

    rows = []
    for name in preset_names():
        data = read_toml(preset_path(name), f"preset {name}")
        rows.append((name, data.get("description", "")))
    if args.json:
        _print_json([{"name": n, "description": d} for n, d in rows])
        return EXIT_OK
    width = max(len(n) for n, _ in rows)
    for n, d in rows:
        mark = " (default)" if n == DEFAULT_PRESET else ""
        print(f"{n:<{width}}  {d}{mark}")
    return EXIT_OK


def cmd_sweep(args) -> int:
    from smms.sweep import run_sweep

    args.kept = ""  # the sweep itself says how many runs it kept, and where
    with _stdout_to_stderr(args.json) as stdout:
        table = run_sweep(args.sweep, out=args.out, scheduler=args.scheduler,
                          workers=args.workers, progress=not args.json, budget=_budget(args),
                          connect_timeout=args.connect_timeout)
        if args.json:
            _print_json({"runs": len(table), "out": str(args.out)}, stdout)
    return EXIT_OK


def cmd_reproduce(args) -> int:
    from smms.experiments import reproduce
    from smms.outputs import REPORT_FILES, AtomicDir

    only = [s.strip() for s in args.only.split(",")] if args.only else None
    target = AtomicDir(args.out, "--out", force=args.force, owned=REPORT_FILES).check()
    args.kept = f"nothing was written to {target.final} (an earlier directory there is " \
                "unchanged)"
    holder: dict[str, Path] = {}

    def work(tmp: Path) -> None:
        holder["path"] = Path(reproduce(out=tmp, quick=args.quick, only=only))

    out = target.write(work)
    print(f"report: {out / holder['path'].name}")
    return EXIT_OK


# --------------------------------------------------------------------------- parser
class _Usage(ValueError):
    """A bad flag value: ``FLAG: reason``."""

    def __init__(self, flag: str, reason: str):
        super().__init__(f"{flag}: {reason}")


def _size(text: str) -> int:
    from smms.scenario.guards import parse_size

    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _seconds(text: str) -> float:
    from smms.scenario.guards import parse_seconds

    try:
        return parse_seconds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1 (got {v})")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text})")
    return v


def _guard_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-memory", type=_size, default=None, metavar="SIZE",
                   help="refuse work estimated to need more memory (e.g. 4G; default: the "
                   "memory available now)")
    p.add_argument("--max-time", type=_seconds, default=None, metavar="DURATION",
                   help="refuse work estimated to take longer (e.g. 2h; default 24h)")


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
    r.add_argument("--out", default=None, metavar="DIR",
                   help="write results and figures into this new directory (atomically)")
    r.add_argument("--force", action="store_true",
                   help="replace an existing results directory given with --out (and an "
                        "existing --mcap file)")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.add_argument("--no-plots", action="store_true", help="do not write figures with --out")
    r.add_argument("--mcap", default=None, metavar="FILE",
                   help="also write the run as MCAP, in the live runtime's layout (the 'live' "
                        "extra)")
    r.add_argument("--no-certify", action="store_true",
                   help="skip the certificate check of the scenario")
    _guard_flags(r)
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
    c.add_argument("--full-q", action="store_true",
                   help="print every TOD weight Q_i (a uniform Q is summarized otherwise)")
    _guard_flags(c)
    c.set_defaults(func=cmd_certify)

    ps = sub.add_parser("presets", help="list the shipped scenarios")
    ps.add_argument("--json", action="store_true")
    ps.set_defaults(func=cmd_presets)

    sw = sub.add_parser("sweep", help="run a parameter sweep (Dask)")
    sw.add_argument("sweep", help="sweep TOML file")
    sw.add_argument("--out", default="sweep-out", metavar="DIR",
                    help="output directory (resumed when it holds the same sweep)")
    sw.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    sw.add_argument("--connect-timeout", type=_positive_float, default=10.0, metavar="SECONDS",
                    help="give up connecting to --scheduler after this long (default 10)")
    sw.add_argument("--workers", type=_positive_int, default=None,
                    help="local cluster workers (default 2)")
    sw.add_argument("--json", action="store_true")
    _guard_flags(sw)
    sw.set_defaults(func=cmd_sweep)

    rp = sub.add_parser("reproduce", help="run the experiments and write the report")
    rp.add_argument("--out", default="report", metavar="DIR",
                    help="write the report into this new directory (atomically)")
    rp.add_argument("--force", action="store_true",
                    help="replace an existing report directory")
    rp.add_argument("--quick", action="store_true", help="short runs, few seeds (CI)")
    rp.add_argument("--only", default=None, help="comma-separated experiment ids, e.g. E3,E4")
    rp.set_defaults(func=cmd_reproduce)

    sc = sub.add_parser("schema", help="print the JSON Schema of scenario files")
    sc.set_defaults(func=cmd_schema)

    from smms.console.cli import add_console_commands
    from smms.live.cli import add_live_commands

    add_live_commands(sub)
    add_console_commands(sub)
    return p


def cmd_schema(args) -> int:
    """``smms schema``: the JSON Schema (draft 2020-12) of scenario files, generated from the
    validator's own tables (:func:`smms.scenario.schema.scenario_schema`)."""
    from smms.scenario.schema import scenario_schema

    sys.stdout.write(json.dumps(scenario_schema(), indent=2, ensure_ascii=False) + "\n")
    return 0


def _error(msg: str) -> None:
    sys.stderr.write(f"smms: error: {msg}\n")
    sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (see the module docstring)."""
    args = None
    try:
        args = build_parser().parse_args(argv)
        args.kept = "nothing was written"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = args.func(args)
        exit_if_interrupted_while_starting()  # `smms node` stopped while starting: exit 130 now
        seen = set()
        for w in caught:  # after a clean finish, each distinct warning once, on one line
            text = " ".join(str(w.message).split())
            if text not in seen:
                seen.add(text)
                sys.stderr.write(f"smms: warning: {text}\n")
        return code
    except KeyboardInterrupt:
        kept = getattr(args, "kept", "nothing was written")
        sys.stderr.write("\nsmms: interrupted" + (f"; {kept}" if kept else "") + "\n")
        return EXIT_INTERRUPTED
    except ValueError as exc:  # ScenarioError, SweepError, OutputError, ResourceError, _Usage
        _error(" ".join(str(exc).split("\n")))
        return EXIT_BAD_INPUT
    except ImportError as exc:
        _error(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        return EXIT_FAILED
    except BrokenPipeError:  # stdout closed early (| head): stop quietly
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        _error(f"{where}{os.strerror(exc.errno) if exc.errno else exc}")
        return EXIT_BAD_INPUT
    except MemoryError:
        _error("out of memory; lower the sizes (plant.slave.count, duration / dt, log_dt) or "
               "set --max-memory to be refused early")
        return EXIT_BAD_INPUT
    except Exception as exc:
        if os.environ.get("SMMS_DEBUG"):
            raise
        _error(f"internal error: {type(exc).__name__}: {' '.join(str(exc).split())} (please "
               "report it; SMMS_DEBUG=1 shows the traceback)")
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())

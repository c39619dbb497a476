"""Machinery shared by the experiments: run levels, jobs, the parallel runner and output files.

An experiment module (``e1`` … ``e8``) exposes ``ID``, ``TITLE``, ``plan(cfg) -> list[Job]`` and
``analyze(cfg, ctx) -> Section``. :func:`run_jobs` executes the jobs of all selected experiments
in one process pool (simulations and certificate searches are independent), then every
experiment's ``analyze`` builds its tables and figures from the outputs in the main process.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smms.analysis.report import Figure, Section, Table, save_figure
from smms.scenario import Scenario, from_dict, load_scenario

MODES = ("tiny", "quick", "full")


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class Config:
    """Run level of the experiments.

    ``full`` is the report's reference level; ``quick`` (CI; < 2 min on 2 cores) shortens runs
    and thins sweeps; ``tiny`` (unit tests only) keeps every code path with seconds-long runs.
    """

    mode: str = "full"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {', '.join(MODES)} (got {self.mode!r})")

    def pick(self, full: Any, quick: Any, tiny: Any = None) -> Any:
        """The value for this level (``tiny`` defaults to ``quick``)."""
        if self.mode == "full":
            return full
        if self.mode == "quick" or tiny is None:
            return quick
        return tiny


# --------------------------------------------------------------------------- jobs
@dataclass
class Job:
    """One independent unit of work: ``fn(*args)`` in a worker; ``key`` is unique."""

    key: str
    fn: Callable[..., Any]
    args: tuple
    toml: str | None = None  # the exact scenario TOML of a simulation job


@dataclass
class RunOut:
    """What a simulation job returns: summary, standard metrics and (if kept) the Result."""

    key: str
    summary: dict
    metrics: dict
    result: Any = None
    toml: str | None = None


def _run_sim(data: dict, source: str, keep: bool, key: str) -> RunOut:
    from smms.analysis.metrics import run_metrics
    from smms.simulate import simulate

    sc = from_dict(data, source=source)
    res = simulate(sc, progress=False)
    return RunOut(key=key, summary=res.summary, metrics=run_metrics(res),
                  result=res if keep else None)


def scenario(base: str, overrides: dict[str, Any] | None = None) -> Scenario:
    """A preset or TOML path with dotted overrides (validated)."""
    return load_scenario(base, overrides or {})


def sim_job(key: str, sc: Scenario, keep: bool = False) -> Job:
    """A simulation job for scenario ``sc``; ``keep`` returns the whole Result (for figures)."""
    return Job(key=key, fn=_run_sim, args=(sc.data, sc.source, keep, key), toml=sc.to_toml())


def _cert_status(data: dict, theorem: int | None) -> dict:
    try:
        from smms.certify.certificates import certify_scenario, theorem_for

        sc = from_dict(data)
        th = theorem_for(sc.scheme) if theorem is None else theorem
        c = certify_scenario(sc, th)
        return {"available": True, "theorem": th, "feasible": bool(c.feasible),
                "status": c.status, "margin": _num(c.margin), "reason": c.reason or ""}
    except Exception as exc:  # noqa: BLE001 - the report must say why, not crash
        return {"available": False, "error": f"{type(exc).__name__}: {exc}"}


def _cert_search(data: dict, what: str, theorem: int, rtol: float) -> dict:
    try:
        from smms.certify import search
        from smms.certify.certificates import design_from_scenario

        design = design_from_scenario(from_dict(data))
        if what == "h":
            r = search.max_h(design, theorem, rtol=rtol)
        elif what == "delay":
            r = search.max_delay(design, theorem, rtol=rtol)
        elif what == "c":
            r = search.max_c(design)
        else:
            raise ValueError(what)
        return {"available": True, "what": what, "theorem": theorem, "value": _num(r.value),
                "tol": _num(r.tol), "bracket": [_num(b) for b in r.bracket],
                "evaluations": r.evaluations, "notes": list(r.notes)}
    except Exception as exc:  # noqa: BLE001
        return {"available": False, "what": what, "theorem": theorem, "value": None,
                "error": f"{type(exc).__name__}: {exc}"}


def cert_job(key: str, sc: Scenario, theorem: int | None = None) -> Job:
    """Certificate status of ``sc`` (its scheme's theorem unless given)."""
    return Job(key=key, fn=_cert_status, args=(sc.data, theorem))


def search_job(key: str, sc: Scenario, what: str, theorem: int = 2, rtol: float = 1e-3) -> Job:
    """Largest certified ``h``, common delay bound or ``c`` for the design of ``sc``."""
    return Job(key=key, fn=_cert_search, args=(sc.data, what, theorem, rtol))


def _num(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _progress(msg: str) -> None:
    sys.stderr.write(f"[smms reproduce] {msg}\n")
    sys.stderr.flush()


def run_jobs(jobs: Sequence[Job], workers: int = 2, label: str = "jobs") -> dict[str, Any]:
    """Execute ``jobs`` (in a process pool when ``workers > 1``); returns ``key → output``.

    Progress goes to stderr about every 10 % of the jobs.
    """
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"duplicate job keys: {dup[:5]}")
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    n = len(jobs)
    step = max(1, n // 10)
    if n == 0:
        return out
    _progress(f"{label}: {n} jobs on {workers} worker(s)")
    if workers <= 1 or n == 1:
        for i, j in enumerate(jobs, 1):
            out[j.key] = j.fn(*j.args)
            if i % step == 0 or i == n:
                _progress(f"{label}: {i}/{n} done ({time.perf_counter() - t0:.1f} s)")
    else:
        from smms.batch import warm

        warm()  # forked workers inherit the compiled engine
        try:
            ctx = mp.get_context("fork")
        except ValueError:  # pragma: no cover - platforms without fork
            ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futs = {pool.submit(j.fn, *j.args): j.key for j in jobs}
            for i, f in enumerate(as_completed(futs), 1):
                out[futs[f]] = f.result()
                if i % step == 0 or i == n:
                    _progress(f"{label}: {i}/{n} done ({time.perf_counter() - t0:.1f} s)")
    for j in jobs:
        if j.toml is not None and isinstance(out.get(j.key), RunOut):
            out[j.key].toml = j.toml
    return out


# --------------------------------------------------------------------------- analysis context
@dataclass
class Context:
    """What ``analyze`` receives: the job outputs and where to write files."""

    cfg: Config
    outputs: dict[str, Any]
    out: Path
    eid: str
    highlights: list[list[Any]] = field(default_factory=list)

    @property
    def exp_dir(self) -> Path:
        d = self.out / self.eid
        d.mkdir(parents=True, exist_ok=True)
        return d

    @property
    def figdir(self) -> Path:
        return self.out / "figures"

    def run(self, key: str) -> RunOut:
        return self.outputs[key]

    def runs(self, prefix: str | None = None) -> dict[str, RunOut]:
        p = prefix or f"{self.eid}."
        return {k: v for k, v in self.outputs.items()
                if k.startswith(p) and isinstance(v, RunOut)}

    def figure(self, fig, name: str, caption: str) -> Figure:
        return save_figure(fig, f"{self.eid}_{name}", caption, self.figdir)

    def highlight(self, what: str, value: Any, source: str) -> None:
        """A row of the report's one-page summary table."""
        self.highlights.append([self.eid, what, value, source])


def write_outputs(ctx: Context, section: Section) -> None:
    """Write the experiment's raw numbers: ``runs.json``, ``runs.csv``, ``tables/*.csv``,
    ``certificates.json`` and every scenario as ``scenarios/<run>.toml``."""
    d = ctx.exp_dir
    runs = ctx.runs()
    sdir = d / "scenarios"
    sdir.mkdir(exist_ok=True)
    blob = {}
    for k, r in runs.items():
        if r.toml is not None:
            (sdir / f"{k}.toml").write_text(r.toml)
            section.scenarios[k] = r.toml
        blob[k] = {"scenario": f"scenarios/{k}.toml", "metrics": r.metrics,
                   "summary": r.summary}
    (d / "runs.json").write_text(json.dumps(blob, indent=1, default=_json))
    if runs:
        cols = sorted({c for r in runs.values() for c in r.metrics})
        lines = ["run," + ",".join(cols)]
        for k, r in runs.items():
            lines.append(k + "," + ",".join(_csv(r.metrics.get(c)) for c in cols))
        (d / "runs.csv").write_text("\n".join(lines) + "\n")
    certs = {k: v for k, v in ctx.outputs.items()
             if k.startswith(f"{ctx.eid}.") and isinstance(v, dict)}
    if certs:
        (d / "certificates.json").write_text(json.dumps(certs, indent=1, default=_json))
    tdir = d / "tables"
    tdir.mkdir(exist_ok=True)
    for t in section.tables():
        (tdir / f"{t.key}.csv").write_text(t.to_csv())
        (tdir / f"{t.key}.json").write_text(json.dumps(
            {"caption": t.caption, "columns": t.columns, "rows": t.rows}, default=_json))


def _csv(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v).replace(",", ";")


def _json(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


# --------------------------------------------------------------------------- small helpers
def plt():
    """matplotlib.pyplot with the headless backend."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as _plt

    return _plt


def mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    """Mean and (population) standard deviation of the non-None values."""
    v = np.array([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return None, None
    return float(v.mean()), float(v.std())


def pm(values: Sequence[float | None], digits: int = 3) -> str:
    """``"mean ± std"`` of the non-None values (``"—"`` if none)."""
    m, s = mean_std(values)
    if m is None:
        return "—"
    return f"{m:.{digits}g} ± {s:.{max(digits - 1, 1)}g}"


def table(key: str, caption: str, columns: list[str], rows: list[list[Any]]) -> Table:
    """Shorthand for :class:`~smms.analysis.report.Table`."""
    return Table(key=key, caption=caption, columns=columns, rows=rows)


def cert_text(c: dict | None) -> str:
    """One-word certificate status for a table cell."""
    if not c or not c.get("available", False):
        return "unavailable"
    return "certified" if c["feasible"] else c["status"]


def synced(m: dict, tol: float = 1e-3) -> str:
    """Classify a run from its metrics: ``sync`` (tail error < tol), ``no sync``, ``diverged``."""
    if m["status"] != "ok":
        return "diverged"
    tail = m.get("sync_error_tail")
    if tail is None:
        tail = m["final_sync_error"]
    return "sync" if tail < tol else "no sync"

"""Parameter sweeps over a grid of scenarios, run on Dask (``smms sweep SWEEP.toml``).

A sweep file (TOML, DESIGN §3) names a base scenario, a number of seeds, fixed overrides and
the varied keys; the grid is the product of the varied keys' values, and every grid point runs
once per seed. The whole file, and every grid point's scenario, is validated before any run
starts; errors are :class:`SweepError` (a :class:`~smms.scenario.ScenarioError`) naming the
sweep key (``vary.network.h``, ``seeds``, ``base``) and the reason.

Runs are grouped into chunks (many runs per Dask task); each task rebuilds its scenarios on the
worker from the base data and the per-run overrides and calls :func:`smms.batch.run_many`.
Finished chunks are written to ``OUT/partial/`` as they arrive, so an interrupted sweep resumes
without redoing finished ``(point, seed)`` runs; the final ``runs.csv`` / ``runs.parquet`` and
the plots are assembled from all parts. See ``docs/sweeps.md``.

Public API: :func:`run_sweep`, :func:`load_sweep`, :class:`Sweep`, :func:`load_runs`,
:func:`plot_sweep`, :class:`SweepError`, :class:`SweepOptionError`.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import itertools
import json
import math
import os
import shutil
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smms.scenario import (
    ScenarioError,
    apply_overrides,
    from_dict,
    preset_names,
    preset_path,
    read_toml,
)

SWEEP_KEYS = ("name", "base", "seeds", "set", "vary", "certify", "chunk")
RANGE_KEYS = {"from", "to", "num", "log"}
RANDOM_KEYS = {"random", "low", "high", "values", "count", "seed"}
RANDOM_KINDS = ("uniform", "loguniform", "choice")
#: metrics drawn in the summary plots (one panel each)
PLOT_METRICS = ("final_sync_error", "sync_error_rms", "transmissions.backward",
                "transmissions.forward", "control_updates_total")
#: columns that differ between two otherwise identical runs (timing)
TIMING_COLUMNS = ("wall_time_s", "robot_steps_per_s", "startup_s")
CERT_COLUMNS = ("certified", "certificate_status", "certificate_margin", "certificate_theorem",
                "certificate_reason")
PARTIAL = "partial"
MANIFEST = "manifest.json"


class SweepError(ScenarioError):
    """A sweep-file problem, naming the sweep key (``vary.network.h``, ``seeds``…) and why."""

    def __init__(self, key: str, reason: str):
        super().__init__(key, reason)
        ValueError.__init__(self, f"sweep key '{key}': {reason}")


class SweepOptionError(ValueError):
    """A bad option of :func:`run_sweep` (``--out``, ``--workers``, ``--scheduler``): names the
    flag, its value and the reason (an unusable directory, an unreachable scheduler…)."""

    def __init__(self, flag: str, value: Any, reason: str):
        self.flag = flag
        super().__init__(f"{flag} {value!r}: {reason}")


def _dask():
    """Import :mod:`distributed` lazily, with an error naming the extra if it is missing."""
    try:
        import distributed
    except ImportError as exc:
        raise ImportError("smms sweep needs Dask: pip install 'smms[sweep]' "
                          f"(could not import distributed: {exc})") from None
    return distributed


def _pandas():
    try:
        import pandas as pd
        import pyarrow  # noqa: F401  (runs.parquet)
    except ImportError as exc:
        raise ImportError("smms sweep needs pandas and pyarrow: pip install 'smms[sweep]' "
                          f"(could not import them: {exc})") from None
    return pd


# --------------------------------------------------------------------------- the sweep file
@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scenario data, fixed overrides and the expanded grid.

    Attributes
    ----------
    name : str
        ``name`` from the file (default: the file's stem).
    path : Path or None
        The sweep file.
    text : str
        The sweep file's text (copied to ``OUT/sweep.toml``).
    base_source : str
        Path of the base scenario TOML (a preset resolves to its shipped file).
    base_data : dict
        The base scenario as parsed TOML (before overrides).
    seeds : int
        Every point runs with ``seed = 0 .. seeds-1``.
    fixed : dict
        The ``[set]`` overrides, as flat dotted keys.
    vary : dict
        Varied dotted key → list of its values, in file order (the grid is their product,
        the first key varying slowest).
    certify : bool
        Add the certificate status of every run.
    chunk : int or None
        Runs per Dask task (None: automatic).
    digest : str
        SHA-256 of everything that determines the results (base data, ``set``, the expanded
        grid, ``seeds``, ``certify``, the smms version); not ``name`` or ``chunk``.
    """

    name: str
    path: Path | None
    text: str
    base_source: str
    base_data: dict
    seeds: int
    fixed: dict
    vary: dict
    certify: bool = True
    chunk: int | None = None
    digest: str = ""
    points: list = field(default_factory=list, repr=False)

    @property
    def n_points(self) -> int:
        """Number of grid points."""
        return len(self.points)

    @property
    def n_runs(self) -> int:
        """Number of runs (points × seeds)."""
        return len(self.points) * self.seeds

    @property
    def base_dir(self) -> str:
        """Directory that relative paths inside the base scenario refer to."""
        return str(Path(self.base_source).parent)

    def overrides(self, point: int, seed: int) -> dict:
        """The dotted-key overrides of run ``(point, seed)`` (``set``, the point, ``seed``)."""
        return {**self.fixed, **self.points[point], "seed": int(seed)}

    def scenario(self, point: int, seed: int = 0):
        """The validated :class:`~smms.scenario.Scenario` of run ``(point, seed)``."""
        return _build(self.base_data, self.base_source, self.base_dir,
                      self.overrides(point, seed))

    def runs(self) -> list[tuple[int, int]]:
        """Every ``(point, seed)`` pair, point-major."""
        return [(p, s) for p in range(self.n_points) for s in range(self.seeds)]


def _build(base: dict, source: str, base_dir: str, overrides: dict):
    return from_dict(apply_overrides(base, overrides), source=source, base_dir=Path(base_dir))


def _flatten_table(prefix: str, table: dict, out: dict, is_leaf: Callable[[dict], bool]) -> None:
    """TOML dotted keys (``network.h = 1``) parse as nested tables; turn them back into
    ``{"network.h": 1}``. A table for which ``is_leaf`` holds is kept as a value."""
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and not is_leaf(v):
            if not v:
                raise SweepError(key, "empty table")
            _flatten_table(key, v, out, is_leaf)
        else:
            out[key] = v


def _is_spec(v: dict) -> bool:
    return "from" in v or "random" in v


def _finite(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SweepError(key, f"must be a finite number (got {v!r})")
    return float(v)


def _count(key: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise SweepError(key, f"must be an integer ≥ 1 (got {v!r})")
    return int(v)


def _expand_range(key: str, spec: dict) -> list:
    """``{from, to, num, log}`` → evenly (or geometrically) spaced values."""
    for k in spec:
        if k not in RANGE_KEYS:
            raise SweepError(f"{key}.{k}", f"unknown range key (allowed: "
                             f"{', '.join(sorted(RANGE_KEYS))})")
    for k in ("from", "to", "num"):
        if k not in spec:
            raise SweepError(f"{key}.{k}", "required in a range { from, to, num }")
    lo = _finite(f"{key}.from", spec["from"])
    hi = _finite(f"{key}.to", spec["to"])
    num = _count(f"{key}.num", spec["num"])
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise SweepError(f"{key}.log", f"must be true or false (got {log!r})")
    if num > 1 and lo == hi:
        raise SweepError(key, f"from = to = {lo:g} with num = {num}: the values would repeat")
    if log:
        if lo <= 0 or hi <= 0:
            raise SweepError(key, f"log = true needs from > 0 and to > 0 (got {lo:g}, {hi:g})")
        values = np.geomspace(lo, hi, num) if num > 1 else np.array([lo])
    else:
        values = np.linspace(lo, hi, num) if num > 1 else np.array([lo])
    values = [float(v) for v in values]
    values[0], values[-1] = lo, (hi if num > 1 else lo)  # exact end points
    ints = (isinstance(spec["from"], int) and isinstance(spec["to"], int)
            and all(float(v).is_integer() for v in values))
    return [int(v) for v in values] if ints else values


def _expand_random(key: str, spec: dict) -> list:
    """``{random = kind, low, high | values, count, seed}`` → ``count`` seeded draws."""
    for k in spec:
        if k not in RANDOM_KEYS:
            raise SweepError(f"{key}.{k}", f"unknown random-draw key (allowed: "
                             f"{', '.join(sorted(RANDOM_KEYS))})")
    kind = spec["random"]
    if kind not in RANDOM_KINDS:
        raise SweepError(f"{key}.random", f"must be one of {', '.join(RANDOM_KINDS)} "
                         f"(got {kind!r})")
    if "count" not in spec:
        raise SweepError(f"{key}.count", "required for a random draw")
    count = _count(f"{key}.count", spec["count"])
    seed = spec.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError(f"{key}.seed", f"must be an integer ≥ 0 (got {seed!r})")
    rng = np.random.default_rng(seed)
    if kind == "choice":
        values = spec.get("values")
        if not isinstance(values, list) or not values:
            raise SweepError(f"{key}.values", "a non-empty list is required for 'choice'")
        for k in ("low", "high"):
            if k in spec:
                raise SweepError(f"{key}.{k}", "not used by random = 'choice'")
        return [copy.deepcopy(values[int(i)]) for i in rng.integers(0, len(values), count)]
    if "values" in spec:
        raise SweepError(f"{key}.values", f"not used by random = {kind!r}")
    for k in ("low", "high"):
        if k not in spec:
            raise SweepError(f"{key}.{k}", f"required for random = {kind!r}")
    lo = _finite(f"{key}.low", spec["low"])
    hi = _finite(f"{key}.high", spec["high"])
    if not lo < hi:
        raise SweepError(key, f"needs low < high (got {lo:g}, {hi:g})")
    if kind == "uniform":
        return [float(v) for v in rng.uniform(lo, hi, count)]
    if lo <= 0:
        raise SweepError(f"{key}.low", f"loguniform needs low > 0 (got {lo:g})")
    return [float(v) for v in np.exp(rng.uniform(math.log(lo), math.log(hi), count))]


def _spec_len(key: str, v: Any) -> int:
    """Number of values a ``[vary]`` entry expands to, without expanding it (0 if malformed:
    the expansion then names the problem)."""
    if isinstance(v, list):
        return len(v)
    if isinstance(v, dict):
        n = v.get("num") if "from" in v else v.get("count")
        if isinstance(n, int) and not isinstance(n, bool) and n > 0:
            return n
    return 0


def _expand(key: str, v: Any) -> list:
    if isinstance(v, list):
        if not v:
            raise SweepError(key, "an empty list of values")
        return copy.deepcopy(v)
    if isinstance(v, dict):
        if "from" in v and "random" in v:
            raise SweepError(key, "give either a range { from, to, num } or a random draw "
                             "{ random = ... }, not both")
        return _expand_range(key, v) if "from" in v else _expand_random(key, v)
    raise SweepError(key, f"must be a list of values, a range {{ from, to, num }} or a random "
                     f"draw {{ random = ... }} (got {v!r})")


def _resolve_base(base: Any, here: Path) -> Path:
    if not isinstance(base, str) or not base:
        raise SweepError("base", f"must be a preset name or a scenario path (got {base!r})")
    candidate = Path(base)
    if not candidate.is_absolute():
        candidate = here / candidate
    looks_like_path = base.endswith(".toml") or "/" in base or os.sep in base
    if looks_like_path:
        if not candidate.is_file():
            raise SweepError("base", f"scenario file not found: {candidate}")
        return candidate
    try:
        return preset_path(base)
    except ScenarioError:
        raise SweepError("base", f"no preset called {base!r} and no file {candidate}; presets: "
                         f"{', '.join(preset_names())}") from None


def _canonical(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in sorted(obj.items())}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, float):
        return repr(obj)
    if hasattr(obj, "isoformat"):
        return obj.isoformat()
    return obj


def _digest(payload: dict) -> str:
    text = json.dumps(_canonical(payload), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _relabel(exc: ScenarioError, fixed: dict, vary: dict, point: dict | None) -> SweepError:
    """Name the sweep key (``vary.K`` / ``set.K``) a scenario error comes from."""
    def owns(k: str) -> bool:
        return (exc.key == k or exc.key.startswith(k + ".") or exc.key.startswith(k + "[")
                or k.startswith(exc.key + "."))

    for k in vary:
        if owns(k) and point is not None:
            return SweepError(f"vary.{k}", f"value {point[k]!r}: {exc.reason} (scenario key "
                              f"'{exc.key}')")
    for k in fixed:
        if owns(k):
            return SweepError(f"set.{k}", f"{exc.reason} (scenario key '{exc.key}')")
    where = "" if point is None else f" at grid point {point}"
    return SweepError("vary" if point else "base", f"scenario key '{exc.key}': "
                      f"{exc.reason}{where}")


def _file_like(v: Any) -> bool:
    return isinstance(v, str) and 0 < len(v) < 4096 and ("." in v or "/" in v or os.sep in v)


def _referenced_files(values: Iterable[Any], base_dir: Path) -> dict[str, str]:
    """SHA-256 of every file the sweep's scenarios refer to (a delay trace, a robot file):
    string values anywhere in the base data, ``[set]`` and ``[vary]`` that name an existing
    file (relative paths: relative to the base scenario, as the scenario resolves them)."""
    found: dict[str, str] = {}
    stack = list(values)
    while stack:
        v = stack.pop()
        if isinstance(v, dict):
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)
        elif _file_like(v):
            p = Path(v) if Path(v).is_absolute() else base_dir / v
            key = str(p)
            if key in found:
                continue
            try:
                if p.is_file():
                    found[key] = hashlib.sha256(p.read_bytes()).hexdigest()
            except OSError as exc:
                raise SweepError("base", f"cannot read {p}, which the scenario refers to: "
                                 f"{os.strerror(exc.errno or 5)}") from None
    return dict(sorted(found.items()))


def load_sweep(path: str | Path, *, validate: bool = True, budget=None) -> Sweep:
    """Read and validate a sweep file.

    Parameters
    ----------
    path : str or Path
        The sweep TOML file.
    validate : bool
        Build every grid point's scenario (seed 0) so that a bad value fails here, before any
        run starts. Seeds only change the ``seed`` key, which every scenario accepts.
    budget : smms.guards.Budget, optional
        Memory and time budget: the number of runs is counted before the grid is expanded,
        and (with ``validate``) every point's run is estimated (:mod:`smms.guards`).

    Returns
    -------
    Sweep

    Raises
    ------
    SweepError
        Naming the sweep key and the reason (:class:`smms.guards.ResourceError`, a
        ``ScenarioError``, when the sweep exceeds the budget).
    """
    from smms import __version__, guards

    path = Path(path)
    try:
        raw = read_toml(path, "sweep")
    except ScenarioError as exc:
        raise SweepError("sweep", exc.reason) from None
    text = path.read_text(encoding="utf-8")
    for k in raw:
        if k not in SWEEP_KEYS:
            raise SweepError(k, f"unknown sweep key (allowed: {', '.join(SWEEP_KEYS)}); "
                             "scenario keys go in [set] or [vary]")
    name = raw.get("name", path.stem)
    if not isinstance(name, str):
        raise SweepError("name", f"must be a string (got {name!r})")
    if "base" not in raw:
        raise SweepError("base", "required: a preset name or a scenario path")
    base_path = _resolve_base(raw["base"], path.parent)
    try:
        base_data = read_toml(base_path, "base")
    except ScenarioError as exc:
        raise SweepError("base", exc.reason) from None
    seeds = raw.get("seeds", 1)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise SweepError("seeds", f"must be an integer ≥ 1 (each point runs with seeds "
                         f"0..seeds-1; got {seeds!r})")
    certify = raw.get("certify", True)
    if not isinstance(certify, bool):
        raise SweepError("certify", f"must be true or false (got {certify!r})")
    chunk = raw.get("chunk", "auto")
    if chunk == "auto":
        chunk = None
    elif isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise SweepError("chunk", f"must be an integer ≥ 1 or \"auto\" (got {chunk!r})")

    fixed: dict[str, Any] = {}
    set_table = raw.get("set", {})
    if not isinstance(set_table, dict):
        raise SweepError("set", "must be a table of dotted scenario keys")
    _flatten_table("", set_table, fixed, lambda v: False)
    vary_table = raw.get("vary", {})
    if not isinstance(vary_table, dict):
        raise SweepError("vary", "must be a table of dotted scenario keys")
    flat_vary: dict[str, Any] = {}
    _flatten_table("", vary_table, flat_vary, _is_spec)
    for k in list(fixed) + list(flat_vary):
        if k == "seed":
            where = "set.seed" if k in fixed else "vary.seed"
            raise SweepError(where, "the seed is set by 'seeds' (each point runs with seeds "
                             "0..seeds-1)")
    lengths = {f"vary.{k}": _spec_len(f"vary.{k}", v) for k, v in flat_vary.items()}
    try:
        guards.check_sweep_size(lengths, seeds, budget)
    except guards.ResourceError as exc:
        raise SweepError(exc.key, exc.reason) from None
    vary = {k: _expand(f"vary.{k}", v) for k, v in flat_vary.items()}
    for k in vary:
        if k in fixed:
            raise SweepError(f"vary.{k}", "also given in [set]")
    for a in vary:  # a key and one of its sub-keys would overwrite each other
        for b in vary:
            if a != b and b.startswith(a + "."):
                raise SweepError(f"vary.{b}", f"overlaps vary.{a}")
    keys = list(vary)
    points = [dict(zip(keys, combo, strict=True))
              for combo in itertools.product(*(vary[k] for k in keys))]
    identity = {"base": base_data, "set": fixed, "vary": vary, "keys": keys, "seeds": seeds,
                "certify": certify, "smms": __version__}
    files = _referenced_files([base_data, fixed, vary], base_path.parent)
    if files:  # only then, so that the digests of sweeps without files stay as they were
        identity["files"] = files
    sw = Sweep(name=name, path=path, text=text, base_source=str(base_path),
               base_data=base_data, seeds=seeds, fixed=fixed, vary=vary, certify=certify,
               chunk=chunk, digest=_digest(identity), points=points)
    if validate:
        validate_sweep(sw, budget)
    return sw


def _guarded_build(sw: Sweep, overrides: dict, budget) -> Any:
    """Build one scenario of the sweep behind the guards of :mod:`smms.guards`."""
    from smms import guards

    data = apply_overrides(sw.base_data, overrides)
    guards.check_raw(data, budget)
    sc = from_dict(data, source=sw.base_source, base_dir=Path(sw.base_dir))
    guards.check_horizon(sc)
    return sc


def validate_sweep(sw: Sweep, budget=None) -> float:
    """Build the base + ``[set]`` scenario, then every grid point's scenario (seed 0), each
    behind the size guards; refuse a sweep whose runs would exceed the time budget.

    Returns
    -------
    float
        Estimated seconds of simulation of one seed of every point (one core).

    Raises
    ------
    SweepError
        Naming ``set.K`` or ``vary.K`` (with the offending value) and the reason.
    """
    from smms import guards

    budget = budget or guards.Budget()
    try:
        _guarded_build(sw, {**sw.fixed, "seed": 0}, budget)
    except ScenarioError as exc:
        raise _relabel(exc, sw.fixed, {}, None) from None
    seconds = 0.0
    batch = min(64, sw.chunk or 8)
    for i, pt in enumerate(sw.points):
        try:
            sc = _guarded_build(sw, sw.overrides(i, 0), budget)
            seconds += guards.check_run(sc, budget, what=f"one run of grid point {i}",
                                        copies=batch).seconds
        except ScenarioError as exc:
            err = _relabel(exc, sw.fixed, sw.vary, pt)
            raise SweepError(err.key, f"{err.reason} (grid point {i})") from None
    if seconds * sw.seeds > budget.max_time * 2:  # two workers by default
        raise SweepError("seeds", f"{sw.n_runs} runs: about {seconds * sw.seeds / 3600:.3g} h "
                         f"of simulation, more than --max-time {budget.max_time / 3600:.3g} h "
                         "on two workers; lower seeds or the grid (or raise --max-time)")
    return seconds


# --------------------------------------------------------------------------- one task
def _cell(v: Any) -> Any:
    """A table cell: scalars as they are, lists and tables as JSON text."""
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return json.dumps(v, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


def flatten_summary(summary: dict) -> dict:
    """Flatten a run summary into table columns.

    Nested tables become dotted columns (``transmissions.forward``,
    ``min_inter_event.backward``); lists (``control_updates``, ``tod_picks``,
    ``min_inter_event.control``, ``Q``…) are kept whole as JSON text in one column, so the
    table's columns do not depend on the number of slaves; the ``certified`` block becomes the
    columns ``certified``, ``certificate_status``, ``certificate_margin``,
    ``certificate_theorem`` and ``certificate_reason``.
    """
    out: dict[str, Any] = {}

    def walk(prefix: str, d: dict) -> None:
        for k, v in d.items():
            key = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                walk(key, v)
            else:
                out[key] = _cell(v)

    cert = summary.get("certified")
    walk("", {k: v for k, v in summary.items() if k != "certified"})
    cert = cert if isinstance(cert, dict) else {}
    out["certified"] = cert.get("certified")
    out["certificate_status"] = cert.get("status")
    out["certificate_margin"] = cert.get("margin")
    out["certificate_theorem"] = cert.get("theorem")
    out["certificate_reason"] = cert.get("reason")
    wall = out.pop("wall_time_s", None)
    out["wall_time_s"] = wall
    return out


def run_chunk(task: dict) -> list[dict]:
    """Run one chunk (a Dask task, or in-process): rebuild the scenarios, call
    :func:`smms.batch.run_many`, return one flat row per run.

    Parameters
    ----------
    task : dict
        ``base`` (scenario data), ``source``, ``base_dir``, ``fixed`` (``[set]``), ``points``
        (point index → its varied values), ``runs`` (list of ``(point, seed)``), ``certify``.

    Returns
    -------
    list of dict
        Rows with ``point``, ``seed``, the varied values, and :func:`flatten_summary`.
    """
    from smms.batch import run_many

    scenarios, heads = [], []
    for point, seed in task["runs"]:
        values = task["points"][point]
        ov = {**task["fixed"], **values, "seed": int(seed)}
        scenarios.append(_build(task["base"], task["source"], task["base_dir"], ov))
        heads.append({"point": int(point), "seed": int(seed),
                      **{k: _cell(v) for k, v in values.items()}})
    try:
        summaries = run_many(scenarios, certify=task["certify"])
    except Exception:  # one bad run must not lose the chunk: retry one at a time
        summaries = []
        for sc in scenarios:
            try:
                summaries.extend(run_many([sc], certify=task["certify"]))
            except Exception as exc:
                summaries.append({"status": "error", "error": f"{type(exc).__name__}: {exc}"})
    rows = []
    for head, s in zip(heads, summaries, strict=True):
        row = dict(head)
        for k, v in flatten_summary(s).items():
            row.setdefault(k, v)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- parts on disk
def _partial_dir(out: Path) -> Path:
    return out / PARTIAL


def _part_files(out: Path) -> list[Path]:
    return sorted(_partial_dir(out).glob("runs-*.jsonl"))


def _check_manifest(out: Path, sw: Sweep) -> bool:
    """Create ``OUT/partial/manifest.json``, or refuse if ``OUT`` holds finished runs of
    another sweep. A manifest without finished runs (a sweep that failed to start) is simply
    replaced. Returns whether the manifest was (re)written.

    Raises
    ------
    SweepError
        ``--out``: a corrupt manifest beside finished runs, or finished runs of another
        definition (both hashes named).
    """
    part = _partial_dir(out)
    man = part / MANIFEST
    if man.exists():
        try:
            old = json.loads(man.read_text(encoding="utf-8"))
            if not isinstance(old, dict) or not isinstance(old.get("digest"), str):
                raise ValueError("no 'digest' string")
        except (OSError, ValueError) as exc:
            if _part_files(out):
                raise SweepError("sweep", f"{man} is not a valid sweep manifest ({exc}); the "
                                 f"finished runs beside it cannot be matched to a sweep "
                                 f"definition. Delete {part} to start fresh, or use another "
                                 "--out") from None
            old = {}
        if old.get("digest") == sw.digest:
            return False
        theirs = [f for f in _part_files(out)
                  if not f.name.startswith(f"runs-{sw.digest[:16]}-")]
        if theirs:
            raise SweepError("sweep", f"{out} holds {len(theirs)} finished chunk(s) of a "
                             f"different sweep definition (hash {old.get('digest', '?')[:12]}, "
                             f"this file {sw.digest[:12]}; the definition includes the files "
                             f"the scenario refers to): they would be stale. Use another "
                             f"--out, or delete {part} to start fresh")
    part.mkdir(parents=True, exist_ok=True)
    _atomic_text(man, json.dumps({"digest": sw.digest, "name": sw.name, "runs": sw.n_runs,
                                  "points": sw.n_points, "seeds": sw.seeds,
                                  "vary": list(sw.vary)}, indent=1))
    return True


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _read_parts(out: Path, digest: str) -> dict[tuple[int, int], dict]:
    """Finished rows by ``(point, seed)`` from every part of this sweep's digest."""
    rows: dict[tuple[int, int], dict] = {}
    for f in sorted(_partial_dir(out).glob(f"runs-{digest[:16]}-*.jsonl")):
        for line in f.read_text().splitlines():
            if not line.strip():
                continue
            try:
                r = json.loads(line)
            except ValueError:  # a torn last line: that run is simply redone
                continue
            if r.pop("_sweep", None) != digest:
                continue
            rows.setdefault((int(r["point"]), int(r["seed"])), r)
    return rows


def _write_part(out: Path, digest: str, rows: Sequence[dict]) -> Path:
    """Write one finished chunk atomically (temporary name, then rename)."""
    part = _partial_dir(out)
    name = f"runs-{digest[:16]}-{time.time_ns()}-{uuid.uuid4().hex[:8]}.jsonl"
    tmp = part / (name + ".tmp")
    try:
        with tmp.open("w") as fh:
            for r in rows:
                fh.write(json.dumps({"_sweep": digest, **r}) + "\n")
        tmp.replace(part / name)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return part / name


def _table(sw: Sweep, rows: Iterable[dict]):
    """The runs table: rows sorted by (point, seed); columns point, seed, varied keys, then
    the summary columns in order of first appearance; all-empty columns as NaN."""
    pd = _pandas()
    rows = sorted(rows, key=lambda r: (r["point"], r["seed"]))
    cols: dict[str, None] = dict.fromkeys(["point", "seed", *sw.vary])
    for r in rows:
        cols.update(dict.fromkeys(r))
    # keep the certificate and timing columns last
    for k in (*CERT_COLUMNS, "wall_time_s"):
        if k in cols:
            cols.pop(k)
            cols[k] = None
    df = pd.DataFrame.from_records(rows, columns=list(cols))
    for c in df.columns:
        if df[c].dtype == object and df[c].isna().all():
            df[c] = df[c].astype(float)
    return df


def load_runs(out: str | Path):
    """Read the final ``OUT/runs.parquet`` of a sweep as a DataFrame."""
    return _pandas().read_parquet(Path(out) / "runs.parquet")


def read_runs_csv(path: str | Path):
    """Read a sweep's ``runs.csv`` back exactly: round-trip float precision, missing values
    are the text ``NaN``, an empty cell is an empty string."""
    pd = _pandas()
    kw = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    return pd.read_csv(path, keep_default_na=False, na_values=["NaN"], **kw)


# --------------------------------------------------------------------------- progress
class _Progress:
    """Runs done, rate and time left, on stderr."""

    def __init__(self, total: int, done: int, enabled: bool, stream=None):
        self.total, self.done, self.enabled = total, done, enabled
        self.start_done = done
        self.t0 = time.perf_counter()
        self.stream = stream or sys.stderr
        self.last = 0.0

    def restart(self) -> None:
        """Measure the rate from now on (after the cluster has started)."""
        self.t0 = time.perf_counter()

    def say(self, msg: str) -> None:
        if self.enabled:
            print(f"smms sweep: {msg}", file=self.stream, flush=True)

    def update(self, n: int, final: bool = False) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        if not final and now - self.last < 0.5 and self.done < self.total:
            return
        self.last = now
        el = now - self.t0
        ran = self.done - self.start_done
        rate = ran / el if el > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta = "—" if not math.isfinite(left) else _hms(left)
        self.say(f"{self.done}/{self.total} runs ({100 * self.done / self.total:.0f}%), "
                 f"{rate:.1f} runs/s, elapsed {_hms(el)}, time left ≈ {eta}")


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else \
        f"{s // 60:d}:{s % 60:02d}"


# --------------------------------------------------------------------------- running
def auto_chunk(n_runs: int, n_workers: int) -> int:
    """Runs per task: about 6 tasks per worker, at least 8 runs (or all), at most 500."""
    if n_runs <= 0:
        return 1
    per = math.ceil(n_runs / (6 * max(1, n_workers)))
    return max(min(8, n_runs), min(per, 500))


def _tasks(sw: Sweep, todo: list[tuple[int, int]], chunk: int) -> list[dict]:
    tasks = []
    for i in range(0, len(todo), chunk):
        runs = todo[i:i + chunk]
        pts = sorted({p for p, _ in runs})
        tasks.append({"base": sw.base_data, "source": sw.base_source, "base_dir": sw.base_dir,
                      "fixed": sw.fixed, "points": {p: sw.points[p] for p in pts},
                      "runs": runs, "certify": sw.certify})
    return tasks


def _check_out(out: Path) -> None:
    """Refuse an output directory that is unusable or holds something other than a sweep's
    outputs (before any work)."""
    from smms.outputs import check_target

    check_target(out, "--out")
    if out.is_dir():
        entries = {e.name for e in out.iterdir()}
        ours = {"sweep.toml", PARTIAL, "runs.csv", "runs.parquet"}
        if entries and not entries & ours:
            shown = ", ".join(sorted(entries)[:3]) + (" …" if len(entries) > 3 else "")
            raise SweepOptionError("--out", str(out), f"an existing directory that holds no "
                                   f"sweep ({shown}); give a new directory or a sweep's")


def _workers(workers: Any) -> int | None:
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise SweepOptionError("--workers", workers, "must be a whole number ≥ 1")
    return int(workers)


def run_sweep(path: str | Path, out: str | Path = "sweep-out", scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, *,
              max_chunks: int | None = None, chunk: int | None = None,
              plots: bool = True, budget=None, connect_timeout: float = 10.0):
    """Run a sweep file and write its tables and plots.

    Parameters
    ----------
    path : str or Path
        The sweep TOML file (see ``docs/sweeps.md``).
    out : str or Path
        Output directory: ``runs.csv``, ``runs.parquet``, ``sweep.toml``, ``plot_*.png`` and
        ``partial/`` (finished chunks, kept for resuming). Checked before any work: not a file,
        not inside a file, writable, and either new, empty or a sweep's directory.
    scheduler : str, optional
        ``None``: a local Dask cluster of ``workers`` processes (default 2); an address such as
        ``tcp://HOST:8786``: an existing Dask scheduler; ``"local-sync"``: no Dask, every chunk
        runs in this process (reference and debugging path).
    workers : int, optional
        Worker processes of the local cluster (default 2; a whole number ≥ 1).
    progress : bool
        Print progress and the estimated time left on stderr.
    max_chunks : int, optional
        Stop after this many chunks have been written (a testing hook that simulates an
        interruption); the final tables are then not written.
    chunk : int, optional
        Runs per task; overrides the file's ``chunk`` (default automatic).
    plots : bool
        Write the summary plots.
    budget : smms.guards.Budget, optional
        Memory and time budget of the guards (default: the memory available now, 24 h).
    connect_timeout : float
        Seconds to wait for ``scheduler`` (an address) before giving up.

    Returns
    -------
    pandas.DataFrame
        One row per finished run (all runs unless stopped by ``max_chunks``).
        ``df.attrs["sweep"]`` holds ``digest``, ``runs_total``, ``runs_skipped`` (finished
        before this call), ``runs_executed`` and ``complete``.

    Raises
    ------
    SweepError
        For an invalid sweep file or grid point (before any run), an unusable ``out`` or
        ``workers``, or when ``out`` holds results of a different sweep definition.
    SweepOptionError
        When the scheduler cannot be reached or the local cluster cannot start.
    ImportError
        Without the ``sweep`` extra (one line naming it).
    """
    from smms.outputs import OutputError, make_dirs

    workers = _workers(workers)
    out = Path(out)
    try:
        _check_out(out)
    except OutputError as exc:
        raise SweepOptionError("--out", exc.path, exc.reason) from None
    _pandas()
    if scheduler != "local-sync":
        _dask()
    sw = load_sweep(path, budget=budget)
    try:
        created = make_dirs(out, "--out")
    except OutputError as exc:
        raise SweepOptionError("--out", exc.path, exc.reason) from None
    fresh_manifest = False
    had_toml = (out / "sweep.toml").exists()
    try:
        fresh_manifest = _check_manifest(out, sw)
        _atomic_text(out / "sweep.toml", sw.text)
    except OSError as exc:
        _undo_start(out, created, fresh_manifest, had_toml)
        raise SweepOptionError("--out", str(out), f"cannot write: "
                               f"{os.strerror(exc.errno or 5)}") from None
    except BaseException:
        _undo_start(out, created, fresh_manifest, had_toml)
        raise
    done = {k: v for k, v in _read_parts(out, sw.digest).items()
            if k[0] < sw.n_points and k[1] < sw.seeds}
    todo = [r for r in sw.runs() if r not in done]
    prog = _Progress(sw.n_runs, len(done), progress)
    prog.say(f"{sw.name}: {sw.n_points} points × {sw.seeds} seeds = {sw.n_runs} runs "
             f"(hash {sw.digest[:12]}) → {out}")
    if done:
        prog.say(f"resuming: {len(done)} runs already finished, {len(todo)} to go")
    executed = 0
    stopped = False
    if todo:
        try:
            executed, stopped = _execute(sw, out, todo, scheduler, workers, prog, max_chunks,
                                         chunk or sw.chunk, connect_timeout)
        except BaseException as exc:
            n = len(_read_parts(out, sw.digest))
            if not _part_files(out):  # nothing finished: leave no trace of the attempt
                _undo_start(out, created, fresh_manifest, had_toml)
            if isinstance(exc, KeyboardInterrupt):
                prog.enabled = True
                where = _partial_dir(out) if n else "nothing (no run had finished)"
                prog.say(f"interrupted: {n}/{sw.n_runs} runs are saved in {where}"
                         + ("; run the same command again to resume" if n else ""))
            if isinstance(exc, OSError):
                raise SweepOptionError("--out", str(out), f"writing a finished chunk failed: "
                                       f"{os.strerror(exc.errno or 5)}; the chunks already "
                                       "written are kept") from None
            raise
        done = _read_parts(out, sw.digest)
    df = _table(sw, done.values())
    complete = len(df) == sw.n_runs
    if complete:
        try:
            write_tables(df, out)
            if plots:
                plot_sweep(df, list(sw.vary), out)
        except OSError as exc:
            raise SweepOptionError("--out", str(out), f"writing the tables failed: "
                                   f"{os.strerror(exc.errno or 5)}; every finished run is kept "
                                   f"in {_partial_dir(out)} (run the same command again)"
                                   ) from None
        prog.say(f"done: {len(df)} runs → {out / 'runs.parquet'}")
    elif stopped:
        prog.say(f"stopped after {max_chunks} chunks: {len(df)}/{sw.n_runs} runs finished; "
                 "run the same command again to resume")
    df.attrs["sweep"] = {"digest": sw.digest, "runs_total": sw.n_runs,
                         "runs_skipped": sw.n_runs - len(todo), "runs_executed": executed,
                         "complete": complete}
    return df


def _undo_start(out: Path, created: list[Path], fresh_manifest: bool, had_toml: bool) -> None:
    """Remove what a sweep that never finished a run wrote: its manifest, its copy of the
    sweep file, and the directories it created."""
    from smms.outputs import remove_created

    if fresh_manifest:
        (_partial_dir(out) / MANIFEST).unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            _partial_dir(out).rmdir()
    if not had_toml:
        (out / "sweep.toml").unlink(missing_ok=True)
    remove_created(created)


@contextlib.contextmanager
def _sigint_ignored():
    """Processes started inside inherit SIGINT ignored: a Ctrl-C then reaches only this
    process, which shuts the cluster down (no KeyboardInterrupt tracebacks from workers)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _client(distributed, scheduler: str | None, workers: int | None, timeout: float):
    """``(client, cluster)``: a local cluster, or a client of ``scheduler``."""
    import logging

    # their errors are reported here; Dask's logging config gives some children their own
    # levels (tornado.application: error prints a client's comm error after a Ctrl-C)
    for name in ("distributed", "distributed.client", "distributed.comm", "distributed.core",
                 "distributed.worker", "distributed.nanny", "distributed.scheduler",
                 "tornado", "tornado.application", "tornado.general", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    cluster = None
    if scheduler is None:
        from smms.batch import warm

        warm()  # the local workers then load a complete compile cache
        try:
            with _sigint_ignored():
                # silence_logs: the workers' own loggers too (their comm errors while the
                # cluster shuts down after a Ctrl-C are not the user's concern)
                cluster = distributed.LocalCluster(n_workers=workers or 2, threads_per_worker=1,
                                                   processes=True, host="127.0.0.1",
                                                   dashboard_address=None,
                                                   silence_logs=logging.CRITICAL)
                client = distributed.Client(cluster)
        except (OSError, TimeoutError, RuntimeError) as exc:
            if cluster is not None:
                cluster.close()
            raise SweepOptionError("--workers", workers or 2, f"could not start a local Dask "
                                 f"cluster: {' '.join(str(exc).split())}") from None
        return client, cluster
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise SweepOptionError("--scheduler", scheduler, "give an address such as "
                             "tcp://HOST:8786")
    try:
        client = distributed.Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise SweepOptionError("--scheduler", scheduler, f"could not connect within {timeout:g} "
                             f"s: {' '.join(str(exc).split())}") from None
    return client, None


def _execute(sw: Sweep, out: Path, todo: list[tuple[int, int]], scheduler: str | None,
             workers: int | None, prog: _Progress, max_chunks: int | None,
             chunk: int | None, connect_timeout: float = 10.0) -> tuple[int, bool]:
    """Run the missing runs; write each finished chunk; return (runs executed, stopped)."""
    executed = 0
    written = 0
    if scheduler == "local-sync":
        tasks = _tasks(sw, todo, chunk or auto_chunk(len(todo), 1))
        prog.say(f"{len(tasks)} chunks in-process (no Dask)")
        prog.restart()
        for task in tasks:
            rows = run_chunk(task)
            _write_part(out, sw.digest, rows)
            executed += len(rows)
            written += 1
            prog.update(len(rows))
            if max_chunks is not None and written >= max_chunks:
                return executed, written < len(tasks)
        return executed, False

    distributed = _dask()
    client, cluster = _client(distributed, scheduler, workers, connect_timeout)
    try:
        n_workers = max(1, sum(client.nthreads().values()))
        tasks = _tasks(sw, todo, chunk or auto_chunk(len(todo), n_workers))
        where = "a local cluster" if cluster is not None else f"scheduler {scheduler}"
        prog.say(f"{len(tasks)} chunks of ≤ {len(tasks[0]['runs'])} runs on {where} "
                 f"({n_workers} worker threads)")
        futures = [client.submit(run_chunk, t, key=f"smms-sweep-{sw.digest[:12]}-{i}-"
                                 f"{uuid.uuid4().hex[:6]}", pure=False)
                   for i, t in enumerate(tasks)]
        prog.restart()
        pending = distributed.as_completed(futures, with_results=True)
        for _fut, rows in pending:
            _write_part(out, sw.digest, rows)
            executed += len(rows)
            written += 1
            prog.update(len(rows))
            if max_chunks is not None and written >= max_chunks and written < len(tasks):
                for f in futures:
                    f.cancel()
                return executed, True
        return executed, False
    finally:
        with _sigint_ignored():  # a second Ctrl-C must not abort the shutdown halfway
            with contextlib.suppress(Exception):
                client.close()
            if cluster is not None:
                with contextlib.suppress(Exception):
                    cluster.close()


# --------------------------------------------------------------------------- outputs
def write_tables(df, out: str | Path) -> None:
    """Write ``runs.csv`` and ``runs.parquet`` (atomically) into ``out``."""
    out = Path(out)
    for name, write in (("runs.parquet", lambda p: df.to_parquet(p, index=False)),
                        ("runs.csv", lambda p: df.to_csv(p, index=False, na_rep="NaN"))):
        tmp = out / (name + ".tmp")
        try:
            write(tmp)
            tmp.replace(out / name)
        except BaseException:  # a full disk or Ctrl-C leaves no half-written table
            tmp.unlink(missing_ok=True)
            raise


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
               for v in values)


def _safe(key: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in key)


def plot_sweep(df, vary_keys: Sequence[str], out: str | Path,
               metrics: Sequence[str] = PLOT_METRICS) -> list[Path]:
    """Summary plots: one PNG per varied key, one panel per metric.

    Each panel shows the metric against the varied key: the mean over seeds at each value,
    with bars from the smallest to the largest seed (when more keys are varied than drawn,
    each seed's value is first averaged over the keys not drawn), one line per value of a second
    varied key (the other varied key with the fewest values, if it has ≤ 10). Axes are
    logarithmic when the values are positive and span more than a factor of 20; string values
    are placed at even positions.

    Returns
    -------
    list of Path
        The written files (``plot_<key>.png``; ``plot_summary.png`` without varied keys).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    pd = _pandas()
    out = Path(out)
    metrics = [m for m in metrics if m in df.columns and pd.api.types.is_numeric_dtype(df[m])]
    if not metrics or df.empty:
        return []
    files = []
    keys = list(vary_keys) or [None]
    for key in keys:
        others = [k for k in vary_keys if k != key and df[k].nunique() <= 10]
        line = min(others, key=lambda k: df[k].nunique()) if others else None
        ncol = min(3, len(metrics))
        nrow = math.ceil(len(metrics) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False)
        xs = sorted(df[key].unique().tolist(), key=_sort_key) if key else [0]
        numeric_x = key is not None and _numeric(xs)
        pos = {x: (float(x) if numeric_x else i) for i, x in enumerate(xs)}
        for ax, m in zip(axes.flat, metrics, strict=False):
            groups = [(None, df)] if line is None else \
                [(lv, df[df[line] == lv]) for lv in sorted(df[line].unique(), key=_sort_key)]
            for lv, sub in groups:
                sub = sub if key else sub.assign(_k=0)
                k = key or "_k"
                per_seed = sub.groupby([k, "seed"], sort=False)[m].mean()  # over other keys
                stats = per_seed.groupby(level=0, sort=False).agg(["mean", "min", "max"])
                stats = stats.loc[sorted(stats.index, key=_sort_key)]
                x = np.array([pos[v] for v in stats.index], dtype=float)
                mean = stats["mean"].to_numpy(float)
                lo = np.clip(mean - stats["min"].to_numpy(float), 0.0, None)
                hi = np.clip(stats["max"].to_numpy(float) - mean, 0.0, None)
                label = None if line is None else f"{line} = {lv}"
                ax.errorbar(x, mean, yerr=[lo, hi], marker="o", ms=3.5, capsize=3, lw=1.2,
                            label=label)
            vals = df[m].to_numpy(float)
            vals = vals[np.isfinite(vals)]
            if vals.size and vals.min() > 0 and vals.max() / vals.min() > 20:
                ax.set_yscale("log")
            if numeric_x:
                xv = np.array(xs, dtype=float)
                if xv.min() > 0 and xv.max() / xv.min() >= 10:
                    ax.set_xscale("log")
                else:
                    ax.locator_params(axis="x", nbins=5)
            elif key:
                ax.set_xticks(range(len(xs)), [str(v) for v in xs])
            ax.set_xlabel(key or "")
            ax.set_ylabel(m)
            ax.grid(True, alpha=0.3)
        for ax in list(axes.flat)[len(metrics):]:
            ax.set_visible(False)
        if line is not None:
            axes.flat[0].legend(fontsize=7)
        rest = len(vary_keys) > (2 if line else 1)
        note = " (each seed averaged over the other keys)" if rest else ""
        fig.suptitle(f"{len(df)} runs: mean over seeds{note}, bars: seed spread min–max",
                     fontsize=9)
        fig.tight_layout()
        f = out / (f"plot_{_safe(key)}.png" if key else "plot_summary.png")
        tmp = f.with_name(f.name + ".tmp")
        try:
            fig.savefig(tmp, dpi=110, format="png")
            tmp.replace(f)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        finally:
            plt.close(fig)
        files.append(f)
    return files


def _sort_key(v: Any):
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        return (0, float(v), "")
    return (1, 0.0, str(v))


def clear_partial(out: str | Path) -> None:
    """Delete ``OUT/partial`` (the finished chunks kept for resuming)."""
    shutil.rmtree(_partial_dir(Path(out)), ignore_errors=True)

"""The sweep file (``smms sweep SWEEP.toml``, DESIGN §3): parsing, grid expansion and
validation of every grid point before any run starts (:func:`load_sweep`, :class:`Sweep`)."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
from collections.abc import Callable, Iterable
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
    budget : smms.scenario.guards.Budget, optional
        Memory and time budget: the number of runs is counted before the grid is expanded,
        and (with ``validate``) every point's run is estimated (:mod:`smms.scenario.guards`).

    Returns
    -------
    Sweep

    Raises
    ------
    SweepError
        Naming the sweep key and the reason (:class:`smms.scenario.guards.ResourceError`, a
        ``ScenarioError``, when the sweep exceeds the budget).
    """
    from smms import __version__

    path = Path(path)
    try:
        raw = read_toml(path, "sweep")
    except ScenarioError as exc:
        raise SweepError("sweep", exc.reason) from None
    text = path.read_text(encoding="utf-8")
    name, seeds, certify, chunk = _header(raw, path)
    if "base" not in raw:
        raise SweepError("base", "required: a preset name or a scenario path")
    base_path = _resolve_base(raw["base"], path.parent)
    try:
        base_data = read_toml(base_path, "base")
    except ScenarioError as exc:
        raise SweepError("base", exc.reason) from None
    fixed, vary = _grid(raw, seeds, budget)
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


def _header(raw: dict, path: Path) -> tuple[str, int, bool, int | None]:
    """The sweep file's own keys, checked: (name, seeds, certify, chunk; None = automatic)."""
    for k in raw:
        if k not in SWEEP_KEYS:
            raise SweepError(k, f"unknown sweep key (allowed: {', '.join(SWEEP_KEYS)}); "
                             "scenario keys go in [set] or [vary]")
    name = raw.get("name", path.stem)
    if not isinstance(name, str):
        raise SweepError("name", f"must be a string (got {name!r})")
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
    return name, seeds, certify, chunk


def _grid(raw: dict, seeds: int, budget) -> tuple[dict[str, Any], dict[str, list]]:
    """The fixed overrides (``[set]``) and the varied keys' value lists (``[vary]``), the
    number of runs counted against the budget before any list is expanded."""
    from smms.scenario import guards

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
    return fixed, vary


def _guarded_build(sw: Sweep, overrides: dict, budget) -> Any:
    """Build one scenario of the sweep behind the guards of :mod:`smms.scenario.guards`."""
    from smms.scenario import guards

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
    from smms.scenario import guards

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

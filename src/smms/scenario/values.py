r"""The scenario's value validators: numbers, integers, per-agent vectors, choices, step
counts and tables of known keys, each naming the dotted key of its error
(:class:`~smms.errors.ScenarioError`); and the compact forms a resolved value is written back
in. The section parsers (:mod:`smms.scenario.sections`, :mod:`smms.scenario.plant`) build on
them."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from smms.errors import ScenarioError


def _fail(key: str, reason: str):
    raise ScenarioError(key, reason)


def _num(key: str, v: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(key, f"must be a number (got {v!r})")
    try:
        v = float(v)
    except OverflowError:  # an integer of hundreds of digits
        _fail(key, f"an integer of {len(str(abs(v)))} digits is beyond the floating-point "
              "range (±1.8e308)")
    if not math.isfinite(v):
        _fail(key, f"must be finite (got {v})")
    if positive and v <= 0:
        _fail(key, f"must be > 0 (got {v})")
    if nonneg and v < 0:
        _fail(key, f"must be ≥ 0 (got {v})")
    return v


def _int(key: str, v: Any, *, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        _fail(key, f"must be an integer (got {v!r})")
    if minimum is not None and v < minimum:
        _fail(key, f"must be ≥ {minimum} (got {v})")
    return int(v)


def _vec(key: str, v: Any, length: int, **kw) -> np.ndarray:
    """A scalar (broadcast) or a list of ``length`` numbers."""
    if isinstance(v, (list, tuple)):
        if len(v) != length:
            _fail(key, f"must have {length} values (got {len(v)})")
        return np.array([_num(f"{key}[{i}]", x, **kw) for i, x in enumerate(v)])
    return np.full(length, _num(key, v, **kw))


def _list(key: str, v: Any, length: int, **kw) -> np.ndarray:
    """Exactly a list of ``length`` numbers (no broadcasting)."""
    if not isinstance(v, (list, tuple)):
        _fail(key, f"must be a list of {length} numbers (got {v!r})")
    return _vec(key, v, length, **kw)


def _choice(key: str, v: Any, options: tuple[str, ...]) -> str:
    if v not in options:
        _fail(key, f"must be one of {', '.join(options)} (got {v!r})")
    return v


#: the engine's step counters are int64; a step count beyond this is refused
MAX_STEPS = 2**62


def _steps(key: str, v: float, dt: float) -> int:
    """``round(v / dt)``, refused (naming ``key``) when it overflows the step counters."""
    ratio = v / dt
    if not math.isfinite(ratio) or ratio >= MAX_STEPS:
        _fail(key, f"{v:g} / dt = {ratio:.3g} steps is beyond the engine's step counter "
              f"(2^62); raise dt = {dt:g}")
    return int(round(ratio))


def _multiple(key: str, v: float, dt: float) -> int:
    k = _steps(key, v, dt)
    if k < 1 or abs(k * dt - v) > 1e-9 * max(1.0, v):
        _fail(key, f"must be a whole multiple of dt = {dt:g} (got {v:g})")
    return int(k)


def _check_keys(key: str, table: Any, allowed: set[str]) -> dict:
    if not isinstance(table, dict):
        _fail(key, f"must be a table (got {table!r})")
    for k in table:
        if k not in allowed:
            where = f"{key}.{k}" if key else k
            _fail(where, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    return table


def _agent_joint(key: str, v: Any, A: int, n: int) -> np.ndarray:
    """A gain per agent and joint, (A, n), from a scalar, a list of A values (one per agent,
    master first), a list of n values (one per joint, every agent), or A rows of n values.

    When A = n a flat list of different values could be either and is refused: the message
    shows both explicit forms (A rows of n values).
    """
    if isinstance(v, (list, tuple)) and len(v) == A == n and A > 1 and \
            not all(isinstance(x, (list, tuple)) for x in v) and len(set(map(repr, v))) > 1:
        row = ", ".join(map(repr, v))
        per_agent = "[" + ", ".join(f"[{', '.join([repr(x)] * n)}]" for x in v) + "]"
        _fail(key, f"[{row}] is ambiguous with N + 1 = n = {A}: write per agent {key} = "
              f"{per_agent} or per joint {key} = [{', '.join([f'[{row}]'] * A)}]")
    if isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple)) for x in v):
        if len(v) != A:
            _fail(key, f"must have one row per agent (N + 1 = {A} rows of {n}; got {len(v)})")
        return np.array([_list(f"{key}[{k}]", row, n, positive=True) for k, row in enumerate(v)])
    if isinstance(v, (list, tuple)) and len(v) == n and len(v) != A:
        return np.tile(_list(key, v, n, positive=True), (A, 1))
    if isinstance(v, (list, tuple)) and len(v) not in (A, n):
        _fail(key, f"must be a number, N + 1 = {A} values (per agent), n = {n} values (per "
              f"joint) or {A} rows of {n} (got {len(v)} values)")
    return np.tile(_vec(key, v, A, positive=True)[:, None], (1, n))


def _compact_aj(v: np.ndarray) -> Any:
    """Write an (A, n) gain back as compactly as it reads (:func:`_agent_joint`)."""
    if np.all(v == v[:, :1]) and (v.shape[0] != v.shape[1] or np.all(v == v.flat[0])):
        return _compact(v[:, 0])
    if np.all(v == v[:1]) and v.shape[0] != v.shape[1]:
        return v[0].tolist()
    return v.tolist()


def _compact(v: np.ndarray) -> float | list[float]:
    """Write a per-agent array back as a scalar when all entries are equal."""
    v = np.asarray(v, dtype=float)
    if v.size and np.all(v == v.flat[0]):
        return float(v.flat[0])
    return v.tolist()

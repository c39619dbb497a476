"""Size and time guards: estimate what a run, a sweep or a certificate needs before allocating.

A scenario with ``plant.slave.count = 10⁹``, ``dt = 1e-12`` or a random delay redrawn every
nanosecond would otherwise allocate until ``MemoryError`` (or run for weeks). The estimates
here are computed from the numbers that size the arrays — never from planar2 constants — and a
run is refused, with the estimate and the key to change, when it exceeds the budget
(:class:`Budget`: ``--max-memory``, default the memory available now; ``--max-time``, default
24 h).

=====================  =======================================================================
symbol                 meaning
=====================  =======================================================================
``A = N + 1``          agents (master first); ``n`` joints, ``p`` parameters per agent
``L``                  log rows, ``n_steps // log_every + 1``
``la``                 logged agents (``log.agents``)
``E``                  event capacity, ``min(log.max_events, (A·[etc] + 2)(n_steps + 1))``
``cap_f``, ``cap_b``   ring buffers, ``⌈bound/dt⌉ + 4`` per channel (× N for protocol ``all``)
``K``                  delay knots (random walk: ``duration / interval``; trace: its rows)
=====================  =======================================================================

Public API: :class:`Budget`, :class:`ResourceError`, :class:`Estimate`,
:func:`estimate_run`, :func:`check_raw`, :func:`check_run`, :func:`check_horizon`,
:func:`check_certify`, :func:`check_sweep_size`, :func:`parse_size`,
:func:`parse_seconds`, :func:`available_memory`.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from typing import Any

from smms.scenario import ScenarioError

F8 = 8  # bytes per float64 / int64
#: engine rows per agent: state 4n + p, θ p, gains 10, walls/disturbance 5n, τ n, offsets n,
#: master flag 1, held Yθ̂ and r 2n, step-end outputs 3n + 2  (smms.sim.lanes for planar2: 55)
ENGINE_ROWS = (16, 2, 13)  # rows = 16 n + 2 p + 13
#: arrays built per agent while validating and packing (q0, dq0, θ, θ̂0, offsets, gains, the
#: packing's per-row vectors): a factor on the engine rows
PACK_FACTOR = 3
#: measured planar2 speed on one core (docs/performance.md, ≈ 1e7 robot-steps/s); n-DOF arms
#: scale by 2/n. An optimistic rate: a refusal means even this speed is too slow.
ROBOT_STEPS_PER_S = 1.0e7
#: the engine's step counters are int64 (as in :data:`smms.scenario.MAX_STEPS`)
MAX_STEPS = 2**62
DEFAULT_MAX_TIME = 24 * 3600.0
#: bytes per run of a sweep's table (≈ 60 columns, JSON text of the list columns), per point of
#: its grid, and the factor for the copies while assembling (rows, DataFrame, CSV/Parquet)
SWEEP_ROW_BYTES = 2048
SWEEP_POINT_BYTES = 1024


class ResourceError(ScenarioError):
    """A run, sweep or certificate that would exceed the memory or time budget.

    Names the key (or flag) to change, the estimate and the budget.
    """

    def __init__(self, key: str, reason: str, estimate: float | None = None):
        super().__init__(key, reason)
        self.estimate = estimate
        if key.startswith("--"):  # a command-line flag, not a scenario key: the reason says it
            ValueError.__init__(self, reason)


# --------------------------------------------------------------------------- parsing
_UNITS = {"": 1, "b": 1, "k": 1024, "kb": 1024, "m": 1024**2, "mb": 1024**2, "g": 1024**3,
          "gb": 1024**3, "t": 1024**4, "tb": 1024**4}
_TIME_UNITS = {"": 1.0, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "d": 86400.0}


def parse_size(text: str) -> int:
    """``"4G"``, ``"500MB"``, ``"1e9"`` → bytes (powers of 1024 for the units).

    Raises
    ------
    ValueError
        For anything else, or a size that is not finite and > 0.
    """
    m = re.fullmatch(r"\s*([0-9.eE+]+)\s*([a-zA-Z]*)\s*", str(text))
    unit = m.group(2).lower() if m else ""
    if not m or unit not in _UNITS:
        raise ValueError(f"{text!r} is not a size (e.g. 4G, 500M, 2000000000)")
    try:
        v = float(m.group(1)) * _UNITS[unit]
    except ValueError:
        raise ValueError(f"{text!r} is not a size (e.g. 4G, 500M, 2000000000)") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{text!r}: must be > 0")
    return int(v)


def parse_seconds(text: str) -> float:
    """``"90"``, ``"30s"``, ``"15min"``, ``"2h"``, ``"1d"`` → seconds."""
    m = re.fullmatch(r"\s*([0-9.eE+]+)\s*([a-zA-Z]*)\s*", str(text))
    unit = m.group(2).lower() if m else ""
    if not m or unit not in _TIME_UNITS:
        raise ValueError(f"{text!r} is not a duration (e.g. 90, 30s, 15min, 2h, 1d)")
    try:
        v = float(m.group(1)) * _TIME_UNITS[unit]
    except ValueError:
        raise ValueError(f"{text!r} is not a duration (e.g. 90, 30s, 2h)") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{text!r}: must be > 0")
    return v


def _address_space_left() -> int | None:
    """Room left under an address-space limit (``ulimit -v``, a batch system's), or None."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft == resource.RLIM_INFINITY:
            return None
        with open("/proc/self/statm") as fh:
            used = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        return max(int(soft) - used, 0)
    except (ImportError, OSError, ValueError, IndexError):
        return None


def available_memory() -> int:
    """Memory available to a new allocation now: ``MemAvailable`` (Linux), else the physical
    memory, else 8 GB; at most the room left under an address-space limit (``ulimit -v``)."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):  # pragma: no cover
            avail = 8 * 1024**3
    limit = _address_space_left()
    return avail if limit is None else min(avail, limit)


def _gb(n: float) -> str:
    from smms.outputs import human_bytes

    return human_bytes(n)


def _hours(s: float) -> str:
    if not math.isfinite(s) or s > 1e9 * 365 * 86400:
        return "practically forever"
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    if s < 3 * 365 * 86400:
        return f"{s / 86400:.0f} days"
    return f"{s / (365 * 86400):.3g} years"


@dataclass(frozen=True)
class Budget:
    """What a command may use: ``max_memory`` bytes (None: :func:`available_memory` at check
    time) and ``max_time`` seconds of estimated run time."""

    max_memory: int | None = None
    max_time: float = DEFAULT_MAX_TIME

    @property
    def memory(self) -> int:
        """The memory budget in bytes."""
        return self.max_memory if self.max_memory is not None else available_memory()

    @property
    def memory_source(self) -> str:
        return "--max-memory" if self.max_memory is not None else "available now"


# --------------------------------------------------------------------------- estimates
@dataclass
class Estimate:
    """Memory (bytes, by part) and time of one run.

    ``parts`` maps a part name to ``(bytes, key to change)``.
    """

    parts: dict[str, tuple[float, str]] = field(default_factory=dict)
    steps: int = 0
    robot_steps: float = 0.0
    seconds: float = 0.0
    output_bytes: float = 0.0

    @property
    def bytes(self) -> float:
        """Total estimated peak memory."""
        return float(sum(b for b, _ in self.parts.values()))

    def largest(self) -> tuple[str, float, str]:
        """``(part, bytes, key)`` of the largest part."""
        name = max(self.parts, key=lambda k: self.parts[k][0])
        return name, self.parts[name][0], self.parts[name][1]

    def describe(self) -> str:
        """``"agents 1.2 GB, logs 3.0 MB, …"``, largest first."""
        items = sorted(self.parts.items(), key=lambda kv: -kv[1][0])
        return ", ".join(f"{k} {_gb(b)}" for k, (b, _) in items if b >= 1024)


#: a lower bound of one MuJoCo sub-step (``mj_step`` of a Panda measured 7.7 µs at load ≈ 8,
#: docs/plants.md; smaller arms are faster): the time estimate of ``plant.substeps``
MJ_STEP_S = 2e-6


def _rate(n: int) -> float:
    return ROBOT_STEPS_PER_S * 2.0 / max(int(n), 2)


def estimate_run(sc) -> Estimate:
    """Peak memory and time of simulating :class:`~smms.scenario.Scenario` ``sc``.

    Counts the engine's arrays (agents in 8-lane blocks, per-slave network state, ring
    buffers, delay knots, event log, time-series logs), the result's copies of the logs and
    events, and the temporaries of packing; the time is ``A · n_steps`` at an optimistic
    robot-step rate (:data:`ROBOT_STEPS_PER_S`, scaled by 2/n).
    """
    N, n, p = int(sc.N), int(sc.n), int(sc.p)
    A = N + 1
    steps = int(sc.n_steps)
    data = sc.data
    blocks = -(-A // 8) * 8
    a_rows = ENGINE_ROWS[0] * n + ENGINE_ROWS[1] * p + ENGINE_ROWS[2]
    L = steps // max(int(sc.log_every), 1) + 1
    la = len(sc.log_agents)
    n_sync = min(N, 64)
    etc = sc.scheme == "etc"
    events = min(int(data["log"]["max_events"]), ((A if etc else 0) + 2) * (steps + 1))
    cap_f = math.ceil(sc.forward.bound / sc.dt) + 4
    cap_b = (math.ceil(sc.backward.bound / sc.dt) + 4) * (N if sc.protocol == "all" else 1)
    knots = sc.forward.knots_t.size + sc.backward.knots_t.size
    log_row = la * (5 * n + p) + n_sync + 3
    parts = {
        "agents": (F8 * PACK_FACTOR * blocks * a_rows + F8 * N * (6 * n + 2), "plant.slave.count"),
        "logs": (2 * F8 * L * log_row, "log_dt"),
        "events": (2 * 4 * F8 * events, "log.max_events"),
        "ring buffers": (F8 * (cap_f + cap_b) * (n + 2), "dt" if sc.dt < 1e-5 else
                         "network.forward.bound" if cap_f >= cap_b else "network.backward.bound"),
        "delay knots": (4 * F8 * knots, "network.forward.interval"
                        if sc.forward.knots_t.size >= sc.backward.knots_t.size
                        else "network.backward.interval"),
    }
    robot_steps = float(A) * steps
    seconds = robot_steps / _rate(n)
    if data.get("plant", {}).get("engine") == "mujoco":  # every step runs `substeps` mj_steps
        seconds += robot_steps * int(data["plant"].get("substeps", 1)) * MJ_STEP_S
    return Estimate(parts=parts, steps=steps, robot_steps=robot_steps, seconds=seconds,
                    output_bytes=F8 * (L * log_row + 4 * events) + 4 * 1024**2)


def _refuse_memory(key: str, what: str, need: float, budget: Budget, detail: str = "",
                   hint: str = "") -> None:
    raise ResourceError(key, f"{what} needs about {_gb(need)} of memory"
                        + (f" ({detail})" if detail else "")
                        + f", more than the {_gb(budget.memory)} {budget.memory_source}"
                        + (f"; {hint}" if hint else "; lower it (or raise --max-memory)"),
                        estimate=need)


def check_run(sc, budget: Budget | None = None, *, what: str = "the run",
              copies: int = 1) -> Estimate:
    """Refuse a scenario whose run exceeds the budget; return its estimate.

    Parameters
    ----------
    sc : Scenario
    budget : Budget, optional
    what : str
        How to name the run in the message.
    copies : int
        Runs held in memory at once (a sweep's batch).

    Raises
    ------
    ResourceError
        Naming the key of the largest part (memory) or ``dt``/``duration`` (time).
    """
    budget = budget or Budget()
    est = estimate_run(sc)
    if est.steps >= MAX_STEPS:
        raise ResourceError("dt", f"duration / dt = {est.steps:.3g} steps exceeds the engine's "
                            f"step counter (2^62); raise dt or lower duration")
    need = est.bytes * copies
    if need > budget.memory:
        part, _, key = est.largest()
        _refuse_memory(key, what + (f" (× {copies} at once)" if copies > 1 else ""), need,
                       budget, est.describe(), f"the largest part is {part}: change {key} "
                       "(or raise --max-memory)")
    sub = int(sc.data.get("plant", {}).get("substeps", 1))
    if est.seconds > budget.max_time and sc.data.get("plant", {}).get("engine") == "mujoco" \
            and est.robot_steps * sub * MJ_STEP_S > 0.5 * est.seconds:
        raise ResourceError("plant.substeps", f"{est.robot_steps:.3g} robot-steps × "
                            f"plant.substeps = {sub} MuJoCo sub-steps take about "
                            f"{_hours(est.seconds)} even at {MJ_STEP_S * 1e6:g} µs each, more "
                            f"than --max-time {_hours(budget.max_time)}; lower plant.substeps "
                            "or duration (or raise --max-time)", estimate=est.seconds)
    if est.seconds > budget.max_time:
        key = "plant.slave.count" if sc.N > 1000 else "dt"
        raise ResourceError(key, f"the run is {est.robot_steps:.3g} robot-steps "
                            f"({sc.N + 1} agents × {est.steps:.3g} steps of dt = {sc.dt:g} s): "
                            f"about {_hours(est.seconds)} even at "
                            f"{_rate(sc.n):.2g} robot-steps/s, more than --max-time "
                            f"{_hours(budget.max_time)}; raise dt, lower duration or "
                            f"plant.slave.count (or raise --max-time)", estimate=est.seconds)
    return est


def _get(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        v = float(v)
    except OverflowError:
        return math.inf
    return v if v == v else None


def check_raw(data: dict, budget: Budget | None = None) -> None:
    """Refuse, from the parsed TOML alone, a scenario whose *validation* would allocate too
    much: many slaves (``plant.slave.count``) and random-walk delay knots
    (``duration / interval``). Values of the wrong type are left to the validation.

    Raises
    ------
    ResourceError
        Naming ``plant.slave.count`` or ``network.<channel>.interval``.
    """
    budget = budget or Budget()
    if not isinstance(data, dict):
        return
    from smms.robots import get_model

    try:
        model = get_model(_get(data, "plant", "model") or "planar2")
        n, p = int(model.n), int(model.p)
    except Exception:  # an unknown model: the validation names it
        n, p = 2, 5
    count = _get(data, "plant", "slave", "count")
    slaves = _get(data, "plant", "slaves")
    N = count if isinstance(count, int) and not isinstance(count, bool) else (
        len(slaves) if isinstance(slaves, list) else 1)
    per_agent = F8 * (PACK_FACTOR * (ENGINE_ROWS[0] * n + ENGINE_ROWS[1] * p + ENGINE_ROWS[2])
                      + 6 * n + 2)
    need = (max(N, 1) + 1) * per_agent  # exact integers: N may have hundreds of digits
    if need > budget.memory:
        key = "plant.slave.count" if count is not None else "plant.slaves"
        _refuse_memory(key, f"N = {N} slaves", need, budget,
                       hint=f"lower {key} (or raise --max-memory)")
    duration = _number(data.get("duration", 10.0))
    for ch in ("forward", "backward"):
        table = _get(data, "network", ch)
        if not isinstance(table, dict) or table.get("kind") != "random":
            continue
        interval = _number(table.get("interval", 0.05))
        if duration is None or interval is None or interval <= 0 or duration <= 0:
            continue
        knots = duration / interval
        need = 4 * F8 * knots
        if need > budget.memory or not math.isfinite(knots):
            _refuse_memory(f"network.{ch}.interval", f"a random delay redrawn every "
                           f"{interval:g} s over {duration:g} s ({knots:.3g} knots)", need,
                           budget, hint=f"raise network.{ch}.interval (or raise --max-memory)")


def check_horizon(sc) -> None:
    """Refuse values that do not fit the run's horizon (they would be accepted silently and
    make the summary meaningless): ``log_dt``, ``network.h`` beyond ``duration``, and a delay
    trace that ends before ``duration``.

    Raises
    ------
    ScenarioError
        Naming ``log_dt``, ``network.h`` or ``network.<channel>.file``.
    """
    T = sc.duration
    log_dt = float(sc.data["log_dt"])
    if log_dt > T:
        raise ScenarioError("log_dt", f"{log_dt:g} s is longer than duration = {T:g} s: only "
                            "the sample at t = 0 would be logged (and sync_error_rms computed "
                            "from it); lower log_dt")
    if sc.h > T:
        raise ScenarioError("network.h", f"{sc.h:g} s is longer than duration = {T:g} s: no "
                            "transmission would follow the one at t = 0; lower network.h")
    for ch, dm in (("forward", sc.forward), ("backward", sc.backward)):
        if dm.kind == "trace" and dm.knots_t.size and float(dm.knots_t[-1]) < T - 1e-12:
            raise ScenarioError(f"network.{ch}.file", f"the trace ends at t = "
                                f"{float(dm.knots_t[-1]):g} s, before duration = {T:g} s "
                                "(the delay after its end would be made up); extend the trace "
                                "or lower duration")


# --------------------------------------------------------------------------- certificates
#: bytes per scalar entry of an LMI once cvxpy has canonicalised it (coefficient matrices,
#: the solver's copy, its factorisation); calibrated on --method full, N = 20 and 40
#: (0.3 and 0.8 GB peak on this project's 2-core machine)
CERT_BYTES_PER_ENTRY = 800
#: interior-point work ≈ 30 iterations × N cones × side³, at this effective rate (flop/s),
#: calibrated on the same runs (N = 40: 18 s)
CERT_FLOPS = 3.0e8


def certify_size(N: int, n: int, method: str) -> tuple[float, float]:
    """``(bytes, seconds)`` estimate of one LMI solve of :func:`smms.certify.stability.certify`.

    ``full`` and ``scalar`` assemble the paper's matrices literally: per slave one block of
    side ``(2N + 2)·k`` (``k = n`` for full, 1 for scalar); ``reduced`` has a few blocks of
    side ≤ 6 per slave, ``symmetric`` a fixed handful whatever N (docs/certificates.md).
    """
    if method in ("full", "scalar"):
        k = n if method == "full" else 1
        side = (2 * N + 2) * k
        entries = float(N) * side * side
        return CERT_BYTES_PER_ENTRY * entries, 30 * float(N) * side**3 / CERT_FLOPS
    blocks = max(N, 1) if method == "reduced" else 1
    return CERT_BYTES_PER_ENTRY * 64.0 * blocks, 30 * 216.0 * blocks / CERT_FLOPS


def check_certify(N: int, n: int, method: str, budget: Budget | None = None,
                  solves: int = 1) -> tuple[float, float]:
    """Refuse a certificate whose LMIs would exceed the budget (``--method full`` at large N).

    Raises
    ------
    ResourceError
        Naming ``--method`` with the estimate and the exact alternative.
    """
    budget = budget or Budget()
    mem, sec = certify_size(N, n, method)
    sec *= solves
    alt = ("--method auto (exact for identical slaves: docs/certificates.md) or --method "
           "reduced")
    if mem > budget.memory:
        raise ResourceError("--method", f"--method {method} at N = {N} builds LMIs of side "
                            f"{(2 * N + 2) * (n if method == 'full' else 1)} per slave: about "
                            f"{_gb(mem)} of memory, more than the {_gb(budget.memory)} "
                            f"{budget.memory_source}; use {alt}", estimate=mem)
    if sec > budget.max_time:
        raise ResourceError("--method", f"--method {method} at N = {N}: about {_hours(sec)} of "
                            f"solver time, more than --max-time {_hours(budget.max_time)}; "
                            f"use {alt}", estimate=sec)
    return mem, sec


# --------------------------------------------------------------------------- sweeps
def check_sweep_size(lengths: dict[str, int], seeds: int, budget: Budget | None = None,
                     *, run_seconds: float = 0.0, workers: int = 1) -> int:
    """Count a sweep's runs from the length of each varied key, before expanding the grid.

    Parameters
    ----------
    lengths : dict
        ``vary.K`` → its number of values.
    seeds : int
    run_seconds : float
        Estimated seconds per run (0: not checked).
    workers : int

    Returns
    -------
    int
        The number of runs.

    Raises
    ------
    ResourceError
        Naming the longest ``vary.K`` (or ``seeds``) with the estimate.
    """
    budget = budget or Budget()
    points = math.prod(lengths.values()) if lengths else 1
    runs = points * seeds
    need = float(points) * SWEEP_POINT_BYTES + float(runs) * SWEEP_ROW_BYTES * 3 + \
        float(sum(lengths.values())) * 64
    key = "seeds"
    if lengths:
        longest = max(lengths, key=lambda k: lengths[k])
        if lengths[longest] >= seeds:
            key = longest
    if need > budget.memory:
        raise ResourceError(key, f"{points:.3g} grid points × {seeds} seeds = {runs:.3g} runs "
                            f"need about {_gb(need)} of memory for the grid and the table, "
                            f"more than the {_gb(budget.memory)} {budget.memory_source}; "
                            f"lower {key} (or raise --max-memory)", estimate=need)
    total = runs * run_seconds / max(workers, 1)
    if run_seconds > 0 and total > budget.max_time:
        raise ResourceError(key, f"{runs:.3g} runs of about {_hours(run_seconds)} each on "
                            f"{workers} workers: about {_hours(total)}, more than --max-time "
                            f"{_hours(budget.max_time)}; lower {key} (or raise --max-time)",
                            estimate=total)
    return runs

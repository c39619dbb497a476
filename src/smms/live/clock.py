r"""The real-time loop of a live node (:class:`RealtimeLoop`); the lockstep virtual clock and
the real-time ``START`` are :mod:`smms.live.coordinator`.

Real-time loop (:class:`RealtimeLoop`): step k is due at t0 + k·dt on
:func:`time.perf_counter_ns`; the loop sleeps until ``spin`` before the due time and spins for
the rest. It records per step the lateness of the start, the work time, and a deadline miss
when step k ends after its deadline t0 + (k + 1)·dt. A late loop runs the steps it owes back
to back until it has caught up (``catch_up="burst"``) or leaves out those whose deadline has
passed (``"skip"``, counted). Optional real-time measures: GC frozen or off during the run,
``SCHED_FIFO``, CPU affinity, nice; :meth:`RealtimeLoop.pause` / :meth:`RealtimeLoop.resume`
stop and restart it with no catch-up. Measurements: ``docs/realtime.md``.
"""

from __future__ import annotations

import gc
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# --------------------------------------------------------------------------- real time
CATCH_UP = ("burst", "skip")
GC_POLICIES = ("keep", "freeze", "off")
_SCHED_NAMES = {getattr(os, n): n[6:].lower() for n in
                ("SCHED_OTHER", "SCHED_BATCH", "SCHED_IDLE", "SCHED_FIFO", "SCHED_RR")
                if hasattr(os, n)}


@dataclass(frozen=True)
class LoopStats:
    """Timing of a real-time loop run (seconds).

    Attributes
    ----------
    steps : int
        Steps that ran (``step`` was called).
    dt : float
        Period.
    work_p50, work_p99, work_max : float
        Work time of a step: from the call of ``step`` to its return.
    late_p50, late_p99, late_max : float
        Start lateness: the call of ``step`` minus its due time.
    deadline_misses : int
        Steps that ran and returned after their deadline (the due time of the next step).
    skipped : int
        Steps not run (``catch_up="skip"``): their deadline had passed before they started.
    pauses : int
        Number of pauses (:meth:`RealtimeLoop.pause`) the loop waited through.
    paused_s : float
        Total time spent paused.
    wall_s : float
        Wall time of the run, pauses included.
    cpu_s : float
        CPU time of the loop's thread during the run (spinning shows here).
    measures : dict
        The waiting and real-time measures in effect (see :class:`RealtimeLoop`); its
        ``refused`` lists those that were asked for and refused by the system, with why.
    """

    steps: int
    dt: float
    work_p50: float
    work_p99: float
    work_max: float
    late_p50: float
    late_p99: float
    late_max: float
    deadline_misses: int
    skipped: int = 0
    pauses: int = 0
    paused_s: float = 0.0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    measures: dict[str, Any] = field(default_factory=dict)

    @property
    def miss_fraction(self) -> float:
        """Missed deadlines per scheduled step: (misses + skipped) / (steps + skipped)."""
        n = self.steps + self.skipped
        return (self.deadline_misses + self.skipped) / n if n else 0.0

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["measures"] = dict(self.measures)
        d["miss_fraction"] = self.miss_fraction
        return d


class _GcGuard:
    """Process-wide GC policy for the loops running in it (the GC is process state)."""

    _lock = threading.Lock()
    _users = 0
    _was_enabled = True
    _unfreeze = False
    _policy = "keep"

    @classmethod
    def enter(cls, policy: str) -> str:
        """Apply ``policy`` (a second loop joins the first one's); returns the one in effect."""
        if policy == "keep":
            return "keep" if cls._users == 0 else cls._policy
        with cls._lock:
            if cls._users == 0:
                cls._was_enabled, cls._unfreeze = gc.isenabled(), gc.get_freeze_count() == 0
                cls._policy = policy
            cls._users += 1
            gc.freeze()  # objects alive now are never scanned again during the run
            if policy == "off":
                gc.disable()
                cls._policy = "off"
            return cls._policy

    @classmethod
    def leave(cls, policy: str) -> None:
        if policy == "keep":
            return
        with cls._lock:
            cls._users -= 1
            if cls._users == 0:
                if cls._was_enabled:
                    gc.enable()
                if cls._unfreeze:
                    gc.unfreeze()
                cls._policy = "keep"


def _other_threads(tid: int) -> list[int]:
    """The ids of this process's threads other than ``tid`` (Linux; [] elsewhere)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task") if int(t) != tid]
    except OSError:
        return []


def _fifo_others(tid: int, priority: int, undo: list[Callable[[], None]],
                 refused: list[str]) -> int:
    """``SCHED_FIFO`` at ``priority`` for the process's other threads; returns how many."""
    done = 0
    for t in _other_threads(tid):
        try:
            old = (os.sched_getscheduler(t), os.sched_getparam(t))
            os.sched_setscheduler(t, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except (OSError, AttributeError) as exc:
            refused.append(f"SCHED_FIFO {priority} for the other threads: {exc}")
            break
        undo.append(lambda t=t, old=old: os.sched_setscheduler(t, *old))
        done += 1
    return done


def _os_measures(priority: int | None, cpus: tuple[int, ...] | None, nice: int | None,
                 undo: list[Callable[[], None]],
                 others_priority: int | None = None) -> dict[str, Any]:
    """Apply the scheduling measures to the calling thread (and ``others_priority`` to the
    process's other threads); appends their reversal to ``undo``. Returns what is in effect
    (queried back) and what was refused, with why."""
    tid = threading.get_native_id()
    refused: list[str] = []
    others = 0 if others_priority is None else _fifo_others(tid, others_priority, undo,
                                                              refused)

    def attempt(what: str, apply: Callable[[], None], revert: Callable[[], None]) -> None:
        try:
            apply()
        except (OSError, AttributeError, ValueError) as exc:
            refused.append(f"{what}: {exc}")
            return
        undo.append(revert)

    if priority is not None:
        old: list = []

        def set_fifo() -> None:
            old[:] = [os.sched_getscheduler(tid), os.sched_getparam(tid)]
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))

        attempt(f"SCHED_FIFO {priority}", set_fifo,
                lambda: os.sched_setscheduler(tid, old[0], old[1]))
    if cpus is not None:
        old_cpus = os.sched_getaffinity(tid) if hasattr(os, "sched_getaffinity") else None
        attempt(f"affinity {list(cpus)}", lambda: os.sched_setaffinity(tid, cpus),
                lambda: os.sched_setaffinity(tid, old_cpus))
    if nice is not None:
        old_nice = os.getpriority(os.PRIO_PROCESS, tid)
        attempt(f"nice {nice}", lambda: os.setpriority(os.PRIO_PROCESS, tid, nice),
                lambda: os.setpriority(os.PRIO_PROCESS, tid, old_nice))
    out: dict[str, Any] = {}
    try:  # what is in effect, whether asked for or not
        out["sched"] = _SCHED_NAMES.get(os.sched_getscheduler(tid), "?")
        out["priority"] = os.sched_getparam(tid).sched_priority
        out["cpus"] = sorted(os.sched_getaffinity(tid))
        out["nice"] = os.getpriority(os.PRIO_PROCESS, tid)
    except (OSError, AttributeError):
        pass
    out["others_priority"] = others_priority if others else None
    out["others_threads"] = others
    out["refused"] = refused
    return out


def fifo_process(priority: int | None) -> tuple[dict[str, Any], list[Callable[[], None]]]:
    """``SCHED_FIFO`` at ``priority`` for every thread of this process now running (the
    netem's forwarders and Zenoh's threads, a router-mode coordinator): the infrastructure
    gets the robots' scheduling (``--rt-priority``). Returns what is in effect — ``sched``,
    ``priority``, ``threads``, ``refused`` (why) — and the undo list (:func:`revert`)."""
    undo: list[Callable[[], None]] = []
    refused: list[str] = []
    if not priority:
        return {"sched": "other", "priority": 0, "threads": 0, "refused": []}, undo
    n = _fifo_others(-1, int(priority), undo, refused)
    return {"sched": "fifo" if n and not refused else "other", "priority": int(priority),
            "threads": n, "refused": refused}, undo


def revert(undo: list[Callable[[], None]]) -> None:
    """Undo :func:`fifo_process`."""
    _revert(undo)


def _revert(undo: list[Callable[[], None]]) -> None:
    for f in reversed(undo):
        try:
            f()
        except OSError:  # e.g. lowering nice back needs a privilege we dropped
            pass


def _wait_until(due: int, spin_ns: int) -> None:
    """Sleep until ``spin_ns`` before ``due`` (perf_counter_ns), then busy-wait to it."""
    clock = time.perf_counter_ns
    rest = due - clock()
    if rest > spin_ns:
        time.sleep((rest - spin_ns) * 1e-9)
    while clock() < due:
        pass


class _Record:
    """Per-step timing of one run (ns), turned into :class:`LoopStats`."""

    def __init__(self, n: int) -> None:
        self.work = np.zeros(n, dtype=np.int64)
        self.late = np.zeros(n, dtype=np.int64)
        self.i = self.misses = self.skipped = self.pauses = self.paused_ns = 0

    def add(self, late: int, work: int, missed: bool) -> None:
        self.late[self.i], self.work[self.i] = late, work
        self.misses += missed
        self.i += 1

    def stats(self, dt: float, wall_ns: int, cpu_ns: int, measures: dict) -> LoopStats:
        work, late = self.work[:self.i] * 1e-9, self.late[:self.i] * 1e-9

        def q(a: np.ndarray, p: float) -> float:
            return float(np.percentile(a, p)) if a.size else 0.0

        return LoopStats(self.i, dt, q(work, 50), q(work, 99), float(work.max(initial=0.0)),
                         q(late, 50), q(late, 99), float(late.max(initial=0.0)), self.misses,
                         skipped=self.skipped, pauses=self.pauses,
                         paused_s=self.paused_ns * 1e-9, wall_s=wall_ns * 1e-9,
                         cpu_s=cpu_ns * 1e-9, measures=measures)


class RealtimeLoop:
    """Call ``step(k, t)`` at t = k·dt against the wall clock.

    Step k is due at t0 + k·dt on :func:`time.perf_counter_ns`, t0 the start of :meth:`run`
    (moved on by each pause, see below). The loop sleeps until ``spin`` before the due time
    and busy-waits the rest, then calls ``step``. The **deadline** of step k is the due time
    of step k + 1, t0 + (k + 1)·dt; a **deadline miss** is a step whose ``step`` call returns
    after its deadline. A step that starts late but returns in time is not a miss (its
    lateness is in ``late_*``). See :class:`LoopStats` for what :meth:`run` reports.

    Parameters
    ----------
    dt : float
        Period in seconds (> 0).
    step : callable
        ``step(k, t)`` with t = k·dt the scheduled time since the loop started (pauses not
        counted); it returns nothing.
    spin : float
        Busy-wait for the last ``spin`` seconds before each due time. Default 0: sleep only
        (measured: spinning costs CPU the other nodes need and adds misses on a loaded
        2-core machine; it cuts the start lateness p50 from ≈ 45–100 µs to ≈ 5 µs).
    catch_up : {"burst", "skip"}
        What a late loop does. ``"burst"`` runs every step, back to back until it is on time
        again (those that end after their deadline are misses). ``"skip"`` does not run a
        step whose deadline passed before it could start: it goes on with the latest step
        that is due (the index jumps; the steps left out count in ``skipped`` and in
        ``miss_fraction``). A node whose step advances its state by one step needs "burst".
    gc_policy : {"keep", "freeze", "off"}
        Garbage collection during the run. ``"freeze"``: :func:`gc.freeze` (the objects
        alive at the start are not scanned again, so no collection walks the whole heap;
        young objects are still collected); ``"off"``: freeze and :func:`gc.disable` (no
        collection at all; cyclic garbage made during the run waits for its end). Restored
        when the last loop of the process ends. ``"keep"``: leave the GC alone. Default
        "freeze": a full collection of a running node's heap (≈ 120 000 objects) was
        measured at 0.13–0.18 s on the loaded machine; frozen, it is not scanned.
    priority : int, optional
        Run the loop's thread under ``SCHED_FIFO`` at this priority (1–99) during the run.
    cpus : sequence of int, optional
        CPU affinity of the loop's thread during the run.
    nice : int, optional
        Nice value of the loop's thread during the run.
    others_priority : int, optional
        Run the process's other threads (Zenoh's, subscriber callbacks, …) under
        ``SCHED_FIFO`` at this priority (1–99; below ``priority``) during the run. A loop
        thread at ``SCHED_FIFO`` still waits for the GIL and for locks those threads hold;
        at the normal policy they can be preempted by the machine's other load while they
        hold them (priority inversion). Measured to halve the misses (``docs/realtime.md``).
        Threads started during the run inherit it from their parent.

    Notes
    -----
    The scheduling measures apply to the thread that calls :meth:`run` and are undone when
    it returns. One the system refuses (no ``CAP_SYS_NICE``, say) is left out, and the run
    goes on: ``LoopStats.measures`` reports what was in effect and ``refused`` why.

    **Pause.** :meth:`pause` and :meth:`resume` may be called from any thread (and from
    within ``step``). :meth:`pause` returns once the step in progress, if any, has returned;
    from then on the loop calls nothing and counts nothing (no step, no miss, no skip) until
    :meth:`resume`. After a resume the schedule restarts from the resume: the next step
    (the index continues where it stopped, t = k·dt as well) is due at once and the
    following ones every dt after it, so there is no catch-up burst. A loop paused before
    :meth:`run` waits for :meth:`resume` before its first step; :meth:`stop` ends a paused
    loop.
    """

    def __init__(self, dt: float, step: Callable[[int, float], None], *,
                 spin: float = 0.0, catch_up: str = "burst", gc_policy: str = "freeze",
                 priority: int | None = None, cpus: Sequence[int] | None = None,
                 nice: int | None = None, others_priority: int | None = None) -> None:
        if not dt > 0:
            raise ValueError(f"dt = {dt}: must be > 0")
        if spin < 0:
            raise ValueError(f"spin = {spin}: must be ≥ 0")
        if catch_up not in CATCH_UP:
            raise ValueError(f"catch_up = {catch_up!r}: must be one of {CATCH_UP}")
        if gc_policy not in GC_POLICIES:
            raise ValueError(f"gc_policy = {gc_policy!r}: must be one of {GC_POLICIES}")
        for name, p in (("priority", priority), ("others_priority", others_priority)):
            if p is not None and not 1 <= int(p) <= 99:
                raise ValueError(f"{name} = {p}: must be in 1..99")
        if cpus is not None and not cpus:
            raise ValueError("cpus: must name at least one CPU")
        self.dt = float(dt)
        self.step = step
        self.spin_ns = int(spin * 1e9)
        self.catch_up, self.gc_policy = catch_up, gc_policy
        self.priority = None if priority is None else int(priority)
        self.cpus = None if cpus is None else tuple(int(c) for c in cpus)
        self.nice = None if nice is None else int(nice)
        self.others_priority = None if others_priority is None else int(others_priority)
        self._stop = threading.Event()
        self._cv = threading.Condition(threading.RLock())  # held while a step runs
        self._paused = False
        self._rec: _Record | None = None

    def stop(self) -> None:
        """Ask a running loop to return after its current step (thread-safe, not blocking)."""
        self._stop.set()
        if self._cv.acquire(blocking=False):  # wake a paused loop (it re-checks anyway)
            try:
                self._cv.notify_all()
            finally:
                self._cv.release()

    def pause(self) -> None:
        """Stop calling ``step`` until :meth:`resume` (thread-safe; see the class Notes).

        Returns once the step in progress, if any, has returned."""
        with self._cv:
            self._paused = True

    def resume(self) -> None:
        """Restart a paused loop from now, with no catch-up (thread-safe; idempotent)."""
        with self._cv:
            self._paused = False
            self._cv.notify_all()

    @property
    def paused(self) -> bool:
        """Whether the loop is paused."""
        return self._paused

    def progress(self) -> tuple[int, int, int]:
        """(steps run, deadline misses, skipped steps) so far in the current or last run
        (thread-safe reads of counters only the loop's thread writes)."""
        rec = self._rec
        if rec is None:
            return 0, 0, 0
        return int(rec.i), int(rec.misses), int(rec.skipped)

    def run(self, n_steps: int) -> LoopStats:
        """Run steps 0 … ``n_steps`` − 1 (or until :meth:`stop`) and return their timing."""
        rec = self._rec = _Record(int(n_steps))
        undo: list[Callable[[], None]] = []
        gc_in_effect = _GcGuard.enter(self.gc_policy)
        try:
            measures = _os_measures(self.priority, self.cpus, self.nice, undo,
                                    self.others_priority)
            measures = {"spin_us": self.spin_ns / 1e3, "catch_up": self.catch_up,
                        "gc": gc_in_effect, **measures}
            wall0, cpu0 = time.perf_counter_ns(), time.thread_time_ns()
            self._loop(int(n_steps), rec)
            wall, cpu = time.perf_counter_ns() - wall0, time.thread_time_ns() - cpu0
        finally:
            _revert(undo)
            _GcGuard.leave(self.gc_policy)
        return rec.stats(self.dt, wall, cpu, measures)

    def _loop(self, n: int, rec: _Record) -> None:
        clock = time.perf_counter_ns
        dt_ns = int(round(self.dt * 1e9))
        skip = self.catch_up == "skip"
        base = clock()  # t0: step k is due at base + k·dt
        k = 0
        while k < n and not self._stop.is_set():
            due = base + k * dt_ns
            _wait_until(due, self.spin_ns)
            if skip and clock() >= due + dt_ns and not self._paused:
                j = min((clock() - base) // dt_ns, n)  # the latest step that is due
                rec.skipped += j - k
                k = j
                continue
            with self._cv:
                if self._paused:
                    base = self._wait_resumed(rec) - k * dt_ns
                    continue
                if self._stop.is_set():
                    break
                start = clock()
                self.step(k, k * self.dt)
                end = clock()
            rec.add(start - due, end - start, end > due + dt_ns)
            k += 1

    def _wait_resumed(self, rec: _Record) -> int:
        """Wait (holding the lock) until resumed or stopped; returns the time (ns)."""
        t = time.perf_counter_ns()
        rec.pauses += 1
        while self._paused and not self._stop.is_set():
            self._cv.wait(0.5)
        now = time.perf_counter_ns()
        rec.paused_ns += now - t
        return now


__all__ = ["CATCH_UP", "GC_POLICIES", "LoopStats", "RealtimeLoop", "fifo_process", "revert"]

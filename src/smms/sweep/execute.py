"""Running a sweep on Dask (:func:`run_sweep`): the tasks, the client or local cluster,
progress, Ctrl-C, and undoing a failed start."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from smms.sweep.parts import (
    _atomic_text,
    _check_manifest,
    _part_files,
    _partial_dir,
    _read_parts,
    _table,
    _write_part,
    run_chunk,
)
from smms.sweep.plots import plot_sweep, write_tables
from smms.sweep.spec import (
    MANIFEST,
    PARTIAL,
    Sweep,
    SweepOptionError,
    _dask,
    _pandas,
    load_sweep,
)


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
    budget : smms.scenario.guards.Budget, optional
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
    from smms.outputs import OutputError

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
    undo = _start_out(out, sw)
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
        executed, stopped = _execute_todo(sw, out, todo, undo, prog, scheduler=scheduler,
                                          workers=workers, max_chunks=max_chunks,
                                          chunk=chunk or sw.chunk,
                                          connect_timeout=connect_timeout)
        done = _read_parts(out, sw.digest)
    df = _table(sw, done.values())
    complete = len(df) == sw.n_runs
    if complete:
        _write_outputs(df, sw, out, plots)
        prog.say(f"done: {len(df)} runs → {out / 'runs.parquet'}")
    elif stopped:
        prog.say(f"stopped after {max_chunks} chunks: {len(df)}/{sw.n_runs} runs finished; "
                 "run the same command again to resume")
    df.attrs["sweep"] = {"digest": sw.digest, "runs_total": sw.n_runs,
                         "runs_skipped": sw.n_runs - len(todo), "runs_executed": executed,
                         "complete": complete}
    return df


def _start_out(out: Path, sw) -> tuple[list[Path], bool, bool]:
    """Create ``out``, check its manifest against this sweep and write ``sweep.toml``;
    returns what :func:`_undo_start` needs to remove them again (created directories,
    whether the manifest is new, whether a ``sweep.toml`` was there before)."""
    from smms.outputs import OutputError, make_dirs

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
    return created, fresh_manifest, had_toml


def _execute_todo(sw, out: Path, todo: list, undo: tuple[list[Path], bool, bool], prog, *,
                  scheduler: str | None, workers: int, max_chunks: int | None, chunk: int,
                  connect_timeout: float) -> tuple[int, bool]:
    """Run the unfinished runs; on any failure keep every finished chunk (and leave no trace
    if none finished), say what was kept on Ctrl-C, and name a failed chunk write."""
    try:
        return _execute(sw, out, todo, scheduler, workers, prog, max_chunks, chunk,
                        connect_timeout)
    except BaseException as exc:
        n = len(_read_parts(out, sw.digest))
        if not _part_files(out):  # nothing finished: leave no trace of the attempt
            _undo_start(out, *undo)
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


def _write_outputs(df, sw, out: Path, plots: bool) -> None:
    """The finished sweep's ``runs.csv``/``runs.parquet`` and (``plots``) its plots."""
    try:
        write_tables(df, out)
        if plots:
            plot_sweep(df, list(sw.vary), out)
    except OSError as exc:
        raise SweepOptionError("--out", str(out), f"writing the tables failed: "
                               f"{os.strerror(exc.errno or 5)}; every finished run is kept "
                               f"in {_partial_dir(out)} (run the same command again)"
                               ) from None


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

"""Many runs at once: independent runs share the cores, each through a single run's kernels.

:func:`run_batch` builds every scenario's engine arrays (:func:`smms.sim.build.build_any`:
planar2 or any serial chain, any N, any length) and runs each on its own thread through exactly
the entry points of a single run (:func:`smms.sim.engine.run_chunk` or
:func:`smms.sim.chain_engine.run_chunk`, compiled ``nogil``): a batched result equals the
one-by-one result bit for bit (tested), and no second copy of the engine is compiled or cached
(an earlier design stacked the runs into a Numba ``prange`` kernel, which compiled the whole
engine a second time: ≈ 2.5 CPU-min on a fresh install). Each run's agent blocks stay on its
thread (no nested parallel region). :func:`run_many` cuts the list into batches and keeps the
input order.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from smms.result import Result
from smms.scenario import Scenario
from smms.sim import engine as E
from smms.sim.build import EngineState, build_any
from smms.simulate import run_state, warm_up


def batch_threads(n_runs: int) -> int:
    """Threads for ``n_runs`` runs: one per run, up to Numba's thread count (the cores, or
    ``NUMBA_NUM_THREADS``)."""
    import numba

    return max(1, min(n_runs, numba.get_num_threads()))


def run_batch(scenarios: Sequence[Scenario], Q: Sequence[np.ndarray | None] | None = None,
              threads: int | None = None) -> list[Result]:
    """Run ``scenarios`` at once, one thread per run (at most ``threads``, default the
    cores); results in input order, each equal bit for bit to :func:`smms.simulate.simulate`'s.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Any mix of robots, N, lengths and schemes.
    Q : sequence of ndarray or None, optional
        Each run's TOD weights (``None``: the scenario's).
    threads : int, optional
        Most runs at a time (default :func:`batch_threads`).
    """
    if not scenarios:
        return []
    Q = list(Q) if Q is not None else [None] * len(scenarios)
    if len(Q) != len(scenarios):
        raise ValueError(f"run_batch: {len(Q)} Q for {len(scenarios)} scenarios")
    for sc, q in zip(scenarios, Q, strict=True):
        warm_up(sc, q)  # compile or load each engine once, before the threads start
    states = [build_any(sc, Q=q) for sc, q in zip(scenarios, Q, strict=True)]
    for st in states:
        if isinstance(st, EngineState):
            st.icfg[E.I_CHUNKS] = 1  # the runs are the parallel loop

    def one(i: int) -> float:
        return run_state(states[i], scenarios[i].n_steps, progress=False)

    n_threads = threads if threads is not None else batch_threads(len(states))
    with ThreadPoolExecutor(max_workers=max(1, n_threads)) as pool:
        walls = list(pool.map(one, range(len(states))))
    results = []
    for sc, st, wall in zip(scenarios, states, walls, strict=True):
        res = Result.from_state(sc, st, wall, Q_used=st.Q.copy())
        res.summary["batch_size"] = len(scenarios)
        results.append(res)
    return results


def warm() -> None:
    """Compile (or load) the planar2 engine in this process. Call it before starting worker
    processes on this machine, so that they find a complete on-disk cache instead of
    compiling concurrently (forked workers inherit the loaded code)."""
    from smms.scenario import load_scenario

    for scheme in ("etc", "etcom"):
        warm_up(load_scenario("paper-etc", {"duration": 0.002, "scheme": scheme}))


def run_many(scenarios: Sequence[Scenario], certify: bool = False,
             batch_size: int = 64) -> list[dict]:
    """Simulate every scenario and return its summary dict, in input order.

    The scenarios run in batches of up to ``batch_size`` (:func:`run_batch`: one thread per
    run, up to the cores); TOD weights ``"certificate"`` are resolved per scenario first.

    Parameters
    ----------
    scenarios : sequence of Scenario
    certify : bool
        Add the ``certified`` block (:func:`smms.certify.certificates.certified_status`).
    batch_size : int
        Most runs built at once (their arrays are held in memory together).
    """
    Qs: list[np.ndarray | None] = []
    for sc in scenarios:
        if isinstance(sc.Q, str):
            from smms.certify.certificates import certificate_weights

            Qs.append(certificate_weights(sc)[0])
        else:
            Qs.append(None)
    summaries: list[dict | None] = [None] * len(scenarios)
    for start in range(0, len(scenarios), batch_size):
        part = list(range(start, min(len(scenarios), start + batch_size)))
        results = run_batch([scenarios[i] for i in part], [Qs[i] for i in part])
        for i, res in zip(part, results, strict=True):
            summaries[i] = res.summary
    if certify:
        from smms.certify.certificates import certified_status

        for sc, s in zip(scenarios, summaries, strict=True):
            s["certified"] = certified_status(sc)
    return summaries  # type: ignore[return-value]

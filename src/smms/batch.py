"""Many runs at once: scenarios that share a shape run in one compiled call over the cores.

Scenarios with the same number of agents, steps, logging shape and event-log width are
*batched*: their engine arrays are stacked along a leading run axis (ring buffers, delay knots
and event logs padded to the largest), and :func:`run_batch_kernel` runs every run's
:func:`smms.sim.engine.initialize` and :func:`smms.sim.engine.run_chunk` in a Numba ``prange`` over
the
runs. Each run goes through exactly the code of a single run, so a batched result equals the
one-by-one result bit for bit (tested). Scenarios of different shapes fall into different
batches; :func:`run_many` handles the grouping and keeps the input order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields

import numpy as np
from numba import njit, prange

from smms.result import Result
from smms.scenario import Scenario
from smms.sim import engine as E
from smms.sim.build import EngineState, build_state
from smms.simulate import warm_up

# arrays whose first axis may differ between runs of one batch (padded to the largest)
_PAD_AXIS0 = {"fbuf_step", "fbuf_slave", "fbuf_val", "bbuf_step", "bbuf_slave", "bbuf_val",
              "ev_t", "ev_agent", "ev_kind", "ev_slave"}
_PAD_AXIS1 = {"dkt", "dkv"}
_NAMES = [f.name for f in fields(EngineState)]


@njit(cache=True, parallel=True)
def run_batch_kernel(n_end, ag, fcfg, icfg, op, stage, net, bk):
    """Initialize and run every run b of a stacked batch to step ``n_end[b]`` (in parallel;
    each run's agent blocks on one thread: ``_stack`` sets ``I_CHUNKS`` to 1). ``net`` and
    ``bk`` hold the stacked arrays (leading batch axis) of :data:`smms.sim.engine.Network` and
    :data:`smms.sim.engine.Books`."""
    B = ag.shape[0]
    for b in prange(B):
        nb = E.Network(
            net.dpar[b], net.dkt[b], net.dkv[b], net.dkn[b], net.Q[b], net.xbar_m[b],
            net.recv_m[b], net.xhat[b], net.xbar_s[b], net.recv_hat[b], net.recv_sum[b],
            net.fbuf_step[b], net.fbuf_slave[b], net.fbuf_val[b], net.fptr[b], net.bbuf_step[b],
            net.bbuf_slave[b], net.bbuf_val[b], net.bptr[b], net.picks[b], net.eta[b])
        kb = E.Books(
            bk.ist[b], bk.st_ctrl[b], bk.st_f[b], bk.st_b[b], bk.ev_t[b], bk.ev_agent[b],
            bk.ev_kind[b], bk.ev_slave[b], bk.log_idx[b], bk.log_t[b], bk.log_q[b], bk.log_dq[b],
            bk.log_x[b], bk.log_dx[b], bk.log_th[b], bk.log_tau[b], bk.log_sync[b],
            bk.log_sync_stats[b], bk.trig[b])
        if kb.ist[E.S_STEP] == 0 and kb.ist[E.S_LOGROW] == 0:
            E.initialize(ag[b], fcfg[b], icfg[b], nb, kb)
        if kb.ist[E.S_STATUS] == E.STATUS_OK:
            E.run_chunk(n_end[b], ag[b], fcfg[b], icfg[b], op[b], nb, kb, stage[b])


def _kernel_args(stacked: dict[str, np.ndarray]) -> tuple:
    """The stacked arrays as :func:`run_batch_kernel`'s arguments after ``n_end``."""
    return (stacked["ag"], stacked["fcfg"], stacked["icfg"], stacked["op"], stacked["stage"],
            E.Network(*(stacked[f] for f in E.Network._fields)),
            E.Books(*(stacked[f] for f in E.Books._fields)))


def shape_key(st: EngineState) -> tuple:
    """Runs with equal keys can share a batch."""
    key = []
    for name in _NAMES:
        shape = getattr(st, name).shape
        if name in _PAD_AXIS0:
            shape = shape[1:]
        elif name in _PAD_AXIS1:
            shape = shape[:1] + shape[2:]
        key.append((name, shape))
    return tuple(key)


def _stack(states: list[EngineState]) -> dict[str, np.ndarray]:
    out = {}
    for name in _NAMES:
        arrs = [getattr(s, name) for s in states]
        if name in _PAD_AXIS0 or name in _PAD_AXIS1:
            ax = 0 if name in _PAD_AXIS0 else 1
            shape = list(arrs[0].shape)
            shape[ax] = max(a.shape[ax] for a in arrs)
            big = np.zeros((len(arrs), *shape), dtype=arrs[0].dtype)
            for b, a in enumerate(arrs):
                if ax == 0:
                    big[b, : a.shape[0]] = a
                else:
                    big[b, :, : a.shape[1]] = a
            out[name] = big
        else:
            out[name] = np.ascontiguousarray(np.stack(arrs))
    # the runs of a batch are the parallel loop: each run's agent blocks stay on its thread
    out["icfg"][:, E.I_CHUNKS] = 1
    return out


def _unstack(stacked: dict[str, np.ndarray], states: list[EngineState]) -> None:
    """Copy the batch's arrays back into each run's own state (original sizes)."""
    for b, st in enumerate(states):
        for name in _NAMES:
            own = getattr(st, name)
            big = stacked[name][b]
            if name in _PAD_AXIS1:
                own[...] = big[:, : own.shape[1]]
            elif name in _PAD_AXIS0:
                # ring buffers are consumed already; events beyond the run's own capacity are
                # dropped exactly as a single run would not have logged them
                own[...] = big[: own.shape[0]]
            else:
                own[...] = big


def run_batch(scenarios: Sequence[Scenario], Q: Sequence[np.ndarray | None] | None = None
              ) -> list[Result]:
    """Run scenarios of one shape in one parallel compiled call; results in input order.

    Raises
    ------
    ValueError
        If the scenarios do not share a shape (use :func:`run_many`, which groups them).
    """
    import time

    if not scenarios:
        return []
    Q = list(Q) if Q is not None else [None] * len(scenarios)
    states = [build_state(sc, Q=q) for sc, q in zip(scenarios, Q, strict=True)]
    keys = {shape_key(s) for s in states}
    if len(keys) != 1:
        raise ValueError("run_batch: scenarios differ in shape (N, steps, logging); use "
                         "run_many")
    warm_up(scenarios[0], states[0].Q)
    _warm_kernel()
    stacked = _stack(states)
    n_end = np.array([sc.n_steps for sc in scenarios], dtype=np.int64)
    t0 = time.perf_counter()
    run_batch_kernel(n_end, *_kernel_args(stacked))
    wall = time.perf_counter() - t0
    _unstack(stacked, states)
    results = []
    for sc, st in zip(scenarios, states, strict=True):
        res = Result.from_state(sc, st, wall / len(scenarios), Q_used=st.Q.copy())
        res.summary["batch_size"] = len(scenarios)
        results.append(res)
    return results


_KERNEL_WARM = False


def _warm_kernel() -> None:
    """Load the batch kernel once (so a batch's wall time measures the runs)."""
    global _KERNEL_WARM
    if _KERNEL_WARM:
        return
    from smms.scenario import load_scenario

    sc = load_scenario("paper-etc", {"duration": 0.002})
    st = build_state(sc)
    s = _stack([st])
    run_batch_kernel(np.array([1], dtype=np.int64), *_kernel_args(s))
    _KERNEL_WARM = True


def warm() -> None:
    """Compile (or load) every engine entry point in this process. Call it before starting
    worker processes on this machine, so that they find a complete on-disk cache instead of
    compiling concurrently (forked workers inherit the loaded code)."""
    from smms.scenario import load_scenario

    warm_up(load_scenario("paper-etc", {"duration": 0.002}))
    _warm_kernel()


def run_many(scenarios: Sequence[Scenario], certify: bool = False,
             batch_size: int = 64) -> list[dict]:
    """Simulate every scenario and return its summary dict, in input order.

    Scenarios that share a shape run together in batches of up to ``batch_size`` (one
    parallel compiled call each, see :func:`run_batch`); TOD weights ``"certificate"`` are
    resolved per scenario first.

    Parameters
    ----------
    scenarios : sequence of Scenario
    certify : bool
        Add the ``certified`` block (:func:`smms.certify.certificates.certified_status`).
    batch_size : int
        Most runs per compiled call.
    """
    Qs: list[np.ndarray | None] = []
    for sc in scenarios:
        if isinstance(sc.Q, str):
            from smms.certify.certificates import certificate_weights

            Qs.append(certificate_weights(sc)[0])
        else:
            Qs.append(None)
    groups: dict[tuple, list[int]] = {}
    for i, sc in enumerate(scenarios):
        key = (sc.N, sc.n_steps, sc.log_every, len(sc.log_agents))
        groups.setdefault(key, []).append(i)
    summaries: list[dict | None] = [None] * len(scenarios)
    for idx in groups.values():
        for start in range(0, len(idx), batch_size):
            part = idx[start:start + batch_size]
            if len(part) == 1:
                from smms.simulate import simulate

                results = [simulate(scenarios[part[0]], progress=False, Q=Qs[part[0]])]
            else:
                results = run_batch([scenarios[i] for i in part], [Qs[i] for i in part])
            for i, res in zip(part, results, strict=True):
                summaries[i] = res.summary
    if certify:
        from smms.certify.certificates import certified_status

        for sc, s in zip(scenarios, summaries, strict=True):
            s["certified"] = certified_status(sc)
    return summaries  # type: ignore[return-value]

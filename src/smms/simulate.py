"""Scenario → engine arrays → compiled loop → :class:`~smms.result.Result`.

:func:`simulate` builds a run's arrays (:func:`smms.sim.build.build_any`: planar2's
:class:`~smms.sim.planar_state.EngineState` or any chain's
:class:`~smms.sim.chain_state.ChainState`), runs :func:`smms.sim.engine.run_chunk` in chunks
(progress on stderr for long
runs) and wraps the outcome. A diverging run stops with time, agent and quantity, and keeps
what it computed.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from smms.result import Result
from smms.scenario import Scenario
from smms.sim import engine as E
from smms.sim import lanes as La
from smms.sim.build import EngineState, build_any, thread_chunks

#: wall time a chunk of steps aims at: a Ctrl-C (handled between chunks, never inside the
#: compiled loop) and the progress line wait at most about this long
CHUNK_TARGET_S = 0.25
#: agent-steps of the first chunk, before any chunk has been timed
FIRST_CHUNK_AGENT_STEPS = 200_000


def _next_chunk(chunk: int, steps: int, seconds: float) -> int:
    """Steps of the next chunk: ``steps`` took ``seconds``; aim at :data:`CHUNK_TARGET_S`
    (at most 4x the last chunk, at least 10 steps)."""
    if seconds <= 0:
        return 4 * chunk
    return max(10, min(4 * chunk, int(steps * CHUNK_TARGET_S / seconds)))


def run_state(st, n_steps: int, *, progress: bool | None = None,
              chunk: int | None = None) -> float:
    """Run the t = 0 events and then ``n_steps`` steps on ``st`` (an :class:`EngineState`
    or a :class:`~smms.sim.chain_state.ChainState`); returns wall time (s).

    The steps run in chunks of ``chunk`` steps, or (None) of about :data:`CHUNK_TARGET_S` s
    each, timed as they run. The results do not depend on the chunks (the compiled loop
    carries its whole state in ``st``).
    """
    t0 = time.perf_counter()
    A = st.n_agents
    if isinstance(st, EngineState):
        if st.icfg[E.I_CHUNKS] == 0 and st.lanes == La.LANES:
            st.icfg[E.I_CHUNKS] = thread_chunks(A)
        E.initialize(*st.init_args())
        advance = lambda nxt: E.run_chunk(nxt, *st.chunk_args())  # noqa: E731
        per_step = A
    else:
        from smms.sim import chain_engine as CE

        CE.initialize(*st.init_args())
        advance = lambda nxt: CE.run_chunk(nxt, *st.run_args())  # noqa: E731
        per_step = A * st.model.n * st.model.n
    timed = chunk is None
    if timed:
        chunk = max(10, FIRST_CHUNK_AGENT_STEPS // max(per_step, 1))
    done = 0
    shown = False
    while done < n_steps and st.ist[E.S_STATUS] == E.STATUS_OK:
        nxt = min(n_steps, done + chunk)
        t_chunk = time.perf_counter()
        advance(nxt)
        if timed:
            chunk = _next_chunk(chunk, nxt - done, time.perf_counter() - t_chunk)
        done = int(st.ist[E.S_STEP])
        elapsed = time.perf_counter() - t0
        show = progress if progress is not None else (elapsed > 2.0 and sys.stderr.isatty())
        if show and done < n_steps:
            eta = elapsed / done * (n_steps - done)
            sys.stderr.write(f"\r  step {done}/{n_steps} ({100 * done / n_steps:5.1f} %), "
                             f"{elapsed:6.1f} s elapsed, ~{eta:6.1f} s left")
            sys.stderr.flush()
            shown = True
    if shown:
        sys.stderr.write("\n")
    return time.perf_counter() - t0


def simulate(scenario: Scenario, *, progress: bool | None = None,
             Q: np.ndarray | None = None, check_step: bool = True) -> Result:
    """Simulate ``scenario`` and return its :class:`~smms.result.Result`.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (:func:`smms.scenario.load_scenario`).
    progress : bool, optional
        Show progress on stderr (default: only for runs longer than ~2 s on a terminal).
    Q : ndarray, optional
        TOD weights to use instead of the scenario's; with ``network.Q = "certificate"`` the
        certificate's weights are computed here when not given.
    check_step : bool
        Refuse, before any work, a ``dt`` that RK4 cannot integrate
        (:func:`smms.scenario.stiffness.check_step_size`); ``False`` runs anyway (to watch a
        divergence,
        which stops the run with time, agent and quantity).

    References
    ----------
    Paper Algorithms 1 and 2; DESIGN §1 (discrete-time contract).
    """
    if scenario.data["plant"].get("engine", "model") != "model":
        from smms.scenario import ScenarioError

        raise ScenarioError("plant.engine", f"{scenario.data['plant']['engine']!r}: the "
                            "compiled simulator integrates the smms model only; run an "
                            "external plant with `smms live SCENARIO --lockstep` (the same "
                            "outputs) or smms.sim.local.run_local")
    if check_step:
        from smms.scenario.stiffness import check_step_size

        check_step_size(scenario)
    cert_info = None
    if Q is None and isinstance(scenario.Q, str):
        from smms.certify.certificates import certificate_weights

        Q, cert_info = certificate_weights(scenario)
    startup = warm_up(scenario, Q)
    st = build_any(scenario, Q=Q)
    wall = run_state(st, scenario.n_steps, progress=progress)
    res = Result.from_state(scenario, st, wall, Q_used=st.Q.copy(), certificate=cert_info)
    res.summary["startup_s"] = startup
    faults = scenario.data["network"].get("faults") or {}
    if any(faults.get(k, 0.0) > 0 for k in ("loss", "duplicate", "reorder", "corrupt")):
        res.summary.setdefault("notes", []).append(
            "network.faults are applied by the live runtime's network emulator (smms live); "
            "the simulator's channels are lossless, so this run has no packet faults")
    return res


_WARM: set[bool] = set()


def warm_up(scenario: Scenario, Q: np.ndarray | None = None) -> float:
    """Load (or compile) the scenario's engine once per process with a one-step run, so that
    ``wall_time_s`` measures the run itself. Returns the seconds it took (0 if warm). One
    compiled robot-generic engine serves every serial chain (the robot is data)."""
    kind = scenario.closed_form
    if kind in _WARM:
        return 0.0
    name = "engine.run_chunk" if kind else "chain_engine.run_chunk"
    cache = Path(os.environ.get("SMMS_NUMBA_CACHE", Path(E.__file__).parent / "__pycache__"))
    if not any(cache.rglob(f"{name}-*.nbi")):
        sys.stderr.write("smms: compiling the simulation engine (first run only; 1-2 "
                         "minutes, then cached)...\n")
    t0 = time.perf_counter()
    run_state(build_any(scenario, Q=Q), 1, progress=False)
    _WARM.add(kind)
    return time.perf_counter() - t0

"""Scenario → engine state: the one entry point to both builders.

:func:`build_any` returns planar2's closed-form :class:`~smms.sim.planar_state.EngineState`
or the robot-generic :class:`~smms.sim.chain_state.ChainState`; both are filled from the same
layout-free arrays (:mod:`smms.sim.arrays`). :func:`thread_chunks` decides how many threads
share one run's agent blocks.
"""

from __future__ import annotations

import os

import numpy as np

from smms.scenario import Scenario
from smms.sim.arrays import (
    book_arrays,
    disturbed_agents,
    network_arrays,
    tod_weights,
    trigger_families,
)
from smms.sim.chain_state import ChainState, build_chain_state
from smms.sim.planar_state import EngineState, build_state

__all__ = ["build_any", "thread_chunks", "PAR_MIN_AGENTS", "EngineState", "build_state",
           "ChainState", "build_chain_state", "book_arrays", "disturbed_agents",
           "network_arrays", "tod_weights", "trigger_families"]

PAR_MIN_AGENTS = 256
_IMPORT_PID = os.getpid()


def thread_chunks(A: int) -> int:
    """How many threads share one run's agent blocks: all of Numba's threads
    (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``) from :data:`PAR_MIN_AGENTS` agents on,
    where the work of a step outweighs the thread pool's start-up (a few µs); else 1 (also
    in a process forked from the one that imported smms)."""
    import numba

    if os.getpid() != _IMPORT_PID:
        # a forked worker (a pool already runs runs in parallel): OpenMP cannot start its
        # threads again after fork() in a process that used them, so stay on one thread
        return 1
    threads = numba.get_num_threads()
    return threads if A >= PAR_MIN_AGENTS and threads > 1 else 1


def build_any(sc: Scenario, Q: np.ndarray | None = None):
    """The engine state of ``sc``: planar2's closed-form :class:`EngineState`, or the
    robot-generic :class:`~smms.sim.chain_state.ChainState` for every other model."""
    if sc.closed_form:
        return build_state(sc, Q=Q)
    return build_chain_state(sc, Q=Q)



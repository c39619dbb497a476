"""Test-session setup: compile (or load) the compiled kernels once before any test runs.

Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) the controller process
compiles every kernel family at session start, before the workers exist; the workers then load
Numba's on-disk cache instead of compiling the same kernels twice at once, and no two processes
race to write it.
Without xdist the same warm-up runs in the one test process.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")

# no time limit per example: the suite tests results, never timings (a first call that
# compiles, or a loaded machine, must not fail a property; speed lives in benchmarks/)
settings.register_profile("smms", deadline=None)
settings.load_profile("smms")


def _warm_kernels() -> None:
    """Load or compile the planar2 engine (both loops), the batch kernel, the chain engine
    and the per-agent kernels of the live nodes (planar2 lanes and chains)."""
    from smms.batch import _warm_kernel
    from smms.scenario import load_scenario
    from smms.sim.agents import run_local
    from smms.simulate import simulate, warm_up

    for scheme in ("etc", "etcom"):
        warm_up(load_scenario("paper-etc", {"duration": 0.002, "scheme": scheme}))
    _warm_kernel()
    simulate(load_scenario("ur5-etc", {"duration": 0.002}))
    for preset in ("paper-etc", "ur5-etc"):
        run_local(load_scenario(preset, {"duration": 0.002}))


#: test modules that start live processes or time real-time loops: one xdist group, so that at
#: most one such test runs at a time (their nodes' SCHED_FIFO loops then preempt the other
#: worker's CPU-bound tests instead of each other)
LIVE_MODULES = ("test_live_", "test_foxglove", "test_console", "test_ros2")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group tests for ``pytest -n N --dist loadgroup`` (``make test``): every module is one
    group (its module-scoped fixtures, e.g. the experiment report, are built once), and the
    live modules share one group."""
    for item in items:
        module = item.path.stem
        group = "live" if module.startswith(LIVE_MODULES) else module
        item.add_marker(pytest.mark.xdist_group(group))


def pytest_sessionstart(session: pytest.Session) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER") is None:  # the controller, or a plain run
        _warm_kernels()


@pytest.fixture(scope="session", autouse=True)
def _compiled_engine():
    # in a worker: load what the controller compiled, so the first test's time is its own
    if os.environ.get("PYTEST_XDIST_WORKER") is not None:
        _warm_kernels()
    yield

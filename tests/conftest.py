"""Test-session setup: compile (or load) the compiled kernels once before any test runs.

Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) the controller compiles
every kernel family at session start, before the workers exist, in two processes at once
(Numba writes each cache file atomically); the workers then load Numba's on-disk cache instead
of compiling the same kernels twice each. Without xdist (one file, one test) nothing is warmed:
a test compiles what it calls.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")


def _worker_port_range() -> None:
    """Each xdist worker picks live listen ports from its own slice of the default range
    (``SMMS_PORT_RANGE``, inherited by the node processes it starts), so two workers' runs never
    pick the same port between a pick and a node's bind."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if not worker.startswith("gw") or count < 2 or "SMMS_PORT_RANGE" in os.environ:
        return
    lo, hi = 20000, 32767
    width = (hi - lo + 1) // count
    start = lo + int(worker[2:]) * width
    os.environ["SMMS_PORT_RANGE"] = f"{start}-{start + width - 1}"


_worker_port_range()

# no time limit per example: the suite tests results, never timings (a first call that
# compiles, or a loaded machine, must not fail a property; speed lives in benchmarks/)
settings.register_profile("smms", deadline=None)
settings.load_profile("smms")


#: the kernel families, each warmed (loaded, or compiled into Numba's cache) by one snippet
WARM_FAMILIES = {
    "planar2 engine": (
        "from smms.scenario import load_scenario\n"
        "from smms.simulate import warm_up\n"
        "for scheme in ('etc', 'etcom'):\n"
        "    warm_up(load_scenario('paper-etc', {'duration': 0.002, 'scheme': scheme}))\n"),
    "chain engine": (
        "from smms.scenario import load_scenario\n"
        "from smms.simulate import simulate\n"
        "simulate(load_scenario('ur5-etc', {'duration': 0.002}))\n"),
    "per-agent planar2 kernels (live nodes)": (
        "from smms.scenario import load_scenario\n"
        "from smms.sim.local import run_local\n"
        "run_local(load_scenario('paper-etc', {'duration': 0.002}))\n"),
    "per-agent chain kernels (live nodes)": (
        "from smms.scenario import load_scenario\n"
        "from smms.sim.local import run_local\n"
        "run_local(load_scenario('ur5-etc', {'duration': 0.002}))\n"),
}

#: the warm-up's processes, one per core of the 2-core reference machine, balanced (cold,
#: load ~1: planar2 engine 91 s + its per-agent kernels 13 s | chain engine 92 s + its
#: per-agent kernels 6 s, which reuse the chain kernels compiled in the same process; two
#: processes compiling the same functions at once would each compile them)
WARM_PROCESSES = (("planar2 engine", "per-agent planar2 kernels (live nodes)"),
                  ("chain engine", "per-agent chain kernels (live nodes)"))


def _warm_kernels(parallel: bool) -> None:
    """Load or compile every kernel family (:data:`WARM_FAMILIES`). ``parallel``: the
    processes of :data:`WARM_PROCESSES` at once (Numba writes its cache files atomically),
    else everything in this process."""
    if not parallel:
        for code in WARM_FAMILIES.values():
            exec(compile(code, "<warm-up>", "exec"), {})
        return
    import subprocess
    import sys

    procs = {names: subprocess.Popen(
        [sys.executable, "-c", "".join(WARM_FAMILIES[n] for n in names)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for names in WARM_PROCESSES}
    failed = []
    for names, proc in procs.items():
        _out, err = proc.communicate(timeout=1800)
        if proc.returncode != 0:
            failed.append(f"{' + '.join(names)}: exit {proc.returncode}\n{err[-2000:]}")
    if failed:
        raise RuntimeError("warming the compiled kernels failed:\n" + "\n".join(failed))


#: test modules that start live processes or time real-time loops: one xdist group, so that at
#: most one such test runs at a time (their nodes' SCHED_FIFO loops then preempt the other
#: worker's CPU-bound tests instead of each other)
LIVE_MODULES = ("test_live_", "test_foxglove", "test_console", "test_ros2")
#: a live test with this in its name runs its nodes in lockstep (no real-time loop, no
#: deadline: its result is compared bit for bit, whatever the load), so it needs no slot in
#: the one "live" group and is scheduled like any CPU-bound test
LOCKSTEP = "lockstep"


def xdist_group_of(item: pytest.Item) -> str:
    """``item``'s xdist group: its module (module-scoped fixtures are built once), the one
    ``"live"`` group for a live test with a real-time loop, ``"<module>-lockstep"`` for a
    live test in lockstep."""
    module = item.path.stem
    if not module.startswith(LIVE_MODULES):
        return module
    return f"{module}-{LOCKSTEP}" if LOCKSTEP in item.name else "live"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group tests for ``pytest -n N --dist loadgroup`` (``make test``): see
    :func:`xdist_group_of`."""
    for item in items:
        item.add_marker(pytest.mark.xdist_group(xdist_group_of(item)))


def pytest_sessionstart(session: pytest.Session) -> None:
    # the xdist controller compiles every family once, before its workers start; a plain
    # run (one file, one test) compiles only what its tests call, when they call it
    if os.environ.get("PYTEST_XDIST_WORKER") is None and \
            session.config.getoption("numprocesses", None):
        _warm_kernels(parallel=True)


@pytest.fixture(scope="session", autouse=True)
def _compiled_engine():
    # an xdist worker loads what the controller's warm-up processes compiled, so that the
    # first test's time is its own
    if os.environ.get("PYTEST_XDIST_WORKER") is not None:
        _warm_kernels(parallel=False)
    yield

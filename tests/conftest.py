"""Test-session setup: compile (or load) the engine once, in this process, before any test
starts worker processes — so that concurrent processes never race to write Numba's cache."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session", autouse=True)
def _compiled_engine():
    from smms.batch import _warm_kernel
    from smms.scenario import load_scenario
    from smms.simulate import warm_up

    for scheme in ("etc", "etcom"):
        warm_up(load_scenario("paper-etc", {"duration": 0.002, "scheme": scheme}))
    _warm_kernel()
    yield

"""smms.errors: the shared exception types."""

from __future__ import annotations

import pickle

from smms.errors import ScenarioError


def test_scenario_error_pickles():
    """A ScenarioError crosses a process boundary (an experiment job in a worker) intact."""
    e = pickle.loads(pickle.dumps(ScenarioError("dt", "too large")))
    assert isinstance(e, ScenarioError) and e.key == "dt" and e.reason == "too large"
    assert str(e) == "scenario key 'dt': too large"

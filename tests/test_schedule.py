"""The reconstructed slave-to-master schedule (``smms.analysis.schedule``) against what the
engine logged itself: the max over slaves of the reconstructed |η_i| = |x̂_i − x_si| equals the
engine's own network-error log (``Result.net_err_max``, computed inside the compiled loop), and
the picks follow the protocol (RR: k mod N)."""

from __future__ import annotations

import numpy as np
import pytest

from smms.analysis.schedule import schedule
from smms.scenario import load_scenario
from smms.simulate import simulate


@pytest.mark.parametrize("over", [{"network.protocol": "tod"}, {"network.protocol": "rr"},
                                  {"network.protocol": "tod", "network.hold_init": "initial"},
                                  {"network.protocol": "rr", "network.h": 0.2}])
def test_schedule_matches_the_engine_log(over):
    res = simulate(load_scenario("paper-etc", {"duration": 3.0, **over}), progress=False)
    s = schedule(res)
    assert "error" not in s
    np.testing.assert_allclose(s["eta"].max(axis=1), res.net_err_max, rtol=1e-12, atol=1e-14)
    k = np.arange(s["pick"].size)
    if over["network.protocol"] == "rr":
        assert np.array_equal(s["pick"], k % 3 + 1)
    else:  # TOD: the picked slave had the largest |η| at its instant (Q = 1, eq. (greatest_error))
        np.testing.assert_allclose(s["eta_at_pick"], s["eta_max_at_pick"], rtol=0, atol=1e-15)


def test_schedule_says_why_it_cannot():
    res = simulate(load_scenario("paper-etc", {"duration": 1.0, "log_dt": 0.003,
                                               "network.h": 0.02}), progress=False)
    assert "log grid" in schedule(res)["error"]

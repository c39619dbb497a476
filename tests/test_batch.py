"""Batched runs equal one-by-one runs exactly (same seeds), and the large-N smoke test."""

from __future__ import annotations

import numpy as np
import pytest

from smms.batch import run_batch, run_many
from smms.scenario import from_dict, load_scenario
from smms.simulate import simulate


def _variants():
    base = load_scenario("paper-etc", {"duration": 1.0})
    return [
        base.with_overrides({"seed": s, "network.protocol": p, "scheme": sch,
                             "network.backward": {"kind": "random", "bound": 0.08,
                                                  "rate": 0.2}})
        for s, p, sch in [(0, "random", "etc"), (1, "random", "etc"), (2, "tod", "etcom"),
                          (3, "rr", "periodic"), (4, "all", "etc")]
    ]


def test_batch_equals_one_by_one_exactly():
    scs = _variants()
    batched = run_batch(scs)
    for sc, rb in zip(scs, batched, strict=True):
        r1 = simulate(sc)
        np.testing.assert_array_equal(rb.final_state, r1.final_state)
        np.testing.assert_array_equal(rb.sync_max, r1.sync_max)
        for k in ("t", "agent", "kind", "slave"):
            np.testing.assert_array_equal(rb.events[k], r1.events[k])
        for key in ("control_updates", "transmissions", "tod_picks", "final_sync_error",
                    "min_inter_event", "status"):
            assert rb.summary[key] == r1.summary[key], key


def test_run_many_groups_shapes_and_keeps_order():
    a = load_scenario("paper-etc", {"duration": 0.5})
    b = load_scenario("paper-etc", {"duration": 0.3, "network.protocol": "rr"})
    scs = [a, b, a.with_overrides({"seed": 3}), b.with_overrides({"trigger.sigma": 1.5})]
    out = run_many(scs, certify=True)
    assert [s["duration"] for s in out] == [0.5, 0.3, 0.5, 0.3]
    assert out[1]["protocol"] == "rr" and "certified" in out[0]
    assert out[0]["control_updates"] == simulate(a).summary["control_updates"]


def test_batch_mixes_robots_lengths_and_n_bit_for_bit():
    """A batch needs no common shape: planar2 runs of two lengths and a UR5 chain run, on
    threads at once (the runs outnumber the threads), each equal to its own simulate()."""
    scs = [load_scenario("paper-etc", {"duration": 0.4}),
           load_scenario("paper-etcom", {"duration": 0.25, "network.protocol": "rr"}),
           load_scenario("ur5-etc", {"duration": 0.1}),
           load_scenario("paper-etc", {"duration": 0.3, "seed": 5})]
    batched = run_batch(scs, threads=2)
    for sc, rb in zip(scs, batched, strict=True):
        r1 = simulate(sc)
        np.testing.assert_array_equal(rb.final_state, r1.final_state)
        np.testing.assert_array_equal(rb.q, r1.q)
        assert rb.summary["control_updates"] == r1.summary["control_updates"]
        assert rb.summary["batch_size"] == 4 and rb.summary["duration"] == sc.duration
    with pytest.raises(ValueError, match="2 Q for 4 scenarios"):
        run_batch(scs, [None, None])


def test_batch_keeps_a_diverging_run_separate():
    good = load_scenario("paper-etc", {"duration": 1.0})
    bad = good.with_overrides({"gains.kappa": [5.0, 5.0, 4000.0, 5.0]})
    rg, rb = run_batch([good, bad])
    assert rg.summary["status"] == "ok" and rb.summary["status"] == "diverged"
    assert rb.summary["divergence"]["agent"] == "s2"


def test_large_n_smoke():
    """N = 1000 slaves (identical table, spread start, circle formation), short run."""
    raw = load_scenario("paper-etc", {"duration": 0.2}).data
    slave = raw["plant"].pop("slaves")[0]
    raw["plant"]["slave"] = {**slave, "count": 1000, "q0_spread": 0.2}
    big = from_dict(raw)
    for scheme in ("etc", "etcom"):
        res = simulate(big.with_overrides({"scheme": scheme}))
        s = res.summary
        assert s["status"] == "ok" and s["N"] == 1000
        assert len(s["control_updates"]) == 1001 and sum(s["tod_picks"]) == \
            s["transmissions"]["backward"]
        assert res.sync.shape[1] == 64 and np.all(np.isfinite(res.sync_max))
        assert len(res.log_agents) == 17

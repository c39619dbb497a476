"""The gateway's shared-medium logic (smms.live.gateway): with every slave present its picks
are the simulator's protocols; absent slaves are skipped and rejoin."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from smms.live.gateway import Gateway


def _xorshift_ref(state: int) -> tuple[int, float]:
    """xorshift64* on Python ints (Vigna 2016, the constants of smms.laws.network)."""
    m = 2**64 - 1
    s = state & m
    s ^= s >> 12
    s ^= (s << 25) & m
    s ^= s >> 27
    return s, float(((s * 2685821657736338717) & m) >> 11) / 2**53


vals = arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 3)),
              elements=st.floats(-5, 5, allow_nan=False))


@given(vals, vals, st.data())
@settings(max_examples=200, deadline=None)
def test_tod_pick_is_the_weighted_argmax(x0, x1, data):
    """Definition 1: i* = argmax η_iᵀ Q_i η_i, ties to the lowest index."""
    N, n = x0.shape
    x1 = np.resize(x1, (N, n))
    Q = np.array(data.draw(st.lists(st.floats(0.1, 10), min_size=N, max_size=N)))
    g = Gateway(N, n, "tod", Q=Q, hold_init=x0)
    for i in range(N):
        g.update(i, x1[i], 0.0)
    (fw,) = g.instant(0.0)
    score = Q * np.sum((x0 - x1) ** 2, axis=1)
    assert fw.slave == int(np.flatnonzero(score == score.max())[0])
    np.testing.assert_array_equal(fw.x, x1[fw.slave])
    np.testing.assert_array_equal(g.xhat[fw.slave], x1[fw.slave])
    others = np.arange(N) != fw.slave
    np.testing.assert_array_equal(g.xhat[others], x0[others])  # the others keep their hold


def test_tod_sequence_on_a_known_case():
    """Three slaves, Q = 1, values moving apart: the biggest change is sent each time."""
    g = Gateway(3, 1, "tod")
    for i, v in enumerate([1.0, 3.0, 2.0]):
        g.update(i, np.array([v]), 0.0)
    assert [g.instant(0.0)[0].slave for _ in range(3)] == [1, 2, 0]
    assert g.picks.tolist() == [1, 1, 1] and g.k == 3


def test_rr_cycles_and_skips_absent():
    g = Gateway(4, 2, "rr", absent_after=0.05)
    for i in range(4):
        g.update(i, np.full(2, i), 0.0)
    assert [g.instant(0.01 * k)[0].slave for k in range(5)] == [0, 1, 2, 3, 0]
    for i in (0, 2, 3):
        g.update(i, np.full(2, i), 0.1)   # slave 1 last reported at 0
    # k = 5 → rr_pick = 1, absent → next present: 2; k = 6 → 2; k = 7 → 3; k = 8 → 0
    assert [g.instant(0.1)[0].slave for _ in range(4)] == [2, 2, 3, 0]
    assert (0.1, 1, "absent") in g.events


def test_random_matches_reference_generator():
    seed_state = 123456789
    N = 5
    g = Gateway(N, 1, "random", rng_state=seed_state)
    for i in range(N):
        g.update(i, np.zeros(1), 0.0)
    s = seed_state
    expect = []
    for _ in range(200):
        s, u = _xorshift_ref(s)
        expect.append(min(int(u * N), N - 1))
    got = [g.instant(0.0)[0].slave for _ in range(200)]
    assert got == expect
    assert set(got) == set(range(N))


def test_random_draws_only_present_slaves():
    g = Gateway(4, 1, "random", rng_state=99, absent_after=1.0)
    g.update(1, np.zeros(1), 0.0)
    g.update(3, np.zeros(1), 0.0)
    picks = {g.instant(0.5)[0].slave for _ in range(100)}
    assert picks == {1, 3}


def test_all_forwards_every_present_slave():
    g = Gateway(3, 2, "all", absent_after=0.1)
    for i in range(3):
        g.update(i, np.full(2, float(i)), 0.0)
    fws = g.instant(0.0)
    assert [f.slave for f in fws] == [0, 1, 2] and all(f.instant == 0 for f in fws)
    g.update(0, np.ones(2), 0.15)
    g.update(2, np.ones(2), 0.15)
    assert [f.slave for f in g.instant(0.2)] == [0, 2]


def test_absent_slave_is_skipped_by_tod_and_rejoins():
    g = Gateway(3, 1, "tod", absent_after=0.05)
    for i in range(3):
        g.update(i, np.array([0.0]), 0.0)
    g.update(0, np.array([0.1]), 0.04)
    g.update(1, np.array([9.0]), 0.00)   # biggest η, but it stops reporting
    g.update(2, np.array([0.2]), 0.04)
    assert g.instant(0.04)[0].slave == 1           # still present at 0.04
    g.update(1, np.array([20.0]), 0.04)            # large change, last report at 0.04
    for i in (0, 2):
        g.update(i, np.array([0.5 + i]), 0.1)
    assert g.instant(0.1)[0].slave == 2            # slave 1 absent (0.06 s silent)
    assert (0.1, 1, "absent") in g.events
    g.update(1, np.array([20.0]), 0.12)            # rejoins
    assert (0.12, 1, "rejoin") in g.events
    assert g.instant(0.12)[0].slave == 1           # η = 20 − 9 dominates


def test_no_slave_present_skips_the_instant():
    g = Gateway(2, 1, "tod", absent_after=0.01)
    assert g.instant(0.0) == [] and g.skipped == 1 and g.k == 0
    g.update(0, np.ones(1), 0.0)
    assert g.instant(0.5) == [] and g.skipped == 2


def test_heartbeat_due_uses_the_last_instant():
    g = Gateway(1, 1, "rr")
    g.update(0, np.zeros(1), 0.0)
    g.instant(0.0, step=0)
    assert not g.heartbeat_due(19, 20) and g.heartbeat_due(20, 20)
    g.instant(0.015, step=15)
    assert not g.heartbeat_due(34, 20) and g.heartbeat_due(35, 20)


def test_validation_names_the_key():
    with pytest.raises(ValueError, match="network.protocol"):
        Gateway(2, 1, "fifo")
    with pytest.raises(ValueError, match="network.Q"):
        Gateway(2, 1, "tod", Q=[1.0, -1.0])
    with pytest.raises(ValueError, match="absent_after"):
        Gateway(2, 1, absent_after=0.0)
    with pytest.raises(ValueError, match="rng_state"):
        Gateway(2, 1, "random", rng_state=0)
    g = Gateway(2, 2, absent_after=math.inf)
    with pytest.raises(ValueError, match="slave index 2"):
        g.update(2, np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="shape"):
        g.update(0, np.zeros(3), 0.0)

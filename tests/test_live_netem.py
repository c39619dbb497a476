"""The emulated wide-area link (smms.live.netem.Link): delivery times follow the delay model,
fault rates match their configuration within binomial tolerance, runs are reproducible."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smms.laws.network import DelayModel, random_walk_knots
from smms.live.messages import Kind, Message, Receiver, Reject, Sender, SessionKey
from smms.live.netem import Faults, Link

KEY = SessionKey(b"k" * 32)


def _delays() -> list[DelayModel]:
    kt, kv = random_walk_knots(0.08, 0.5, 0.05, 3.0, 0.04, np.random.default_rng(3))
    return [DelayModel(),
            DelayModel("constant", 0.05, 0.0, value=0.03),
            DelayModel("sine", 0.1, math.pi * 0.1 / 0.8, period=0.8, phase=0.3),
            DelayModel("random", 0.08, 0.5, knots_t=kt, knots_v=kv)]


@pytest.mark.parametrize("delay", _delays(), ids=lambda d: d.kind)
def test_delivery_times_follow_the_delay_model(delay):
    """Each packet sent at s is released exactly at t* with t* − T(t*) = s: not before, and
    at t* itself (the delayed hold of DESIGN §1)."""
    link = Link(delay, tol=0.0)
    sends = np.sort(np.random.default_rng(1).uniform(0.0, 2.0, 200))
    for j, s in enumerate(sends):
        link.send(s, bytes([j % 256, j // 256]))
    for j, s in enumerate(sends):
        t_star = link.delivery_time(s)
        assert t_star - float(delay(t_star)) == pytest.approx(s, abs=1e-12)
        assert t_star >= s
        if delay.kind == "constant":
            assert t_star == pytest.approx(s + delay.value, abs=1e-12)
        assert link.due(t_star - 1e-7) == []          # not yet
        out = link.due(t_star + 1e-12)                # now
        assert out == [bytes([j % 256, j // 256])]
    assert link.pending == 0 and link.stats.delivered == 200


def test_next_delivery_is_the_earliest_pending():
    link = Link(DelayModel("constant", 0.1, 0.0, value=0.1))
    assert link.next_delivery() is None
    link.send(0.5, b"b")
    link.send(0.2, b"a")
    assert link.next_delivery() == pytest.approx(0.3)
    assert link.due(0.31) == [b"a"]
    assert link.due_with_times(0.61) == [(0.5, b"b")]
    assert link.stats.delivered == 2 and link.next_delivery() is None


def _binomial_ok(count: int, n: int, p: float, z: float = 5.0) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1 - p)) + 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fault_rates_match_configuration(seed):
    f = Faults(loss=0.1, duplicate=0.05, reorder=0.2, corrupt=0.03, reorder_delay=0.01)
    link = Link(DelayModel("constant", 0.02, 0.0, value=0.02), f, seed=seed)
    n = 20_000
    copies = [link.send(k * 1e-3, b"p" * 40) for k in range(n)]
    s = link.stats
    assert s.sent == n
    assert _binomial_ok(s.lost, n, 0.1)
    kept = n - s.lost
    # duplicate / reorder / corrupt are counted among the packets that were not lost
    assert _binomial_ok(s.duplicated, kept, 0.05)
    assert _binomial_ok(s.reordered, kept, 0.2)
    assert _binomial_ok(s.corrupted, kept, 0.03)
    assert sum(copies) == kept + s.duplicated == link.pending
    released = link.due(1e9)
    assert len(released) == kept + s.duplicated
    assert sum(b != b"p" * 40 for b in released) >= s.corrupted  # a corrupted dup counts twice


def test_faults_are_reproducible_for_a_seed_and_differ_across_seeds():
    f = Faults(loss=0.3, duplicate=0.3, reorder=0.3, corrupt=0.3)

    def run(seed):
        link = Link(DelayModel("constant", 0.01, 0.0, value=0.01), f, seed=seed)
        for k in range(500):
            link.send(k * 1e-3, k.to_bytes(2, "little"))
        return link.due(1e9)

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_reordered_packets_are_overtaken():
    f = Faults(reorder=1.0, reorder_delay=0.0105)
    link = Link(DelayModel("constant", 0.02, 0.0, value=0.02), f, seed=0)
    link.send(0.0, b"first")           # held 10.5 ms more
    link.faults = Faults()             # later packets are not reordered
    for k in range(1, 20):
        link.send(k * 1e-3, bytes([k]))
    order = link.due(1.0)
    assert order.index(b"first") == 10  # released after the packets sent at 1..10 ms


def test_receiver_rejects_what_the_link_breaks():
    """Corrupted copies fail the MAC (forged), duplicates are replays; every intact packet
    gets through exactly once."""
    f = Faults(loss=0.1, duplicate=0.2, reorder=0.2, corrupt=0.1, reorder_delay=0.003)
    link = Link(DelayModel("sine", 0.02, math.pi * 0.02 / 0.5, period=0.5), f, seed=11)
    s = Sender(KEY, 1, start_seq=0)
    for k in range(2000):
        link.send(k * 1e-3, s.encode(Kind.MASTER, np.array([k, -k], float), t_send=k * 1e-3,
                                     step=k)[1])
    r = Receiver(KEY, window=256)
    got = [m for m in (r.accept(b) for b in link.due(1e9)) if isinstance(m, Message)]
    st_ = r.stats()
    ls = link.stats
    assert st_["forged"] + st_["bad_magic"] + st_["bad_version"] + st_["malformed"] \
        + st_["truncated"] > 0.5 * ls.corrupted
    assert st_["replayed"] >= 0.9 * ls.duplicated
    steps = [m.step for m in got]
    assert len(set(steps)) == len(steps)           # each accepted once
    assert len(steps) >= 2000 - ls.lost - ls.corrupted
    assert st_["accepted"] + sum(v for k, v in st_.items() if k != "accepted") \
        == 2000 - ls.lost + ls.duplicated
    assert all(isinstance(v, int) for v in st_.values()) and Reject.FORGED.value in st_


def test_lockstep_tolerance_reproduces_the_step_cutoff():
    """With tol = 1e-9·dt and sends at step times, a packet sent at step j is released at the
    first step n with j ≤ floor(n − T(n·dt)/dt + 1e-9) (the engine's cutoff, DESIGN §1)."""
    dt = 1e-3
    for delay in _delays():
        link = Link(delay, tol=1e-9 * dt)
        for j in range(300):
            link.send(j * dt, j.to_bytes(2, "little"))
        got = {}
        for n in range(3000):
            for b in link.due(n * dt):
                got[int.from_bytes(b, "little")] = n
        for j in range(300):
            first = next(n for n in range(3000)
                         if j <= math.floor(n - float(delay(n * dt)) / dt + 1e-9))
            assert got[j] == first, (delay.kind, j)


@given(st.sampled_from(["loss", "duplicate", "reorder", "corrupt"]),
       st.one_of(st.floats(-10, -1e-9), st.floats(1.000001, 10), st.just(float("nan"))))
@settings(max_examples=40, deadline=None)
def test_bad_rates_name_the_key(name, value):
    with pytest.raises(ValueError, match=f"network.faults.{name}"):
        Faults(**{name: value})


def test_from_mapping():
    assert Faults.from_mapping({"loss": 0.2}).loss == 0.2
    assert Faults.from_mapping(None) == Faults()
    with pytest.raises(ValueError, match="network.faults.jitter: unknown key"):
        Faults.from_mapping({"jitter": 0.1})

"""The console's commands as the live processes consume them, without processes: the netem's
new delay models and loss (a delivered delay measured on a Link), the gateway's protocol
switch (picks follow RR), the command inbox (applied at the step boundary only, refusals
counted by reason), recording stopped and started (the MCAP file stays valid), the summary
lines. The same consumers in live runs: tests/test_live_ops.py."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from smms.console.commands import encode_command
from smms.laws.network import DelayModel, random_walk_knots
from smms.live.gateway import Gateway
from smms.live.messages import generate_key
from smms.live.netem import Faults, Link, rescale_delay
from smms.live.operator import IGNORED, CommandInbox, merge_command_reports


# --------------------------------------------------------------------------- netem
def test_rescale_delay_builds_a_new_model_of_each_kind():
    const = DelayModel("constant", 0.01, 0.0, value=0.01)
    new = rescale_delay(const, 0.05)
    assert (new.kind, new.value, new.bound) == ("constant", 0.05, 0.05)
    assert const.value == 0.01  # the shared model is not mutated
    assert rescale_delay(DelayModel(), 0.02).value == 0.02  # "none" becomes constant
    sine = DelayModel("sine", 0.05, math.pi * 0.05 / 2.0, period=2.0, phase=1.0)
    s2 = rescale_delay(sine, 0.2)
    assert (s2.bound, s2.period, s2.phase) == (0.2, 2.0, 1.0)
    assert s2.rate == pytest.approx(math.pi * 0.2 / 2.0)
    t = np.linspace(0, 4, 401)
    np.testing.assert_allclose(s2(t), 4.0 * sine(t), rtol=1e-12)
    assert sine.bound == 0.05
    kt, kv = random_walk_knots(0.04, 0.2, 0.1, 2.0, 0.02, np.random.default_rng(3))
    rnd = DelayModel("random", 0.04, 0.2, knots_t=kt, knots_v=kv)
    r2 = rescale_delay(rnd, 0.02)
    np.testing.assert_allclose(r2(t), 0.5 * rnd(t), rtol=1e-12)
    assert r2.rate == pytest.approx(0.1) and float(np.max(r2.knots_v)) <= 0.02 + 1e-15
    np.testing.assert_array_equal(rnd.knots_v, kv)  # the original's knots untouched


def test_rescale_delay_refuses_what_breaks_assumption_3():
    sine = DelayModel("sine", 0.05, math.pi * 0.05 / 2.0, period=2.0)
    with pytest.raises(ValueError, match="network.delay_bound.*π·d/period"):
        rescale_delay(sine, 1.0)  # π·1/2 ≥ 1
    with pytest.raises(ValueError, match="bound 0"):
        rescale_delay(DelayModel("random", 0.0, 0.1), 0.1)
    with pytest.raises(ValueError, match="network.delay_bound"):
        rescale_delay(DelayModel("constant", 0.01, 0.0, value=0.01), -1.0)


def _delivered_at(link: Link, t_send: float, until: float, dt: float = 1e-4) -> float | None:
    link.send(t_send, b"p")
    for k in range(int(round((until - t_send) / dt)) + 1):
        t = t_send + k * dt
        if link.due(t):
            return t
    return None


def test_link_with_a_new_delay_and_loss_delivers_accordingly():
    lk = Link(DelayModel("constant", 0.01, 0.0, value=0.01), Faults(), seed=1, tol=1e-9)
    assert _delivered_at(lk, 0.0, 0.1) == pytest.approx(0.01, abs=2e-4)
    lk.delay = rescale_delay(lk.delay, 0.05)  # what the netem node does for `network`
    assert _delivered_at(lk, 1.0, 1.2) == pytest.approx(1.05, abs=2e-4)
    lk.faults = dataclasses.replace(lk.faults, loss=1.0)
    before = lk.stats.delivered
    for k in range(50):
        lk.send(2.0 + 0.001 * k, b"x")
    assert lk.due(10.0) == [] and lk.stats.delivered == before
    assert lk.stats.lost == 50
    lk.faults = dataclasses.replace(lk.faults, loss=0.0)
    assert _delivered_at(lk, 3.0, 3.2) == pytest.approx(3.05, abs=2e-4)


# --------------------------------------------------------------------------- gateway
def test_gateway_protocol_switch_then_picks_follow_rr():
    N = 4
    gw = Gateway(N, 2, "tod")
    x = np.zeros(2)
    for _ in range(3):  # TOD: slave 2 has the largest error every time, so it is picked
        for i in range(N):
            gw.update(i, x + (5.0 if i == 2 else 0.1), 0.0)
        assert gw.instant(0.0)[0].slave == 2
        gw.xhat[2] = 0.0  # keep its error the largest
    gw.set_protocol("rr")
    picks = []
    for _ in range(2 * N):
        for i in range(N):
            gw.update(i, x + (5.0 if i == 2 else 0.1), 0.0)
        k = gw.k
        picks.append((k, gw.instant(0.0)[0].slave))
    assert [s for _, s in picks] == [k % N for k, _ in picks]
    assert len({s for _, s in picks}) == N
    with pytest.raises(ValueError, match="protocol.protocol"):
        gw.set_protocol("fifo")


def test_gateway_shift_clock_keeps_slaves_present_after_a_pause():
    gw = Gateway(2, 1, "rr", absent_after=0.1)
    gw.update(0, np.zeros(1), 1.0)
    gw.update(1, np.zeros(1), 1.0)
    gw.shift_clock(5.0)  # a 5 s pause
    assert gw.present(6.05).all()


# --------------------------------------------------------------------------- inbox
def _packet(key, seq: int, **cmd) -> bytes:
    return encode_command({"v": 1, **cmd, "seq": seq, "t": time.time()}, key)


def test_inbox_applies_at_the_boundary_and_counts_outcomes():
    key = generate_key()
    seen = []

    def trigger(c):
        if c.get("sigma") is not None and c["sigma"] >= 5.0:
            return "sigma_ge_kappa"
        if c.get("sigma") is None:
            return IGNORED
        seen.append(c["sigma"])
        return None

    box = CommandInbox(key, {"trigger": trigger, "record": lambda c: None}, n=2, N=3)
    box.on_packet("trigger", _packet(key, 10, cmd="trigger", sigma=1.0))
    box.on_packet("trigger", _packet(key, 11, cmd="trigger", sigma=6.0))
    box.on_packet("trigger", _packet(key, 12, cmd="trigger", c_s=0.5))
    box.on_packet("trigger", _packet(key, 12, cmd="trigger", sigma=2.0))  # replayed seq
    box.on_packet("trigger", _packet(generate_key(), 13, cmd="trigger", sigma=2.0))  # forged
    box.on_packet("record", _packet(key, 14, cmd="record", recording=False))
    assert seen == [] and box.pending() == 4  # nothing applied on arrival
    assert box.apply(only=["record"]) == 1 and box.pending() == 3
    assert box.apply() == 1 and seen == [1.0]
    rep = box.report()
    assert rep["applied"] == {"record": 1, "trigger": 1}
    assert rep["ignored"] == {"trigger": 1}
    assert rep["refused"] == {"trigger": {"replayed": 1, "forged": 1, "sigma_ge_kappa": 1}}
    assert any(e["outcome"] == "refused: sigma_ge_kappa" and "sigma=6.0" in e["detail"]
               for e in rep["log"])
    tot = merge_command_reports([rep, rep, None])
    assert tot["applied"]["trigger"] == 2 and tot["refused"]["trigger"]["forged"] == 2
    with pytest.raises(ValueError, match="unknown command"):
        CommandInbox(key, {"steer": lambda c: None})


def test_inbox_binds_each_command_to_its_key_and_shares_one_replay_window():
    """Issue 22: a signed command re-published on another command key is ``misrouted`` (a
    captured pause on ctl/op/record, a trigger on ctl/op/network: no KeyError), a command
    seen once is ``replayed`` after (one window per console for every key), a signed but
    odd body is refused, never raised."""
    from smms.console.commands import encode_command

    key = generate_key()
    got = []
    box = CommandInbox(key, {"record": lambda c: got.append(c) or None,
                             "network": lambda c: got.append(c) or None,
                             "pause": lambda c: None}, n=2, N=3)
    pause = _packet(key, 20, cmd="pause", paused=True)
    trig = _packet(key, 21, cmd="trigger", sigma=0.5)
    box.on_packet("record", pause)
    box.on_packet("network", trig)
    box.on_packet("pause", pause)
    box.on_packet("record", pause)       # the same seq, now on another key
    box.on_packet("pause", pause)        # and on its own
    body = {"v": 1, "cmd": "record", "recording": True, "t": 1.0}
    for odd in ({**body, "seq": True}, {**body, "seq": -1}, {**body, "seq": 30, "t": 10**400},
                {**body, "seq": 31, "src": ["x"]}, {**body, "seq": 32, "recording": 10**400}):
        box.on_packet("record", encode_command(odd, key))
    assert box.apply() == 1 and got == []
    ref = box.report()["refused"]
    assert ref["record"] == {"misrouted": 2, "malformed": 4, "invalid": 1}
    assert ref["network"] == {"misrouted": 1} and ref["pause"] == {"replayed": 1}


def test_inbox_refuses_what_a_handler_cannot_take():
    key = generate_key()

    def network(c):
        rescale_delay(DelayModel("sine", 0.05, 0.08, period=2.0), c["delay_bound"])

    box = CommandInbox(key, {"network": network})
    box.on_packet("network", _packet(key, 1, cmd="network", delay_bound=9.0))
    assert box.apply() == 0
    assert box.report()["refused"] == {"network": {"invalid": 1}}
    assert "π·d/period" in box.report()["log"][0]["detail"]


# --------------------------------------------------------------------------- recording
def test_recorder_stop_and_start_keeps_a_valid_file(tmp_path):
    pytest.importorskip("mcap", reason="mcap is not installed (the 'live' extra)")
    from smms.live.recording import Recorder, iter_records, read_counts

    path = tmp_path / "n.mcap"
    rec = Recorder(path, "n")
    rec.event(0.1, "a")
    rec.recording = False
    rec.event(0.2, "b")
    rec.drop(0.25, "k", "loss")
    rec.recording = True
    rec.event(0.3, "c")
    rec.close()
    assert read_counts(path)["/n/events"] == 2 and read_counts(path)["/n/drops"] == 0
    assert [r["kind"] for _, _, r in iter_records(path)] == ["a", "c"]
    assert rec.suppressed == 2


def test_summary_lines_name_applied_and_refused_commands():
    from smms.live.cli import command_lines

    cmds = {"nodes": {"master": {"applied": {"target": 12, "trigger": 1}, "ignored": {},
                                 "refused": {"trigger": {"sigma_ge_kappa": 1}}},
                      "netem": {"applied": {}, "ignored": {}, "refused": {}}},
            "coordinator": {"applied": {}, "refused": {"slave": {"lockstep": 2}}}}
    assert command_lines(cmds) == [
        "console commands master: applied target 12, trigger 1; refused trigger "
        "sigma_ge_kappa 1",
        "console commands coordinator: applied -; refused slave lockstep 2"]
    assert command_lines(None) == []


def test_lockstep_watch_does_not_time_out_while_paused():
    """A lockstep node gives up after ``timeout`` s without a step — unless the console
    paused the run (the coordinator then issues no STEP on purpose)."""
    import threading
    from types import SimpleNamespace

    from smms.live.node import Node

    ls = SimpleNamespace(stopped=threading.Event(), error=None, done_step=7)
    me = SimpleNamespace(ops=None, paused=True, spec=SimpleNamespace(timeout=0.5),
                         stop_event=threading.Event())
    threading.Timer(1.5, ls.stopped.set).start()
    t = time.monotonic()
    Node.watch_lockstep(me, ls)  # paused for 1.5 s > timeout: returns when stopped
    assert time.monotonic() - t >= 1.4
    ls.stopped.clear()
    me.paused = False
    t = time.monotonic()
    with pytest.raises(TimeoutError, match="no step for 0.5 s"):
        Node.watch_lockstep(me, ls)
    assert time.monotonic() - t < 5.0
    # a stop (SIGINT/SIGTERM) that came before the lockstep node existed (Node.stop could not
    # reach it) still ends the watch at once, and stops that node
    ls.stopped.clear()
    me.stop_event.set()
    t = time.monotonic()
    Node.watch_lockstep(me, ls)
    assert ls.stopped.is_set() and time.monotonic() - t < 1.0

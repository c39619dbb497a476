"""The nodes' live loop status (smms.live.status): signed packets, what a receiver refuses, a
publisher's packets from a loop's counters, and RealtimeLoop.progress()."""

from __future__ import annotations

import json
import threading

from smms.live.clock import RealtimeLoop
from smms.live.messages import MAC_SIZE, generate_key
from smms.live.status import (
    StatusPublisher,
    StatusReceiver,
    encode_status,
    status_key,
)


def _body(node="master", seq=1, **kw):
    return {"v": 1, "node": node, "seq": seq, "t": 0.0, "steps": 10, "misses": 1,
            "skipped": 0, "paused": False, **kw}


def test_receiver_keeps_the_newest_and_refuses_the_rest():
    key = generate_key()
    rx = StatusReceiver(key)
    assert rx.accept(encode_status(_body(seq=5), key))["steps"] == 10
    assert rx.accept(encode_status(_body(seq=5), key)) == "replayed"
    assert rx.accept(encode_status(_body(seq=4, steps=3), key)) == "replayed"
    assert rx.accept(encode_status(_body(node="slave1", seq=1), key))["node"] == "slave1"
    assert rx.accept(encode_status(_body(seq=6), generate_key())) == "forged"
    good = encode_status(_body(seq=7), key)
    assert rx.accept(good[:MAC_SIZE]) == "truncated"
    assert rx.accept(encode_status(_body(seq=8, misses=-1), key)) == "malformed"
    assert rx.accept(encode_status(_body(seq=9, v=2), key)) == "malformed"
    assert rx.accept(encode_status({"v": 1, "seq": 10}, key)) == "malformed"
    snap = rx.snapshot()
    assert set(snap) == {"master", "slave1"} and snap["master"]["seq"] == 5
    assert rx.rejected == {"replayed": 2, "forged": 1, "truncated": 1, "malformed": 3}
    assert status_key("r1") == "smms/r1/stat/*" and status_key("r1", "gateway") == \
        "smms/r1/stat/gateway"


class _Transport:
    def __init__(self):
        self.packets: list[tuple[str, bytes]] = []

    def raw_publisher(self, key):
        outer = self

        class _Pub:
            def put(self, data):
                outer.packets.append((key, data))
        return _Pub()


def test_publisher_reports_the_loop_counters():
    """A loop of 50 steps at 1 ms with a publisher every 10 ms: the packets carry
    non-decreasing step counts, authenticated, on the node's key, and the last is the end."""
    key = generate_key()
    loop = RealtimeLoop(0.001, lambda k, t: None, gc_policy="keep")
    assert loop.progress() == (0, 0, 0)
    tr = _Transport()
    pub = StatusPublisher(tr, "r1", "slave2", key, loop, period=0.01).start()
    st = loop.run(50)
    pub.close()
    assert loop.progress() == (50, st.deadline_misses, st.skipped)
    rx = StatusReceiver(key)
    steps = []
    for k, data in tr.packets:
        assert k == "smms/r1/stat/slave2"
        body = rx.accept(data)
        assert isinstance(body, dict), body
        steps.append(body["steps"])
    assert steps == sorted(steps) and steps[-1] == 50 and len(steps) >= 2
    assert json.loads(tr.packets[-1][1][:-MAC_SIZE])["misses"] == st.deadline_misses


def test_progress_while_paused():
    loop = RealtimeLoop(0.001, lambda k, t: None, gc_policy="keep")
    done = threading.Event()

    def step(k, t):
        if k == 9:
            loop.pause()
            done.set()

    loop.step = step
    th = threading.Thread(target=loop.run, args=(100,), daemon=True)
    th.start()
    assert done.wait(10.0)
    assert loop.paused and loop.progress()[0] >= 9
    loop.stop()
    th.join(10.0)
    assert not th.is_alive()

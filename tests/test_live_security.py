"""Issue 22, class 1 — the signed route, through real processes: during a real-time
`smms live paper-etc` run (six node processes on Zenoh loopback, constant 40 ms delays both
ways) an outside Zenoh session holding no key captures every authentic packet and console
command and re-publishes it: past the netem (``m/x`` → ``net/m/x``, ``gw/pick`` →
``net/gw/pick``), across keys (``m/x`` → ``s/2/x``, ``s/1/x`` → ``s/3/x``, a command on every
other command key) and as a replay on its own key. Nothing it sends is accepted: the slaves'
latency on ``net/m/x`` is still the emulated delay (the bypass gave 2.7 ms), every reception
on ``net/…`` is one the netem released, the run ends ok, and each rejection is counted by
reason (``misrouted``, ``replayed``). The lockstep twin with a bit-for-bit check is
``tests/test_live_nodes.py::test_lockstep_etcom_with_attack_traffic_equals_smms_run``.

Every wait is bounded; the processes are stopped in a ``finally``."""

from __future__ import annotations

import queue
import threading
import time

import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")

from smms.console.commands import COMMANDS, Commands, command_key  # noqa: E402
from smms.live.run import LiveRun  # noqa: E402
from smms.live.transport import Transport  # noqa: E402

TIMEOUT = 60.0
DELAY = 0.04


class Outsider:
    """An outside session without the key: captures raw packets and re-publishes them on
    other keys and on their own key (from its own thread, never inside Zenoh's callback)."""

    def __init__(self, tr: Transport, live: LiveRun) -> None:
        k = live.keys
        self.routes = {k.master_x: [k.master_x_net, k.slave_x(2), k.master_x],
                       k.gw_pick: [k.gw_pick_net, k.gw_pick],
                       k.slave_x(1): [k.slave_x(3), k.slave_x(1)]}
        for c in COMMANDS:
            src = command_key(live.run_name, c)
            self.routes[src] = [command_key(live.run_name, o) for o in COMMANDS] + [src]
        self.sent: dict[str, int] = {}
        self.seen: set[bytes] = set()  # its own puts come back to its subscribers: once each
        self.tr = tr
        self.q: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        for src in self.routes:
            tr.subscribe_raw(src, lambda d, src=src: self.q.put((src, d)))
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                src, data = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            if data in self.seen:
                continue
            self.seen.add(data)
            for dst in self.routes[src]:
                self.tr.put_raw(dst, data)
                self.sent[dst] = self.sent.get(dst, 0) + 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def test_outsider_reroutes_replays_and_crossposts_during_a_realtime_run(tmp_path):
    sets = ["duration=1.2", f'network.forward={{kind = "constant", value = {DELAY}}}',
            f'network.backward={{kind = "constant", value = {DELAY}}}']
    live = LiveRun("paper-etc", sets, nodes_dir=tmp_path / "nodes", record=False,
                   timeout=TIMEOUT, extra_sessions=["outsider"])
    sc = live.sc
    out = None
    try:
        tr = Transport(live.transport_config("outsider"))  # every node connects to it
        try:
            live.start()
            out = Outsider(tr, live)
            cmds = Commands(live.tr, live.run_name, live.key, n=sc.n, N=sc.N)
            t0 = live.start_realtime()
            while time.time() < t0 + 0.3:  # (commands before START: issue 18)
                time.sleep(0.02)
            # authentic commands that change nothing (the outsider re-posts each one)
            cmds.send({"cmd": "pause", "paused": False})       # ignored: not paused
            cmds.send({"cmd": "protocol", "protocol": "tod"})  # ignored: already tod
            cmds.send({"cmd": "network", "channel": "both", "delay_bound": DELAY})
            cmds.send({"cmd": "trigger", "sigma": sc.data["trigger"]["sigma"]})
            live.finish_realtime()
            live.wait(TIMEOUT)
        finally:
            if out is not None:
                out.close()
            tr.close()
    finally:
        live.close()
    res = live.result()
    s = res.summary
    # the outsider's traffic is refused and counted: the health list may honestly report the
    # rejected share (or a loaded machine's deadline misses), never a lost or failed node
    assert s["status"] in ("ok", "degraded"), s.get("health")
    assert {h["kind"] for h in s.get("health", [])} <= {"rejected", "stale",
                                                         "deadline_misses"}, s["health"]
    assert s["final_sync_error"] < s["sync_error_initial"]
    lv = s["live"]
    k, ch = live.keys, lv["channels"]
    P = len(live.groups)
    assert sum(out.sent.values()) > 300, out.sent
    # nothing the outsider sent was taken: the emulated delay is intact on every net/ key
    for key in (k.master_x_net, k.gw_pick_net):
        assert ch[key]["latency"]["p50"] >= DELAY - 1e-3, (key, ch[key]["latency"])
        assert ch[key]["rejected"].get("misrouted", 0) > 30, (key, ch[key]["rejected"])
    # every reception on net/m/x is a release of the netem (P slave processes subscribe)
    assert ch[k.master_x_net]["received"] <= P * ch[k.master_x_net]["sent"]
    assert ch[k.gw_pick_net]["received"] <= ch[k.gw_pick_net]["sent"]
    assert ch[k.master_x]["rejected"].get("replayed", 0) > 30     # at the netem
    assert ch[k.slave_x(2)]["rejected"].get("misrouted", 0) > 30  # cross-posted m/x
    assert ch[k.slave_x(3)]["rejected"].get("misrouted", 0) > 30  # cross-posted s/1/x
    assert lv["rejected"].get("forged", 0) == 0  # authentic bytes: refused for their route
    # console commands: each applied once where it belongs; every re-post refused by reason
    tot = lv["commands"]["total"]
    assert tot["applied"].get("network", 0) == 1 and tot["applied"].get("trigger", 0) == 1 + P
    why = {r for rs in tot["refused"].values() for r in rs}
    assert {"misrouted", "replayed"} <= why, tot["refused"]
    assert "error" not in why and "invalid" not in why, tot["refused"]
    assert all(n["status"] == "ok" for n in lv["nodes"].values()), \
        {m: n["status"] for m, n in lv["nodes"].items()}

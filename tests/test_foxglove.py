"""The Foxglove live view (smms.live.foxglove): a real live run (every node a process, Zenoh
full mesh on loopback) watched by a WebSocket client speaking the Foxglove protocol — the
advertised channels and schemas are the MCAP recordings', and the messages a client receives
are the recorded ones, record for record; a real-time run's arrival clock; rejected packets on
the drops topics; loopback only; the missing-extra error.

Every wait is bounded; the server listens on 127.0.0.1 only."""

from __future__ import annotations

import contextlib
import json
import socket
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
pytest.importorskip("mcap", reason="mcap is not installed (the 'live' extra)")
pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (the 'foxglove' extra)")
ws_client = pytest.importorskip("websockets.sync.client",
                                reason="the websockets client library is not installed")

from smms.live.foxglove import (  # noqa: E402
    SUBPROTOCOL,
    FoxgloveBridge,
    RunClock,
    channel_topics,
    check_host,
    check_port,
    start_foxglove,
)
from smms.live.messages import Command, Kind, Message, Sender, SessionKey, encode  # noqa: E402
from smms.live.recording import (  # noqa: E402
    SCHEMAS,
    Recorder,
    iter_records,
    message_record,
    read_schemas,
)
from smms.live.run import LiveRun  # noqa: E402
from smms.live.transport import Keys, Transport, TransportConfig, free_port, loopback  # noqa: E402
from smms.scenario import load_scenario  # noqa: E402

TIMEOUT = 40.0
LAG = 0.05  # s the bridge's lockstep clock may lag the nodes' (seen: 7 ms on a loaded machine)
KEY = SessionKey(b"f" * 32)


class Client:
    """A Foxglove WebSocket client (websockets library): serverInfo, advertised channels,
    subscribe, and a reader thread that collects ``(topic, log_time, record)``."""

    def __init__(self, url: str) -> None:
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(ws_client.connect(
            url, subprotocols=[SUBPROTOCOL, "foxglove.websocket.v1"], open_timeout=10,
            compression=None))
        self.info = json.loads(self.ws.recv(timeout=10))
        self.channels: dict[int, dict] = {}
        self.got: list[tuple[str, int, dict]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def advertised(self, count: int, timeout: float = 10.0) -> dict[str, dict]:
        """Read advertise messages until ``count`` channels are known."""
        deadline = time.monotonic() + timeout
        while len(self.channels) < count and time.monotonic() < deadline:
            m = json.loads(self.ws.recv(timeout=max(deadline - time.monotonic(), 0.1)))
            if m["op"] == "advertise":
                self.channels.update({c["id"]: c for c in m["channels"]})
        return {c["topic"]: c for c in self.channels.values()}

    def subscribe(self, topics) -> None:
        ids = [cid for cid, c in self.channels.items() if c["topic"] in set(topics)]
        self.ws.send(json.dumps({"op": "subscribe",
                                 "subscriptions": [{"id": i, "channelId": i} for i in ids]}))
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 - connection closed: stop reading
                return
            if isinstance(m, bytes) and m[0] == 1:  # MessageData: op, subscription, log time
                _, sub, log_time = struct.unpack_from("<BIQ", m)
                self.got.append((self.channels[sub]["topic"], log_time, json.loads(m[13:])))

    def on(self, tp: str) -> list[dict]:
        return [r for t, _, r in self.got if t == tp]

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self._stack.close()


def _wait(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s: {what}")
        time.sleep(0.02)


def _listeners(port: int) -> list[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} spell them) listening on ``port``."""
    out = []
    for f in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(f).read_text().splitlines()[1:]:
            local, st = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if int(p, 16) == port and st == "0A":  # 0A: LISTEN
                out.append(addr)
    return out


def _watch(bridge: FoxgloveBridge, topics) -> Client:
    c = Client(bridge.url)
    c.advertised(len(bridge.topics))
    c.subscribe(topics)
    _wait(lambda: set(bridge.watched()) >= set(topics), 10.0, "the bridge sees the subscriptions")
    return c


def _drain(bridge: FoxgloveBridge, c: Client) -> None:
    """Wait until the client has every message the bridge logged."""
    _wait(lambda: len(c.got) >= sum(bridge.counts.values()), 10.0,
          "the client receives what the bridge forwarded")


def _increasing(recs: list[dict], field: str) -> bool:
    return all(b[field] > a[field] for a, b in zip(recs, recs[1:], strict=False))


def _ident(r: dict) -> tuple:
    return (r["key"], r["sender"], r["seq"], r["kind"], r["step"], r["slave"], r["t_send"],
            tuple(r["x"]))


# --------------------------------------------------------------------------- the live run
def test_lockstep_run_in_foxglove_is_the_recorded_run(tmp_path):
    """paper-etc (N = 3) on the lockstep clock, recorded and watched: channels and schemas are
    the recordings'; every message on the tx topics is the recorded record (t included), and
    every rx record is the recorded one, its t the node's arrival time to within the bridge's
    lag (at most one phase ahead)."""
    sc = load_scenario("paper-etc", {"duration": 0.3})
    nd = tmp_path / "nodes"
    with LiveRun("paper-etc", ["duration=0.3"], lockstep=True, nodes_dir=nd,
                 timeout=TIMEOUT) as live:
        live.start()
        bridge = start_foxglove(live, port=0)
        try:
            assert bridge.port > 0 and bridge.url == f"ws://127.0.0.1:{bridge.port}"
            assert _listeners(bridge.port) == ["0100007F"]  # 127.0.0.1, and nothing else
            c = Client(bridge.url)
            assert c.ws.subprotocol == SUBPROTOCOL and c.info["op"] == "serverInfo"
            adv = c.advertised(15)
            assert set(adv) == set(channel_topics(3)) and len(adv) == 15
            for tp, ch in adv.items():
                name = "smms.Drop" if tp.endswith("/drops") else "smms.Message"
                assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == \
                    ("json", "jsonschema", name), tp
                assert json.loads(ch["schema"]) == SCHEMAS[name], tp
            c.subscribe(adv)
            _wait(lambda: len(bridge.watched()) == 15, 10.0, "15 subscriptions")
            clock = threading.Thread(target=live.run_clock, daemon=True)
            clock.start()
            clock.join(TIMEOUT)
            assert not clock.is_alive(), "the lockstep clock did not finish"
            for proc in live.procs.values():  # the nodes linger and still publish: let them
                proc.wait(TIMEOUT)  # end, so the bridge's counts are final before the drain
            _drain(bridge, c)
            c.close()
        finally:
            bridge.close()
        live.wait(TIMEOUT)
    assert live.result().summary["status"] == "ok"
    st = bridge.stats()
    assert st["unrouted"] == 0 and all(not v for v in st["rejected"].values()), st
    for tp in channel_topics(3):
        assert st["counts"][tp] == len(c.on(tp)), tp  # counted = received by the client
    for tp, log_time, r in c.got:
        assert log_time == max(round(r["t"] * 1e9), 0), tp  # log time = run time, as MCAP
    for node in ("master", "gateway", "slave1", "slave2", "slave3"):
        path = nd / f"{node}.mcap"
        rec_schemas = read_schemas(path)
        for what in ("tx", "rx", "drops"):
            tp = f"/{node}/{what}"
            assert rec_schemas[tp] == adv[tp]["schemaName"], tp  # the recording's topic
            recorded = [r for _, _, r in iter_records(path, [tp])]
            live_recs = c.on(tp)
            if what == "tx":
                assert live_recs == recorded, tp  # record for record, t included
            else:
                assert sorted(map(_ident, live_recs)) == sorted(map(_ident, recorded)), tp
                arrival = {_ident(r): r["t"] for r in recorded}
                for r in live_recs:  # the bridge's STEP view may lag (module notes)
                    assert -LAG <= r["t"] - arrival[_ident(r)] <= sc.dt + 1e-12, (tp, r)
                    assert r["latency"] == pytest.approx(r["t"] - r["t_send"], abs=1e-12)
    # what the run looks like in the view: master and slaves, increasing times, n values
    m = c.on("/master/tx")
    assert len(m) >= sc.duration / sc.h
    assert all(r["kind"] == "master" and r["sender"] == 0 and len(r["x"]) == sc.n for r in m)
    assert _increasing(m, "t_send") and _increasing(m, "seq")
    for i in (1, 2, 3):
        s = c.on(f"/slave{i}/tx")
        assert s and all(r["slave"] == i - 1 and r["sender"] == i and len(r["x"]) == sc.n
                         and r["key"] == Keys(live.run_name).slave_x(i) for r in s)
        assert _increasing(s, "t_send")
    assert min(r["latency"] for r in c.on("/master/rx")) > 0  # the backward delay


def test_realtime_run_arrival_clock_from_start(tmp_path):
    """A real-time run: the bridge, started before START, takes the epoch from it; on that
    clock the master's deliveries arrive after their send by at least the backward delay
    T(t) (the netem releases a packet sent at s at the first t with t − T(t) ≥ s)."""
    sc = load_scenario("paper-etc", {"duration": 1.0})
    with LiveRun("paper-etc", ["duration=1.0"], nodes_dir=tmp_path / "nodes", record=False,
                 timeout=TIMEOUT) as live:
        live.start()
        bridge = start_foxglove(live, port=0)
        assert bridge.clock.t0 is None
        try:
            c = _watch(bridge, ["/master/tx", "/master/rx", "/slave2/tx"])
            clock = threading.Thread(target=live.run_clock, daemon=True)
            clock.start()
            clock.join(TIMEOUT)
            assert not clock.is_alive(), "the real-time run did not finish"
            _drain(bridge, c)
            c.close()
        finally:
            bridge.close()
        live.wait(TIMEOUT)
    assert bridge.clock.t0 == live.t0
    rx = c.on("/master/rx")
    assert len(rx) > 20
    for r in rx:  # 5 ms: T changes by at most p·(arrival − release); 0.4 s: a loaded machine
        assert sc.backward(r["t"]) - 0.005 <= r["latency"] <= sc.backward(r["t"]) + 0.4, r
    tx = c.on("/master/tx")
    assert tx[-1]["t"] > 0.8 and _increasing(tx, "t")
    assert {r["slave"] for r in c.on("/slave2/tx")} == {1}
    assert not bridge.counts["/slave1/tx"]  # no client subscribed: nothing encoded


# --------------------------------------------------------------------------- one session
def test_rejected_packets_reach_the_drops_topics(tmp_path):
    """Forged and replayed packets on net/gw/pick go to /master/drops with the reason; the
    valid one to /master/rx (a bare Zenoh session: its own puts reach its subscribers). A
    client offering only the old subprotocol name is refused."""
    sc = load_scenario("paper-etc", {})
    keys = Keys("fgdrops")
    with Transport(TransportConfig(listen=(loopback(free_port()),))) as tr:
        with FoxgloveBridge(sc, keys.run, KEY, tr, port=0) as bridge:
            with pytest.raises(ws_client.InvalidStatus, match="400"):  # the old name alone
                ws_client.connect(bridge.url, subprotocols=["foxglove.websocket.v1"],
                                  open_timeout=10)
            c = _watch(bridge, ["/master/rx", "/master/drops", "/slave1/rx"])
            try:
                msg, good = Sender(KEY, 0xFFFF0000, start_seq=5).encode(
                    Kind.PICK, [0.1, 0.2], t_send=0.5, step=500, slave=1, instant=3,
                    channel=keys.gw_pick_net)
                forged = encode(msg, SessionKey(b"x" * 32))
                for data in (forged, good, good):  # the second good one is a replay
                    tr.put_raw(keys.gw_pick_net, data)
                _wait(lambda: len(c.got) >= 3, 10.0, "three records")
            finally:
                c.close()
    drops = c.on("/master/drops")
    assert [d["reason"] for d in drops] == ["forged", "replayed"]
    assert all(d["key"] == keys.gw_pick_net and d["size"] == 0 for d in drops)
    (r,) = c.on("/master/rx")
    assert (r["kind"], r["slave"], r["step"], r["x"], r["t_send"]) == ("pick", 1, 500,
                                                                      [0.1, 0.2], 0.5)
    assert r["t"] == 0.5 and r["latency"] == 0.0  # no clock message yet: newest send time
    assert bridge.stats()["rejected"]["net/gw/pick"] == {"forged": 1, "replayed": 1}
    assert c.on("/slave1/rx") == []


def test_message_record_is_the_recorders(tmp_path):
    """The live record of a message is the one Recorder.message writes (tx and rx)."""
    msg = Message(Kind.SLAVE, 2, 17, 0.25, x=np.array([1.5, -2.0]), step=250,
                  slave=1, flags=1)
    with Recorder(tmp_path / "r.mcap", "slave2") as rec:
        rec.message("tx", 0.25, "smms/r/s/2/x", msg)
        rec.message("rx", 0.3, "smms/r/s/2/x", msg, latency=0.05)
        rec.message("rx", 0.3, "smms/r/s/2/x", msg, latency=float("nan"))
    got = [r for _, _, r in iter_records(tmp_path / "r.mcap")]
    assert got == [message_record(0.25, "smms/r/s/2/x", msg),
                   message_record(0.3, "smms/r/s/2/x", msg, latency=0.05),
                   message_record(0.3, "smms/r/s/2/x", msg, latency=float("nan"))]


def test_run_clock_phase_map_and_start_epoch():
    """STEP k → 0, t_n (delivery 1 + 2n), t_{n+1} (compute 2 + 2n); START → wall − t0."""
    ck = RunClock(0.001, wall=lambda: 1000.25)
    ck.saw(0.004)
    assert ck.now() == 0.004

    def ctl(command: int, step: int = 0, t_send: float = 0.0) -> Message:
        return Message(Kind.CONTROL, 0xFFFF0002, 1, t_send, step=step, command=command)

    ck.on_control(ctl(Command.START, t_send=1000.0))
    assert ck.now() == pytest.approx(0.25)
    for k, t in ((0, 0.0), (1, 0.0), (2, 0.001), (3, 0.001), (4, 0.002), (201, 0.1)):
        ck.on_control(ctl(Command.STEP, step=k))
        assert ck.now() == pytest.approx(t), k
    ck.on_control(ctl(Command.STOP, step=9))
    assert ck.now() == pytest.approx(0.1)


# --------------------------------------------------------------------------- errors
def test_only_loopback_and_valid_ports():
    assert check_host("127.0.0.1") == "127.0.0.1" and check_host("::1") == "::1"
    for bad in ("0.0.0.0", "localhost", "192.168.1.2", "::", ""):
        with pytest.raises(ValueError, match="loopback"):
            check_host(bad)
    assert check_port(0) == 0 and check_port(8765) == 8765
    for bad in (-1, 65536, True, 1.5, "8765"):
        with pytest.raises(ValueError, match="0..65535"):
            check_port(bad)
    sc = load_scenario("paper-etc", {})
    with pytest.raises(ValueError, match="loopback"):
        FoxgloveBridge(sc, "r", KEY, None, host="0.0.0.0")

    class NotStarted:
        tr = None

    with pytest.raises(ValueError, match="start the LiveRun first"):
        start_foxglove(NotStarted())


def test_port_in_use_is_an_error_naming_it():
    sc = load_scenario("paper-etc", {})
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        b = FoxgloveBridge(sc, "r", KEY, None, port=port)
        with pytest.raises(RuntimeError, match=f"127.0.0.1:{port}: cannot listen"):
            b.start()
    assert b.port == port


def test_missing_extra_names_it(monkeypatch):
    sc = load_scenario("paper-etc", {})
    monkeypatch.setitem(sys.modules, "foxglove", None)  # `import foxglove` fails
    with pytest.raises(ImportError, match=r"pip install 'smms\[foxglove\]'"):
        FoxgloveBridge(sc, "r", KEY, None, port=0).start()


def test_smms_live_foxglove_flag(tmp_path):
    """``smms live --foxglove 0``: the URL of the live view on a loopback port is printed,
    the run completes; a bad port is a usage error naming the option."""
    import subprocess
    import sys
    from pathlib import Path

    smms = Path(sys.executable).with_name("smms")
    cp = subprocess.run([str(smms), "live", "paper-etc", "--lockstep", "--foxglove", "0",
                         "--duration", "0.1", "--out", str(tmp_path / "out"), "--no-plots"],
                        capture_output=True, text=True, timeout=120)
    assert cp.returncode == 0, cp.stderr
    line = next(x for x in cp.stderr.splitlines() if "Foxglove live view at" in x)
    assert "ws://127.0.0.1:" in line and ":0 " not in line
    cp = subprocess.run([str(smms), "live", "paper-etc", "--foxglove", "port"],
                        capture_output=True, text=True, timeout=60)
    assert cp.returncode == 2 and "--foxglove 'port'" in cp.stderr

r"""A live view of ``smms live`` in Foxglove: a bridge from the run's Zenoh value keys to a
Foxglove WebSocket server (``foxglove-sdk``), with the channels of the MCAP recordings.

The bridge subscribes (on an open :class:`smms.live.transport.Transport`, authenticating every
packet with the run's session key through :class:`smms.live.messages.Receiver`) to the keys
below and republishes each accepted message on the topics of the node(s) that send or receive
it, with the schemas and record layouts of :mod:`smms.live.recording` — so one Foxglove layout
opens both the live view and the recorded files (docs/foxglove.md):

==========================  =======================================  ===================
key (docs/live.md)          topics (schema ``smms.Message``)         ``t`` of the record
==========================  =======================================  ===================
``smms/<run>/m/x``          ``/master/tx``                           ``t_send``
``smms/<run>/s/<i>/x``      ``/slave<i>/tx``; ``/gateway/rx``        ``t_send``; arrival
``smms/<run>/gw/pick``      ``/gateway/tx``; ``/slave<i>/rx`` (∀ i)  ``t_send``; arrival
``smms/<run>/net/m/x``      ``/slave<i>/rx`` (∀ i)                   arrival
``smms/<run>/net/gw/pick``  ``/master/rx``                           arrival
==========================  =======================================  ===================

A packet a receiver rejects goes to the receiving nodes' ``/<node>/drops`` (schema
``smms.Drop``, ``size`` 0 as the nodes record it). A ``tx`` record's t is the message's
``t_send`` (what the sender records); an ``rx`` record's t is the arrival time on the bridge
(never before ``t_send``), with ``latency`` = t − ``t_send``: in real time wall − t0, with the
epoch t0 from the coordinator's ``START`` (or given); in lockstep the virtual time of the
coordinator's latest ``STEP k`` seen (docs/live.md, phases of a base step: k = 0 → 0,
delivery phase 1 + 2n → t_n, compute phase 2 + 2n → t_{n+1}); before either, the newest
``t_send`` seen. In lockstep this is the receiving node's time exactly when the bridge keeps
up; on a loaded machine its ``STEP`` callbacks can lag the nodes by a few steps (seen: 7 ms),
so a lockstep rx t can be that much early (tested within 50 ms). Every message's Foxglove
``log_time`` is its record's t in nanoseconds, as the MCAP ``log_time`` (so live and recorded
timelines align). The node states (``/<node>/state``) and events are not on the wire and are
not in the live view.

Security: the Foxglove WebSocket protocol has no authentication, so the server listens on a
loopback address only (:func:`check_host` refuses any other); anyone on this machine can watch.
"""

from __future__ import annotations

import ipaddress
import json
import threading
import time
from collections.abc import Callable
from typing import Any

from smms.live.recording import SCHEMAS, message_record, topic

DEFAULT_PORT = 8765
#: the WebSocket subprotocol foxglove-sdk 0.30 accepts (the older ``foxglove.websocket.v1`` of
#: the ws-protocol spec is refused with HTTP 400)
SUBPROTOCOL = "foxglove.sdk.v1"
_EXTRA_HINT = "pip install 'smms[foxglove]'"


def _foxglove():
    """The ``foxglove`` module, or an ImportError naming the extra."""
    try:
        import foxglove
    except ImportError as exc:
        raise ImportError(f"the Foxglove live view needs foxglove-sdk: {_EXTRA_HINT}") from exc
    return foxglove


def check_host(host: str) -> str:
    """``host`` if it is a loopback IP address (127.0.0.0/8 or ::1).

    Raises
    ------
    ValueError
        For any other address or a host name: the Foxglove protocol has no authentication.
    """
    try:
        ok = ipaddress.ip_address(str(host)).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"foxglove host {host!r}: must be a loopback IP address such as "
                         "127.0.0.1 (the Foxglove protocol has no authentication)")
    return str(host)


def check_port(port: int) -> int:
    """``port`` if in 0..65535 (0: a free port picked by the system)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"foxglove port {port!r}: must be an integer in 0..65535 "
                         "(0: a free one)")
    return port


def channel_topics(N: int) -> dict[str, str]:  # noqa: N803 - the paper's N
    """``{topic: schema name}`` of every channel the bridge advertises for N slaves."""
    out: dict[str, str] = {}
    for node in ("master", "gateway", *(f"slave{i}" for i in range(1, int(N) + 1))):
        out[topic(node, "tx")] = "smms.Message"
        out[topic(node, "rx")] = "smms.Message"
        out[topic(node, "drops")] = "smms.Drop"
    return out


class RunClock:
    """The run time on the bridge, from the coordinator's control messages (module notes).

    Parameters
    ----------
    dt : float
        The scenario's base step.
    t0 : float, optional
        The real-time epoch (wall-clock seconds), if already known.
    wall : callable
        Wall clock (default :func:`time.time`).
    """

    def __init__(self, dt: float, *, t0: float | None = None,
                 wall: Callable[[], float] = time.time) -> None:
        self.dt = float(dt)
        self.t0 = None if t0 is None else float(t0)
        self.wall = wall
        self.vtime: float | None = None
        self.newest_send = 0.0

    def on_control(self, msg: Any, _key: str = "") -> None:
        """Take a ``START`` (epoch) or ``STEP k`` (lockstep phase) from ``ctl/step``."""
        from smms.live.messages import Command, Kind

        if msg.kind != Kind.CONTROL:
            return
        if msg.command == Command.START:
            self.t0 = float(msg.t_send)
        elif msg.command == Command.STEP:
            k = int(msg.step)
            if k <= 0:
                self.vtime = 0.0
            else:
                n, phase = divmod(k - 1, 2)
                self.vtime = (n + (1 if phase else 0)) * self.dt

    def saw(self, t_send: float) -> None:
        """Note a message's send time (the fallback before any control message)."""
        if t_send > self.newest_send:
            self.newest_send = float(t_send)

    def now(self) -> float:
        """Run time now: lockstep virtual time, else wall − t0, else the newest send time."""
        if self.vtime is not None:
            return self.vtime
        if self.t0 is not None:
            return self.wall() - self.t0
        return self.newest_send


class FoxgloveBridge:
    """Republishes a live run's value keys on a Foxglove WebSocket server (module table).

    Context manager; :meth:`close` is idempotent. Messages are encoded and logged only on the
    channels a Foxglove client subscribed to (``Channel.has_sinks``).

    Parameters
    ----------
    sc : Scenario
        The run's scenario (N and dt).
    run : str
        The run name (the keys' ``<run>``).
    key : SessionKey
        The run's session key (every packet is authenticated).
    transport : smms.live.transport.Transport
        An open session linked to the nodes (the caller owns it).
    host : str
        Loopback address to listen on (:func:`check_host`).
    port : int
        TCP port; 0 lets the system pick a free one (read :attr:`port` after :meth:`start`).
    t0 : float, optional
        The real-time epoch, if the run has already started (else taken from ``START``).

    Attributes
    ----------
    counts : dict
        ``{topic: messages logged to subscribed clients}``.
    received : dict
        ``{key name: messages accepted}`` (``m/x``, ``s/*/x``, ``gw/pick``, ``net/m/x``,
        ``net/gw/pick``).
    unrouted : int
        Accepted SLAVE reports whose ``slave`` index is outside 1..N (not shown).
    """

    def __init__(self, sc: Any, run: str, key: Any, transport: Any, *,
                 host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 t0: float | None = None) -> None:
        from smms.live.transport import Keys

        self.sc = sc
        self.run = run
        self.keys = Keys(run)
        self.key = key
        self.transport = transport
        self.host = check_host(host)
        self.requested_port = check_port(port)
        self.N = int(sc.N)
        self.clock = RunClock(sc.dt, t0=t0)
        self.topics = channel_topics(self.N)
        self.counts = dict.fromkeys(self.topics, 0)
        self.received = dict.fromkeys(("m/x", "s/*/x", "gw/pick", "net/m/x", "net/gw/pick"), 0)
        self.unrouted = 0
        self.receivers: dict[str, Any] = {}
        self._channels: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._server = None
        self._context = None
        self._closed = False
        self._lock = threading.Lock()
        slaves = range(1, self.N + 1)
        self._slave_rx = [topic(f"slave{i}", "rx") for i in slaves]
        self._drops = {"m/x": [], "s/*/x": [topic("gateway", "drops")],
                       "gw/pick": [topic(f"slave{i}", "drops") for i in slaves],
                       "net/m/x": [topic(f"slave{i}", "drops") for i in slaves],
                       "net/gw/pick": [topic("master", "drops")]}

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> FoxgloveBridge:
        """Advertise the channels, start the server and subscribe to the run's keys.

        Raises
        ------
        ImportError
            If ``foxglove-sdk`` is missing (naming the extra to install).
        RuntimeError
            If the server cannot listen (port in use), naming the address; or if started twice.
        """
        if self._server is not None or self._closed:
            raise RuntimeError("FoxgloveBridge.start: already started (or closed)")
        fg = _foxglove()
        ctx = self._context = fg.Context()  # kept: channels detach when it is collected
        for tp, name in self.topics.items():
            schema = fg.Schema(name=name, encoding="jsonschema",
                               data=json.dumps(SCHEMAS[name]).encode())
            self._channels[tp] = fg.Channel(tp, schema=schema, message_encoding="json",
                                            context=ctx)
        try:
            self._server = fg.start_server(name=f"smms live {self.run}", host=self.host,
                                           port=self.requested_port, context=ctx)
        except RuntimeError as exc:
            self._close_channels()
            self._closed = True
            raise RuntimeError(f"foxglove server on {self.host}:{self.requested_port}: cannot "
                               f"listen: {exc}") from None
        try:
            self._subscribe()
        except BaseException:
            self.close()
            raise
        return self

    def _subscribe(self) -> None:
        from smms.live.messages import Receiver

        k = self.keys
        for name, key_expr in (("m/x", k.master_x), ("s/*/x", k.slaves_x),
                               ("gw/pick", k.gw_pick), ("net/m/x", k.master_x_net),
                               ("net/gw/pick", k.gw_pick_net)):
            rx = Receiver(self.key, max_age=None)
            self.receivers[name] = rx
            self._subs.append(self.transport.subscriber(
                key_expr, rx, callback=lambda m, kk, n=name: self._on_message(n, m, kk),
                on_reject=lambda r, kk, n=name: self._on_reject(n, r, kk)))
        self.receivers["ctl/step"] = Receiver(self.key, max_age=None)
        self._subs.append(self.transport.subscriber(
            k.ctl("step"), self.receivers["ctl/step"], callback=self.clock.on_control))

    def _close_channels(self) -> None:
        for ch in self._channels.values():
            ch.close()

    def close(self) -> None:
        """Unsubscribe, stop the server and close the channels (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closed already
                pass
        self._subs.clear()
        if self._server is not None:
            self._server.stop()
        self._close_channels()

    def __enter__(self) -> FoxgloveBridge:
        return self if self._server is not None else self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ properties
    @property
    def port(self) -> int:
        """The port the server listens on (the requested one before :meth:`start`)."""
        if self._server is not None and not self._closed:
            return int(self._server.port)
        return self.requested_port

    @property
    def url(self) -> str:
        """``ws://HOST:PORT`` (open it in Foxglove: Open connection → Foxglove WebSocket)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def app_url(self) -> str | None:
        """A Foxglove app link that opens this server (None before start or after close)."""
        if self._server is None or self._closed:
            return None
        return self._server.app_url()

    def watched(self) -> list[str]:
        """Topics a client is subscribed to now."""
        return sorted(tp for tp, ch in self._channels.items() if ch.has_sinks())

    def stats(self) -> dict[str, Any]:
        """Counters: ``counts`` per topic, ``received`` per key, the receivers' ``rejected``
        by reason (non-zero only) and ``unrouted``."""
        with self._lock:
            return {"counts": dict(self.counts), "received": dict(self.received),
                    "rejected": {n: {r: c for r, c in rx.rejected.items() if c}
                                 for n, rx in self.receivers.items()},
                    "unrouted": self.unrouted}

    # ------------------------------------------------------------------ forwarding
    def _targets(self, name: str, msg: Any) -> tuple[str | None, list[str]]:
        """The tx topic and the rx topics of an accepted message on key ``name``."""
        if name == "m/x":
            return topic("master", "tx"), []
        if name == "s/*/x":
            i = int(msg.slave) + 1  # SLAVE carries the 0-based slave index
            return (topic(f"slave{i}", "tx") if 1 <= i <= self.N else None,
                    [topic("gateway", "rx")])
        if name == "gw/pick":
            return topic("gateway", "tx"), self._slave_rx
        if name == "net/m/x":
            return None, self._slave_rx
        return None, [topic("master", "rx")]

    def _log(self, topics: list[str], rec: dict, t: float) -> None:
        chans = [(tp, self._channels[tp]) for tp in topics if self._channels[tp].has_sinks()]
        if not chans:
            return
        data = json.dumps(rec, separators=(",", ":")).encode()
        log_time = max(int(round(t * 1e9)), 0)
        for _, ch in chans:
            ch.log(data, log_time=log_time)
        with self._lock:
            for tp, _ in chans:
                self.counts[tp] += 1

    def _on_message(self, name: str, msg: Any, key: str) -> None:
        self.clock.saw(msg.t_send)
        tx, rx = self._targets(name, msg)
        with self._lock:
            self.received[name] += 1
            if name == "s/*/x" and tx is None:
                self.unrouted += 1
        if self._closed:
            return
        if tx is not None:
            self._log([tx], message_record(msg.t_send, key, msg), msg.t_send)
        if rx:
            t = max(self.clock.now(), float(msg.t_send))
            self._log(rx, message_record(t, key, msg, latency=t - msg.t_send), t)

    def _on_reject(self, name: str, reason: Any, key: str) -> None:
        if self._closed or not self._drops[name]:
            return
        t = self.clock.now()
        self._log(self._drops[name], {"t": float(t), "key": key, "reason": str(reason.value),
                                      "size": 0}, t)


def start_foxglove(live_run: Any, port: int = DEFAULT_PORT, *,
                   host: str = "127.0.0.1") -> FoxgloveBridge:
    """Serve the live view of a started :class:`smms.live.run.LiveRun` (``smms live
    --foxglove``) on the coordinator's Zenoh session ``live_run.tr`` with the run's key.

    The caller prints ``bridge.url`` (or ``bridge.app_url()``) and calls ``bridge.close()``
    before the run is closed (the session belongs to the run).

    Returns
    -------
    FoxgloveBridge
        Started.

    Raises
    ------
    ValueError
        If the run has not been started (no session), or host/port are invalid.
    ImportError
        If ``foxglove-sdk`` is missing (``pip install 'smms[foxglove]'``).
    """
    if live_run.tr is None:
        raise ValueError("start_foxglove: start the LiveRun first (its session is closed)")
    return FoxgloveBridge(live_run.sc, live_run.run_name, live_run.key, live_run.tr,
                          host=host, port=port, t0=live_run.t0).start()

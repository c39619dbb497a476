r"""Zenoh transport: sessions, the run's key expressions, and publishers/subscribers that
carry :mod:`smms.live.messages` packets.

Key expressions of a run named ``<run>`` (:class:`Keys`):

=============================  =====================  ======================================
key                            publisher → subscriber  content
=============================  =====================  ======================================
``smms/<run>/m/x``             master → netem          x̄_m (Kind.MASTER)
``smms/<run>/net/m/x``         netem → slaves          x̄_m after the forward link
``smms/<run>/s/<i>/x``         slave i → gateway       x_si (Kind.SLAVE), i = 1..N; or a
                                                       slave group's batch (Kind.SLAVES)
                                                       on its first slave i's key
``smms/<run>/gw/pick``         gateway → netem         x̂_{i*} (Kind.PICK)
``smms/<run>/net/gw/pick``     netem → master          the pick after the backward link
``smms/<run>/hb/<node>``       any node                Kind.HEARTBEAT
``smms/<run>/ctl/step``        coordinator → nodes     Kind.CONTROL (STEP, STOP)
``smms/<run>/ctl/done``        nodes → coordinator     Kind.CONTROL (HELLO, DONE, RECEIVED)
=============================  =====================  ======================================

Without a netem node the ``net/…`` keys are simply published by the sender itself.

Every packet is signed for the key it is published on (:func:`smms.live.messages.channel_id`)
and a subscriber accepts on each key only what the table says it carries (:func:`expect_for`:
the kind, the sender — the netem's id with hop 1 on ``net/…`` — and, on ``s/<i>/x``, slave i);
anything else authentic is ``misrouted``.

Sessions: peer mode, multicast scouting off, endpoints explicit. Measured on zenoh 1.10 here:
with gossip scouting off, a peer talks only to the peers it has a direct link to (a star of
peers around one listening peer delivered 0 of 10 messages between two leaves), so a run either
connects every node to every other (full mesh, what the tests do: each node listens on its own
``tcp/127.0.0.1:PORT`` and connects to the others), or turns on ``gossip`` (peers learn each
other's listen locators over the links they already have, no multicast; with 127.0.0.1 listen
endpoints nothing leaves loopback), or uses a Zenoh router with nodes in ``client`` mode.
"""

from __future__ import annotations

import json
import os
import random
import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from smms.live.messages import (
    SENDER_COORDINATOR,
    SENDER_GATEWAY,
    SENDER_NETEM,
    Expect,
    Kind,
    Message,
    Receiver,
    Reject,
    Sender,
    channel_id,
)

DEFAULT_PORT = 7447
#: the data keys (values x): best effort under the ``realtime`` data QoS (:func:`is_data_key`)
_DATA_KEY_RE = re.compile(r"^smms/[A-Za-z0-9_\-]+/(m/x|net/m/x|s/[0-9]+/x|gw/pick|net/gw/pick"
                          r"|ros/state/[A-Za-z0-9_.\-]+)$")
DATA_QOS = ("realtime", "reliable")
_RUN_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-]*$")  # no leading "-": not an option
_ENDPOINT_RE = re.compile(r"^(tcp|udp|quic|tls|unixsock-stream)/.+$")


def _route_check(rest: str):
    """The (kind, sender, hop, slave) predicate of a key below ``smms/<run>/`` (module table)."""
    direct = {"m/x": (Kind.MASTER, 0), "gw/pick": (Kind.PICK, SENDER_GATEWAY)}
    if rest in direct:
        k0, s0 = direct[rest]
        return lambda k, s, h, _i: k == k0 and s == s0 and h == 0
    if rest in ("net/m/x", "net/gw/pick"):
        k0, s0 = direct[rest[4:]]
        return lambda k, s, h, _i: k == k0 and ((s == s0 and h == 0) or
                                                (s == SENDER_NETEM and h == 1))
    parts = rest.split("/")
    if len(parts) == 3 and parts[0] == "s" and parts[2] == "x" and parts[1].isdigit():
        i = int(parts[1]) - 1  # the SLAVE field is 0-based; a slave process's id is ≥ 1
        return lambda k, s, h, sl: k in (Kind.SLAVE, Kind.SLAVES) and sl == i and \
            1 <= s < SENDER_GATEWAY and h == 0
    if rest == "ctl/step":
        return lambda k, s, h, _i: k == Kind.CONTROL and s == SENDER_COORDINATOR and h == 0
    if rest == "ctl/done":
        return lambda k, s, h, _i: k == Kind.CONTROL and s != SENDER_COORDINATOR and h == 0
    if parts[0] == "hb":
        return lambda k, s, h, _i: k == Kind.HEARTBEAT and h == 0
    return None


def expect_for(key_expr: str) -> Expect:
    """What the key ``key_expr`` (a concrete key, no wildcards) may carry: its channel id and,
    for the run's keys (module table), the kind, sender and hop of each (the receivers'
    route check; ``misrouted`` otherwise)."""
    parts = key_expr.split("/", 2)
    check = _route_check(parts[2]) if len(parts) == 3 and parts[0] == "smms" else None
    return Expect(channel_id(key_expr), check)


#: environment variable ``LO-HI`` (inclusive): the TCP ports :func:`free_port` picks from
PORT_RANGE_ENV = "SMMS_PORT_RANGE"
#: environment variable: a Zenoh log filter (e.g. ``zenoh_transport=debug``) for its stderr
ZENOH_LOG_ENV = "SMMS_ZENOH_LOG"
#: the default listen-port range: below Linux's default ephemeral range (32768–60999), from
#: which the kernel takes the source port of every outgoing connection
DEFAULT_PORT_RANGE = (20000, 32767)
_port_lock = threading.Lock()
_ports_given: set[int] = set()


def port_range() -> tuple[int, int]:
    """The inclusive TCP port range :func:`free_port` picks from: ``$SMMS_PORT_RANGE``
    (``LO-HI``) or :data:`DEFAULT_PORT_RANGE`.

    Raises
    ------
    ValueError
        ``SMMS_PORT_RANGE`` is not ``LO-HI`` with 1024 ≤ LO ≤ HI ≤ 65535.
    """
    text = os.environ.get(PORT_RANGE_ENV, "").strip()
    if not text:
        return DEFAULT_PORT_RANGE
    m = re.fullmatch(r"(\d+)\s*-\s*(\d+)", text)
    lo, hi = (int(m.group(1)), int(m.group(2))) if m else (0, -1)
    if not (1024 <= lo <= hi <= 65535):
        raise ValueError(f"{PORT_RANGE_ENV}={text!r}: expected LO-HI with "
                         f"1024 <= LO <= HI <= 65535")
    return lo, hi


def free_port(host: str = "127.0.0.1") -> int:
    """A currently free TCP port on ``host`` for a node to listen on.

    Picked at random from :func:`port_range` (outside the kernel's ephemeral range by default,
    so no outgoing connection of any process can take it between this call and the node's
    bind: a port 0 pick came from that range and once lost that race), checked free by binding
    it, and never the same port twice in one process (a node binds only after its launcher has
    picked every port of the run).

    Raises
    ------
    OSError
        No port of the range is free.
    """
    lo, hi = port_range()
    rng = random.Random()
    with _port_lock:
        tried = set()
        while len(tried) < min(hi - lo + 1, 512):
            port = rng.randint(lo, hi)
            if port in tried or port in _ports_given:
                tried.add(port)
                continue
            tried.add(port)
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind((host, port))
                except OSError:
                    continue
            _ports_given.add(port)
            return port
    raise OSError(f"no free TCP port on {host} in {lo}-{hi} ({PORT_RANGE_ENV})")


def is_data_key(key: str) -> bool:
    """Whether ``key`` carries values (``m/x``, ``net/m/x``, ``s/<i>/x``, ``gw/pick``,
    ``net/gw/pick``, ``ros/state/<node>``): a newer value replaces a lost one, so these go best
    effort; everything else (``ctl/…``, ``hb/…``, ``stat/…``, the console's commands, the
    operator force) is control and stays reliable."""
    return bool(_DATA_KEY_RE.match(key))


def loopback(port: int) -> str:
    """``tcp/127.0.0.1:PORT``."""
    return f"tcp/127.0.0.1:{int(port)}"


@dataclass(frozen=True)
class Keys:
    """The key expressions of one run (see the module table).

    Parameters
    ----------
    run : str
        Run name: letters, digits, ``_`` and ``-`` only (no Zenoh wildcards or separators).
    """

    run: str

    def __post_init__(self) -> None:
        if not _RUN_RE.match(self.run):
            raise ValueError(f"run name {self.run!r}: use letters, digits, '_' and '-' only "
                             "(starting with a letter or digit)")

    @property
    def root(self) -> str:
        return f"smms/{self.run}"

    @property
    def master_x(self) -> str:
        return f"{self.root}/m/x"

    @property
    def master_x_net(self) -> str:
        return f"{self.root}/net/m/x"

    def slave_x(self, i: int) -> str:
        """Key of slave ``i`` (1-based, as the paper's s_i)."""
        if int(i) < 1:
            raise ValueError(f"slave index {i}: slaves are numbered from 1")
        return f"{self.root}/s/{int(i)}/x"

    @property
    def slaves_x(self) -> str:
        """Wildcard matching every slave's key."""
        return f"{self.root}/s/*/x"

    @property
    def gw_pick(self) -> str:
        return f"{self.root}/gw/pick"

    @property
    def gw_pick_net(self) -> str:
        return f"{self.root}/net/gw/pick"

    def heartbeat(self, node: str) -> str:
        if not _RUN_RE.match(node):
            raise ValueError(f"node name {node!r}: use letters, digits, '_' and '-' only")
        return f"{self.root}/hb/{node}"

    def ctl(self, what: str) -> str:
        if not _RUN_RE.match(what):
            raise ValueError(f"control key {what!r}: use letters, digits, '_' and '-' only")
        return f"{self.root}/ctl/{what}"


@dataclass(frozen=True)
class TransportConfig:
    """Where a session listens and what it connects to.

    Attributes
    ----------
    listen, connect : tuple of str
        Zenoh endpoints (``tcp/127.0.0.1:7447``). Default: listen on loopback port 7447.
    mode : str
        ``peer`` (default), ``client`` or ``router``.
    gossip : bool
        Gossip scouting over existing links (off by default; see the module notes).
    data_qos : str
        ``realtime`` (default): data keys (:func:`is_data_key`) best effort, congestion control
        *drop* (a value that cannot be sent now is dropped, never queued behind newer ones),
        priority real time, express (no batching); ``reliable``: every key reliable and
        blocking on congestion (lockstep runs use it: their clock counts every delivery).
        Control keys are reliable and blocking in both.
    open_wait_ms : int
        How long opening the session waits for its peers (Zenoh's ``scouting/delay``; 500 ms,
        Zenoh's default). A node sets 0: it waits for its links itself
        (:meth:`Transport.wait_linked`) before its first message, so the 0.5 s that every
        open otherwise took while some peer was not yet listening is gone.
    """

    listen: tuple[str, ...] = (loopback(DEFAULT_PORT),)
    connect: tuple[str, ...] = ()
    mode: str = "peer"
    gossip: bool = False
    data_qos: str = "realtime"
    open_wait_ms: int = 500

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"--mode {self.mode!r}: must be peer, client or router")
        if self.data_qos not in DATA_QOS:
            raise ValueError(f"--data-qos {self.data_qos!r}: must be realtime or reliable")
        for flag, eps in (("--listen", self.listen), ("--connect", self.connect)):
            for ep in eps:
                if not _ENDPOINT_RE.match(ep):
                    raise ValueError(f"{flag} {ep!r}: not a Zenoh endpoint like tcp/HOST:PORT")

    def zenoh_config(self):
        """The ``zenoh.Config`` (multicast scouting off, endpoints explicit)."""
        zenoh = _zenoh()
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", json.dumps(bool(self.gossip)))
        c.insert_json5("scouting/delay", json.dumps(int(self.open_wait_ms)))
        return c


def _zenoh():
    try:
        import zenoh
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("smms.live needs Zenoh: install the 'live' extra "
                          "(pip install 'smms[live]')") from exc
    return zenoh


class _RawPublisher:
    def __init__(self, pub) -> None:
        self._pub = pub

    def put(self, data: bytes) -> None:
        self._pub.put(data)

    def wait_matching(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until some subscriber matches this key."""
        deadline = time.monotonic() + timeout
        while not self._pub.matching_status.matching:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return True

    def undeclare(self) -> None:
        self._pub.undeclare()


class Transport:
    """One Zenoh session (context manager; :meth:`close` is idempotent).

    A ``connect`` endpoint that is not up yet is retried by Zenoh in the background; use
    :meth:`MessagePublisher.wait_matching` to wait for the other side. A ``listen`` endpoint
    that cannot be bound (port in use) raises ``RuntimeError`` naming it.

    Parameters
    ----------
    config : TransportConfig
    """

    def __init__(self, config: TransportConfig | None = None) -> None:
        self.config = config if config is not None else TransportConfig()
        zenoh = _zenoh()
        try:
            if os.environ.get(ZENOH_LOG_ENV):  # Zenoh's own log on stderr (debugging links)
                zenoh.init_log_from_env_or(os.environ[ZENOH_LOG_ENV])
            self.session = zenoh.open(self.config.zenoh_config())
        except zenoh.ZError as exc:
            raise RuntimeError(f"zenoh session (--listen {' '.join(self.config.listen) or '-'}"
                               f", --connect {' '.join(self.config.connect) or '-'}): cannot "
                               f"open: {str(exc).split(' at /')[0]}") from None
        self._closed = False
        self._entities: list = []

    def linked(self) -> int:
        """Sessions this one has a direct link to (peers and routers)."""
        info = self.session.info
        return len(list(info.peers_zid())) + len(list(info.routers_zid()))

    def wait_linked(self, count: int, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until :meth:`linked` ≥ ``count``; a full mesh of m
        sessions is complete when every one is linked to m − 1 others."""
        deadline = time.monotonic() + timeout
        while self.linked() < count:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def raw_publisher(self, key: str) -> _RawPublisher:
        """A publisher of raw bytes on ``key``: a data key under the ``realtime`` data QoS
        best effort, dropping on congestion, real-time priority, express; any other key
        reliable and blocking on congestion (:class:`TransportConfig`)."""
        zenoh = _zenoh()
        if self.config.data_qos == "realtime" and is_data_key(key):
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME, express=True,
                reliability=zenoh.Reliability.BEST_EFFORT)
        else:
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._entities.append(pub)
        return _RawPublisher(pub)

    def put_raw(self, key: str, data: bytes) -> None:
        """One raw put (for injecting packets in tests)."""
        self.session.put(key, data)

    def subscribe_raw(self, key: str, callback: Callable[[bytes], None]):
        """Subscribe to ``key``; ``callback(bytes)`` runs on Zenoh's thread. Returns the
        subscriber (``undeclare()`` it, or let :meth:`close` do it)."""

        def cb(sample) -> None:
            callback(sample.payload.to_bytes())

        sub = self.session.declare_subscriber(key, cb)
        self._entities.append(sub)
        return sub

    def publisher(self, key: str, sender: Sender) -> MessagePublisher:
        """A :class:`MessagePublisher` on ``key`` stamping with ``sender``."""
        return MessagePublisher(self.raw_publisher(key), sender, key)

    def subscriber(self, key: str, receiver: Receiver, *,
                   callback: Callable[[Message, str], None] | None = None,
                   on_reject: Callable[[Reject, str], None] | None = None,
                   maxlen: int = 100_000) -> MessageSubscriber:
        """A :class:`MessageSubscriber` on ``key`` (wildcards allowed)."""
        s = MessageSubscriber(receiver, callback=callback, on_reject=on_reject, maxlen=maxlen)
        zsub = self.session.declare_subscriber(key, s._on_sample)
        s._zsub = zsub
        self._entities.append(zsub)
        return s

    def close(self) -> None:
        """Undeclare everything and close the session."""
        if self._closed:
            return
        self._closed = True
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - already undeclared
                pass
        self.session.close()

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class MessagePublisher:
    """Encodes and publishes messages of one sender on one key."""

    def __init__(self, raw: _RawPublisher, sender: Sender, key: str) -> None:
        self.raw = raw
        self.sender = sender
        self.key = key
        self.sent = 0

    def send(self, kind: Kind, x=None, *, t_send: float | None = None, **fields: int) -> Message:
        """Stamp, encode and put one message; returns it (with its seq and send time)."""
        msg, data = self.sender.encode(kind, x, t_send=t_send, channel=self.key, **fields)
        self.raw.put(data)
        self.sent += 1
        return msg

    def wait_matching(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until some subscriber matches this key."""
        return self.raw.wait_matching(timeout)


@dataclass
class Delivery:
    """A received, accepted message with the key it arrived on."""

    key: str
    message: Message


class MessageSubscriber:
    """Decodes packets through a :class:`Receiver`; accepted messages go to ``callback(msg,
    key)`` or, without a callback, to a bounded queue read by :meth:`recv`. Rejections are
    counted by the receiver and passed to ``on_reject(reason, key)`` if given (a lockstep node
    counts every packet that reached it, accepted or not); exceptions raised by either
    callback are counted in ``callback_errors`` and never reach Zenoh."""

    def __init__(self, receiver: Receiver, *,
                 callback: Callable[[Message, str], None] | None = None,
                 on_reject: Callable[[Reject, str], None] | None = None,
                 maxlen: int = 100_000) -> None:
        self.receiver = receiver
        self.callback = callback
        self.on_reject = on_reject
        self.callback_errors = 0
        self.overflow = 0
        self._queue: deque[Delivery] = deque()
        self._maxlen = int(maxlen)
        self._cv = threading.Condition()
        self._zsub = None
        self._expect: dict[str, Expect] = {}
        self.last_rejection: Reject | None = None

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        exp = self._expect.get(key)
        if exp is None:
            if len(self._expect) > 4096:  # wildcard subscriptions: bound the cache
                self._expect.clear()
            exp = self._expect[key] = expect_for(key)
        res = self.receiver.accept(sample.payload.to_bytes(), exp)
        if isinstance(res, Reject):
            self.last_rejection = res
            if self.on_reject is not None:
                try:
                    self.on_reject(res, key)
                except Exception:  # noqa: BLE001 - a bad handler must not kill the transport
                    self.callback_errors += 1
            return
        if self.callback is not None:
            try:
                self.callback(res, key)
            except Exception:  # noqa: BLE001 - a bad handler must not kill the transport
                self.callback_errors += 1
            return
        with self._cv:
            if len(self._queue) >= self._maxlen:
                self._queue.popleft()
                self.overflow += 1
            self._queue.append(Delivery(key, res))
            self._cv.notify()

    def recv(self, timeout: float) -> Delivery | None:
        """The next accepted message, waiting at most ``timeout`` seconds (None on timeout)."""
        with self._cv:
            if not self._queue:
                self._cv.wait_for(lambda: bool(self._queue), timeout)
            return self._queue.popleft() if self._queue else None

    def drain(self) -> list[Delivery]:
        """Every queued message, without waiting."""
        with self._cv:
            out = list(self._queue)
            self._queue.clear()
            return out

    def undeclare(self) -> None:
        if self._zsub is not None:
            self._zsub.undeclare()
            self._zsub = None


def mesh_configs(ports: Sequence[int], *, gossip: bool = False,
                 data_qos: str = "realtime") -> list[TransportConfig]:
    """Full-mesh loopback configs: session j listens on ``ports[j]`` and connects to every
    earlier one (so every pair has a direct link with gossip off)."""
    return [TransportConfig(listen=(loopback(p),), connect=tuple(loopback(q) for q in ports[:j]),
                            gossip=gossip, data_qos=data_qos) for j, p in enumerate(ports)]

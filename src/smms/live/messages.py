r"""The live runtime's wire format: versioned compact binary messages authenticated with
HMAC-SHA256, and a receiver that rejects (and counts) every bad packet without raising.

Layout (little-endian; byte offsets):

======  =====  ==========  ===============================================================
offset  size   field       meaning
======  =====  ==========  ===============================================================
0       4      magic       ``b"SMMS"``
4       1      version     :data:`VERSION` (3)
5       1      kind        :class:`Kind`
6       2      n           dimension of x (u16); 0 for kinds without x
8       4      sender      sender id (u32): master 0, slave i → i, service ids ≥ 0xFFFF0000
12      8      seq         sequence number (u64), strictly increasing per sender
20      8      t_send      send time (f64, seconds; run time or wall time, see ``max_age``)
28      4      length      payload length in bytes (u32) = 8·n + the kind's field block
32      4      channel     :func:`channel_id` of the key expression it is published on (u32)
36      1      hop         forwarders passed: 0 from the origin, 1 after the netem (u8)
37      3      (zero)      padding (x starts 8-aligned)
40      len    payload     x as n float64, then the kind's typed fields (:data:`KIND_FIELDS`)
40+len  32     mac         HMAC-SHA256 over bytes [0, 40+len) under the session key
======  =====  ==========  ===============================================================

The MAC covers the route: the channel id of the key expression and the hop are signed, so an
authentic packet re-published on another key (or replayed past the netem) is ``misrouted``,
and a forwarder (the netem) verifies what it receives and signs what it forwards as itself.

Rejections (:class:`Reject`), in the order they are checked: ``truncated`` (shorter than its
header, or than the length it declares), ``bad_magic``, ``bad_version``, ``malformed`` (unknown
kind, longer than declared, payload length not the kind's, non-finite x), ``forged`` (the MAC
does not verify; constant-time compare), ``misrouted`` (authentic, but signed for another
key expression, or a kind/sender/hop that this key does not carry: :class:`Expect`),
``stale`` (``t_send`` older than ``now − max_age``),
``replayed`` (the sequence number was seen, or is older than the per-sender window — the
anti-replay bitmap of IPsec, RFC 4303 §3.4.3). The replay window is only updated by messages
that pass every other check, so a forged packet can never advance it.

Keys: 32 random bytes, stored as hex in a file (mode 0600) or in ``$SMMS_KEY``. A
:class:`SessionKey` never prints its bytes (its ``repr`` shows a fingerprint only).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from functools import lru_cache
from typing import Any

import numpy as np

from smms.live.keyfile import (  # noqa: F401 - re-exported (messages was their home)
    KEY_ENV,
    MIN_KEY_BYTES,
    SessionKey,
    generate_key,
    load_key,
    write_key,
)

MAGIC = b"SMMS"
VERSION = 3  # 2: SLAVE carries flags; 3: the signed route (channel id, hop)
HEADER = struct.Struct("<4sBBHIQdIIB3x")
HEADER_SIZE = HEADER.size  # 40
MAC_SIZE = 32
MAX_N = 4096  # largest x accepted (a sanity bound on the declared dimension)

#: sender ids of the service nodes (robots use 0 = master, 1..N = slaves)
SENDER_GATEWAY = 0xFFFF0000
SENDER_NETEM = 0xFFFF0001
SENDER_COORDINATOR = 0xFFFF0002


def sender_name(sender: int) -> str:
    """A sender id in words (``master``, ``slave2`` — a slave process by its first slave —,
    ``gateway``, ``netem``, ``coordinator``, else ``0x…``), for messages naming nodes."""
    names = {0: "master", SENDER_GATEWAY: "gateway", SENDER_NETEM: "netem",
             SENDER_COORDINATOR: "coordinator"}
    if sender in names:
        return names[sender]
    return f"slave{sender}" if 0 < sender < SENDER_GATEWAY else f"0x{sender:08x}"


class Kind(IntEnum):
    """Message kinds (the header's ``kind`` byte)."""

    MASTER = 1  # the master's transmitted value x̄_m
    SLAVE = 2  # a slave's value x_si, slave → gateway
    PICK = 3  # the gateway's forwarded value x̂_{i*} (protocol pick), gateway → master
    HEARTBEAT = 4  # liveness ping of a node
    CONTROL = 5  # control/admin: lockstep clock, start/stop
    SLAVES = 6  # a slave group's values x_si, i = slave+1 … slave+count, one batch per step


class Command(IntEnum):
    """``command`` field of :attr:`Kind.CONTROL` messages."""

    HELLO = 1  # node → coordinator: subscribed and ready
    STEP = 2  # coordinator → nodes: run step ``step``
    DONE = 3  # node → coordinator: step done; ``sent`` deliveries so far, ``received`` so far
    RECEIVED = 4  # node → coordinator: ``received`` grew after DONE
    STOP = 5  # coordinator → nodes: stop
    START = 6  # coordinator → nodes: real-time run starts at wall-clock t_send (epoch s)
    PING = 7  # node → coordinator: clock probe, the node's wall clock in t_send, nonce in step
    PONG = 8  # coordinator → node ``received``: its wall clock in t_send, the nonce in step


#: the typed fields after x, per kind: (name, struct code)
KIND_FIELDS: dict[Kind, tuple[tuple[str, str], ...]] = {
    Kind.MASTER: (("step", "q"),),
    Kind.SLAVE: (("step", "q"), ("slave", "i"), ("flags", "B")),
    Kind.PICK: (("step", "q"), ("slave", "i"), ("instant", "q")),
    Kind.HEARTBEAT: (("step", "q"),),
    Kind.CONTROL: (("step", "q"), ("command", "B"), ("sent", "Q"), ("received", "Q")),
    Kind.SLAVES: (("step", "q"), ("slave", "i"), ("count", "I")),
}
_FIELD_STRUCTS = {k: struct.Struct("<" + "".join(c for _, c in f)) for k, f in KIND_FIELDS.items()}


class Reject(StrEnum):
    """Why a packet was dropped (also the counter names of :class:`Receiver`)."""

    TRUNCATED = "truncated"
    BAD_MAGIC = "bad_magic"
    BAD_VERSION = "bad_version"
    MALFORMED = "malformed"
    FORGED = "forged"
    MISROUTED = "misrouted"
    STALE = "stale"
    REPLAYED = "replayed"


@lru_cache(maxsize=4096)
def channel_id(key_expr: str) -> int:
    """The u32 channel id of a key expression (the first 4 bytes of its SHA-256), signed in
    every packet's header so that a packet is authentic only on the key it was sent on."""
    return int.from_bytes(hashlib.sha256(b"smms-channel:" + key_expr.encode()).digest()[:4],
                          "little")


@dataclass(frozen=True)
class Expect:
    """What one key expression may carry: its channel id and a predicate on the signed
    ``(kind, sender, hop, slave)`` (None: anything authentic on that channel).

    A packet that passes the MAC but fails either is ``misrouted``."""

    channel: int
    check: Callable[[int, int, int, int], bool] | None = None

    def allows(self, kind: int, sender: int, hop: int, slave: int) -> bool:
        return self.check is None or bool(self.check(kind, sender, hop, slave))


@dataclass(frozen=True)
class Message:
    """One decoded (or to-be-encoded) message.

    Attributes
    ----------
    kind : Kind
    sender : int
        Sender id (u32).
    seq : int
        Sequence number (u64).
    t_send : float
        Send time in seconds.
    x : ndarray
        The value, float64 of length ``n`` (empty for heartbeat and control).
    step, slave, instant, command, sent, received, flags, count : int
        Typed fields (``flags`` of a SLAVE report: bit 0 = ι′_si ≥ 0 at ``step``; ``slave``
        and ``count`` of a SLAVES batch: its first 0-based slave and how many); only
        those of :data:`KIND_FIELDS` [kind] travel on the wire, the others
        decode to their defaults.
    """

    kind: Kind
    sender: int
    seq: int
    t_send: float
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    step: int = 0
    slave: int = -1
    instant: int = 0
    command: int = 0
    sent: int = 0
    received: int = 0
    flags: int = 0
    count: int = 0
    channel: int = 0
    hop: int = 0


#: ``flags`` bit of a SLAVE report: the slave's communication trigger fired (Algorithm 2)
FLAG_FIRED = 1


def batch_x(xs: np.ndarray, fired: np.ndarray) -> np.ndarray:
    """The x of a :attr:`Kind.SLAVES` batch: the (K, n) values row by row, then K flags
    (1.0: that slave's ι′_si ≥ 0 at the batch's step, else 0.0)."""
    return np.concatenate([np.ascontiguousarray(xs, dtype=float).reshape(-1),
                           np.asarray(fired, dtype=float).reshape(-1)])


def batch_rows(msg: Message, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """A :attr:`Kind.SLAVES` batch as ((count, n) values, (count,) bool fired), or None if
    its x does not hold ``count`` rows of ``n`` values and ``count`` flags of 0 or 1."""
    c = int(msg.count)
    if c < 1 or msg.x.shape != (c * (n + 1),):
        return None
    flags = msg.x[c * n:]
    if not np.all((flags == 0.0) | (flags == 1.0)):
        return None
    return msg.x[:c * n].reshape(c, n), flags == 1.0


# --------------------------------------------------------------------------- codec
def encode(msg: Message, key: SessionKey, channel: str | None = None) -> bytes:
    """The wire bytes of ``msg`` (header, payload, HMAC), signed for the key expression
    ``channel`` (default: ``msg.channel``, the id as is) and ``msg.hop``.

    Raises
    ------
    ValueError
        If a header field is out of its range (sender u32, seq u64, n ≤ :data:`MAX_N`) or x
        is not a finite 1-D vector.
    """
    kind = Kind(msg.kind)
    x = np.ascontiguousarray(msg.x, dtype="<f8")
    if x.ndim != 1 or x.shape[0] > MAX_N:
        raise ValueError(f"message x: need a 1-D vector of at most {MAX_N} values")
    if not np.all(np.isfinite(x)):
        raise ValueError("message x: non-finite values")
    if not 0 <= msg.sender < 2**32:
        raise ValueError(f"message sender {msg.sender}: not a u32")
    if not 0 <= msg.seq < 2**64:
        raise ValueError(f"message seq {msg.seq}: not a u64")
    fs = _FIELD_STRUCTS[kind]
    try:
        extra = fs.pack(*(getattr(msg, name) for name, _ in KIND_FIELDS[kind]))
    except struct.error as exc:
        names = ", ".join(name for name, _ in KIND_FIELDS[kind])
        raise ValueError(f"message {kind.name} fields ({names}): out of range: {exc}") from None
    if not 0 <= msg.hop < 256:
        raise ValueError(f"message hop {msg.hop}: not a u8")
    payload = x.tobytes() + extra
    chan = channel_id(channel) if channel is not None else int(msg.channel) & 0xFFFFFFFF
    head = HEADER.pack(MAGIC, VERSION, int(kind), x.shape[0], msg.sender, msg.seq,
                       float(msg.t_send), len(payload), chan, int(msg.hop))
    body = head + payload
    return body + key.mac(body)


def decode(data: bytes | bytearray | memoryview, key: SessionKey, *,
           now: float | None = None, max_age: float | None = None,
           window: ReplayWindow | None = None, expect: Expect | None = None) -> Message | Reject:
    """Decode and check one packet; never raises on any input bytes.

    Parameters
    ----------
    data : bytes-like
        The packet.
    key : SessionKey
    now, max_age : float, optional
        If both are given, a message with ``t_send < now − max_age`` is ``stale``.
    window : ReplayWindow, optional
        The sender's anti-replay window; checked and updated only for an otherwise valid
        message.
    expect : Expect, optional
        The key the packet arrived on: its channel id and the kinds/senders it carries
        (otherwise ``misrouted``); None skips the route check (codec tests only).

    Returns
    -------
    Message or Reject
    """
    try:
        buf = memoryview(data).cast("B")
    except TypeError:
        return Reject.MALFORMED
    if len(buf) < HEADER_SIZE:
        return Reject.TRUNCATED
    magic, version, kind, n, sender, seq, t_send, length, chan, hop = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        return Reject.BAD_MAGIC
    if version != VERSION:
        return Reject.BAD_VERSION
    total = HEADER_SIZE + length + MAC_SIZE
    if len(buf) < total:
        return Reject.TRUNCATED
    if len(buf) > total:
        return Reject.MALFORMED
    try:
        kind = Kind(kind)
    except ValueError:
        return Reject.MALFORMED
    fs = _FIELD_STRUCTS[kind]
    if n > MAX_N or length != 8 * n + fs.size:
        return Reject.MALFORMED
    body = buf[:HEADER_SIZE + length]
    if not hmac.compare_digest(key.mac(body), bytes(buf[HEADER_SIZE + length:total])):
        return Reject.FORGED
    x = np.frombuffer(buf, dtype="<f8", count=n, offset=HEADER_SIZE).astype(float)
    if not (np.all(np.isfinite(x)) and math.isfinite(t_send)):
        return Reject.MALFORMED
    values = fs.unpack_from(buf, HEADER_SIZE + 8 * n)
    fields = {name: int(v) for (name, _), v in zip(KIND_FIELDS[kind], values, strict=True)}
    if expect is not None and (chan != expect.channel or not expect.allows(
            int(kind), sender, hop, fields.get("slave", -1))):
        return Reject.MISROUTED
    if now is not None and max_age is not None and t_send < now - max_age:
        return Reject.STALE
    if window is not None and not window.check_and_update(seq):
        return Reject.REPLAYED
    return Message(kind, sender, seq, t_send, x, **fields, channel=chan, hop=hop)


# --------------------------------------------------------------------------- signed JSON
def _mac_with(key: Any, raw: bytes) -> bytes:
    """HMAC-SHA256 under a :class:`SessionKey` or raw key bytes."""
    return key.mac(raw) if hasattr(key, "mac") else hmac.new(bytes(key), raw,
                                                             hashlib.sha256).digest()


def encode_signed_json(body: dict[str, Any], key: Any) -> bytes:
    """``json(body) ‖ HMAC-SHA256(key, json(body))``: the packet of the console's commands
    (docs/console.md) and of the nodes' status (:mod:`smms.live.status`)."""
    raw = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
    return raw + _mac_with(key, raw)


def decode_signed_json(data: bytes, key: Any, max_size: int) -> dict[str, Any] | str:
    """The JSON object of a signed packet, or why it is refused: ``truncated`` (no room for
    the MAC, or longer than ``max_size``), ``forged`` (MAC), ``malformed`` (not a JSON
    object)."""
    if len(data) <= MAC_SIZE or len(data) > max_size:
        return "truncated"
    raw, mac = bytes(data[:-MAC_SIZE]), bytes(data[-MAC_SIZE:])
    if not hmac.compare_digest(_mac_with(key, raw), mac):
        return "forged"
    try:
        obj = json.loads(raw)
    except ValueError:
        return "malformed"
    return obj if isinstance(obj, dict) else "malformed"


class ReplayWindow:
    """Per-sender sliding anti-replay window (RFC 4303 §3.4.3).

    Accepts a sequence number once: a number above the highest seen slides the window; one
    within ``size`` below it is accepted if its bit is unset; one older than the window is
    refused. Reordering within ``size`` packets is therefore tolerated.

    Parameters
    ----------
    size : int
        Window length in sequence numbers (≥ 1).
    """

    __slots__ = ("size", "highest", "bits")

    def __init__(self, size: int = 64) -> None:
        if size < 1:
            raise ValueError(f"replay window size {size}: must be ≥ 1")
        self.size = int(size)
        self.highest = -1
        self.bits = 0  # bit j set ⇔ highest − j was seen

    def check_and_update(self, seq: int) -> bool:
        """True (and remember ``seq``) if ``seq`` is new; False if replayed or too old."""
        if seq > self.highest:
            shift = seq - self.highest
            self.bits = ((self.bits << shift) | 1) & ((1 << self.size) - 1) if shift < self.size \
                else 1
            self.highest = seq
            return True
        offset = self.highest - seq
        if offset >= self.size:
            return False
        mask = 1 << offset
        if self.bits & mask:
            return False
        self.bits |= mask
        return True


def initial_sequence() -> int:
    """A starting sequence number above any a previous incarnation of the sender used:
    microseconds since the epoch (so a restarted node is not refused as a replay, as long as
    it sent fewer than 10⁶ messages per second before)."""
    return time.time_ns() // 1000


class Sender:
    """Stamps and encodes outgoing messages of one sender (thread-safe sequence counter).

    Parameters
    ----------
    key : SessionKey
    sender : int
        This node's sender id.
    clock : callable, optional
        Send time source (default :func:`time.time`); lockstep nodes pass their virtual time.
    start_seq : int, optional
        First sequence number (default :func:`initial_sequence`).
    """

    def __init__(self, key: SessionKey, sender: int, *, clock: Callable[[], float] = time.time,
                 start_seq: int | None = None) -> None:
        if not 0 <= sender < 2**32:
            raise ValueError(f"sender id {sender}: not a u32")
        self.key = key
        self.sender = int(sender)
        self.clock = clock
        self._seq = initial_sequence() if start_seq is None else int(start_seq)
        self._lock = threading.Lock()

    def next_seq(self) -> int:
        """Reserve the next sequence number."""
        with self._lock:
            s = self._seq
            self._seq += 1
        return s

    def message(self, kind: Kind, x: np.ndarray | None = None, *, t_send: float | None = None,
                **fields: int) -> Message:
        """A stamped :class:`Message` (next seq, send time now unless given)."""
        x = np.zeros(0) if x is None else np.asarray(x, dtype=float)
        t = self.clock() if t_send is None else float(t_send)
        return Message(Kind(kind), self.sender, self.next_seq(), t, x, **fields)

    def encode(self, kind: Kind, x: np.ndarray | None = None, *, t_send: float | None = None,
               channel: str | None = None, **fields: int) -> tuple[Message, bytes]:
        """A stamped message and its wire bytes, signed for the key expression ``channel``."""
        msg = self.message(kind, x, t_send=t_send, **fields)
        return msg, encode(msg, self.key, channel)

    def forward(self, msg: Message, channel: str) -> bytes:
        """``msg`` re-signed as this sender (its seq, one more hop) for ``channel``: what a
        forwarder (the netem) publishes after it verified ``msg``."""
        out = Message(msg.kind, self.sender, self.next_seq(), msg.t_send, msg.x, step=msg.step,
                      slave=msg.slave, instant=msg.instant, command=msg.command, sent=msg.sent,
                      received=msg.received, flags=msg.flags, hop=min(msg.hop + 1, 255))
        return encode(out, self.key, channel)


class Receiver:
    """Decodes incoming packets with per-sender replay windows; counts every rejection.

    Thread-safe; :meth:`accept` never raises on any input.

    Parameters
    ----------
    key : SessionKey
    max_age : float, optional
        Staleness bound in seconds (None: no staleness check, e.g. in lockstep).
    window : int
        Replay window length per sender.
    clock : callable
        ``now`` for the staleness check (default :func:`time.time`).
    """

    def __init__(self, key: SessionKey, *, max_age: float | None = None, window: int = 64,
                 clock: Callable[[], float] = time.time) -> None:
        if max_age is not None and not max_age > 0:
            raise ValueError(f"receiver max_age {max_age}: must be > 0 seconds")
        self.key = key
        self.max_age = max_age
        self.window_size = int(window)
        ReplayWindow(self.window_size)  # validates
        self.clock = clock
        self.windows: dict[int, ReplayWindow] = {}
        self.accepted = 0
        self.rejected: dict[str, int] = {r.value: 0 for r in Reject}
        self._lock = threading.Lock()

    def accept(self, data: bytes | bytearray | memoryview,
               expect: Expect | None = None) -> Message | Reject:
        """Decode one packet arriving on the key of ``expect``; returns the message, or the
        reason it was dropped."""
        with self._lock:
            try:
                sender = _peek_sender(data)
                win = None
                if sender is not None:
                    win = self.windows.get(sender)
                    if win is None:
                        win = ReplayWindow(self.window_size)
                res = decode(data, self.key, now=self.clock() if self.max_age else None,
                             max_age=self.max_age, window=win, expect=expect)
                if isinstance(res, Message) and sender is not None:
                    self.windows[sender] = win  # only authenticated senders get a window
            except Exception:  # noqa: BLE001 - a receiver must survive any input
                res = Reject.MALFORMED
            if isinstance(res, Reject):
                self.rejected[res.value] += 1
            else:
                self.accepted += 1
            return res

    @property
    def total_rejected(self) -> int:
        """Packets dropped, all reasons."""
        return sum(self.rejected.values())

    def stats(self) -> dict[str, int]:
        """``{"accepted": …, "truncated": …, …}`` (a copy)."""
        with self._lock:
            return {"accepted": self.accepted, **self.rejected}


@dataclass(frozen=True)
class Header:
    """The unauthenticated header fields of a packet (:func:`peek`)."""

    kind: int
    n: int
    sender: int
    seq: int
    t_send: float


def peek(data: bytes | bytearray | memoryview) -> Header | None:
    """The header of a packet *without* checking its MAC (None if it has no valid header).

    For scheduling only (the netem reads ``t_send`` to place a packet on the virtual
    timeline); never act on these fields as if they were authentic.
    """
    try:
        buf = memoryview(data).cast("B")
        if len(buf) < HEADER_SIZE:
            return None
        magic, version, kind, n, sender, seq, t_send, *_ = HEADER.unpack_from(buf, 0)
    except (TypeError, struct.error):
        return None
    if magic != MAGIC or version != VERSION:
        return None
    return Header(kind, n, sender, seq, t_send)


def _peek_sender(data: bytes | bytearray | memoryview) -> int | None:
    try:
        buf = memoryview(data).cast("B")
    except TypeError:
        return None
    if len(buf) < HEADER_SIZE:
        return None
    return struct.unpack_from("<I", buf, 8)[0]

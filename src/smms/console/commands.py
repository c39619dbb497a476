r"""The operator's actions: the console's command protocol over Zenoh (docs/console.md).

Every command is published on ``smms/<run>/ctl/op/<cmd>`` (subscribe to
``smms/<run>/ctl/op/*`` for all of them). The payload is the UTF-8 JSON object of the command
followed by its 32-byte HMAC-SHA256 under the run's session key::

    packet = body ‖ HMAC-SHA256(key, body)      body = {"v": 1, "cmd": ..., "seq": ..., ...}

=============  =========================================  ========================================
cmd            fields (besides v, cmd, seq, t)            consumer and meaning
=============  =========================================  ========================================
``target``     ``q`` (n floats, rad), ``stiffness`` K,    master: operator force
               ``damping`` D, ``active`` (bool)           f_m = K (q* − q_m) − D q̇_m (joint space)
``network``    ``channel`` (forward|backward|both),       netem: new delay bound d (s) of the
               ``delay_bound`` (s, ≥ 0), ``loss`` [0, 1]  delay model, packet loss rate
``trigger``    ``sigma`` (> 0), ``c_m``, ``c_s`` (> 0)     every robot node: trigger constants σ, c
``protocol``   ``protocol`` (tod|rr)                      gateway: the slave-side protocol
``slave``      ``slave`` (1..N), ``action`` (kill|        coordinator: kill / restart slave i's
               restart)                                   process
``pause``      ``paused`` (bool)                          coordinator: hold / resume the clock
``record``     ``recording`` (bool)                       every node: start / stop MCAP
=============  =========================================  ========================================

Fields other than ``v``, ``cmd``, ``seq``, ``t``, ``src`` are optional where the table says so
(a ``network`` or ``trigger`` command carries the values that change). ``seq`` is strictly
increasing per console (starts at the wall clock in µs, as :func:`smms.live.messages
.initial_sequence`), ``src`` names the console (random per :class:`Commands`), ``t`` the
wall-clock send time (epoch s). :class:`CommandReceiver` authenticates, validates and refuses
replays; a node needs only it. The body's ``cmd`` must be the command of the key it arrives on
(else ``misrouted``: a command captured on one key is refused on any other), and every
command key of a process shares one replay window per ``src`` (:class:`CommandReplay`): the
console's one sequence counter, checked once for all its commands.

Bounds: ``target.q`` within the arm's joint limits (the URDF/DH ``lower``/``upper``; a joint
without limits: :data:`MAX_TARGET_Q` rad), ``target.stiffness`` ≤ :data:`MAX_STIFFNESS`,
``target.damping`` ≤ :data:`MAX_DAMPING`.
"""

from __future__ import annotations

import math
import secrets
import threading
import time
from typing import Any

PROTOCOL_VERSION = 1
MAC_BYTES = 32
MAX_PACKET = 65536
COMMANDS = ("target", "network", "trigger", "protocol", "slave", "pause", "record", "estop")
MAX_STIFFNESS = 1.0e4  # N·m/rad (or N/m), the console target's spring K
MAX_DAMPING = 1.0e3  # N·m·s/rad, the console target's damper D
MAX_TARGET_Q = 100.0  # |q*| of a joint without position limits (rad or m)
MAX_SOURCES = 64  # consoles a process keeps a replay window for


class CommandError(ValueError):
    """A command that is malformed or out of range (the message names the field)."""


def command_key(run: str, cmd: str | None = None) -> str:
    """``smms/<run>/ctl/op/<cmd>``, or the wildcard ``smms/<run>/ctl/op/*`` (cmd None)."""
    from smms.live.transport import Keys

    root = Keys(run).root
    if cmd is None:
        return f"{root}/ctl/op/*"
    if cmd not in COMMANDS:
        raise CommandError(f"command {cmd!r}: must be one of {', '.join(COMMANDS)}")
    return f"{root}/ctl/op/{cmd}"


def _num(obj: dict, name: str, lo: float | None = None, hi: float | None = None,
         strict_lo: bool = False) -> float:
    v = obj[name]
    if isinstance(v, bool) or not isinstance(v, int | float) or \
            (isinstance(v, int) and abs(v) > 2**1000) or not math.isfinite(v):
        shown = f"{v!r}" if not isinstance(v, int) or abs(v) < 10**20 else "a huge integer"
        raise CommandError(f"{obj['cmd']}.{name}: must be a finite number, got {shown}")
    v = float(v)
    if lo is not None and (v <= lo if strict_lo else v < lo):
        raise CommandError(f"{obj['cmd']}.{name} = {v}: must be {'>' if strict_lo else '≥'} {lo}")
    if hi is not None and v > hi:
        raise CommandError(f"{obj['cmd']}.{name} = {v}: must be ≤ {hi}")
    return v


def _bool(obj: dict, name: str) -> bool:
    v = obj[name]
    if not isinstance(v, bool):
        raise CommandError(f"{obj['cmd']}.{name}: must be true or false, got {v!r}")
    return v


def validate(obj: Any, *, n: int | None = None, N: int | None = None,  # noqa: N803
             limits: tuple[Any, Any] | None = None) -> dict[str, Any]:
    """A checked copy of one command's fields (``cmd`` plus the table's fields).

    Parameters
    ----------
    obj : dict
        ``{"cmd": ..., fields...}`` (``v``, ``seq``, ``t``, ``src`` are ignored here).
    n, N : int, optional
        Joints per agent and number of slaves, to check ``target.q`` and ``slave.slave``.
    limits : (lower, upper), optional
        The arm's joint position limits (n values each, ±inf: none) for ``target.q``.

    Raises
    ------
    CommandError
        Unknown command or field, missing field, wrong type or range (names the field).
    """
    if not isinstance(obj, dict):
        raise CommandError("a command must be a JSON object")
    cmd = obj.get("cmd")
    if cmd not in COMMANDS:
        raise CommandError(f"command {cmd!r}: must be one of {', '.join(COMMANDS)}")
    allowed = {"target": {"q", "stiffness", "damping", "active"},
               "network": {"channel", "delay_bound", "loss"},
               "trigger": {"sigma", "c_m", "c_s"}, "protocol": {"protocol"},
               "slave": {"slave", "action"}, "pause": {"paused"},
               "record": {"recording"}, "estop": {"engaged"}}[cmd]
    extra = set(obj) - allowed - {"cmd", "v", "seq", "t", "src"}
    if extra:
        raise CommandError(f"{cmd}: unknown field(s) {', '.join(sorted(extra))}")
    out: dict[str, Any] = {"cmd": cmd}
    need = {"target": ("q",), "protocol": ("protocol",), "slave": ("slave", "action"),
            "pause": ("paused",), "record": ("recording",), "estop": ("engaged",)}.get(cmd, ())
    for f in need:
        if f not in obj:
            raise CommandError(f"{cmd}: field {f!r} is required")
    if cmd == "target":
        q = obj["q"]
        if not isinstance(q, list) or not q or (n is not None and len(q) != n):
            raise CommandError(f"target.q: must be a list of {n or 'n'} numbers")
        out["q"] = [_target_q(v, j, limits) for j, v in enumerate(q)]
        out["stiffness"] = _num(obj, "stiffness", 0.0, MAX_STIFFNESS, strict_lo=True) \
            if "stiffness" in obj else 20.0
        out["damping"] = _num(obj, "damping", 0.0, MAX_DAMPING) if "damping" in obj else 2.0
        out["active"] = _bool(obj, "active") if "active" in obj else True
    elif cmd == "network":
        ch = obj.get("channel", "both")
        if ch not in ("forward", "backward", "both"):
            raise CommandError(f"network.channel {ch!r}: must be forward, backward or both")
        out["channel"] = ch
        if "delay_bound" not in obj and "loss" not in obj:
            raise CommandError("network: give delay_bound and/or loss")
        if "delay_bound" in obj:
            out["delay_bound"] = _num(obj, "delay_bound", 0.0, 10.0)
        if "loss" in obj:
            out["loss"] = _num(obj, "loss", 0.0, 1.0)
    elif cmd == "trigger":
        got = [f for f in ("sigma", "c_m", "c_s") if f in obj]
        if not got:
            raise CommandError("trigger: give sigma, c_m and/or c_s")
        for f in got:
            out[f] = _num(obj, f, 0.0, strict_lo=True)
    elif cmd == "protocol":
        if obj["protocol"] not in ("tod", "rr"):
            raise CommandError(f"protocol.protocol {obj['protocol']!r}: must be tod or rr")
        out["protocol"] = obj["protocol"]
    elif cmd == "slave":
        i = obj["slave"]
        if isinstance(i, bool) or not isinstance(i, int) or i < 1 or (N is not None and i > N):
            raise CommandError(f"slave.slave {i!r}: must be an integer in 1..{N or 'N'}")
        if obj["action"] not in ("kill", "restart"):
            raise CommandError(f"slave.action {obj['action']!r}: must be kill or restart")
        out.update(slave=i, action=obj["action"])
    elif cmd == "pause":
        out["paused"] = _bool(obj, "paused")
    elif cmd == "estop":  # every robot node: safe hold (true) / an explicit resume (false)
        out["engaged"] = _bool(obj, "engaged")
    else:
        out["recording"] = _bool(obj, "recording")
    return out


def _target_q(v: Any, j: int, limits: tuple[Any, Any] | None) -> float:
    """``target.q[j]``: finite, within joint j's position limits (or ±:data:`MAX_TARGET_Q`)."""
    v = _num({"cmd": "target", f"q[{j}]": v}, f"q[{j}]")
    lo, hi = -MAX_TARGET_Q, MAX_TARGET_Q
    if limits is not None:
        lj, hj = float(limits[0][j]), float(limits[1][j])
        lo = lj if math.isfinite(lj) else lo
        hi = hj if math.isfinite(hj) else hi
    if not lo <= v <= hi:
        raise CommandError(f"target.q[{j}] = {v:g}: outside the joint's range "
                           f"[{lo:g}, {hi:g}]")
    return v


class CommandReplay:
    """One anti-replay window (RFC 4303 §3.4.3) per console (the body's ``src``), shared by
    every command key of a process; at most :data:`MAX_SOURCES` consoles."""

    def __init__(self, size: int = 64) -> None:
        self.size = int(size)
        self.windows: dict[str, Any] = {}
        self._lock = threading.Lock()

    def check(self, src: str, seq: int, update: bool = True) -> bool | None:
        """True if ``seq`` is new for ``src`` (remembered when ``update``), False if replayed;
        None if ``src`` would be one console too many."""
        from smms.live.messages import ReplayWindow

        with self._lock:
            win = self.windows.get(src)
            if win is None:
                if len(self.windows) >= MAX_SOURCES:
                    return None
                win = ReplayWindow(self.size)
            if not update:
                probe = ReplayWindow(self.size)
                probe.highest, probe.bits = win.highest, win.bits
                return probe.check_and_update(seq)
            ok = win.check_and_update(seq)
            self.windows[src] = win
            return ok


def encode_command(body: dict[str, Any], key: Any) -> bytes:
    """``json(body) ‖ HMAC-SHA256(key, json(body))`` (``key``: a SessionKey or raw bytes)."""
    from smms.live.messages import encode_signed_json

    return encode_signed_json(body, key)


class CommandReceiver:
    """Authenticates, validates and de-duplicates command packets (for the nodes).

    Parameters
    ----------
    key : SessionKey or bytes
    n, N : int, optional
        Passed to :func:`validate`.
    max_age : float, optional
        Refuse commands whose ``t`` is older than this many seconds (same-clock machines).
    cmd : str, optional
        The command of the key this receiver listens on: a body with another ``cmd`` is
        ``misrouted``.
    replay : CommandReplay, optional
        The replay windows, shared by the receivers of one process (default: its own).
    limits : (lower, upper), optional
        The arm's joint limits for ``target.q`` (:func:`validate`).

    Attributes
    ----------
    rejected : dict
        Counts by reason: ``truncated``, ``forged``, ``malformed``, ``misrouted``,
        ``invalid``, ``replayed``, ``stale``.
    """

    def __init__(self, key: Any, *, n: int | None = None, N: int | None = None,  # noqa: N803
                 max_age: float | None = None, cmd: str | None = None,
                 replay: CommandReplay | None = None,
                 limits: tuple[Any, Any] | None = None) -> None:
        self._key = key
        self.n, self.N, self.max_age = n, N, max_age
        self.cmd, self.limits = cmd, limits
        self.replay = replay if replay is not None else CommandReplay()
        self.rejected = {r: 0 for r in ("truncated", "forged", "malformed", "misrouted",
                                         "invalid", "replayed", "stale")}
        self.last_error = ""
        self._lock = threading.Lock()

    def accept(self, data: bytes) -> dict[str, Any] | str:
        """The validated command (with ``seq`` and ``t``), or the reason it was refused."""
        with self._lock:
            reason = self._accept(bytes(data))
            if isinstance(reason, str):
                self.rejected[reason] += 1
            return reason

    def _accept(self, data: bytes) -> dict[str, Any] | str:
        from smms.live.messages import decode_signed_json

        obj = decode_signed_json(data, self._key, MAX_PACKET)
        if isinstance(obj, str):
            return obj
        try:
            seq, src = obj["seq"], obj.get("src", "")
            t = float(obj["t"])
            if obj.get("v") != PROTOCOL_VERSION or isinstance(seq, bool) or not (
                    isinstance(seq, int) and 0 <= seq < 2**64) or not isinstance(src, str) \
                    or len(src) > 64 or not math.isfinite(t):
                return "malformed"
        except (ValueError, KeyError, TypeError, OverflowError):
            return "malformed"
        if self.cmd is not None and obj.get("cmd") != self.cmd:
            return "misrouted"
        try:
            out = validate(obj, n=self.n, N=self.N, limits=self.limits)
        except CommandError as exc:
            self.last_error = str(exc)
            return "invalid"
        except Exception as exc:  # noqa: BLE001 - a signed but odd body is refused, never raised
            self.last_error = f"{type(exc).__name__}: {exc}"[:200]
            return "invalid"
        if not self.replay.check(src, seq, update=False):
            return "replayed"  # (None: a console too many, refused the same way)
        if self.max_age is not None and t < time.time() - self.max_age:
            return "stale"
        self.replay.check(src, seq)
        out.update(seq=seq, t=t)
        return out


class Commands:
    """Publishes the operator's commands of one run over Zenoh (module table).

    Parameters
    ----------
    transport : smms.live.transport.Transport
        An open session (the caller owns it).
    run : str
        The run name of the key expressions.
    key : SessionKey
        The run's session key (commands are authenticated like every message).
    n, N : int, optional
        For validation (joints, slaves).
    limits : (lower, upper), optional
        The arm's joint limits (``target.q``).

    Attributes
    ----------
    sent : list of dict
        Every body published, in order (for the page's log and for tests).
    """

    def __init__(self, transport: Any, run: str, key: Any, *, n: int | None = None,
                 N: int | None = None, ready: Any = None,  # noqa: N803
                 limits: tuple[Any, Any] | None = None) -> None:
        self.transport = transport
        self.run = run
        #: ``ready()`` → None, or why no command can be taken yet (the run has not started:
        #: the nodes may not be subscribed, so a command would vanish); refused, not sent
        self.ready = ready
        self._key = key
        self.n, self.N, self.limits = n, N, limits
        self._seq = time.time_ns() // 1000
        self.src = secrets.token_hex(4)  # this console's replay window at the nodes
        self._lock = threading.Lock()
        self._pubs: dict[str, Any] = {}
        self.sent: list[dict[str, Any]] = []
        #: seconds a new command key waits for its first subscriber before publishing
        self.match_timeout = 1.0

    def send(self, command: dict[str, Any]) -> dict[str, Any]:
        """Validate and publish one command (``{"cmd": ..., fields}``); returns the body sent.

        Raises
        ------
        CommandError
            If :func:`validate` refuses it (nothing is published).
        """
        body = validate(command, n=self.n, N=self.N, limits=self.limits)
        why = self.ready() if self.ready is not None else None
        if why:
            raise CommandError(f"{body['cmd']}: refused: {why}")
        with self._lock:
            self._seq += 1
            body = {"v": PROTOCOL_VERSION, **body, "seq": self._seq, "src": self.src,
                    "t": time.time()}
            k = command_key(self.run, body["cmd"])
            pub = self._pubs.get(k)
            if pub is None:
                pub = self._pubs[k] = self.transport.raw_publisher(k)
                # a fresh publisher's first put is lost until the route to the subscribers
                # exists: wait (bounded) for a matching subscriber
                if hasattr(pub, "wait_matching"):
                    pub.wait_matching(self.match_timeout)
            pub.put(encode_command(body, self._key))
            self.sent.append(body)
        return body

    # convenience wrappers -------------------------------------------------------------
    def target(self, q: list[float], *, stiffness: float = 20.0, damping: float = 2.0,
               active: bool = True) -> dict[str, Any]:
        """Master target q* of the virtual haptic device (spring K, damper D)."""
        return self.send({"cmd": "target", "q": [float(v) for v in q], "stiffness": stiffness,
                          "damping": damping, "active": active})

    def network(self, *, channel: str = "both", delay_bound: float | None = None,
                loss: float | None = None) -> dict[str, Any]:
        """New delay bound and/or loss rate of the wide-area link."""
        c: dict[str, Any] = {"cmd": "network", "channel": channel}
        if delay_bound is not None:
            c["delay_bound"] = delay_bound
        if loss is not None:
            c["loss"] = loss
        return self.send(c)

    def close(self) -> None:
        """Undeclare the publishers (the transport stays open)."""
        with self._lock:
            for p in self._pubs.values():
                try:
                    p.undeclare()
                except Exception:  # noqa: BLE001 - already closed with the session
                    pass
            self._pubs.clear()

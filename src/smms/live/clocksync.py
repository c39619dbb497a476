r"""Clock offsets and run fingerprints at a node's HELLO (issue 18, items 5 and 6).

**Clock offset.** Before it says HELLO a real-time node probes the coordinator's clock
``PROBES`` times (:func:`estimate_offset`): it sends ``PING`` with its wall clock t₁, the
coordinator (:class:`ClockServer`) answers ``PONG`` with its own wall clock t₂, the node reads
t₃ on arrival. Each exchange gives the round trip δ = t₃ − t₁ and the offset
θ = t₂ − (t₁ + t₃)/2; as NTP does (RFC 5905 §8, the clock filter), the exchange with the
smallest δ is taken, whose error is at most δ/2. The node then runs on the coordinator's
clock (its wall clock + θ): run time, ``t_send``, staleness and latency are all measured on
one clock. An offset within its own error bound (|θ| ≤ δ/2: clocks that agree, e.g. on one
machine) is taken as 0, so the correction never adds the probes' own error. An offset
larger than the staleness bound (``max_age``, 2 s) is reported as a ``degraded`` health entry
naming the node (clocks that far apart are a setup fault even when corrected).

Test hook: ``SMMS_TEST_CLOCK_OFFSET=S`` in a node's environment makes its wall clock read
``S`` seconds wrong (:func:`skewed_wall`), so a skewed node can be tested on one machine.

**Fingerprint.** :func:`run_fingerprint` — 64 bits of SHA-256 over the resolved scenario
(every key after defaults and ``--set``) and the smms version — travels in HELLO's ``sent``
field and in START's; a coordinator refuses a node whose HELLO differs (one line naming the
node), and a node refuses a START that differs.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from typing import Any

from smms.live.messages import SENDER_COORDINATOR, Command, Kind, Message, Receiver, Sender

PROBES = 16  #: clock probes per node
PROBE_EVERY = 0.02  #: s between two probes
TEST_OFFSET_ENV = "SMMS_TEST_CLOCK_OFFSET"


def skewed_wall() -> float:
    """This process's wall clock, plus the test hook's offset (module docstring)."""
    return time.time() + _test_offset()


def _test_offset() -> float:
    try:
        return float(os.environ.get(TEST_OFFSET_ENV, "0") or 0.0)
    except ValueError:
        return 0.0


def run_fingerprint(sc: Any) -> int:
    """64-bit fingerprint of the resolved scenario and the smms version (module docstring)."""
    from smms import __version__
    from smms.result import json_safe

    text = json.dumps(json_safe(sc.data), sort_keys=True, default=str)
    h = hashlib.sha256(f"smms {__version__}\n{text}".encode()).digest()
    return int.from_bytes(h[:8], "little")


class ClockServer:
    """The coordinator's side of the clock probes: answers every authenticated ``PING`` on
    ``ctl/done`` with a ``PONG`` on ``ctl/step`` (for the whole run, so a restarted node
    probes too)."""

    def __init__(self, transport: Any, keys: Any, key: Any) -> None:
        self._pub = transport.publisher(keys.ctl("step"),
                                        Sender(key, SENDER_COORDINATOR, clock=time.time))
        self._lock = threading.Lock()
        self.answered = 0
        self._sub = transport.subscriber(keys.ctl("done"), Receiver(key), callback=self._on)

    def _on(self, msg: Message, _key: str) -> None:
        if msg.kind != Kind.CONTROL or msg.command != Command.PING:
            return
        with self._lock:
            self._pub.send(Kind.CONTROL, command=int(Command.PONG), step=int(msg.step),
                           received=int(msg.sender), t_send=time.time())
            self.answered += 1

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - closed with its session
            pass


def estimate_offset(transport: Any, keys: Any, key: Any, node_id: int, *,
                    wall=skewed_wall, probes: int = PROBES,
                    timeout: float = 2.0) -> dict[str, Any] | None:
    """The node's side: ``{"offset", "rtt", "samples"}`` (seconds; offset = coordinator −
    this node's ``wall``) from the minimum-RTT exchange, or None if no PONG came back within
    ``timeout`` (a coordinator without a :class:`ClockServer`)."""
    sent: dict[int, float] = {}
    got: list[tuple[float, float]] = []
    cv = threading.Condition()

    def on(msg: Message, _key: str) -> None:
        if msg.kind != Kind.CONTROL or msg.command != Command.PONG or \
                int(msg.received) != int(node_id):
            return
        t3 = wall()
        with cv:
            t1 = sent.pop(int(msg.step), None)
            if t1 is not None:
                got.append((t3 - t1, float(msg.t_send) - (t1 + t3) / 2))
                cv.notify_all()

    sub = transport.subscriber(keys.ctl("step"), Receiver(key), callback=on)
    pub = transport.publisher(keys.ctl("done"), Sender(key, int(node_id), clock=wall))
    nonce = time.time_ns() & 0x3FFFFFFFFFFFFFFF
    deadline = time.monotonic() + timeout
    try:
        for i in range(probes):
            with cv:
                sent[nonce + i] = wall()
            pub.send(Kind.CONTROL, command=int(Command.PING), step=nonce + i, t_send=wall())
            with cv:
                cv.wait_for(lambda i=i: len(got) > i, PROBE_EVERY * 5)
            if time.monotonic() > deadline:
                break
        with cv:
            cv.wait_for(lambda: len(got) >= probes, max(deadline - time.monotonic(), 0.0))
            samples = list(got)
    finally:
        sub.undeclare()
    if not samples:
        return None
    rtt, off = min(samples)
    return {"offset": off if abs(off) > rtt / 2 else 0.0, "measured": off, "rtt": rtt,
            "samples": len(samples)}


__all__ = ["PROBES", "TEST_OFFSET_ENV", "ClockServer", "estimate_offset", "run_fingerprint",
           "skewed_wall"]

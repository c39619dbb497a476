"""Node status while a real-time run goes on: loop steps, deadline misses, skipped steps.

The nodes' reports (``<node>.json``) carry the full loop timing at the end of a run; the
operator console also wants the deadline misses *while* it runs (issue 13). Each real-time
robot or gateway node publishes a small status packet every :data:`PERIOD` seconds on

    ``smms/<run>/stat/<node>``

in the console commands' packet format (docs/console.md: ``body ‖ HMAC-SHA256(body)`` under
the run's session key, ``body`` a compact JSON object with ``v = 1``, ``seq`` strictly
increasing per node and ``t`` the wall clock), with the fields

=============  ====================================================================
``node``       the node's name (``master``, ``slave2``, ``gateway``, …)
``steps``      loop steps run so far
``misses``     of those, steps that ended after their deadline
``skipped``    steps left out after a stall (``catch_up = "skip"`` only)
``paused``     whether the loop is paused
=============  ====================================================================

:class:`StatusReceiver` authenticates them (forged, malformed, replayed, truncated packets are
counted and dropped); :class:`smms.console.live.LiveFeed` shows the newest per node.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from smms.live.messages import decode_signed_json, encode_signed_json

PERIOD = 0.5  #: seconds between two status packets of a node
VERSION = 1
MAX_PACKET = 4096


def status_key(run: str, node: str | None = None) -> str:
    """The status key of ``node`` in ``run`` (``None``: every node's, a wildcard)."""
    return f"smms/{run}/stat/{node if node is not None else '*'}"


def encode_status(body: dict[str, Any], key: Any) -> bytes:
    """A status packet: :func:`smms.live.messages.encode_signed_json`."""
    return encode_signed_json(body, key)


class StatusReceiver:
    """Authenticate status packets; keeps the newest per node and counts what it refused.

    Attributes
    ----------
    latest : dict
        ``{node: body}`` of the newest accepted packet per node.
    rejected : dict
        ``{reason: count}`` (``truncated``, ``forged``, ``malformed``, ``replayed``).
    """

    def __init__(self, key: Any) -> None:
        self.key = key
        self.latest: dict[str, dict[str, Any]] = {}
        self.rejected: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._lock = threading.Lock()

    def accept(self, data: bytes) -> dict[str, Any] | str:
        """The packet's body, or the reason it was refused."""
        why = self._check(data)
        if isinstance(why, str):
            with self._lock:
                self.rejected[why] = self.rejected.get(why, 0) + 1
        return why

    def _check(self, data: bytes) -> dict[str, Any] | str:
        obj = decode_signed_json(data, self.key, MAX_PACKET)
        if isinstance(obj, str):
            return obj
        try:
            node, seq = str(obj["node"]), obj["seq"]
            if obj.get("v") != VERSION or not isinstance(seq, int) or not all(
                    isinstance(obj[f], int) and obj[f] >= 0
                    for f in ("steps", "misses", "skipped")):
                return "malformed"
        except (ValueError, KeyError, TypeError):
            return "malformed"
        with self._lock:
            if seq <= self._seq.get(node, -1):
                return "replayed"
            self._seq[node] = seq
            self.latest[node] = obj
        return obj

    def snapshot(self) -> dict[str, dict[str, Any]]:
        """A copy of :attr:`latest`."""
        with self._lock:
            return {k: dict(v) for k, v in self.latest.items()}


class StatusPublisher:
    """A thread that publishes a node's loop status every :data:`PERIOD` s until closed.

    Parameters
    ----------
    transport : smms.live.transport.Transport
        The node's session.
    run, node : str
        Run and node names (the key).
    key : SessionKey
        The run's session key.
    loop : smms.live.clock.RealtimeLoop
        The node's loop (:meth:`~smms.live.clock.RealtimeLoop.progress`).
    """

    def __init__(self, transport: Any, run: str, node: str, key: Any, loop: Any,
                 period: float = PERIOD) -> None:
        self._pub = transport.raw_publisher(status_key(run, node))
        self.node, self.key, self.loop, self.period = node, key, loop, float(period)
        self._seq = time.time_ns() // 1000
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="status", daemon=True)
        self.sent = 0

    def start(self) -> StatusPublisher:
        self._thread.start()
        return self

    def publish(self) -> None:
        """One status packet now."""
        steps, misses, skipped = self.loop.progress()
        self._seq += 1
        body = {"v": VERSION, "node": self.node, "seq": self._seq, "t": time.time(),
                "steps": int(steps), "misses": int(misses), "skipped": int(skipped),
                "paused": bool(self.loop.paused)}
        self._pub.put(encode_status(body, self.key))
        self.sent += 1

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self.publish()
            except Exception:  # noqa: BLE001 - a status packet never stops the node
                pass

    def close(self) -> None:
        """Publish a last status and stop the thread."""
        self._stop.set()
        self._thread.join(2.0)
        try:
            self.publish()
        except Exception:  # noqa: BLE001
            pass

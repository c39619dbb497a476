r"""Per-key channel counters of a live node: sent, accepted, rejected by reason, latency
(:attr:`smms.live.node.Node.channels`; the summary's ``live.channels``)."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np


def _quantiles(a: list[float]) -> dict[str, float | int | None]:
    if not a:
        return {"count": 0, "p50": None, "p99": None, "max": None}
    v = np.asarray(a)
    return {"count": int(v.size), "p50": float(np.percentile(v, 50)),
            "p99": float(np.percentile(v, 99)), "max": float(v.max())}



class Channels:
    """Per key counters of one node: sent, accepted, rejected by reason, latency."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.data: dict[str, dict[str, Any]] = {}

    def _ch(self, key: str) -> dict[str, Any]:
        ch = self.data.get(key)
        if ch is None:
            ch = self.data[key] = {"sent": 0, "received": 0, "rejected": {}, "lat": []}
        return ch

    def sent(self, key: str) -> None:
        with self.lock:
            self._ch(key)["sent"] += 1

    def received(self, key: str, latency: float) -> None:
        with self.lock:
            ch = self._ch(key)
            ch["received"] += 1
            ch["lat"].append(latency)

    def arrived(self, key: str) -> None:
        """A packet reached a forwarding node (no latency: it is not the destination)."""
        with self.lock:
            self._ch(key)["received"] += 1

    def rejected(self, key: str, reason: str) -> None:
        with self.lock:
            r = self._ch(key)["rejected"]
            r[reason] = r.get(reason, 0) + 1

    def report(self, latency: bool = True) -> dict[str, Any]:
        """Counters per key; ``latency=False`` (a checkpoint): counts only, no quantiles."""
        with self.lock:
            return {k: {"sent": c["sent"], "received": c["received"],
                        "rejected": dict(c["rejected"]),
                        "latency": _quantiles(c["lat"]) if latency else
                        {"count": len(c["lat"]), "p50": None, "p99": None, "max": None}}
                    for k, c in self.data.items()}


__all__ = ["Channels"]

r"""The slave side's shared medium: at each slave-side instant sample every present slave,
let the protocol pick one, and forward its value (Algorithm 2's i*_k; DESIGN §1 "Network").

==============  ==================  ======================================================
paper           code                meaning
==============  ==================  ======================================================
x_si(s_k)       ``latest[i]``       the latest value slave i reported (its sample at s_k)
x̂_si            ``xhat[i]``         the value last forwarded for slave i (held at the master)
η_i             ``eta[i]``          x̂_si − x_si(s_k) (eq. (greatest_error))
Q_i             ``Q``               TOD weights
i*_k            :class:`Forward`    the picked slave (0-based ``slave``; the wire uses i + 1)
==============  ==================  ======================================================

The picks call the simulator's kernels in :mod:`smms.laws.network` (``tod_pick``, ``rr_pick``,
``xorshift_uniform``); the gateway adds only what a live medium needs on top:

* a slave is *absent* when it has not reported for ``absent_after`` seconds (or never has);
  an absent slave is skipped: TOD picks among the present slaves (``tod_pick`` on their rows,
  so ties still go to the lowest index), RR takes ``rr_pick(k, N)`` and moves on cyclically
  to the next present slave, random draws uniformly among the present slaves;
* a slave that reports again rejoins at once (its x̂ is what was last forwarded for it, so
  its η is large and TOD soon picks it).

With every slave present the picks are exactly the simulator's. The instant itself (when the
slave-side trigger or the heartbeat fires) is decided by the caller; :meth:`Gateway.heartbeat_due`
calls the trigger kernel :func:`smms.laws.triggers.heartbeat_due`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from smms.laws.network import PROTOCOLS, rr_pick, xorshift_uniform
from smms.laws.triggers import heartbeat_due


@njit(cache=True)
def tod_pick_present(xhat, latest, Q, present):  # noqa: N803
    """TOD (Definition 1) among the present slaves, O(N) over the arrays with no copy:
    ``argmax_i η_iᵀ Q_i η_i`` over i with ``present[i]``, η_i = x̂_i − x_i, ties → lowest index
    (what :func:`smms.laws.network.tod_pick` gives on the present rows, term by term); −1 if
    none is present."""
    best = -1.0
    pick = -1
    for i in range(xhat.shape[0]):
        if not present[i]:
            continue
        v = 0.0
        for j in range(xhat.shape[1]):
            e = xhat[i, j] - latest[i, j]
            v += e * e
        v *= Q[i]
        if v > best or pick < 0:
            best = v
            pick = i
    return pick


@dataclass(frozen=True)
class Forward:
    """One value the gateway forwards to the master.

    Attributes
    ----------
    instant : int
        k, the index of the slave-side instant (0-based).
    slave : int
        0-based slave index i*_k.
    x : ndarray
        The forwarded value x_{si*}(s_k).
    t : float
        The instant's time.
    """

    instant: int
    slave: int
    x: np.ndarray
    t: float


class Gateway:
    """Shared-medium logic of the slave side (pure; the caller supplies the times).

    Parameters
    ----------
    N : int
        Number of slaves.
    n : int
        Dimension of each slave's value.
    protocol : str
        ``tod``, ``rr``, ``random`` or ``all``.
    Q : array_like, optional
        (N,) positive TOD weights (default 1).
    rng_state : int
        Nonzero xorshift64* state of the ``random`` protocol (the simulator seeds its state
        from the scenario seed in ``smms.simulate``).
    absent_after : float
        Seconds without a report after which a slave is absent (> 0, or ``inf``: never).
    hold_init : array_like, optional
        (N, n) initial x̂ (default zeros, ``hold_init = "zero"``).
    """

    def __init__(self, N: int, n: int, protocol: str = "tod", *,  # noqa: N803
                 Q: np.ndarray | None = None, rng_state: int = 1,  # noqa: N803
                 absent_after: float = math.inf, hold_init: np.ndarray | None = None) -> None:
        if int(N) < 1:
            raise ValueError(f"gateway N = {N}: need at least one slave")
        if protocol not in PROTOCOLS:
            raise ValueError(f"network.protocol = {protocol!r}: must be one of "
                             f"{', '.join(PROTOCOLS)}")
        if not absent_after > 0:
            raise ValueError(f"gateway absent_after = {absent_after}: must be > 0 s")
        self.N, self.n, self.protocol = int(N), int(n), protocol
        self.Q = np.ones(self.N) if Q is None else np.array(Q, dtype=float).reshape(-1)
        if self.Q.shape != (self.N,) or not np.all(self.Q > 0):
            raise ValueError(f"network.Q: need {self.N} positive weights")
        if int(rng_state) % 2**64 == 0:
            raise ValueError("gateway rng_state: must be nonzero (xorshift64*)")
        self.rng = np.array([np.uint64(int(rng_state) % 2**64).view(np.int64)], dtype=np.int64)
        self.absent_after = float(absent_after)
        self.xhat = np.zeros((self.N, self.n)) if hold_init is None else \
            np.array(hold_init, dtype=float).reshape(self.N, self.n)
        self.latest = np.zeros((self.N, self.n))
        self.last_seen = np.full(self.N, -math.inf)
        self.k = 0  # slave-side instants performed
        self.last_instant_step = 0
        self.picks = np.zeros(self.N, dtype=np.int64)
        self.skipped = 0  # instants with no slave present
        self.events: list[tuple[float, int, str]] = []  # (t, slave, "absent" | "rejoin")
        self._present = np.zeros(self.N, dtype=bool)

    def set_protocol(self, protocol: str) -> None:
        """Switch the protocol from the next :meth:`instant` on (the console's ``protocol``
        command); RR continues with ``rr_pick(k, N)`` of the next instant index k."""
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol.protocol = {protocol!r}: must be one of "
                             f"{', '.join(PROTOCOLS)}")
        self.protocol = protocol

    def shift_clock(self, dt: float) -> None:
        """Move every slave's last report ``dt`` s later (after a pause of ``dt`` s no slave
        is absent for the pause alone)."""
        self.last_seen = self.last_seen + float(dt)

    def update(self, i: int, x: np.ndarray, t: float) -> None:
        """Slave ``i`` (0-based) reported value ``x`` at time ``t`` (it is present again)."""
        if not 0 <= i < self.N:
            raise ValueError(f"gateway: slave index {i} out of range 0..{self.N - 1}")
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise ValueError(f"gateway: slave {i} value has shape {x.shape}, need ({self.n},)")
        self.latest[i] = x
        self.last_seen[i] = t
        if not self._present[i]:
            self._present[i] = True
            self.events.append((float(t), i, "rejoin"))

    def update_rows(self, i0: int, xs: np.ndarray, t: float, mask: np.ndarray) -> None:
        """Slaves ``i0 … i0 + K − 1`` (0-based; a slave group's batch, ``xs`` (K, n)) reported
        at ``t``, the rows where ``mask`` holds (the others carried an older step)."""
        K = xs.shape[0]  # noqa: N806
        if not (0 <= i0 and i0 + K <= self.N) or xs.shape[1:] != (self.n,):
            raise ValueError(f"gateway: batch of slaves {i0}..{i0 + K - 1} with shape "
                             f"{xs.shape} does not fit N = {self.N}, n = {self.n}")
        rows = slice(i0, i0 + K)
        self.latest[rows][mask] = xs[mask]
        self.last_seen[rows][mask] = t
        back = mask & ~self._present[rows]
        for a in np.flatnonzero(back):
            self.events.append((float(t), int(i0 + a), "rejoin"))
        self._present[rows] |= mask

    def present(self, t: float) -> np.ndarray:
        """(N,) bool: slaves that reported within ``absent_after`` of ``t``; records
        transitions to absent in :attr:`events`."""
        now = (t - self.last_seen) <= self.absent_after
        for i in np.flatnonzero(self._present & ~now):
            self.events.append((float(t), int(i), "absent"))
        self._present = now
        return now.copy()

    def heartbeat_due(self, step: int, h_steps: int) -> bool:
        """True when h has passed since the last instant (``smms.laws.triggers.heartbeat_due``)."""
        return bool(heartbeat_due(step, self.last_instant_step, h_steps))

    def instant(self, t: float, step: int = 0) -> list[Forward]:
        """Perform a slave-side instant at time ``t`` (base step ``step``): the values to
        forward (one, or every present slave for ``all``; none if no slave is present)."""
        pres = self.present(t)
        idx = np.flatnonzero(pres)
        if idx.size == 0:
            self.skipped += 1
            return []
        if self.protocol == "all":
            chosen = [int(i) for i in idx]
        else:
            chosen = [self._pick(idx)]
        out = []
        for i in chosen:
            self.xhat[i] = self.latest[i]
            self.picks[i] += 1
            out.append(Forward(self.k, i, self.latest[i].copy(), float(t)))
        self.k += 1
        self.last_instant_step = int(step)
        return out

    def _pick(self, idx: np.ndarray) -> int:
        if self.protocol == "tod":
            return int(tod_pick_present(self.xhat, self.latest, self.Q, self._present))
        if self.protocol == "rr":
            i = int(rr_pick(self.k, self.N))
            present = np.zeros(self.N, dtype=bool)
            present[idx] = True
            while not present[i]:
                i = (i + 1) % self.N
            return i
        u = xorshift_uniform(self.rng, 0)
        return int(idx[min(int(u * idx.size), idx.size - 1)])

r"""The network: delay models, the delayed zero-order-hold channel (a ring buffer), and the
scheduling protocols of the slave-to-master channel.

==============  ====================  =====================================================
paper           code                  meaning
==============  ====================  =====================================================
T_m, T_s        ``DelayModel``        forward (master→slaves) / backward delay
d_j, p_j        ``bound``, ``rate``   delay bound and rate bound, 0 ≤ T ≤ d, Ṫ ≤ p < 1
                                      (Assumption 3)
η_i             ``eta``               held value minus current sample (eq. (greatest_error))
Q_i             ``Q``                 TOD weights (Definition 1); scalars, Q_i = q_i I
i*_k            ``pick``              the slave granted the channel at s_k (eq. (updating_x_sk))
==============  ====================  =====================================================

Delay kinds (``[network.forward]`` / ``[network.backward]``):

* ``none`` — T = 0;
* ``constant`` — T = ``value`` ≤ ``bound``;
* ``sine`` — T(t) = bound/2 · (1 + sin(2π t/period + phase)); rate bound π·bound/period < 1;
* ``random`` — a seeded piecewise-linear random walk in [0, bound] whose slope is redrawn
  uniformly in [−rate, rate] every ``interval`` seconds and reflected at 0 and ``bound``;
* ``trace`` — a CSV of (time, delay) rows, linearly interpolated, checked against bound and rate.

The engine evaluates delays through :func:`delay_at` with kind codes; ``random`` and
``trace`` become knot arrays (times, values) so both share one interpolation kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

DELAY_KINDS = ("none", "constant", "sine", "random", "trace")
D_NONE, D_CONSTANT, D_SINE, D_KNOTS = 0, 1, 2, 3

PROTOCOLS = ("tod", "rr", "random", "all")
P_TOD, P_RR, P_RANDOM, P_ALL = 0, 1, 2, 3


@dataclass(frozen=True)
class DelayModel:
    """A validated delay model of one channel.

    Attributes
    ----------
    kind : str
        One of :data:`DELAY_KINDS`.
    bound : float
        d, the bound of T (Assumption 3).
    rate : float
        p, the bound of Ṫ (Assumption 3), < 1.
    value, period, phase : float
        ``constant`` value; ``sine`` period and phase.
    knots_t, knots_v : ndarray
        Piecewise-linear knots for ``random`` and ``trace``.
    """

    kind: str = "none"
    bound: float = 0.0
    rate: float = 0.0
    value: float = 0.0
    period: float = 1.0
    phase: float = 0.0
    knots_t: np.ndarray = field(default_factory=lambda: np.zeros(1))
    knots_v: np.ndarray = field(default_factory=lambda: np.zeros(1))

    @property
    def code(self) -> int:
        return {"none": D_NONE, "constant": D_CONSTANT, "sine": D_SINE}.get(self.kind, D_KNOTS)

    def params(self) -> np.ndarray:
        """The kernel's parameter row ``[value, bound, period, phase]``."""
        return np.array([self.value, self.bound, self.period, self.phase])

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        """T(t), vectorised (for tests and plots; the engine uses :func:`delay_at`)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "none":
            return np.zeros_like(t)
        if self.kind == "constant":
            return np.full_like(t, self.value)
        if self.kind == "sine":
            return 0.5 * self.bound * (1.0 + np.sin(2.0 * np.pi * t / self.period + self.phase))
        return np.interp(t, self.knots_t, self.knots_v)


def random_walk_knots(bound: float, rate: float, interval: float, duration: float,
                      start: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Knots of a piecewise-linear random walk in [0, bound] with |slope| ≤ rate.

    Each segment's slope is drawn uniformly in [−rate, rate]; a knot that would leave
    [0, bound] is reflected back, which only shortens the segment, so the slope bound holds.
    """
    n = int(math.ceil(duration / interval)) + 2
    t = np.arange(n) * interval
    v = np.empty(n)
    v[0] = start
    slopes = rng.uniform(-rate, rate, size=n - 1)
    for k in range(1, n):
        y = v[k - 1] + slopes[k - 1] * interval
        if y < 0.0:
            y = -y
        if y > bound:
            y = 2.0 * bound - y
        v[k] = min(max(y, 0.0), bound)
    return t, v


def load_trace(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a (time, delay) CSV; a header line is allowed. Raises ValueError naming the file."""
    from smms.inputs import special_file

    why = special_file(path)
    if why is not None:
        raise ValueError(f"network trace file {path}: {why}")
    try:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2,
                          skiprows=_header_rows(path))
    except (OSError, ValueError) as exc:
        raise ValueError(f"network trace file {path}: cannot read: {exc}") from exc
    if data.shape[1] != 2 or data.shape[0] < 2:
        raise ValueError(f"network trace file {path}: need ≥ 2 rows of 'time,delay'")
    t, v = data[:, 0].copy(), data[:, 1].copy()
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise ValueError(f"network trace file {path}: non-finite values")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"network trace file {path}: times must be strictly increasing")
    if np.any(v < 0):
        raise ValueError(f"network trace file {path}: delays must be ≥ 0")
    return t, v


def _header_rows(path: Path) -> int:
    try:
        first = Path(path).read_text().lstrip().splitlines()[0]
    except (OSError, IndexError):
        return 0
    try:
        [float(s) for s in first.split(",")]
    except ValueError:
        return 1
    return 0


# --------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def delay_at(kind, par, kt, kv, kn, ptr, ch, t):
    """T(t) of channel ``ch``; ``ptr[ch]`` is a monotone cursor into the knots (t rises).

    ``par[ch] = [value, bound, period, phase]``; ``kt[ch, :kn[ch]]``, ``kv[ch, :kn[ch]]``.
    """
    if kind == D_NONE:
        return 0.0
    if kind == D_CONSTANT:
        return par[ch, 0]
    if kind == D_SINE:
        return 0.5 * par[ch, 1] * (1.0 + math.sin(2.0 * math.pi * t / par[ch, 2] + par[ch, 3]))
    n = kn[ch]
    k = ptr[ch]
    while k + 1 < n and kt[ch, k + 1] <= t:
        k += 1
    ptr[ch] = k
    if k + 1 >= n:
        return kv[ch, n - 1]
    w = (t - kt[ch, k]) / (kt[ch, k + 1] - kt[ch, k])
    if w < 0.0:
        w = 0.0
    return kv[ch, k] + w * (kv[ch, k + 1] - kv[ch, k])


@njit(cache=True, inline="always")
def xorshift_uniform(state, idx):
    """Uniform [0, 1) from a xorshift64* generator whose state lives in ``state[idx]``."""
    s = np.uint64(state[idx])
    s ^= s >> np.uint64(12)
    s ^= s << np.uint64(25)
    s ^= s >> np.uint64(27)
    state[idx] = np.int64(s)
    return float((s * np.uint64(2685821657736338717)) >> np.uint64(11)) / 9007199254740992.0


@njit(cache=True)
def tod_pick(eta, Q):  # noqa: N803
    """TOD (Definition 1): ``argmax_i η_iᵀ Q_i η_i`` with scalar Q_i; ties → lowest index.

    Parameters
    ----------
    eta : (N, n) array
    Q : (N,) array of positive weights

    Returns
    -------
    int
        0-based slave index.
    """
    best = -1.0
    pick = 0
    for i in range(eta.shape[0]):
        v = 0.0
        for j in range(eta.shape[1]):
            v += eta[i, j] * eta[i, j]
        v *= Q[i]
        if v > best:
            best = v
            pick = i
    return pick


@njit(cache=True)
def rr_pick(k, N):  # noqa: N803
    """Round-Robin: slave ``k mod N`` at the k-th slave-side instant (0-based)."""
    return k % N


@njit(cache=True, inline="always")
def protocol_pick(protocol, k, N, rng_state, rng_idx, eta, Q):  # noqa: N803
    """The slave (0-based) granted the channel at the k-th slave-side instant under
    ``protocol`` (TOD, RR or random; ``all`` sends every slave and picks none); one kernel
    for both engines. ``rng_state[rng_idx]`` is the random protocol's xorshift state."""
    if protocol == P_RR:
        return rr_pick(k, N)
    if protocol == P_RANDOM:
        return min(int(xorshift_uniform(rng_state, rng_idx) * N), N - 1)
    return tod_pick(eta, Q)


@njit(cache=True, inline="always")
def ring_push(buf_step, buf_slave, buf_val, ptrs, step, slave, val0, val1):
    """Append (send step, slave, value) to a ring buffer; ``ptrs = [head, tail]``.

    Returns False (and writes nothing) if the buffer is full of undelivered entries.
    """
    cap = buf_step.shape[0]
    if ptrs[0] - ptrs[1] >= cap:
        return False
    k = ptrs[0] % cap
    buf_step[k] = step
    buf_slave[k] = slave
    buf_val[k, 0] = val0
    buf_val[k, 1] = val1
    ptrs[0] += 1
    return True


@njit(cache=True, inline="always")
def ring_push_row(buf_step, buf_slave, buf_val, ptrs, step, slave, vals):
    """As :func:`ring_push` for a value of any length n (``vals`` (n,), ``buf_val`` (cap, n))."""
    cap = buf_step.shape[0]
    if ptrs[0] - ptrs[1] >= cap:
        return False
    k = ptrs[0] % cap
    buf_step[k] = step
    buf_slave[k] = slave
    for j in range(vals.shape[0]):
        buf_val[k, j] = vals[j]
    ptrs[0] += 1
    return True


@njit(cache=True, inline="always")
def ring_ready(buf_step, ptrs, cutoff):
    """Index of the next entry sent at or before step ``cutoff``, or −1 (delivery order)."""
    if ptrs[1] >= ptrs[0]:
        return -1
    k = ptrs[1] % buf_step.shape[0]
    if buf_step[k] <= cutoff:
        return k
    return -1

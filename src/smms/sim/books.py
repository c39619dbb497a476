r"""The network bookkeeping of a run, written once for both engines.

Both compiled loops (:mod:`smms.sim.engine`, planar2 in SIMD lanes; :mod:`smms.sim.chain_engine`,
any serial chain) keep the network and the books in the same arrays (:data:`Network`,
:data:`Books`) and differ only in where an agent's state lives. Each engine copies the samples
of a transmission instant out of its own layout — x_m into ``net.xbar_m``, every x_si into
``net.xbar_s`` — and calls :func:`master_send` / :func:`slave_instant`, which do the rest: the
protocol's pick, the held values, the ring buffers of the delayed channels, the picks, the
inter-event statistics and the event log. :func:`deliver` is the step start's delayed
zero-order hold.

==============  ==================  =====================================================
paper           code                meaning
==============  ==================  =====================================================
x̄_m             ``net.xbar_m``      the master's broadcast at its last send
x̄_si (sample)   ``net.xbar_s[i]``   slave i's sample at the current slave-side instant
x̂_si            ``net.xhat[i]``     slave i's held (last transmitted) value
η_i             ``net.eta[i]``      x̂_si − x̄_si (eq. (greatest_error))
Q_i             ``net.Q[i]``        TOD weights (Definition 1)
==============  ==================  =====================================================
"""

from __future__ import annotations

import math
from collections import namedtuple

from numba import njit

from smms.laws.network import (
    P_ALL,
    delay_at,
    protocol_pick,
    ring_push_row,
    ring_ready,
)
from smms.numerics import NO_REFCOUNT

# trigger-family state per agent (the ``trig`` array, (A, 2)): dynamic variables η
# run-wide codes of both engines
# trigger-family state per agent (the ``trig`` array, (A, 2)): dynamic variables η
TR_ETA_CONTROL, TR_ETA_COMM = 0, 1
SCHEME_ETC, SCHEME_ETCOM, SCHEME_PERIODIC = 0, 1, 2

#: The network of a run (any n): delay parameters and
#: knots of both channels, TOD weights, the master's broadcast x̄_m and its received hold, the
#: slaves' held values x̂ and samples x̄_s, the received holds and their sum (kept
#: incrementally), both channels' ring buffers (send step, slave, value; head/tail), picks, η.
Network = namedtuple("Network", [
    "dpar", "dkt", "dkv", "dkn", "Q", "xbar_m", "recv_m", "xhat", "xbar_s", "recv_hat",
    "recv_sum", "fbuf_step", "fbuf_slave", "fbuf_val", "fptr", "bbuf_step", "bbuf_slave",
    "bbuf_val", "bptr", "picks", "eta"])
#: Bookkeeping of a run: the int state ``ist`` (slots
#: ``S_*``), inter-event statistics (control per agent, forward, backward; columns ``ST_*``),
#: the event log, the decimated log, and the trigger families' dynamic variables (A, 2).
Books = namedtuple("Books", [
    "ist", "st_ctrl", "st_f", "st_b", "ev_t", "ev_agent", "ev_kind", "ev_slave", "log_idx",
    "log_t", "log_q", "log_dq", "log_x", "log_dx", "log_th", "log_tau", "log_sync",
    "log_sync_stats", "trig"])
SCHEMES = ("etc", "etcom", "periodic")
# int state
(S_STEP, S_LASTSLAVE, S_KSLAVE, S_FHEAD, S_FTAIL, S_BHEAD, S_BTAIL, S_NEV, S_PTRF, S_PTRB,
 S_STATUS, S_BADSTEP, S_BADAGENT, S_BADQTY, S_RNG, S_LOGROW) = range(16)
NISTATE = 16
STATUS_OK, STATUS_DIVERGED, STATUS_OVERFLOW = 0, 1, 2
# event kinds
EV_CONTROL, EV_FORWARD, EV_BACKWARD = 0, 1, 2
# channel statistics columns: [count, last_t, min, max, sum]
ST_COUNT, ST_LAST, ST_MIN, ST_MAX, ST_SUM = range(5)

# --------------------------------------------------------------------------- books
@njit(cache=True, inline="always")
def stat_add(st, row, t):
    """Update inter-event statistics [count, last, min, max, sum] of one agent / channel."""
    if st[row, ST_COUNT] > 0:
        d = t - st[row, ST_LAST]
        if d < st[row, ST_MIN]:
            st[row, ST_MIN] = d
        if d > st[row, ST_MAX]:
            st[row, ST_MAX] = d
        st[row, ST_SUM] += d
    st[row, ST_COUNT] += 1
    st[row, ST_LAST] = t


@njit(cache=True, inline="always")
def log_event(ev_t, ev_agent, ev_kind, ev_slave, ist, t, agent, kind, slave):
    n = ist[S_NEV]
    if n < ev_t.shape[0]:
        ev_t[n] = t
        ev_agent[n] = agent
        ev_kind[n] = kind
        ev_slave[n] = slave
    ist[S_NEV] = n + 1




# --------------------------------------------------------------------------- transmissions
@njit(**NO_REFCOUNT)
def master_send(net, bk, t, step):
    """The master broadcasts x̄_m (Algorithm 1: at k h; Algorithm 2: when ι′_m ≥ 0; eq.
    (updating_x_sk), master side). The engine has copied x_m into ``net.xbar_m``."""
    if not ring_push_row(net.fbuf_step, net.fbuf_slave, net.fbuf_val, net.fptr, step, 0,
                         net.xbar_m):
        return False
    stat_add(bk.st_f, 0, t)
    log_event(bk.ev_t, bk.ev_agent, bk.ev_kind, bk.ev_slave, bk.ist, t, 0, EV_FORWARD, -1)
    return True


@njit(**NO_REFCOUNT)
def slave_instant(net, bk, protocol, t, step):
    """A slave-side instant s_k: η_i = x̂_si − x̄_si for every slave, the protocol picks i*,
    x̂_si* ← x̄_si* is sent (eqs. (updating_x_sk), (weighting_matrices), (greatest_error)).
    The engine has copied every slave's sample x_si(s_k) into ``net.xbar_s``."""
    N, n = net.xhat.shape
    for i in range(N):
        for j in range(n):
            net.eta[i, j] = net.xhat[i, j] - net.xbar_s[i, j]
    kk = bk.ist[S_KSLAVE]
    if protocol == P_ALL:
        for i in range(N):
            for j in range(n):
                net.xhat[i, j] = net.xbar_s[i, j]
            if not ring_push_row(net.bbuf_step, net.bbuf_slave, net.bbuf_val, net.bptr, step, i,
                                 net.xhat[i]):
                return False
            net.picks[i] += 1
        pick = -2
    else:
        i = protocol_pick(protocol, kk, N, bk.ist, S_RNG, net.eta, net.Q)
        for j in range(n):
            net.xhat[i, j] = net.xbar_s[i, j]
        if not ring_push_row(net.bbuf_step, net.bbuf_slave, net.bbuf_val, net.bptr, step, i,
                             net.xhat[i]):
            return False
        net.picks[i] += 1
        pick = i + 1
    bk.ist[S_KSLAVE] = kk + 1
    bk.ist[S_LASTSLAVE] = step
    stat_add(bk.st_b, 0, t)
    log_event(bk.ev_t, bk.ev_agent, bk.ev_kind, bk.ev_slave, bk.ist, t,
              pick if pick > 0 else -1, EV_BACKWARD, pick)
    return True


# --------------------------------------------------------------------------- deliveries
# with reference counting: it hands a slice of ``ist`` to delay_at (compiled with it), which
# crashes when the slice is made in refcount-free code
@njit(cache=True)
def deliver(dkf, dkb, dt, net, bk, n, t):
    """Step start (any n): evaluate both delays and deliver what has arrived (the delayed
    zero-order hold, DESIGN §1); the master's received mean is kept incrementally (O(1) per
    arrival). ``dkf``, ``dkb``: the channels' delay kind codes."""
    tol = 1e-9
    Tf = delay_at(dkf, net.dpar, net.dkt, net.dkv, net.dkn, bk.ist[S_PTRF:S_PTRF + 2], 0, t)
    Tb = delay_at(dkb, net.dpar, net.dkt, net.dkv, net.dkn, bk.ist[S_PTRF:S_PTRF + 2], 1, t)
    cut_f = math.floor(n - Tf / dt + tol)
    cut_b = math.floor(n - Tb / dt + tol)
    nq = net.recv_m.shape[0]
    while True:
        kf = ring_ready(net.fbuf_step, net.fptr, cut_f)
        if kf < 0:
            break
        for j in range(nq):
            net.recv_m[j] = net.fbuf_val[kf, j]
        net.fptr[1] += 1
    while True:
        kb = ring_ready(net.bbuf_step, net.bptr, cut_b)
        if kb < 0:
            break
        i = net.bbuf_slave[kb]
        for j in range(nq):
            net.recv_sum[j] += net.bbuf_val[kb, j] - net.recv_hat[i, j]
            net.recv_hat[i, j] = net.bbuf_val[kb, j]
        net.bptr[1] += 1



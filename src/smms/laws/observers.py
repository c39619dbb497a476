r"""Virtual systems (velocity-free observers) of the master and the slaves.

=====================  ==============================  =========================================
paper                  code                            meaning
=====================  ==============================  =========================================
x_z, ẋ_z               ``x``, ``dx``                   virtual-system state of agent z
α_z, κ_z, β_z          ``alpha``, ``kappa``, ``beta``  damping, coupling to the own robot, to the
                                                       remote side
x̂_si^recv(t)           ``recv``                        delayed ZOH of the slaves' held values
x̄_m^recv(t)            ``recv``                        delayed ZOH of the master broadcast
γ_i                    ``offset``                      formation offset of slave i
=====================  ==============================  =========================================

Master (paper eq. (virtual_m_c))::

    ẍ_m = −α_m ẋ_m − κ_m (x_m − q_m) − β_m (x_m − (1/N) Σ_i x̂_si^recv)

Slave i (paper eq. (virtual_si_c)), with x̌_si = x_si − γ_i::

    ẍ_si = −α_si ẋ_si − κ_si (x_si − q_si) − β_si (x̌_si − x̄_m^recv)

The observer's κ is the controller's κ (the proof of Theorem 1 needs them equal). Both reduce to
one kernel: the master's "target" is the received mean, a slave's is x̄_m^recv + γ_i.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def observer_accel(x, dx, q, target, alpha, kappa, beta):
    """ẍ of one joint of one virtual system: ``−α ẋ − κ (x − q) − β (x − target)``.

    References
    ----------
    Paper eqs. (virtual_m_c) (master: target = mean of received slave values) and
    (virtual_si_c) (slave i: target = received master value + γ_i).
    """
    return -alpha * dx - kappa * (x - q) - beta * (x - target)


@njit(cache=True)
def observer_accels(x, dx, q, target, alpha, kappa, beta):
    """Batched :func:`observer_accel`: arrays (A, n), per-agent gains (A,) → ẍ (A, n)."""
    A, n = x.shape
    out = np.empty((A, n))
    for k in range(A):
        for j in range(n):
            out[k, j] = observer_accel(x[k, j], dx[k, j], q[k, j], target[k, j],
                                       alpha[k], kappa[k], beta[k])
    return out

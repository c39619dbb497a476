r"""Trigger guards: the control trigger ι (Algorithm 1), the communication trigger ι′
(Algorithm 2), periodic instants and the heartbeat.

A trigger is a guard (these functions) plus a reset (done by the engine, which owns the state).

==================  ====================  ==================================================
paper               code                  meaning
==================  ====================  ==================================================
ρ_z                 ``rho``               ``Yθ̂ − (Yθ̂)(t_k)`` (eq. (Y_error))
ε_z                 ``eps_r``             ``r − r(t_k)`` (eq. (s_error))
γ_z, ε_z, ν_z       ``sigma``, ``epsilon``, ``nu``   control-trigger constants
δ_z                 ``delta``             ``x − x̄`` (eq. (delta))
c_z, ε′_z, ν′_z     ``c``, ``epsilon_c``, ``nu_c``   communication-trigger constants
p_z                 ``p``                 delay-rate bound of the agent's channel
==================  ====================  ==================================================
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def control_trigger_part(rho_norm, eps_norm, r_norm, kappa, sigma):
    """The state-dependent part of ι_z: ``|ρ_z| + κ_z |ε_z| − (σ_z/2) |r_z|``."""
    return rho_norm + kappa * eps_norm - 0.5 * sigma * r_norm


@njit(cache=True, inline="always")
def control_trigger(part, epsilon, decay):
    """ι_z = |ρ_z| + κ_z |ε_z| − (σ_z/2) |r_z| − ε_z e^{−ν_z t}; update τ when ι_z ≥ 0.

    ``part`` is :func:`control_trigger_part` and ``decay`` is e^{−ν_z t} (the engine computes
    the part for all agents in its vectorized pass and the decay once per step).

    References
    ----------
    Paper eqs. (eq:event_iota1) and (eq:event1). Theorem 1 needs κ_z > σ_z.
    """
    return part - epsilon * decay


@njit(cache=True, inline="always")
def comm_threshold(c, p, beta_m, epsilon_c, nu_c, dx_sq, t):
    """Right-hand side of ι′_z ≥ 0: ``(2 c (1 − p)/β_m) |ẋ|² + ε′ e^{−ν′ t}``.

    The paper's trigger definition (eq. (triggering condition)) writes β_z; its proof of
    Theorem 2 uses β_m for the slaves too. We follow the proof: pass β_m for every agent.
    """
    return 2.0 * c * (1.0 - p) / beta_m * dx_sq + epsilon_c * math.exp(-nu_c * t)


@njit(cache=True, inline="always")
def comm_trigger(delta_sq, c, p, beta_m, epsilon_c, nu_c, dx_sq, t):
    """ι′_z = |δ_z|² − (2 c_z (1 − p_z)/β_m) |ẋ_z|² − ε′_z e^{−ν′_z t}; transmit when ≥ 0.

    References
    ----------
    Paper eqs. (eq:event_iota2), (eq:triggering condition), (eq:delta).
    """
    return delta_sq - comm_threshold(c, p, beta_m, epsilon_c, nu_c, dx_sq, t)


@njit(cache=True, inline="always")
def periodic_due(step, h_steps):
    """True at the step ends that are periodic instants k·h (step counts step ends, from 1)."""
    return step % h_steps == 0


@njit(cache=True, inline="always")
def heartbeat_due(step, last_step, h_steps):
    """True when h has passed since the last slave-side instant (keeps Assumption 2)."""
    return step - last_step >= h_steps


# --------------------------------------------------------------------------- trigger families
#: ``trigger.kind`` (control trigger ι, Algorithm 1) and ``trigger.comm_kind`` (communication
#: triggers ι′, Algorithm 2); see ``docs/semantics.md`` for the equations and references
TRIGGER_KINDS = ("paper", "dynamic", "mixed", "regularized")
TK_PAPER, TK_DYNAMIC, TK_MIXED, TK_REGULARIZED = range(4)
#: parameter columns of one family (control or communication)
TP_FLOOR, TP_TAU_MIN, TP_LAMBDA, TP_THETA = range(4)
NTP = 4


@njit(cache=True, inline="always")
def family_event(kind, iota, t, t_last, eta, par, dt):
    """One step-end check of a trigger family; returns ``(event, η after the step)``.

    ``iota`` is the paper's static guard (ι_z of eq. (eq:event_iota1) or ι′_z of eq.
    (eq:event_iota2), an event when ≥ 0), ``t_last`` the time of the last event on this agent
    and channel, ``eta`` the dynamic variable, ``par`` = (floor, τ_min, λ_η, θ_η):

    * ``paper``: ι ≥ 0;
    * ``mixed``: ι − floor ≥ 0 (an absolute floor: events stop once the guard stays below it;
      practical synchronization);
    * ``regularized``: ι ≥ 0 and t − t_last ≥ τ_min (time regularization: every inter-event
      time ≥ τ_min);
    * ``dynamic`` (Girard 2015): with g = −ι (≥ 0 while the static guard is quiet), an event
      when η + θ_η g ≤ 0, and η̇ = −λ_η η + g integrated by explicit Euler over the step
      (η clamped at 0; η(0) = 0), so events wait until the accumulated slack is used up.

    References
    ----------
    A. Girard, "Dynamic triggering mechanisms for event-triggered control", IEEE TAC 60(7),
    2015; D. P. Borgers and W. P. M. H. Heemels, "Event-separation properties of
    event-triggered control systems", IEEE TAC 59(10), 2014 (time regularization).
    """
    if kind == TK_PAPER:
        return iota >= 0.0, eta
    if kind == TK_MIXED:
        return iota - par[TP_FLOOR] >= 0.0, eta
    if kind == TK_REGULARIZED:
        return iota >= 0.0 and t - t_last >= par[TP_TAU_MIN] - 1e-12, eta
    g = -iota
    event = eta + par[TP_THETA] * g <= 0.0
    nxt = eta + dt * (-par[TP_LAMBDA] * eta + g)
    return event, nxt if nxt > 0.0 else 0.0

"""The per-concept kernels that the engine composes and a live node would call directly:
observer, controller, adaptation law and triggers, checked against the paper's formulas
written out here with the explicit regressor matrix Y of planar2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smms.laws.control import adaptation_rates, control_torques
from smms.laws.observers import observer_accels
from smms.laws.triggers import (
    comm_trigger,
    control_trigger,
    control_trigger_part,
    heartbeat_due,
    periodic_due,
)
from smms.robots.planar2 import regressor

finite = st.floats(-3.0, 3.0, allow_nan=False)


def _agents(data, A):
    arr = lambda m: np.array(data.draw(st.lists(st.lists(finite, min_size=m, max_size=m),  # noqa: E731
                                                min_size=A, max_size=A)))
    return arr(2), arr(2), arr(2), arr(2), arr(5)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 4), st.data())
def test_controller_and_adaptation_match_the_paper(A, data):
    """τ = −κ r − Y(q, q̇, λ(q̇ − ẋ), λe) θ̂ and θ̂̇ = Γ Yᵀ r (eq. (tol_c)/(tol_event))."""
    q, dq, x, dx, th = _agents(data, A)
    lam = np.full(A, 1.5)
    kappa = np.full(A, 5.0)
    Gamma = np.full(A, 0.7)
    g = 9.81
    e = q - x
    r = dq + lam[:, None] * e
    Y = regressor(q, dq, lam[:, None] * (dq - dx), lam[:, None] * e, g)
    tau = -kappa[:, None] * r - np.einsum("aij,aj->ai", Y, th)
    np.testing.assert_allclose(control_torques(th, q, dq, x, dx, lam, kappa, g), tau,
                               rtol=1e-12, atol=1e-12)
    rate = Gamma[:, None] * np.einsum("aij,ai->aj", Y, r)
    np.testing.assert_allclose(adaptation_rates(q, dq, x, dx, lam, Gamma, g), rate,
                               rtol=1e-12, atol=1e-12)


def test_observer_matches_eqs_virtual_m_c_and_virtual_si_c():
    rng = np.random.default_rng(1)
    x, dx, q, tgt = (rng.normal(size=(4, 2)) for _ in range(4))
    alpha, kappa, beta = np.array([8.0, 6, 7, 9]), np.full(4, 5.0), np.array([4.0, 3, 2, 1])
    want = -alpha[:, None] * dx - kappa[:, None] * (x - q) - beta[:, None] * (x - tgt)
    np.testing.assert_allclose(observer_accels(x, dx, q, tgt, alpha, kappa, beta), want)


def test_control_trigger_eq_event_iota1():
    part = control_trigger_part(0.3, 0.1, 0.8, 5.0, 0.8)
    assert part == pytest.approx(0.3 + 5.0 * 0.1 - 0.4 * 0.8)
    assert control_trigger(part, 0.05, math.exp(-0.2 * 3.0)) == pytest.approx(
        part - 0.05 * math.exp(-0.6))


def test_comm_trigger_uses_beta_m_and_rate_bound():
    # |δ|² − (2c(1 − p)/β_m)|ẋ|² − ε′e^{−ν′t}, eq. (triggering condition) with β_m (proof)
    v = comm_trigger(0.04, 0.3, 0.1, 4.0, 1e-4, 0.2, 0.5, 2.0)
    assert v == pytest.approx(0.04 - 2 * 0.3 * 0.9 / 4.0 * 0.5 - 1e-4 * math.exp(-0.4))


def test_periodic_and_heartbeat_instants():
    assert [s for s in range(1, 61) if periodic_due(s, 20)] == [20, 40, 60]
    assert not heartbeat_due(19, 0, 20) and heartbeat_due(20, 0, 20)

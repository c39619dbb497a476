"""Tests of the 2-DOF planar arm model (``smms.robots.planar2``).

Two groups:

* cross-checks against Pinocchio (an independent rigid-body-dynamics library): the same arm
  is built by hand with ``pin.Model()`` and M, G, C q̇, inverse/forward dynamics and the
  regressor are compared at seeded random states for several parameter sets;
* hypothesis property tests of the Euler-Lagrange structure (P1, P2, P6), the θ formulas,
  batched-vs-scalar agreement and the model protocol / registry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smms.robots import Planar2, RobotModel, get_model
from smms.robots import planar2 as p2

pin = pytest.importorskip("pinocchio")

RTOL = 1e-10

# (physical parameters, gravity): several arms, with and without gravity
PARAM_SETS = [
    (dict(m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=0.5, I1=1.0 / 12, I2=1.0 / 12), 9.81),
    (dict(m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=0.5, I1=1.0 / 12, I2=1.0 / 12), 0.0),
    (dict(m1=2.3, m2=0.7, l1=0.8, lc1=0.31, lc2=0.42, I1=0.05, I2=0.013), 9.81),
    (dict(m1=0.4, m2=3.1, l1=1.7, lc1=1.1, lc2=0.2, I1=0.3, I2=0.002), 9.81),
    (dict(m1=5.0, m2=0.2, l1=0.3, lc1=0.05, lc2=0.9, I1=0.001, I2=0.4), 0.0),
    (dict(m1=1.5, m2=1.2, l1=0.6, lc1=0.3, lc2=0.35, I1=0.02, I2=0.015), 3.7),
]
PARAM_IDS = [f"set{i}-g{g}" for i, (_, g) in enumerate(PARAM_SETS)]
N_STATES = 25


# --------------------------------------------------------------------------- helpers
def build_pin_arm(prm: dict[str, float], g: float):
    """The planar arm built by hand in Pinocchio.

    Two revolute joints about z; joint 2 sits at l1 along link 1's x axis; link i has its COM
    at lc_i along its x axis, mass m_i and rotational inertia I_i about z through the COM;
    gravity is −g ŷ. With the zero configuration along +x, q1 is measured from the horizontal
    and q2 relative to link 1, as in the module docstring.
    """
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    # the x/y rotational inertias do not affect z-axis torques; any valid value will do
    in1 = np.diag([prm["I1"], prm["I1"], prm["I1"]])
    model.appendBodyToJoint(j1, pin.Inertia(prm["m1"], np.array([prm["lc1"], 0.0, 0.0]), in1),
                            pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRZ(),
                        pin.SE3(np.eye(3), np.array([prm["l1"], 0.0, 0.0])), "joint2")
    in2 = np.diag([prm["I2"], prm["I2"], prm["I2"]])
    model.appendBodyToJoint(j2, pin.Inertia(prm["m2"], np.array([prm["lc2"], 0.0, 0.0]), in2),
                            pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -g, 0.0])
    return model, model.createData()


def pin_dynamic_parameters(model) -> np.ndarray:
    """Pinocchio's 10 inertial parameters per body, stacked (20,)."""
    return np.concatenate([model.inertias[j].toDynamicParameters() for j in (1, 2)])


def random_states(seed: int, n: int = N_STATES):
    """Seeded (q, q̇, q̈) triples; angles over several turns, moderate rates."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2 * math.pi, 2 * math.pi, size=(n, 2))
    dq = rng.uniform(-3.0, 3.0, size=(n, 2))
    ddq = rng.uniform(-5.0, 5.0, size=(n, 2))
    return q, dq, ddq


def close(actual, desired, scale=1.0, rtol=RTOL):
    """Relative-ish comparison: rtol on each entry plus rtol · scale absolute slack."""
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=rtol * scale)


MODEL = Planar2()


# --------------------------------------------------------------------------- Pinocchio
@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_mass_matches_pinocchio_crba(prm, g):
    """M(q) equals Pinocchio's CRBA (upper triangle symmetrised). Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    q, _, _ = random_states(1)
    M = MODEL.mass(np.tile(th, (len(q), 1)), q)
    for k in range(len(q)):
        Mp = pin.crba(model, data, q[k]).copy()
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        close(M[k], Mp, scale=np.abs(Mp).max())


@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_gravity_matches_pinocchio_rnea(prm, g):
    """G(q) equals Pinocchio's rnea(q, 0, 0). Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    q, _, _ = random_states(2)
    G = MODEL.gravity(np.tile(th, (len(q), 1)), q, g)
    scale = max(g, 1.0) * (prm["m1"] + prm["m2"]) * prm["l1"]
    for k in range(len(q)):
        Gp = pin.rnea(model, data, q[k], np.zeros(2), np.zeros(2))
        close(G[k], Gp, scale=scale)
    if g == 0.0:
        assert np.all(G == 0.0)


@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_inverse_dynamics_matches_pinocchio_rnea(prm, g):
    """M q̈ + C q̇ + G equals Pinocchio's rnea(q, q̇, q̈). Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    q, dq, ddq = random_states(3)
    ths = np.tile(th, (len(q), 1))
    M, C, G = MODEL.mass(ths, q), MODEL.coriolis(ths, q, dq), MODEL.gravity(ths, q, g)
    tau = np.einsum("kij,kj->ki", M, ddq) + np.einsum("kij,kj->ki", C, dq) + G
    for k in range(len(q)):
        tp = pin.rnea(model, data, q[k], dq[k], ddq[k])
        close(tau[k], tp, scale=np.abs(tp).max() + 1.0)


@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_coriolis_times_dq_matches_pinocchio(prm, g):
    """C(q, q̇) q̇ equals Pinocchio's rnea(q, q̇, 0) − rnea(q, 0, 0). Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    q, dq, _ = random_states(4)
    C = MODEL.coriolis(np.tile(th, (len(q), 1)), q, dq)
    Cdq = np.einsum("kij,kj->ki", C, dq)
    zero = np.zeros(2)
    for k in range(len(q)):
        ref = (pin.rnea(model, data, q[k], dq[k], zero)
               - pin.rnea(model, data, q[k], zero, zero))
        # also against Pinocchio's own nonLinearEffects − gravity
        nle = pin.nonLinearEffects(model, data, q[k], dq[k]) \
            - pin.computeGeneralizedGravity(model, data, q[k])
        scale = np.abs(ref).max() + 1.0
        close(Cdq[k], ref, scale=scale)
        close(Cdq[k], nle, scale=scale)


@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_forward_dynamics_matches_pinocchio_aba(prm, g):
    """forward_dynamics(u) equals Pinocchio's aba(q, q̇, u). Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    q, dq, _ = random_states(5)
    rng = np.random.default_rng(55)
    u = rng.uniform(-20.0, 20.0, size=q.shape)
    acc = MODEL.forward_dynamics(np.tile(th, (len(q), 1)), q, dq, u, g)
    for k in range(len(q)):
        ap = pin.aba(model, data, q[k], dq[k], u[k])
        # M can be ill-conditioned for some parameter sets; scale the tolerance accordingly
        Mp = pin.crba(model, data, q[k])
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        close(acc[k], ap, scale=(np.abs(ap).max() + 1.0) * np.linalg.cond(Mp))
        # and the scalar kernel agrees
        a0, a1 = p2.forward_dynamics_1(th, q[k, 0], q[k, 1], dq[k, 0], dq[k, 1],
                                       u[k, 0], u[k, 1], g)
        close(np.array([a0, a1]), ap, scale=(np.abs(ap).max() + 1.0) * np.linalg.cond(Mp))


@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_regressor_matches_pinocchio(prm, g):
    """Y(q, q̇, q̈, q̇) θ + 2G = rnea(q, q̇, q̈) (P6 writes −G), and Y(q, q̇, a, b) θ = M a + C b − G
    for independent a, b with M, C, G from Pinocchio (crba, computeCoriolisMatrix, rnea).
    Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    q, dq, ddq = random_states(6)
    rng = np.random.default_rng(66)
    a = rng.uniform(-5.0, 5.0, size=q.shape)
    b = rng.uniform(-3.0, 3.0, size=q.shape)
    Y = MODEL.regressor(q, dq, ddq, dq, g)
    assert Y.shape == (len(q), 2, 5)
    Yab = MODEL.regressor(q, dq, a, b, g)
    zero = np.zeros(2)
    for k in range(len(q)):
        tp = pin.rnea(model, data, q[k], dq[k], ddq[k])
        Gp = pin.rnea(model, data, q[k], zero, zero)
        scale = np.abs(tp).max() + 1.0
        close(Y[k] @ th + 2.0 * Gp, tp, scale=scale)
        # flipping the sign of g flips the sign of G in Y: Y(…, −g) θ = M q̈ + C q̇ + G
        Yneg = MODEL.regressor(q[k], dq[k], ddq[k], dq[k], -g)[0]
        close(Yneg @ th, tp, scale=scale)
        # general a, b: M a + C b − G with M, C from Pinocchio (crba, computeCoriolisMatrix)
        Mp = pin.crba(model, data, q[k]).copy()
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        Cp = pin.computeCoriolisMatrix(model, data, q[k], dq[k]).copy()
        ref = Mp @ a[k] + Cp @ b[k] - Gp
        close(Yab[k] @ th, ref, scale=np.abs(ref).max() + 1.0)


def christoffel_from_pinocchio(model, data, q, dq):
    """C(q, q̇) from the Christoffel symbols of Pinocchio's M(q): ∂M/∂q_i by a 4th-order
    central stencil on pin.crba (truncation ~h⁴, round-off ~1e-16/h; both ≪ 1e-10)."""
    n = 2
    h = 1e-3
    dM = np.empty((n, n, n))  # dM[i] = ∂M/∂q_i
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        Ms = []
        for s in (2, 1, -1, -2):
            Mi = pin.crba(model, data, q + s * e).copy()
            Ms.append(np.triu(Mi) + np.triu(Mi, 1).T)
        dM[i] = (-Ms[0] + 8 * Ms[1] - 8 * Ms[2] + Ms[3]) / (12 * h)
    C = np.zeros((n, n))
    for k in range(n):
        for j in range(n):
            C[k, j] = sum(0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * dq[i]
                          for i in range(n))
    return C


@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_coriolis_matrix_matches_pinocchio(prm, g):
    """The full matrix C(q, q̇) equals Pinocchio's computeCoriolisMatrix (built so that Ṁ − 2C
    is skew) and the Christoffel-symbol matrix of Pinocchio's crba M(q). Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    q, dq, _ = random_states(7)
    C = MODEL.coriolis(np.tile(th, (len(q), 1)), q, dq)
    for k in range(len(q)):
        Cp = pin.computeCoriolisMatrix(model, data, q[k], dq[k]).copy()
        close(C[k], Cp, scale=np.abs(Cp).max() + 1.0)
        close(C[k], christoffel_from_pinocchio(model, data, q[k], dq[k]),
              scale=np.abs(Cp).max() + 1.0, rtol=1e-9)


@pytest.mark.parametrize(("prm", "g"), PARAM_SETS, ids=PARAM_IDS)
def test_torque_regressor_matches_pinocchio(prm, g):
    """Y(q, q̇, q̈, q̇; −g) θ (i.e. with the G sign fixed to +G) equals Pinocchio's
    computeJointTorqueRegressor(q, q̇, q̈) @ π, π the 10 inertial parameters per link; and θ is
    the linear image of π given l1. Reference: Pinocchio."""
    model, data = build_pin_arm(prm, g)
    th = MODEL.theta(prm)
    pi = pin_dynamic_parameters(model)
    # π per body: [m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] about the joint origin
    l1 = prm["l1"]
    th_from_pi = np.array([
        pi[9] + pi[19] + l1**2 * pi[10],
        l1 * pi[11],
        pi[19],
        pi[1] + l1 * pi[10],
        pi[11],
    ])
    close(th, th_from_pi, scale=np.abs(th).max())
    q, dq, ddq = random_states(8)
    Y = MODEL.regressor(q, dq, ddq, dq, g)
    G = MODEL.gravity(np.tile(th, (len(q), 1)), q, g)
    for k in range(len(q)):
        Yp = pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k]).copy()
        assert Yp.shape == (2, 20)
        ref = Yp @ pi
        scale = np.abs(ref).max() + 1.0
        close(Y[k] @ th + 2.0 * G[k], ref, scale=scale)
        Yneg = MODEL.regressor(q[k], dq[k], ddq[k], dq[k], -g)[0]
        close(Yneg @ th, ref, scale=scale)
        # Column by column: Pinocchio's regressor restricted to the planar-relevant parameters
        # (m, m cx, Izz of each body) maps onto ours through ∂θ/∂π.
        P = np.zeros((5, 20))
        P[0, 9], P[0, 19], P[0, 10] = 1.0, 1.0, l1**2
        P[1, 11] = l1
        P[2, 19] = 1.0
        P[3, 1], P[3, 10] = 1.0, l1
        P[4, 11] = 1.0
        cols = [0, 1, 9, 10, 11, 19]
        close((Yneg @ P)[:, cols], Yp[:, cols], scale=np.abs(Yp).max() + 1.0)


# --------------------------------------------------------------------------- hypothesis
finite = dict(allow_nan=False, allow_infinity=False)
angle = st.floats(-10.0, 10.0, **finite)
rate = st.floats(-5.0, 5.0, **finite)
accel = st.floats(-20.0, 20.0, **finite)
grav = st.sampled_from([0.0, 9.81, 1.62, 3.71])
pair = st.tuples


@st.composite
def physical(draw):
    l1 = draw(st.floats(0.1, 2.0, **finite))
    return dict(
        m1=draw(st.floats(0.1, 10.0, **finite)),
        m2=draw(st.floats(0.1, 10.0, **finite)),
        l1=l1,
        lc1=draw(st.floats(0.0, 1.0, **finite)) * l1,
        lc2=draw(st.floats(0.01, 2.0, **finite)),
        I1=draw(st.floats(1e-3, 1.0, **finite)),
        I2=draw(st.floats(1e-3, 1.0, **finite)),
    )


HSET = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


@HSET
@given(prm=physical(), q=pair(angle, angle))
def test_mass_symmetric_positive_definite(prm, q):
    """P1: M(q) is symmetric positive definite."""
    th = MODEL.theta(prm)
    M = MODEL.mass(th, np.array(q))[0]
    assert M[0, 1] == M[1, 0]
    ev = np.linalg.eigvalsh(M)
    assert ev.min() > 0.0
    # a physical lower bound: det M = θ1θ3 − θ3² − θ2² cos² q2 ≥ (I1 + m1 lc1²) I2 … > 0
    assert np.linalg.det(M) > 0.0


@HSET
@given(prm=physical(), q=pair(angle, angle), dq=pair(rate, rate))
def test_mdot_minus_2c_skew(prm, q, dq):
    """P2: Ṁ − 2C is skew-symmetric, Ṁ = d/dt M(q(t)) by central differences along q̇."""
    th = MODEL.theta(prm)
    q, dq = np.array(q), np.array(dq)
    h = 1e-5
    Mdot = (MODEL.mass(th, q + h * dq)[0] - MODEL.mass(th, q - h * dq)[0]) / (2 * h)
    C = MODEL.coriolis(th, q, dq)[0]
    N = Mdot - 2.0 * C
    tol = 1e-6 * (np.abs(th).max() * (np.abs(dq).max() + 1.0))
    np.testing.assert_allclose(N + N.T, 0.0, atol=tol)
    # and Ṁ = C + Cᵀ
    np.testing.assert_allclose(Mdot, C + C.T, atol=tol)


@HSET
@given(prm=physical(), g=grav, q=pair(angle, angle), dq=pair(rate, rate),
       a=pair(accel, accel), b=pair(rate, rate))
def test_regressor_identity(prm, g, q, dq, a, b):
    """P6: Y(q, q̇, a, b) θ = M a + C b − G for arbitrary a, b."""
    th = MODEL.theta(prm)
    q, dq, a, b = map(np.array, (q, dq, a, b))
    M = MODEL.mass(th, q)[0]
    C = MODEL.coriolis(th, q, dq)[0]
    G = MODEL.gravity(th, q, g)[0]
    Y = MODEL.regressor(q, dq, a, b, g)[0]
    ref = M @ a + C @ b - G
    scale = np.abs(th).max() * (np.abs(a).max() + np.abs(dq).max() * np.abs(b).max() + g + 1)
    np.testing.assert_allclose(Y @ th, ref, rtol=1e-12, atol=1e-12 * scale)
    y0, y1 = p2.regressor_theta_1(th, q[0], q[1], dq[0], dq[1], a[0], a[1], b[0], b[1], g)
    np.testing.assert_allclose([y0, y1], Y @ th, rtol=1e-12, atol=1e-12 * scale)
    # regressor is independent of θ; it is linear in (a, b) pieces and g
    Y0 = MODEL.regressor(q, dq, a, b, 0.0)[0]
    assert np.all(Y0[:, 3:] == 0.0)


@HSET
@given(prm=physical())
def test_theta_closed_form(prm):
    """θ matches the closed-form formulas of the module docstring (P6)."""
    m1, m2, l1, lc1, lc2, I1, I2 = (prm[k] for k in p2.PHYSICAL_KEYS)
    expected = np.array([
        m1 * lc1**2 + m2 * (l1**2 + lc2**2) + I1 + I2,
        m2 * l1 * lc2,
        m2 * lc2**2 + I2,
        m1 * lc1 + m2 * l1,
        m2 * lc2,
    ])
    th = MODEL.theta(prm)
    assert th.shape == (p2.N_PARAMS,)
    np.testing.assert_allclose(th, expected, rtol=1e-14)
    np.testing.assert_array_equal(th, p2.theta_from_physical(**prm))
    # structure: θ1 ≥ θ3 + θ2·(…) and θ1 θ3 > θ2² (M positive definite at every q2)
    assert th[0] * th[2] > th[1] ** 2
    # keys not in a different order: theta reads by name
    assert np.array_equal(MODEL.theta(dict(reversed(list(prm.items())))), th)


@st.composite
def batch(draw, cols, lo, hi, agents):
    flat = draw(st.lists(st.floats(lo, hi, **finite), min_size=agents * cols,
                         max_size=agents * cols))
    return np.array(flat).reshape(agents, cols)


@st.composite
def batched_case(draw):
    A = draw(st.integers(1, 5))
    ths = np.stack([MODEL.theta(draw(physical())) for _ in range(A)])
    return dict(
        th=ths,
        q=draw(batch(2, -10.0, 10.0, A)),
        dq=draw(batch(2, -5.0, 5.0, A)),
        a=draw(batch(2, -20.0, 20.0, A)),
        b=draw(batch(2, -5.0, 5.0, A)),
        u=draw(batch(2, -50.0, 50.0, A)),
        r=draw(batch(2, -5.0, 5.0, A)),
        g=draw(grav),
    )


@HSET
@given(case=batched_case())
def test_batched_agree_with_scalar_kernels(case):
    """The batched kernels agree with the scalar ``*_1`` kernels agent by agent, and
    ``regressor_transpose_1`` equals Yᵀ r."""
    th, q, dq, a, b, u, r, g = (case[k] for k in ("th", "q", "dq", "a", "b", "u", "r", "g"))
    M = p2.mass(th, q)
    C = p2.coriolis(th, q, dq)
    G = p2.gravity(th, q, g)
    Y = p2.regressor(q, dq, a, b, g)
    F = p2.forward_dynamics(th, q, dq, u, g)
    for k in range(len(q)):
        m11, m12, m22 = p2.mass_1(th[k], q[k, 0], q[k, 1])
        assert np.array_equal(M[k], [[m11, m12], [m12, m22]])
        c = p2.coriolis_times_1(th[k], q[k, 1], dq[k, 0], dq[k, 1], b[k, 0], b[k, 1])
        np.testing.assert_allclose(c, C[k] @ b[k], rtol=1e-12, atol=1e-12 * (th[k].max() + 1))
        assert np.array_equal(G[k], p2.gravity_1(th[k], q[k, 0], q[k, 1], g))
        assert np.array_equal(F[k], p2.forward_dynamics_1(th[k], q[k, 0], q[k, 1], dq[k, 0],
                                                          dq[k, 1], u[k, 0], u[k, 1], g))
        # forward dynamics inverts the dynamics: M q̈ + C q̇ + G = u
        resid = M[k] @ F[k] + C[k] @ dq[k] + G[k] - u[k]
        assert np.abs(resid).max() <= 1e-8 * (np.abs(u[k]).max() + th[k].max() * 100)
        Yk = np.empty((2, 5))
        p2.regressor_into_1(q[k, 0], q[k, 1], dq[k, 0], dq[k, 1], a[k, 0], a[k, 1],
                            b[k, 0], b[k, 1], g, Yk)
        assert np.array_equal(Y[k], Yk)
        yt = p2.regressor_theta_1(th[k], q[k, 0], q[k, 1], dq[k, 0], dq[k, 1], a[k, 0], a[k, 1],
                                  b[k, 0], b[k, 1], g)
        scale = np.abs(Yk).max() * np.abs(th[k]).max() + 1.0
        np.testing.assert_allclose(yt, Yk @ th[k], rtol=1e-12, atol=1e-12 * scale)
        out = np.full(5, np.nan)
        p2.regressor_transpose_1(q[k, 0], q[k, 1], dq[k, 0], dq[k, 1], a[k, 0], a[k, 1],
                                 b[k, 0], b[k, 1], g, r[k, 0], r[k, 1], out)
        np.testing.assert_allclose(out, Yk.T @ r[k], rtol=1e-12,
                                   atol=1e-12 * (np.abs(Yk).max() * np.abs(r[k]).max() + 1.0))


@HSET
@given(prm=physical(), g=grav, q=pair(angle, angle), dq=pair(rate, rate), a=pair(accel, accel))
def test_wrapper_accepts_single_agent_1d(prm, g, q, dq, a):
    """Planar2 methods accept unbatched 1-D inputs (one agent) and match the batched kernels."""
    th = MODEL.theta(prm)
    q, dq, a = map(np.array, (q, dq, a))
    assert MODEL.mass(th, q).shape == (1, 2, 2)
    assert MODEL.coriolis(th, q, dq).shape == (1, 2, 2)
    assert MODEL.gravity(th, q, g).shape == (1, 2)
    assert MODEL.regressor(q, dq, a, dq, g).shape == (1, 2, 5)
    assert MODEL.forward_dynamics(th, q, dq, a, g).shape == (1, 2)
    np.testing.assert_array_equal(MODEL.mass(th, q), p2.mass(th[None], q[None]))
    np.testing.assert_array_equal(MODEL.gravity(th, q, g), p2.gravity(th[None], q[None], g))


# --------------------------------------------------------------------------- protocol
def test_planar2_satisfies_protocol():
    """Planar2 is a RobotModel (runtime_checkable Protocol) with consistent sizes."""
    model = Planar2()
    assert isinstance(model, RobotModel)
    assert model.name == "planar2"
    assert model.n == p2.N_JOINTS == 2
    assert model.p == p2.N_PARAMS == 5
    assert model.physical_keys == ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2")
    assert not isinstance(object(), RobotModel)


def test_get_model():
    """get_model('planar2') returns a Planar2; an unknown name raises naming plant.model."""
    model = get_model("planar2")
    assert isinstance(model, Planar2)
    assert isinstance(model, RobotModel)
    with pytest.raises(ValueError, match=r"plant\.model") as exc:
        get_model("nope")
    assert "nope" in str(exc.value)
    assert "planar2" in str(exc.value)

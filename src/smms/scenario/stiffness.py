r"""Pre-run check: can classic RK4 at ``dt`` integrate the closed loop?

Real arms are stiff: a distal link of inertia 1e-4 kg m² under κ = 5 gives a closed-loop mode
near −κ/M ≈ −5e4 s⁻¹, far outside RK4's stability region at dt = 1 ms, and the run diverges
within milliseconds. The check linearizes each agent's closed loop at its initial state, at rest
and without model compensation (θ̂ = 0, the start of every adaptive run), in the coordinates
z = (q, q̇, x, ẋ)::

    q̈ = −M⁻¹ K (q̇ + Λ (q − x)),      ẍ = −α ẋ − K (x − q) − β x

(eqs. (tol_c), (virtual_m_c), (virtual_si_c) with the network input frozen), and requires
every eigenvalue μ to satisfy |R(μ dt)| ≤ 1, with R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 the
stability function of RK4. M includes the armature; K = diag(κ_j), Λ = diag(λ_j).

The plant's friction (``plant.friction``, :mod:`smms.plants.physics`) adds D = diag(b_j +
c_j/s_j) to the q̇ column, the slope at rest of b q̇ + c tanh(q̇/s): q̈ = −M⁻¹ (K (q̇ + Λ (q − x))
+ D q̇). A viscous term or a small Coulomb smoothing s is a fast mode −D_jj/M_jj the check
refuses like a stiff gain, naming the dt, or the smoothing, that would work.
"""

from __future__ import annotations

import math

import numpy as np

#: slack on |R(z)| ≤ 1 (eigenvalues on the imaginary axis give |R| slightly above 1)
TOL = 1e-6


def rk4_amplification(z: np.ndarray) -> np.ndarray:
    """|R(z)| of classic RK4."""
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def closed_loop_matrix(M: np.ndarray, kappa: np.ndarray, lam: np.ndarray, alpha: float,  # noqa: N803
                       beta: float, damping: np.ndarray | None = None) -> np.ndarray:
    """The 4n × 4n linearization (module docstring) for one agent; ``damping`` the friction's
    slope at rest D_jj = b_j + c_j/s_j (n,)."""
    n = M.shape[0]
    K = np.diag(kappa)
    Minv_K = np.linalg.solve(M, K)
    Minv_D = np.zeros((n, n)) if damping is None else np.linalg.solve(M, np.diag(damping))
    I = np.eye(n)
    Z = np.zeros((n, n))
    return np.block([
        [Z, I, Z, Z],
        [-Minv_K @ np.diag(lam), -Minv_K - Minv_D, Minv_K @ np.diag(lam), Z],
        [Z, Z, Z, I],
        [K, Z, -(K + beta * I), -alpha * I],
    ])


def largest_stable_dt(mu: np.ndarray) -> float:
    """The largest dt with |R(μ dt)| ≤ 1 for all eigenvalues μ (bisection on a log scale)."""
    if not mu.size or np.max(np.abs(mu)) == 0:
        return math.inf
    ok = lambda dt: bool(np.all(rk4_amplification(mu * dt) <= 1 + TOL))  # noqa: E731
    hi = 3.0 / np.max(np.abs(mu))
    lo = hi * 1e-3
    while not ok(lo):
        lo *= 0.1
    while ok(hi) and hi < 1e6:
        hi *= 2
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


MAX_MASS_MATRIX = 1e12  # kg·m² (or kg): a larger M(q0) entry is refused (the run overflows)


def _check_mass_matrix(sc, k: int, M: np.ndarray) -> None:
    """Refuse an arm whose M(q0) is not finite and positive definite, or beyond
    :data:`MAX_MASS_MATRIX`, naming the arm's key and the joint (a zero-mass, zero-inertia
    link leaves the joints that move only it without inertia: M is singular)."""
    from smms.scenario import ScenarioError

    key = "plant.master" if k == 0 else f"plant.slaves[{k - 1}]"
    desc = getattr(sc.model, "desc", None)
    names = list(desc.joint_names) if desc is not None else \
        [f"joint {j + 1}" for j in range(M.shape[0])]
    big = float(np.max(np.abs(M))) if np.all(np.isfinite(M)) else math.inf
    if big > MAX_MASS_MATRIX:
        raise ScenarioError(key, f"the mass matrix M(q0) reaches {big:.3g} (beyond "
                            f"{MAX_MASS_MATRIX:g} kg·m²): a link mass or inertia is out of range "
                            "(plant.dh links, the URDF's <inertial>, payload_mass)")
    w, v = np.linalg.eigh(0.5 * (M + M.T))
    if not w[0] > 1e-12 * max(big, 1.0):
        j = int(np.argmax(np.abs(v[:, 0])))
        raise ScenarioError(key, f"the mass matrix M(q0) is singular along joint "
                            f"'{names[j]}' (smallest eigenvalue {w[0]:.3g}): the links it moves "
                            "have no mass and no inertia; give them mass/inertia, or lock the "
                            "joint (plant.lock)")


def check_step_size(sc) -> dict:
    """Refuse a ``dt`` that RK4 cannot integrate; returns the fastest mode found.

    Checks the master and every distinct slave (θ, κ, λ, α, β), at its initial q.

    Returns
    -------
    dict
        ``fastest_mode`` (s⁻¹, the largest |μ|), ``max_dt`` (s), ``agent``.

    Raises
    ------
    ScenarioError
        ``dt``: naming the agent, the fastest mode, the joint that dominates it, the largest
        dt that would work and the gain or armature change that would too.
    """
    from smms.plants.physics import friction_arrays
    from smms.scenario import ScenarioError

    model = sc.model
    A = sc.N + 1
    fric, _ = friction_arrays(sc.data["plant"], A, sc.n)
    slope = fric[:, :, 0] + fric[:, :, 1] / fric[:, :, 2]  # D_jj = b + c/s
    keys = np.column_stack([sc.theta, sc.kappa_joint, sc.lam_joint, sc.alpha, sc.beta, slope])
    _, first = np.unique(keys, axis=0, return_index=True)
    worst = {"fastest_mode": 0.0, "max_dt": math.inf, "agent": 0}
    for k in sorted(set(first.tolist()) | {0}):
        if k >= A:
            continue
        M = np.asarray(model.mass(sc.theta[k:k + 1], sc.q0[k:k + 1]))[0]
        _check_mass_matrix(sc, k, M)
        Acl = closed_loop_matrix(M, sc.kappa_joint[k], sc.lam_joint[k], float(sc.alpha[k]),
                                 float(sc.beta[k]), slope[k])
        mu, vec = np.linalg.eig(Acl)
        dt_max = largest_stable_dt(mu)
        if dt_max < worst["max_dt"]:
            i = int(np.argmax(np.abs(mu)))
            n = M.shape[0]
            joint = int(np.argmax(np.abs(vec[n:2 * n, i]))) + 1
            worst = {"fastest_mode": float(np.abs(mu[i])), "max_dt": dt_max, "agent": k,
                     "joint": joint, "M_jj": float(M[joint - 1, joint - 1]),
                     "friction": fric[k, joint - 1].tolist()}
    if sc.dt > worst["max_dt"]:
        k = worst["agent"]
        j = worst["joint"]
        name = "master" if k == 0 else f"slave {k}"
        kap = float(sc.kappa_joint[k, j - 1])
        kap_ok = kap * worst["max_dt"] / sc.dt
        b, c, s = worst["friction"]
        if b + c / s > kap:  # the friction's slope, not the gain, makes the mode fast
            raise ScenarioError("dt", _friction_advice(sc.dt, name, j, worst, b, c, s))
        raise ScenarioError(
            "dt", f"dt = {sc.dt:g} s is too large for RK4: the closed loop of the {name} has "
            f"a mode at {worst['fastest_mode']:.3g} 1/s, dominated by joint {j} (κ = {kap:g}, "
            f"M_jj = {worst['M_jj']:.3g}); use dt ≤ {worst['max_dt']:.3g} s (with h and log_dt "
            f"multiples of it), or lower gains.kappa on joint {j} to about {kap_ok:.3g} "
            f"(per-joint: kappa = [..]), or add the motors' reflected inertia "
            f"(plant.armature)")
    return worst


def _friction_advice(dt: float, name: str, j: int, worst: dict, b: float, c: float,
                     s: float) -> str:
    """The refusal when the plant's friction makes the fastest mode: the dt that works and,
    for a Coulomb term, the smoothing s that keeps b + c/s within what dt allows."""
    slope = b + c / s
    ok = slope * worst["max_dt"] / dt  # the slope that this dt would allow, to first order
    msg = (f"dt = {dt:g} s is too large for RK4: the plant's friction on joint {j} of the "
           f"{name} (viscous {b:g}, Coulomb {c:g} smoothed over {s:g}, slope at rest b + c/s "
           f"= {slope:.3g}, M_jj = {worst['M_jj']:.3g}) makes a mode at "
           f"{worst['fastest_mode']:.3g} 1/s; use dt ≤ {worst['max_dt']:.3g} s")
    if c > 0 and ok > b:
        msg += f", or plant.friction.smoothing ≥ {c / (ok - b):.3g} on that joint"
    return msg

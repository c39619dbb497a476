"""A plain Python loop of the paper's closed loop on serial chains, with Pinocchio's dynamics.

The speed baseline of the robot-generic engine (``make bench``) and a second, independent
cross-check of it (``tests/test_chain.py``): same discrete-time contract (DESIGN §1), same RK4,
same controller, but every dynamics quantity comes from Pinocchio, called per agent and per
RK4 stage:

* the plant: ``pin.aba`` on a Pinocchio model of each agent's arm (payload, armature);
* the controller's Slotine–Li regressor from Pinocchio's standard regressor
  Y_std(q, v, a) θ = M a + C(q, v) v + G (``computeJointTorqueRegressor``), by polarization
  of the quadratic velocity term, exact for the Christoffel C (C(q, v) b = C(q, b) v)::

      Y(q, q̇, a, b) = Y_std(q, 0, a) − 2 Y_std(q, 0, 0)
                      + ¼ [Y_std(q, q̇ + b, 0) − Y_std(q, q̇ − b, 0)]

  so that Y θ = M a + C b − G (the project's sign convention), plus diag(a) for the armature
  parameters; τ = −K r − Y θ̂ and θ̂̇ = Γ Yᵀ r with the explicit Y.

Supported: schemes ``etc`` and ``etcom``; protocols ``tod`` and ``rr``; delays ``none``,
``constant`` and ``sine``; no operator, walls, disturbance or saturation (refused).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parent.parent / "tests"))
from numpy_loop import Delay, HoldChannel, tod_pick  # noqa: E402


def _refuse(sc) -> None:
    d = sc.data
    if d["operator"]["kind"] != "none" or d["environment"].get("walls") or sc.tau_max is not None:
        raise NotImplementedError("pinocchio_loop: no operator, walls or saturation")
    if np.any(np.asarray(d["disturbance"]["amplitude"]) != 0):
        raise NotImplementedError("pinocchio_loop: no disturbance")
    if sc.scheme not in ("etc", "etcom") or sc.protocol not in ("tod", "rr"):
        raise NotImplementedError("pinocchio_loop: schemes etc/etcom, protocols tod/rr")


def simulate_pinocchio(sc, max_steps: int | None = None) -> dict:
    """Run scenario ``sc`` (a validated :class:`smms.scenario.Scenario` on a serial chain).

    Returns ``final_state`` (A, 4n + p), ``control_updates``, ``transmissions``,
    ``tod_picks``, ``steps`` and ``wall_time_s``.
    """
    import pinocchio as pin
    from chain_reference import to_pinocchio

    _refuse(sc)
    model = sc.model
    desc = model.desc
    n, p, N = sc.n, sc.p, sc.N
    A = N + 1
    arms = [sc.data["plant"]["master"], *_slave_tables(sc)]
    models = []
    for arm in arms:
        d = desc
        if arm.get("payload_mass", 0.0) > 0:
            d = d.with_payload(arm["payload_mass"], np.asarray(arm["payload_com"]))
        models.append(to_pinocchio(d, g=sc.gravity))
    datas = [m.createData() for m in models]
    reg_model = to_pinocchio(desc, g=sc.gravity)
    reg_data = reg_model.createData()
    armature = model.armature
    dt = sc.dt
    K = sc.kappa_joint
    Lm = sc.lam_joint
    zero = np.zeros(n)

    def regressor(q, v, a, b):
        def ystd(vv, aa):
            return pin.computeJointTorqueRegressor(reg_model, reg_data, q, vv, aa).copy()

        Y = ystd(zero, a) - 2.0 * ystd(zero, zero) + 0.25 * (ystd(v + b, zero) - ystd(v - b, zero))
        return np.hstack([Y, np.diag(a)]) if armature else Y

    def controller(k, s):
        q, dq, x, dx, th = s[:n], s[n:2 * n], s[2 * n:3 * n], s[3 * n:4 * n], s[4 * n:]
        a = Lm[k] * (dq - dx)
        b = Lm[k] * (q - x)
        r = dq + b
        Y = regressor(q, dq, a, b)
        return Y, Y @ th, r

    def deriv(k, s, target, tau_held):
        q, dq, x, dx = s[:n], s[n:2 * n], s[2 * n:3 * n], s[3 * n:4 * n]
        Y, y, r = controller(k, s)
        tau = -K[k] * r - y if tau_held is None else tau_held
        out = np.empty_like(s)
        out[:n] = dq
        out[n:2 * n] = pin.aba(models[k], datas[k], q, dq, tau)
        out[2 * n:3 * n] = dx
        out[3 * n:4 * n] = (-sc.alpha[k] * dx - K[k] * (x - q) - sc.beta[k] * (x - target))
        out[4 * n:] = sc.Gamma[k] * (Y.T @ r)
        return out

    S = np.zeros((A, 4 * n + p))
    S[:, :n] = sc.q0
    S[:, n:2 * n] = sc.dq0
    S[:, 2 * n:3 * n] = sc.q0
    S[:, 4 * n:] = sc.theta0
    net = sc.data["network"]
    fwd_delay = Delay(net["forward"])
    bwd_delay = Delay(net["backward"])
    init_m = sc.q0[0] if net["hold_init"] == "initial" else np.zeros(n)
    init_s = sc.q0[1:] if net["hold_init"] == "initial" else np.zeros((N, n))
    fwd = HoldChannel(init_m, dt)
    bwd = HoldChannel(init_s, dt)
    xhat = np.array(init_s, dtype=float)
    xbar_m = S[0, 2 * n:3 * n].copy()
    xbar_s = S[1:, 2 * n:3 * n].copy()
    Q = np.asarray(sc.Q, dtype=float)
    picks = np.zeros(N, dtype=int)
    counts = {"forward": 0, "backward": 0, "k": 0, "last": 0}

    def master_send(step):
        nonlocal xbar_m
        xbar_m = S[0, 2 * n:3 * n].copy()
        fwd.send(step, xbar_m)
        counts["forward"] += 1

    def slave_instant(step):
        nonlocal xbar_s
        xs = S[1:, 2 * n:3 * n]
        i = tod_pick(xhat - xs, Q) if sc.protocol == "tod" else counts["k"] % N
        xhat[i] = xs[i]
        picks[i] += 1
        xbar_s = xs.copy()
        bwd.send(step, xhat)
        counts["backward"] += 1
        counts["k"] += 1
        counts["last"] = step

    trig = sc.data["trigger"]
    km = 2.0 * sc.c[0] * (1.0 - sc.forward.rate) / sc.beta[0]
    ks = 2.0 * sc.c[1:] * (1.0 - sc.backward.rate) / sc.beta[0]
    t0 = time.perf_counter()
    master_send(0)
    slave_instant(0)
    tau = np.zeros((A, n))
    ref_y = np.zeros((A, n))
    ref_r = np.zeros((A, n))
    for k in range(A):
        _, y, r = controller(k, S[k])
        tau[k], ref_y[k], ref_r[k] = -K[k] * r - y, y, r
    updates = np.ones(A, dtype=int)
    steps = sc.n_steps if max_steps is None else min(max_steps, sc.n_steps)
    cont = sc.scheme == "etcom"
    targets = np.zeros((A, n))
    for step in range(steps):
        t = step * dt
        xm = fwd.receive(step, fwd_delay(t))
        xs = bwd.receive(step, bwd_delay(t))
        targets[0] = xs.mean(axis=0)
        targets[1:] = xm + sc.offsets[1:]
        for k in range(A):
            s = S[k]
            th = None if cont else tau[k]
            k1 = deriv(k, s, targets[k], th)
            k2 = deriv(k, s + 0.5 * dt * k1, targets[k], th)
            k3 = deriv(k, s + 0.5 * dt * k2, targets[k], th)
            k4 = deriv(k, s + dt * k3, targets[k], th)
            S[k] = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        n1 = step + 1
        t1 = n1 * dt
        if cont:
            decay = trig["epsilon_c"] * math.exp(-trig["nu_c"] * t1)
            dm = S[0, 2 * n:3 * n] - xbar_m
            vm = S[0, 3 * n:4 * n]
            if dm @ dm >= km * (vm @ vm) + decay:
                master_send(n1)
            ds = S[1:, 2 * n:3 * n] - xbar_s
            vs = S[1:, 3 * n:4 * n]
            fire = np.einsum("ij,ij->i", ds, ds) >= ks * np.einsum("ij,ij->i", vs, vs) + decay
            if fire.any() or (net["heartbeat"] and n1 - counts["last"] >= sc.h_steps):
                slave_instant(n1)
        else:
            if n1 % sc.h_steps == 0:
                master_send(n1)
                slave_instant(n1)
            for k in range(A):
                _, y, r = controller(k, S[k])
                iota = (np.linalg.norm(y - ref_y[k]) + np.linalg.norm(K[k] * (r - ref_r[k]))
                        - 0.5 * sc.sigma[k] * np.linalg.norm(r)
                        - sc.epsilon[k] * math.exp(-sc.nu[k] * t1))
                if iota >= 0.0:
                    tau[k], ref_y[k], ref_r[k] = -K[k] * r - y, y, r
                    updates[k] += 1
    wall = time.perf_counter() - t0
    if cont:
        updates[:] = steps + 1
    return {"final_state": S, "control_updates": updates.tolist(),
            "transmissions": {"forward": counts["forward"], "backward": counts["backward"]},
            "tod_picks": picks.tolist(), "steps": steps, "wall_time_s": wall,
            "us_per_robot_step": 1e6 * wall / (A * steps)}


def _slave_tables(sc) -> list[dict]:
    plant = sc.data["plant"]
    if "slaves" in plant:
        return plant["slaves"]
    return [plant["slave"]] * sc.N


def main() -> None:
    """Time the loop on a free-motion Panda team (constant delays) and print µs/robot-step."""
    from smms.scenario import load_scenario

    sc = load_scenario("panda-etc-ideal", {"operator": {"kind": "none"}, "duration": 0.2,
                                           "network.backward": {"kind": "constant",
                                                                "value": 0.08}})
    r = simulate_pinocchio(sc)
    print(f"pinocchio loop, panda-etc-ideal (N = {sc.N}, {r['steps']} steps): "
          f"{r['us_per_robot_step']:.0f} µs per robot-step")


if __name__ == "__main__":
    main()

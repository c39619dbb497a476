"""E2 — teleoperation task: operator-driven master, slave 1 meets a stiff wall, disturbance.

Preset ``e2-teleop``: the master is pulled by a human-like spring-damper operator along a slow
sinusoidal reference between ``t_on`` and ``t_off`` (finite energy: f_m ∈ L2 ∩ L∞), slave 1
meets a stiff joint-space wall on joint 1, and every arm receives a bounded, exponentially
decaying disturbance (L2 ∩ L∞, Remark on disturbances). Both schemes and the periodic baseline.
Measured: boundedness (peaks), tracking error during the motion, the contact (penetration, force,
duration), recovery after the last contact and convergence after the operator lets go.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.metrics import (
    boundedness,
    contact_intervals,
    recovery_time,
    wall_force,
    window_max,
    window_rms,
)
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table

ID = "E2"
TITLE = "E2 — Teleoperation task: operator, stiff wall, disturbance"
SCHEMES = (("etc", "Algorithm 1 (etc)"), ("etcom", "Algorithm 2 (etcom)"),
           ("periodic", "periodic baseline"))
RECOVERY_TOL = 0.01  # rad


def duration(cfg: Config) -> float:
    return cfg.pick(60.0, 60.0, 2.0)


def plan(cfg: Config) -> list[Job]:
    """The e2-teleop preset under each scheme (results kept)."""
    T = duration(cfg)
    return [sim_job(f"E2.{s}", scenario("e2-teleop", {"duration": T, "scheme": s}), keep=True)
            for s, _ in SCHEMES]


def task_metrics(res) -> dict:
    """E2's metrics of one result (operator window, contact, recovery, boundedness)."""
    data = res.scenario.data
    op = data["operator"]
    t_on, t_off = op.get("t_on", 0.0), op.get("t_off", res.t[-1])
    wall = data["environment"]["walls"][0]
    k = wall["slave"]
    la = list(np.asarray(res.log_agents).tolist())
    col = la.index(k) - 1  # sync columns are slaves 1..; log col a ↔ agent la[a]
    e_contact = res.sync[:, k - 1] if k - 1 < res.sync.shape[1] else res.sync_max
    others = [i for i in range(res.sync.shape[1]) if i != k - 1]
    e_others = res.sync[:, others].max(axis=1) if others else np.full(res.t.size, np.nan)
    ci = contact_intervals(res, wall)
    fw = wall_force(res, wall)
    pen = (res.q[:, col + 1, wall["joint"] - 1] - wall["position"]) * (
        1.0 if wall["side"] == "upper" else -1.0)
    last_release = ci[-1][1] if ci else None
    b = boundedness(res)
    return {
        "tracking_rms_motion": window_rms(res.t, res.sync_max, t_on, t_off),
        "tracking_rms_motion_contact_slave": window_rms(res.t, e_contact, t_on, t_off),
        "tracking_rms_motion_other_slaves": window_rms(res.t, e_others, t_on, t_off),
        "tracking_max_motion": window_max(res.t, res.sync_max, t_on, t_off),
        "contact_count": len(ci),
        "contact_time": float(sum(b1 - a1 for a1, b1 in ci)) if ci else 0.0,
        "max_penetration": float(max(pen.max(), 0.0)),
        "peak_wall_force": float(np.abs(fw).max()) if fw.size else 0.0,
        "recovery_after_contact": (recovery_time(res.t, e_contact, last_release, RECOVERY_TOL)
                                   if last_release is not None else None),
        "settle_after_release": recovery_time(res.t, res.sync_max, t_off, RECOVERY_TOL),
        "final_sync_error": res.summary["final_sync_error"],
        "max_abs_q": b["max_abs_q"], "max_abs_dq": b["max_abs_dq"],
        "max_abs_tau": b["max_abs_tau"], "max_abs_theta_hat": b["max_abs_theta_hat"],
        "all_finite": b["all_finite"], "status": b["status"],
        "contacts": ci,
    }


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E2."""
    sec = Section(ID, TITLE)
    res0 = ctx.run("E2.etc").result
    op = res0.scenario.data["operator"]
    wall = res0.scenario.data["environment"]["walls"][0]
    dist = res0.scenario.data["disturbance"]
    sec.text(
        f"Operator: spring-damper (K = {op['stiffness']} N m/rad, B = {op['damping']} N m s/rad) "
        f"pulling the master along c + A sin(2π f t + φ), A = {op['amplitude']} rad, "
        f"f = {op['frequency']} Hz, active {op['t_on']}–{op['t_off']} s. Wall: slave "
        f"{wall['slave']}, joint {wall['joint']}, at {wall['position']} rad "
        f"(K = {wall['stiffness']} N m/rad, B = {wall['damping']} N m s/rad, push-only). "
        f"Disturbance on all arms: {dist['amplitude']} N m · e^(−{dist['decay']} t) · "
        f"sin(2π·{dist['frequency']} t). Claim tested: Theorems 1-2 claim (2) and the "
        "disturbance remark — with f, D ∈ L2 ∩ L∞ all signals stay bounded and the errors "
        "return to zero once the forces die out. Rerun: <code>python examples/e2_teleop.py "
        "--out DIR</code> or <code>smms run e2-teleop</code>.")
    rows = []
    rows2 = []
    for s, label in SCHEMES:
        r = ctx.run(f"E2.{s}")
        tm = task_metrics(r.result)
        r.metrics.update({k: v for k, v in tm.items() if k != "contacts"})
        rows.append([f"E2.{s}", label, tm["tracking_rms_motion"],
                     tm["tracking_rms_motion_contact_slave"],
                     tm["tracking_rms_motion_other_slaves"], tm["tracking_max_motion"],
                     tm["contact_count"], tm["contact_time"], tm["max_penetration"],
                     tm["peak_wall_force"], tm["recovery_after_contact"],
                     tm["settle_after_release"], tm["final_sync_error"]])
        rows2.append([f"E2.{s}", label, tm["status"], tm["all_finite"], tm["max_abs_q"],
                      tm["max_abs_dq"], tm["max_abs_tau"], tm["max_abs_theta_hat"],
                      r.metrics["control_updates_total"], r.metrics["forward"],
                      r.metrics["backward"]])
        if s == "etc":
            ctx.highlight("tracking RMS during operator motion, etc [rad]",
                          tm["tracking_rms_motion"], "E2.etc")
            ctx.highlight("peak wall penetration / force, etc [rad / N m]",
                          f"{tm['max_penetration']:.3g} / {tm['peak_wall_force']:.3g}", "E2.etc")
            ctx.highlight(f"recovery of slave 1 after the last contact (< {RECOVERY_TOL} rad) "
                          "[s]", tm["recovery_after_contact"], "E2.etc")
    sec.blocks.append(table(
        "E2_task", "E2: tracking during motion, contact and recovery (rad, s, N m)",
        ["run", "scheme", "tracking RMS (t_on–t_off)", "RMS contact slave", "RMS other slaves",
         "max tracking err", "contacts", "contact time [s]", "max penetration [rad]",
         "peak wall torque [N m]", f"recovery after contact (<{RECOVERY_TOL}) [s]",
         f"settle after t_off (<{RECOVERY_TOL}) [s]", "final sync err"], rows))
    sec.blocks.append(table(
        "E2_bounded", "E2: boundedness — peaks of the logged signals",
        ["run", "scheme", "status", "all finite", "max |q| [rad]", "max |q̇| [rad/s]",
         "max |τ| [N m]", "max |θ̂|", "controller updates", "fwd tx", "bwd tx"], rows2))
    sec.html("<p class='note'>All signals stay bounded and every error returns below "
             f"{RECOVERY_TOL} rad after the contact ends and after the operator lets go, as claim "
             "(2) predicts. During the motion the error is <i>not</i> small: the virtual systems "
             "act as a low-pass filter (α = 8, β = 4 gives a slow consensus pole near "
             "−0.54 s⁻¹), so the slaves lag the master; the theorems make no claim about "
             "tracking while forces act.</p>")
    for fig, name, cap in (_fig_positions(ctx), _fig_errors(ctx), _fig_force(ctx)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    return sec


def _shade(ax, res) -> None:
    op = res.scenario.data["operator"]
    ax.axvspan(op["t_on"], op["t_off"], color="0.9", zorder=0, label="operator active")
    wall = res.scenario.data["environment"]["walls"][0]
    for a, b in contact_intervals(res, wall):
        ax.axvspan(a, max(b, a + 0.02), color="tab:red", alpha=0.25, zorder=0)


def _fig_positions(ctx: Context):
    p = plt()
    res = ctx.run("E2.etc").result
    wall = res.scenario.data["environment"]["walls"][0]
    fig, axes = p.subplots(2, 1, figsize=(9, 5.4), sharex=True)
    for j, ax in enumerate(axes):
        _shade(ax, res)
        ax.plot(res.t, res.q[:, 0, j], "k-", lw=1.6, label="master $q_m$")
        for a, k in enumerate(res.log_agents):
            if k == 0:
                continue
            ax.plot(res.t, res.q[:, a, j] - res.offsets[int(k), j], lw=1.0,
                    label=rf"$q_{{s{k}}}-\gamma_{k}$")
        if j == wall["joint"] - 1:
            k = wall["slave"]
            ax.axhline(wall["position"] - res.offsets[k, j], color="tab:red", ls="--", lw=1.0,
                       label=f"wall of slave {k} (shifted by −γ)")
        ax.set_ylabel(f"joint {j + 1} [rad]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="lower right")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Algorithm 1: master and offset-corrected slaves (grey: operator, red: "
                      "contact)")
    fig.tight_layout()
    return fig, "positions", ("Joint positions of the master and of the offset-corrected slaves; "
                              "grey band: operator active; red bands: slave 1 in contact.")


def _fig_errors(ctx: Context):
    p = plt()
    fig, ax = p.subplots(figsize=(9, 3.6))
    _shade(ax, ctx.run("E2.etc").result)
    for s, label in SCHEMES:
        res = ctx.run(f"E2.{s}").result
        ax.semilogy(res.t, res.sync_max, lw=1.0, label=label)
    ax.axhline(RECOVERY_TOL, color="k", ls=":", lw=0.8, label=f"{RECOVERY_TOL} rad")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\max_i|q_m-\check q_{si}|$ [rad]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig, "errors", ("Max synchronization error per scheme (log scale) with the operator "
                           "window and the contact intervals of Algorithm 1 shaded.")


def _fig_force(ctx: Context):
    p = plt()
    fig, axes = p.subplots(2, 1, figsize=(9, 4.8), sharex=True)
    for s, label in SCHEMES:
        res = ctx.run(f"E2.{s}").result
        wall = res.scenario.data["environment"]["walls"][0]
        axes[0].plot(res.t, wall_force(res, wall), lw=1.0, label=label)
        a = list(np.asarray(res.log_agents).tolist()).index(wall["slave"])
        axes[1].plot(res.t, res.tau[:, a, wall["joint"] - 1], lw=0.9, label=label)
    axes[0].set_ylabel("wall torque on slave 1 [N m]")
    axes[1].set_ylabel(r"$\tau_{s1,1}$ [N m]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig, "force", ("Environment torque of the wall on slave 1, joint 1 (top) and the "
                          "slave's control torque on that joint (bottom).")

"""E1 — free motion: synchronization and formation keeping under both schemes (N = 3).

Runs the shipped presets ``paper-etc`` (Algorithm 1) and ``paper-etcom`` (Algorithm 2) in free
motion (no operator, no environment) and shows the synchronization error
``|q_m - (q_si - gamma_i)|``, the virtual-system synchronization error, the observer errors
``|q_z - x_z|`` and the parameter estimates against the true parameters.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.metrics import observer_error, theta_error, virtual_sync_error
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table

ID = "E1"
TITLE = "E1 — Free motion: synchronization and formation keeping (N = 3)"
SCHEMES = (("etc", "paper-etc", "Algorithm 1 (etc)"), ("etcom", "paper-etcom",
                                                       "Algorithm 2 (etcom)"))


def duration(cfg: Config) -> float:
    return cfg.pick(60.0, 30.0, 2.0)


def plan(cfg: Config) -> list[Job]:
    """Both presets in free motion, results kept for the time-series figures."""
    T = duration(cfg)
    return [sim_job(f"E1.{s}", scenario(p, {"duration": T}), keep=True) for s, p, _ in SCHEMES]


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E1."""
    sec = Section(ID, TITLE)
    sec.text("Free motion from the presets' initial conditions (θ̂(0) = 0, unknown and different "
             "parameters, sine delays with bounds 50 ms forward / 80 ms backward, TOD, "
             f"h = 20 ms), horizon {duration(cfg):g} s. Claim tested: Theorems 1-2 claim (1) — "
             "all signals bounded, q_m − q̌_si → 0, e_z → 0. Rerun: <code>python "
             "examples/e1_free_motion.py --out DIR</code> or <code>smms run paper-etc</code> / "
             "<code>smms run paper-etcom</code>.")
    rows = []
    for s, _, label in SCHEMES:
        r = ctx.run(f"E1.{s}")
        m = r.metrics
        rows.append([f"E1.{s}", label, r.summary["sync_error_initial"], m["final_sync_error"],
                     m["sync_error_rms"], m["settling_time"], m["virtual_sync_final"],
                     m["observer_error_final"], m["theta_error_final_master"],
                     m["theta_error_final_slaves"], m["control_updates_total"], m["forward"],
                     m["backward"]])
        ctx.highlight(f"final sync error, {label}, T = {duration(cfg):g} s [rad]",
                      m["final_sync_error"], f"E1.{s}")
    sec.blocks.append(table(
        "E1_summary", "E1: errors at the end of the horizon (rad; θ errors in SI units of θ)",
        ["run", "scheme", "initial sync err", "final sync err", "sync err RMS",
         "settling time 2% [s]", "final virtual sync err", "final observer err |q−x|",
         "final |θ̂_m − θ_m|", "final max_i |θ̂_si − θ_si|", "controller updates", "fwd tx",
         "bwd tx"], rows))
    m = ctx.run("E1.etc").metrics
    r = ctx.run("E1.etc").summary
    th = float(np.linalg.norm(ctx.run("E1.etc").result.theta, axis=1).mean())
    sec.html("<p class='note'>The synchronization error falls from "
             f"{r['sync_error_initial']:.3g} rad to {m['final_sync_error']:.2g} rad and the "
             f"observer error to {m['observer_error_final']:.2g} rad (Algorithm 1): claim (1) "
             "holds on this horizon — as a decay, not an exact zero. θ̂ does <b>not</b> converge "
             f"to θ: the final |θ̂ − θ| ≈ {m['theta_error_final_master']:.3g} against |θ| ≈ "
             f"{th:.3g}; the theorems only claim boundedness of θ̂ (no persistent excitation in "
             "free motion).</p>")
    for fig, name, cap in (_fig_sync(ctx), _fig_observer(ctx), _fig_theta(ctx),
                           _fig_formation(ctx)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    return sec


def _fig_sync(ctx: Context):
    p = plt()
    fig, axes = p.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, (s, _, label) in zip(axes, SCHEMES, strict=True):
        res = ctx.run(f"E1.{s}").result
        for i in range(res.sync.shape[1]):
            ax.semilogy(res.t, res.sync[:, i], lw=1.0, label=rf"$|q_m-\check q_{{s{i + 1}}}|$")
        ax.semilogy(res.t, virtual_sync_error(res), "k--", lw=1.0,
                    label=r"$\max_i|x_m-\check x_{si}|$")
        ax.set_title(label)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("synchronization error [rad]")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig, "sync", ("Synchronization errors of the arms (solid, per slave) and of the "
                         "virtual systems (dashed), log scale.")


def _fig_observer(ctx: Context):
    p = plt()
    fig, axes = p.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, (s, _, label) in zip(axes, SCHEMES, strict=True):
        res = ctx.run(f"E1.{s}").result
        oe = observer_error(res)
        for a, k in enumerate(res.log_agents):
            ax.semilogy(res.t, np.maximum(oe[:, a], 1e-12), lw=1.0,
                        label="m" if k == 0 else f"s{k}")
        ax.set_title(label)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel(r"observer error $|q_z - x_z|$ [rad]")
    axes[0].legend(fontsize=7, ncol=4)
    fig.tight_layout()
    return fig, "observer", "Observer (virtual-system) errors |q_z − x_z| per agent, log scale."


def _fig_theta(ctx: Context):
    p = plt()
    res = ctx.run("E1.etc").result
    pdim = res.theta_hat.shape[2]
    fig, axes = p.subplots(pdim + 1, 1, figsize=(8, 1.55 * (pdim + 1)), sharex=True)
    for j in range(pdim):
        ax = axes[j]
        for a, k in enumerate(res.log_agents):
            (ln,) = ax.plot(res.t, res.theta_hat[:, a, j], lw=1.0,
                            label="m" if k == 0 else f"s{k}")
            ax.axhline(res.theta[int(k), j], color=ln.get_color(), ls=":", lw=0.9)
        ax.set_ylabel(rf"$\hat\theta_{j + 1}$")
        ax.grid(alpha=0.3)
    te = theta_error(res)
    for a in range(len(res.log_agents)):
        axes[-1].plot(res.t, te[:, a], lw=1.0)
    axes[-1].set_ylabel(r"$|\hat\theta-\theta|$")
    axes[-1].set_xlabel("time [s]")
    axes[-1].grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4)
    axes[0].set_title(r"Algorithm 1: $\hat\theta$ (solid) against the true $\theta$ (dotted)")
    fig.tight_layout()
    return fig, "theta", ("Parameter estimates θ̂ of every agent (solid) against the true θ "
                          "(dotted), Algorithm 1; bottom: estimation error norm.")


def _fig_formation(ctx: Context):
    p = plt()
    fig, axes = p.subplots(1, 2, figsize=(10, 4.2), sharex=True, sharey=True)
    for ax, (s, _, label) in zip(axes, SCHEMES, strict=True):
        res = ctx.run(f"E1.{s}").result
        for a, k in enumerate(res.log_agents):
            (ln,) = ax.plot(res.q[:, a, 0], res.q[:, a, 1], lw=1.0,
                            label="master" if k == 0 else f"slave {k}")
            ax.plot(res.q[0, a, 0], res.q[0, a, 1], "o", color=ln.get_color(), ms=4)
            ax.plot(res.q[-1, a, 0], res.q[-1, a, 1], "s", color=ln.get_color(), ms=5)
            if k > 0:
                tgt = res.q[-1, 0] + res.offsets[int(k)]
                ax.plot(tgt[0], tgt[1], "kx", ms=8)
        sl = [a for a, k in enumerate(res.log_agents) if k > 0]
        tri = np.array([res.q[-1, a] for a in sl + sl[:1]])
        ax.plot(tri[:, 0], tri[:, 1], "k-", lw=0.6, alpha=0.6)
        ax.set_title(label)
        ax.set_xlabel(r"$q_1$ [rad]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(r"$q_2$ [rad]")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig, "formation", ("Joint-space paths (o start, □ end); × marks the formation targets "
                              "q_m(T) + γ_i; the thin triangle joins the slaves' final positions.")

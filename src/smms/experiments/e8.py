"""E8 — unknown parameters: adaptive control against the same controller with exact parameters.

Both schemes from the paper presets (free motion) and the E2 teleoperation task (Algorithm 1):
adaptive (``gains.theta0 = "zero"``, Γ = 1, the presets) against exact parameters
(``gains.theta0 = "true"``, ``gains.Gamma = 0``: θ̂ ≡ θ), a faster adaptation (Γ = 5) and no
model at all (θ̂ ≡ 0, Γ = 0). Errors, settling, observer error, parameter error and events.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.metrics import observer_error, theta_error
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table

ID = "E8"
TITLE = "E8 — Unknown parameters: adaptive vs exact-parameter control"
VARIANTS = (("adaptive", "adaptive, θ̂(0) = 0, Γ = 1", {}),
            ("adaptive5", "adaptive, θ̂(0) = 0, Γ = 5", {"gains.Gamma": 5.0}),
            ("exact", "exact θ, Γ = 0", {"gains.theta0": "true", "gains.Gamma": 0.0}),
            ("none", "no model: θ̂ ≡ 0, Γ = 0", {"gains.Gamma": 0.0}))
PRESETS = (("etc", "paper-etc"), ("etcom", "paper-etcom"), ("teleop", "e2-teleop"))


def duration(cfg: Config) -> float:
    return cfg.pick(60.0, 30.0, 2.0)


def plan(cfg: Config) -> list[Job]:
    """Every variant under both schemes (results kept)."""
    from smms.experiments.e2 import duration as teleop_duration

    def T(s: str) -> float:
        return teleop_duration(cfg) if s == "teleop" else duration(cfg)

    return [sim_job(f"E8.{s}.{v}", scenario(p, {"duration": T(s), **ov}), keep=True)
            for s, p in PRESETS for v, _, ov in VARIANTS]


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E8."""
    sec = Section(ID, TITLE)
    sec.text(f"N = 3, horizon {duration(cfg):g} s; etc / etcom: free motion (paper presets); "
             "teleop: the E2 task under Algorithm 1 (operator, wall, disturbance). "
             "The exact-parameter run uses "
             "the same controller with θ̂ ≡ θ (theta0 = \"true\", Γ = 0): the ideal the adaptive "
             "law has to approach. Rerun: <code>python examples/e8_adaptive.py --out DIR</code>.")
    rows = []
    for s, _ in PRESETS:
        for v, label, _ in VARIANTS:
            r = ctx.run(f"E8.{s}.{v}")
            m = r.metrics
            track = None
            if s == "teleop":
                from smms.experiments.e2 import task_metrics

                track = task_metrics(r.result)["tracking_rms_motion"]
                m["tracking_rms_motion"] = track
            rows.append([f"E8.{s}.{v}", s, label, m["sync_error_rms"], m["final_sync_error"],
                         track,
                         m["settling_time"], m["observer_error_rms"], m["observer_error_final"],
                         m["theta_error_final_master"], m["theta_error_final_slaves"],
                         m["control_updates_total"], m["forward"], m["backward"]])
    sec.blocks.append(table(
        "E8_summary", "E8: adaptive vs exact parameters (errors in rad)",
        ["run", "case", "variant", "sync err RMS", "final sync err",
         "tracking RMS, operator on", "settling [s]",
         "observer err RMS", "final observer err", "final |θ̃_m|", "final max |θ̃_si|",
         "ctrl updates", "fwd tx", "bwd tx"], rows))
    a = ctx.run("E8.etc.adaptive").metrics
    e = ctx.run("E8.etc.exact").metrics
    ctx.highlight("settling time (2 %), adaptive vs exact parameters, etc [s]",
                  f"{_f(a['settling_time'])} vs {_f(e['settling_time'])}", "E8.etc.*")
    ctx.highlight("observer error RMS, adaptive vs exact, etc [rad]",
                  f"{_f(a['observer_error_rms'])} vs {_f(e['observer_error_rms'])}", "E8.etc.*")
    n = ctx.run("E8.etc.none").metrics
    ctx.highlight("final sync error without any model (θ̂ ≡ 0, Γ = 0) vs adaptive, etc [rad]",
                  f"{_f(n['final_sync_error'])} vs {_f(a['final_sync_error'])}", "E8.etc.*")
    th = float(np.linalg.norm(ctx.run("E8.etc.adaptive").result.theta, axis=1).mean())
    sec.html(
        "<p class='note'>Adaptation is what makes the scheme work with unknown parameters: "
        "without a model (θ̂ ≡ 0) gravity is not compensated and the arms settle with a "
        f"final error of {_f(n['final_sync_error'])} rad instead of "
        f"{_f(a['final_sync_error'])} rad. But the adaptive controller is already as good as "
        "the exact-parameter one (settling "
        f"{_f(a['settling_time'])} s vs {_f(e['settling_time'])} s; observer error RMS "
        f"{_f(a['observer_error_rms'])} vs {_f(e['observer_error_rms'])} rad): the transient "
        "is set by the virtual systems' slow consensus pole, not by the parameter learning, so a "
        "larger Γ hardly helps. θ̂ does not converge to θ (final |θ̃| ≈ "
        f"{_f(a['theta_error_final_master'])} for |θ| ≈ {th:.3g}): it converges to a value that "
        "matches the gravity load at the final posture (no persistent excitation); the theorems "
        "do not claim parameter convergence.</p>")
    for fig, name, cap in (_fig_errors(ctx), _fig_theta(ctx)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    return sec


def _f(v) -> str:
    return "—" if v is None else f"{v:.4g}"


def _fig_errors(ctx: Context):
    p = plt()
    fig, axes = p.subplots(2, len(PRESETS), figsize=(13, 6), sharex="col")
    for col, (s, _) in enumerate(PRESETS):
        for v, label, _ in VARIANTS:
            res = ctx.run(f"E8.{s}.{v}").result
            axes[0, col].semilogy(res.t, res.sync_max, lw=1.0, label=label)
            axes[1, col].semilogy(res.t, np.maximum(observer_error(res).max(axis=1), 1e-14),
                                  lw=1.0, label=label)
        axes[0, col].set_title(s)
        axes[1, col].set_xlabel("time [s]")
    axes[0, 0].set_ylabel(r"$\max_i|q_m-\check q_{si}|$ [rad]")
    axes[1, 0].set_ylabel(r"$\max_z|q_z-x_z|$ [rad]")
    for ax in axes.flat:
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig, "errors", "Synchronization (top) and observer (bottom) errors, log scale."


def _fig_theta(ctx: Context):
    p = plt()
    fig, ax = p.subplots(figsize=(9, 3.4))
    for v, label, _ in VARIANTS[:2]:
        res = ctx.run(f"E8.etc.{v}").result
        te = theta_error(res)
        for a, k in enumerate(res.log_agents):
            ax.plot(res.t, te[:, a], lw=1.0, ls="-" if v == "adaptive" else "--",
                    label=f"{label}: {'m' if k == 0 else f's{k}'}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$|\hat\theta_z-\theta_z|$")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    ax.set_title("etc: parameter error per agent")
    fig.tight_layout()
    return fig, "theta", "Parameter estimation error per agent for the adaptive variants."

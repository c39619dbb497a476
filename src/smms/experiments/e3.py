"""E3 — bandwidth: transmissions and controller updates against the periodic baseline.

The three schemes at the same ``h`` (the presets' 20 ms and a slower 100 ms): controller updates
per agent, transmissions per channel, rates, percent saved against the periodic baseline
(transmissions every ``h``, controller every step), inter-event statistics (min / mean /
percentiles) and a Zeno / chattering check per stream: the minimum interval is > 0 (no two events
in one step) and the fraction of intervals equal to one step ``dt``.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.metrics import event_stats, iet_by_window, rate_by_window
from smms.analysis.plots import plot_events
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table
from smms.result import agent_name

ID = "E3"
TITLE = "E3 — Bandwidth: transmissions, controller updates and inter-event times"
PRESETS = {"etc": "paper-etc", "etcom": "paper-etcom", "periodic": "paper-periodic"}
LABEL = {"etc": "Algorithm 1 (etc)", "etcom": "Algorithm 2 (etcom)",
         "periodic": "periodic baseline"}


def duration(cfg: Config) -> float:
    return cfg.pick(300.0, 60.0, 2.0)


def hs(cfg: Config) -> list[float]:
    return cfg.pick([0.02, 0.1], [0.02, 0.1], [0.02])


def key(s: str, h: float) -> str:
    return f"E3.{s}.h{h:g}"


def plan(cfg: Config) -> list[Job]:
    """Each scheme at each h (results kept: the event log is needed)."""
    T = duration(cfg)
    return [sim_job(key(s, h), scenario(p, {"duration": T, "network.h": h}), keep=True)
            for h in hs(cfg) for s, p in PRESETS.items()]


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E3."""
    sec = Section(ID, TITLE)
    T = duration(cfg)
    sec.text(f"Free motion, N = 3, horizon {T:g} s, dt = 1 ms. The periodic baseline transmits "
             "on both channels at every k·h and updates every controller at every step "
             "(T/dt + 1 updates per agent). Algorithm 1 keeps the periodic transmissions and "
             "saves controller updates; Algorithm 2 keeps continuous controllers and saves "
             "transmissions (slave side: trigger or heartbeat h). Rerun: <code>python "
             "examples/e3_bandwidth.py --out DIR</code>.")
    rows = []
    ierows = []
    for h in hs(cfg):
        base = ctx.run(key("periodic", h)).metrics
        for s in PRESETS:
            r = ctx.run(key(s, h))
            m = r.metrics
            A = r.summary["N"] + 1
            rows.append([key(s, h), LABEL[s], h, m["control_updates_total"],
                         m["control_updates_total"] / (A * T),
                         100.0 * (1 - m["control_updates_total"] / base["control_updates_total"]),
                         m["forward"], m["forward"] / T, m["forward_saved_pct"],
                         m["backward"], m["backward"] / T, m["backward_saved_pct"],
                         m["final_sync_error"], m["sync_error_rms"]])
            res = r.result
            streams = [("control", k) for k in range(A)] + [("forward", None),
                                                              ("backward", None)]
            for kind, agent in streams:
                es = event_stats(res, kind, agent)
                name = f"ctrl {agent_name(agent)}" if kind == "control" else kind
                ierows.append([key(s, h), name, es["count"], es["rate"], es["min"], es["mean"],
                               es["p1"], es["p5"], es["p50"], es["frac_dt"], es["zeno_free"]])
    sec.blocks.append(table(
        "E3_counts", f"E3: events over {T:g} s and percent saved against the periodic baseline "
        "at the same h",
        ["run", "scheme", "h [s]", "ctrl updates (all agents)", "ctrl rate per agent [1/s]",
         "ctrl saved [%]", "fwd tx", "fwd rate [1/s]", "fwd saved [%]", "bwd tx",
         "bwd rate [1/s]", "bwd saved [%]", "final sync err [rad]", "sync err RMS [rad]"], rows))
    sec.blocks.append(table(
        "E3_iet", "E3: inter-event intervals per stream [s] and Zeno / chattering check "
        "(fraction of intervals equal to dt; Zeno-free = min interval > 0)",
        ["run", "stream", "count", "rate [1/s]", "min", "mean", "p1", "p5", "p50",
         "fraction = dt", "Zeno-free"], ierows))
    h0 = hs(cfg)[0]
    etc = ctx.run(key("etc", h0)).metrics
    com = ctx.run(key("etcom", h0)).metrics
    base = ctx.run(key("periodic", h0)).metrics
    saved_ctrl = 100.0 * (1 - etc["control_updates_total"] / base["control_updates_total"])
    ctx.highlight(f"controller updates saved by Algorithm 1 vs periodic (h = {h0:g} s) [%]",
                  saved_ctrl, key("etc", h0))
    ctx.highlight(f"forward / backward transmissions saved by Algorithm 2 (h = {h0:g} s) [%]",
                  f"{com['forward_saved_pct']:.1f} / {com['backward_saved_pct']:.1f}",
                  key("etcom", h0))
    res_etc = ctx.run(key("etc", h0)).result
    fr = [event_stats(res_etc, "control", k)["frac_dt"] for k in range(4)]
    ctx.highlight("Algorithm 1: fraction of controller inter-event intervals equal to dt "
                  "(min over agents – max)",
                  f"{100 * min(x for x in fr if x is not None):.2g} % – "
                  f"{100 * max(x for x in fr if x is not None):.2g} %" if any(
                      x is not None for x in fr) else "—", key("etc", h0))
    sec.html(_iet_note(res_etc, com))
    for fig, name, cap in (_fig_bars(ctx, h0), _fig_windows(ctx, h0), _fig_zoom(ctx, h0)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    for s in ("etc", "etcom"):
        fig = plot_events(ctx.run(key(s, h0)).result)
        for ax in fig.axes:
            for ln in ax.get_lines():
                ln.set_rasterized(True)
        sec.blocks.append(ctx.figure(fig, f"raster_{s}", f"Event raster of {LABEL[s]} at "
                                     f"h = {h0:g} s (top) and every inter-event interval "
                                     "(bottom, log scale)."))
    return sec


def _fig_bars(ctx: Context, h: float):
    p = plt()
    fig, axes = p.subplots(1, 3, figsize=(11, 3.4))
    names = list(PRESETS)
    for ax, (col, label) in zip(axes, (("control_updates_total", "controller updates"),
                                       ("forward", "forward transmissions"),
                                       ("backward", "backward transmissions")), strict=True):
        vals = [ctx.run(key(s, h)).metrics[col] for s in names]
        bars = ax.bar(range(3), vals, color=["tab:blue", "tab:orange", "0.5"])
        ax.set_xticks(range(3), ["etc", "etcom", "periodic"])
        ax.set_yscale("log")
        ax.set_ylabel(f"{label} [count]")
        for b, v in zip(bars, vals, strict=True):
            ax.text(b.get_x() + b.get_width() / 2, v, str(v), ha="center", va="bottom",
                    fontsize=7)
        ax.grid(alpha=0.3, axis="y", which="both")
    fig.suptitle(f"events over the horizon at h = {h:g} s (log scale)")
    fig.tight_layout()
    return fig, "counts", "Controller updates and transmissions per scheme at the same h."


def _fig_windows(ctx: Context, h: float):
    p = plt()
    res = ctx.run(key("etc", h)).result
    T = res.summary["t_end"]
    w = max(T / 24, 0.25)
    fig, axes = p.subplots(1, 2, figsize=(11, 3.6))
    for k in range(res.summary["N"] + 1):
        d = iet_by_window(res, "control", k, w)
        axes[0].semilogy(d["t"], d["min"], ".-", lw=0.9, label=agent_name(k))
        tc, rate = rate_by_window(res, "control", k, w)
        axes[1].plot(tc, rate, ".-", lw=0.9, label=agent_name(k))
    axes[0].axhline(res.summary["dt"], color="k", ls=":", lw=0.8, label="dt")
    axes[0].set_ylabel("min inter-event time in window [s]")
    axes[1].set_ylabel("controller updates per second")
    axes[1].axhline(1 / res.summary["dt"], color="k", ls=":", lw=0.8, label="1/dt")
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, ncol=3)
    fig.suptitle(f"Algorithm 1 (h = {h:g} s): windowed minimum inter-event time and update rate "
                 f"(windows of {w:.3g} s)")
    fig.tight_layout()
    return fig, "iet_windows", ("Algorithm 1: minimum controller inter-event time and update rate "
                                "per time window (Remark on the minimum IET).")


def _iet_note(res, com: dict) -> str:
    """The data-driven comparison with the paper's Zeno / minimum-IET statements."""
    A = res.summary["N"] + 1
    T = res.summary["t_end"]
    dt = res.summary["dt"]
    t_late = T / 10
    w = max(T / 24, 0.25)
    mins, late_mins, fr, last = [], [], [], []
    for k in range(A):
        t = res.event_times("control", k)
        d = np.diff(t)
        mins.append(float(d.min()) if d.size else float("nan"))
        late = d[t[1:] > t_late]
        late_mins.append(float(late.min()) if late.size else float("nan"))
        fr.append(float(np.mean(d < 1.5 * dt)) if d.size else float("nan"))
        last.append(float(t[-1]) if t.size else 0.0)
    t_stop = min(last)
    stopped = t_stop < T - 2 * w
    t_hi = t_stop - w if stopped else T
    plateau = []
    for k in range(A):
        tc, rate = rate_by_window(res, "control", k, w)
        sel = rate[(tc > t_late) & (tc < t_hi)]
        plateau.append(float(np.median(sel)) if sel.size else float(rate[-1]))
    e_mid = res.sync_error_at(0.5 * (t_late + t_hi))
    rate_txt = (
        f"the update rate settles at {min(plateau):.0f}–{max(plateau):.0f} per second per agent "
        f"({100 * min(plateau) * dt:.0f}–{100 * max(plateau) * dt:.0f} % of the loop rate) and "
        "stays there while the errors keep decaying exponentially (sync error "
        f"{e_mid:.2g} rad at t = {0.5 * (t_late + t_hi):.3g} s): once ε e^(−νt) has decayed the "
        "trigger is purely relative (|ρ| + κ|ε| against (σ/2)|r|), so it fires at a constant "
        "rate however small the errors are. ")
    if stopped:
        rate_txt += (
            f"The updates stop only at t ≈ {t_stop:.3g} s, when the sync error has reached "
            f"{res.sync_error_at(t_stop):.2g} rad: the state has become a fixed point in double "
            "precision (ρ = ε = 0 exactly), a numerical artefact, not a property of the "
            "trigger; with sensor noise a real controller would keep firing. The total saving "
            "over a horizon therefore depends on the horizon length. ")
    return (
        "<p class='note'><b>Against the paper.</b> (i) Zeno: no stream ever has two events in "
        "one step (every Zeno-free entry is yes; in discrete time this holds by construction). "
        f"(ii) Minimum IET of Algorithm 1: over the whole run it is {min(mins):.3g} s "
        f"(= dt), but intervals equal to dt are rare ({100 * min(fr):.2g}–{100 * max(fr):.2g} % "
        f"per agent) and occur in the initial transient; after t = {t_late:.3g} s the minimum "
        f"is {np.nanmin(late_mins):.3g} s. The paper's Remark warns that the minimum IET may "
        "become small as t → ∞; here it does not shrink further, but " + rate_txt +
        "The controller-side saving of Algorithm 1 is a constant factor, not a vanishing update "
        f"rate. (iii) Algorithm 2's master trigger saves {com['forward_saved_pct']:.1f} % of the "
        "forward transmissions; the slave side is dominated by the heartbeat "
        f"({com['backward_saved_pct']:.1f} % saved at this h): the slave trigger almost never "
        "fires before h, so backward savings need a larger h (E5).</p>")


def _fig_zoom(ctx: Context, h: float):
    """Event rasters of both event-triggered schemes in a short early and a late window."""
    p = plt()
    fig, axes = p.subplots(2, 2, figsize=(11, 5.2), sharey="row")
    for row, s in enumerate(("etc", "etcom")):
        res = ctx.run(key(s, h)).result
        T = res.summary["t_end"]
        A = res.summary["N"] + 1
        span = min(0.5, T / 4)
        late = min(T, max(T / 3, 2 * span))  # a late window while updates are still active
        streams = [(f"ctrl {agent_name(k)}", res.event_times("control", k)) for k in range(A)]
        streams += [("fwd m→s", res.event_times("forward")),
                    ("bwd s→m", res.event_times("backward"))]
        for col, (a, b) in enumerate(((0.0, span), (late - span, late))):
            ax = axes[row, col]
            for y, (_, t) in enumerate(streams):
                sel = t[(t >= a) & (t <= b)]
                ax.vlines(sel, y - 0.35, y + 0.35, lw=0.7, color=f"C{y}")
            ax.set_xlim(a, b)
            ax.set_yticks(range(len(streams)), [n for n, _ in streams], fontsize=7)
            ax.set_title(f"{LABEL[s]}: {a:.3g}–{b:.3g} s", fontsize=9)
            ax.grid(alpha=0.3, axis="x")
            if row == 1:
                ax.set_xlabel("time [s]")
    fig.tight_layout()
    return fig, "raster_zoom", ("Event rasters in the first half second and in a half second "
                                "at T/3 (each tick one controller update or transmission; "
                                "dt = 1 ms). Algorithm 2's controllers are continuous (updated "
                                "every step) and are not in the event log.")

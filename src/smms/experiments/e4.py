"""E4 — scheduling protocols: TOD vs Round-Robin vs random vs unconstrained (``all``).

Preset ``e4-protocols`` (Algorithm 1, N = 3, seeded random-walk backward delay): every protocol
at the same ``h`` and several seeds (the seed changes the random protocol's picks and the delay
realisation). Error (RMS, final, settling time; arms and virtual systems) against the number of
slave-to-master messages, mean ± std over seeds.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.metrics import virtual_sync_error
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, mean_std, plt, pm, scenario, sim_job, table

ID = "E4"
TITLE = "E4 — Protocols: TOD vs Round-Robin vs random vs unconstrained"
PROTOCOLS = ("tod", "rr", "random", "all")
LABEL = {"tod": "TOD", "rr": "Round-Robin", "random": "random", "all": "all (unconstrained)"}


def duration(cfg: Config) -> float:
    return cfg.pick(40.0, 30.0, 2.0)


def seeds(cfg: Config) -> int:
    return cfg.pick(10, 5, 2)


def hs(cfg: Config) -> list[float]:
    return cfg.pick([0.02, 0.1, 0.2], [0.02, 0.1], [0.1])


def key(proto: str, h: float, seed: int) -> str:
    return f"E4.{proto}.h{h:g}.s{seed}"


def plan(cfg: Config) -> list[Job]:
    """Every protocol × h × seed; seed 0 keeps its result for the time-series figure."""
    T = duration(cfg)
    return [sim_job(key(pr, h, sd), scenario("e4-protocols", {
        "duration": T, "network.h": h, "network.protocol": pr, "seed": sd}), keep=sd == 0)
        for h in hs(cfg) for pr in PROTOCOLS for sd in range(seeds(cfg))]


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E4."""
    sec = Section(ID, TITLE)
    S = seeds(cfg)
    sec.text(f"Algorithm 1, N = 3, horizon {duration(cfg):g} s, random-walk backward delay "
             f"(bound 80 ms, rate 0.5), {S} seeds per point (seed → random picks and delay "
             "realisation). Messages = slave-to-master messages (one per instant for TOD / RR / "
             "random, N per instant for <code>all</code>). Rerun: <code>python "
             "examples/e4_protocols.py --out DIR</code>.")
    per = []
    agg = []
    for h in hs(cfg):
        for pr in PROTOCOLS:
            ms = [ctx.run(key(pr, h, sd)).metrics for sd in range(S)]
            for sd, m in enumerate(ms):
                per.append([key(pr, h, sd), LABEL[pr], h, sd, m["sync_error_rms"],
                            m["final_sync_error"], m["settling_time"], m["virtual_sync_rms"],
                            m["backward_messages"], m["control_updates_total"]])
            agg.append([LABEL[pr], h, S, pm([m["sync_error_rms"] for m in ms], 4),
                        pm([m["final_sync_error"] for m in ms]),
                        pm([m["settling_time"] for m in ms]),
                        pm([m["virtual_sync_rms"] for m in ms], 4),
                        pm([m["backward_messages"] for m in ms], 4)])
    sec.blocks.append(table(
        "E4_protocols", "E4: mean ± std over seeds at equal h (errors in rad, times in s)",
        ["protocol", "h [s]", "seeds", "sync err RMS", "final sync err", "settling time",
         "virtual sync err RMS", "slave→master messages"], agg))
    hh = max(hs(cfg))
    tod = [ctx.run(key("tod", hh, sd)).metrics["virtual_sync_rms"] for sd in range(S)]
    rr = [ctx.run(key("rr", hh, sd)).metrics["virtual_sync_rms"] for sd in range(S)]
    ctx.highlight(f"virtual sync error RMS, TOD vs RR (N = 3, h = {hh:g} s, {S} seeds) [rad]",
                  f"{pm(tod, 4)} vs {pm(rr, 4)}", f"E4.*.h{hh:g}")
    tod = [ctx.run(key("tod", hh, sd)).metrics["sync_error_rms"] for sd in range(S)]
    rr = [ctx.run(key("rr", hh, sd)).metrics["sync_error_rms"] for sd in range(S)]
    ctx.highlight(f"arm sync error RMS, TOD vs RR (N = 3, h = {hh:g} s) [rad]",
                  f"{pm(tod, 4)} vs {pm(rr, 4)}", f"E4.*.h{hh:g}")
    sec.html(_note(ctx, hh))
    for fig, name, cap in (_fig_tradeoff(ctx), _fig_series(ctx)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    sec.blocks.append(table("E4_runs", "E4: every run", [
        "run", "protocol", "h [s]", "seed", "sync err RMS", "final sync err", "settling time",
        "virtual sync err RMS", "messages", "ctrl updates"], per))
    return sec


def _fig_tradeoff(ctx: Context):
    p = plt()
    cfg = ctx.cfg
    S = seeds(cfg)
    fig, axes = p.subplots(1, 2, figsize=(11, 3.8))
    markers = {"tod": "o", "rr": "s", "random": "^", "all": "D"}
    for pr in PROTOCOLS:
        for col, ax in (("sync_error_rms", axes[0]), ("virtual_sync_rms", axes[1])):
            xs, ys, es = [], [], []
            for h in hs(cfg):
                ms = [ctx.run(key(pr, h, sd)).metrics for sd in range(S)]
                mx, _ = mean_std([m["backward_messages"] for m in ms])
                my, sy = mean_std([m[col] for m in ms])
                xs.append(mx)
                ys.append(my)
                es.append(sy)
            ax.errorbar(xs, ys, yerr=es, marker=markers[pr], capsize=3, lw=1.0,
                        label=LABEL[pr])
    from matplotlib.ticker import NullFormatter

    for ax, lab in zip(axes, ("arm sync error RMS [rad]", "virtual sync error RMS [rad]"),
                       strict=True):
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("slave→master messages over the horizon [count]")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    fig.suptitle("error against transmissions (points: h = " +
                 ", ".join(f"{h:g}" for h in hs(cfg)) + " s; bars: ± std over seeds)")
    fig.tight_layout()
    return fig, "tradeoff", "Error against slave-to-master messages, mean ± std over seeds."


def _fig_series(ctx: Context):
    p = plt()
    h = max(hs(ctx.cfg))
    fig, axes = p.subplots(1, 2, figsize=(11, 3.6))
    for pr in PROTOCOLS:
        res = ctx.run(key(pr, h, 0)).result
        axes[0].semilogy(res.t, res.sync_max, lw=1.0, label=LABEL[pr])
        axes[1].semilogy(res.t, np.maximum(virtual_sync_error(res), 1e-12), lw=1.0,
                         label=LABEL[pr])
    axes[0].set_ylabel(r"$\max_i|q_m-\check q_{si}|$ [rad]")
    axes[1].set_ylabel(r"$\max_i|x_m-\check x_{si}|$ [rad]")
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"seed 0, h = {h:g} s")
    fig.tight_layout()
    return fig, "series", "Arm and virtual-system synchronization errors per protocol (seed 0)."


def _note(ctx: Context, h: float) -> str:
    """Data-driven comparison of the protocols at the largest h."""
    S = seeds(ctx.cfg)
    mu = {pr: mean_std([ctx.run(key(pr, h, sd)).metrics["sync_error_rms"] for sd in range(S)])
          for pr in PROTOCOLS}
    vmu = {pr: mean_std([ctx.run(key(pr, h, sd)).metrics["virtual_sync_rms"]
                         for sd in range(S)]) for pr in PROTOCOLS}
    best = min(PROTOCOLS, key=lambda pr: mu[pr][0])
    rel = 100 * (mu["tod"][0] - mu["rr"][0]) / mu["rr"][0]
    spread = 100 * max(mu["tod"][1], mu["rr"][1]) / mu["rr"][0]
    picks = ctx.run(key("tod", h, 0)).summary["tod_picks"]
    return (
        "<p class='note'>At h = " + f"{h:g} s the lowest mean arm error RMS is "
        f"{LABEL[best]}'s; TOD's is {rel:+.2f} % relative to Round-Robin "
        f"(virtual systems: TOD {vmu['tod'][0]:.4g} vs RR {vmu['rr'][0]:.4g} rad). "
        + ("<b>TOD does not beat Round-Robin here</b>" if rel >= -2 * spread else
           "TOD is better than Round-Robin here") +
        f" (difference {abs(mu['tod'][0] - mu['rr'][0]):.2g} rad, seed std ≤ "
        f"{max(mu['tod'][1], mu['rr'][1]):.2g} rad: "
        + ("larger than the spread" if abs(mu["tod"][0] - mu["rr"][0]) >
           2 * max(mu["tod"][1], mu["rr"][1]) else "within the spread") + "). "
        "With three slaves every protocol refreshes a slave at least about every N·h, faster "
        "than the closed loop's slowest pole, so the protocol changes the arm error by about a "
        "percent at most. TOD's greedy choice (largest "
        f"ηᵀQη now; picks of seed 0: {picks}) favours the slaves whose value moves most and "
        "starves the others for longer than RR would; the paper's theorems give TOD a stability "
        "certificate, not an optimality guarantee. The unconstrained <code>all</code> spends N "
        "times the messages for essentially the same error. E7 repeats TOD vs RR up to "
        "N = 50.</p>")

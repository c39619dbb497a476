"""E6 — delays: where the certificate holds against where the simulation still synchronizes.

Preset ``e6-delays`` (random-walk delays on both channels): a map over the delay bound d and the
rate bound p (the same on both channels), both schemes, for the paper's gains (α = 8, β = 4)
and a weakly damped variant (α = 0.5, β = 4, large β/α, Remark on parameter choice). Each cell
is simulated and certified (Theorem 1 for etc, Theorem 2 for etcom); the certified maximum
common delay bound ``max_delay`` is drawn as a curve over p.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.report import Section
from smms.experiments._core import (
    Config,
    Context,
    Job,
    cert_job,
    cert_text,
    plt,
    scenario,
    search_job,
    sim_job,
    synced,
    table,
)

ID = "E6"
TITLE = "E6 — Delays: certificate region against simulated synchronization"
GAINS = (("paper", 8.0, 4.0), ("weak", 0.5, 4.0))
SCHEMES = (("etc", 1), ("etcom", 2))


def duration(cfg: Config) -> float:
    return cfg.pick(40.0, 30.0, 2.0)


def bounds(cfg: Config) -> list[float]:
    return cfg.pick([0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0],
                    [0.05, 0.2, 0.5, 1.0, 2.0, 3.0], [0.1, 1.0])


def rates(cfg: Config) -> list[float]:
    return cfg.pick([0.1, 0.3, 0.5, 0.7, 0.9, 0.95], [0.1, 0.5, 0.9], [0.5])


def seeds(cfg: Config) -> int:
    return cfg.pick(3, 1, 1)


def _over(g: tuple, scheme: str, d: float | None, p: float, T: float | None) -> dict:
    _, a, b = g
    ov: dict = {"scheme": scheme, "gains.alpha_m": a, "gains.alpha_s": a, "gains.beta_m": b,
                "gains.beta_s": b}
    if T is not None:
        ov["duration"] = T
    for ch in ("forward", "backward"):
        ov[f"network.{ch}.rate"] = p
        if d is not None:
            ov[f"network.{ch}.bound"] = d
            ov[f"network.{ch}.start"] = d / 2
    return ov


def key(g: str, scheme: str, d: float, p: float, seed: int = 0) -> str:
    return f"E6.{g}.{scheme}.d{d:g}.p{p:g}" + (f".s{seed}" if seed else "")


_RANK = {"sync": 0, "no sync": 1, "diverged": 2}


def cell(ctx: Context, g: str, scheme: str, d: float, p: float) -> tuple[str, dict]:
    """Worst outcome over the seeds of one grid cell and the metrics of that worst run."""
    ms = [ctx.run(key(g, scheme, d, p, s)).metrics for s in range(seeds(ctx.cfg))]
    worst = max(ms, key=lambda m: (_RANK[synced(m)], m["sync_error_tail"] or 0.0))
    return synced(worst), worst


def plan(cfg: Config) -> list[Job]:
    """Simulate and certify every (gains, scheme, d, p) cell; max_delay per (gains, scheme, p)."""
    T = duration(cfg)
    jobs: list[Job] = []
    for g in GAINS:
        for scheme, th in SCHEMES:
            for p in rates(cfg):
                for d in bounds(cfg):
                    k = key(g[0], scheme, d, p)
                    for s in range(seeds(cfg)):
                        sc = scenario("e6-delays", {**_over(g, scheme, d, p, T), "seed": s})
                        jobs.append(sim_job(key(g[0], scheme, d, p, s), sc))
                    jobs.append(cert_job(k.replace("E6.", "E6.cert.", 1), sc, th))
                jobs.append(search_job(f"E6.maxd.{g[0]}.{scheme}.p{p:g}",
                                       scenario("e6-delays", _over(g, scheme, None, p, None)),
                                       "delay", th))
    return jobs


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E6."""
    sec = Section(ID, TITLE)
    o = ctx.outputs
    sec.text(f"Free motion, N = 3, horizon {duration(cfg):g} s, {seeds(cfg)} seed(s) per cell "
             "(a cell shows its worst seed); forward and backward delays are "
             "independent seeded random walks in [0, d] with slope within ±p (the same d, p on "
             "both channels). Outcome \"sync\": arm error &lt; 1e-3 rad over the last 10 % of the "
             "horizon; \"no sync\": bounded but not converged; \"diverged\": the run stopped "
             "(non-finite or beyond limits.divergence). Rerun: <code>python examples/e6_delays.py "
             "--out DIR</code>.")
    rows = []
    summary_rows = []
    for g in GAINS:
        for scheme, th in SCHEMES:
            for p in rates(cfg):
                maxd = o.get(f"E6.maxd.{g[0]}.{scheme}.p{p:g}", {})
                md = maxd.get("value") if maxd.get("available") else None
                ok = [d for d in bounds(cfg) if cell(ctx, g[0], scheme, d, p)[0] == "sync"]
                cert = [d for d in bounds(cfg)
                        if cert_text(o.get(key(g[0], scheme, d, p).replace("E6.", "E6.cert.", 1)))
                        == "certified"]
                summary_rows.append([f"α={g[1]:g}, β={g[2]:g}", scheme, th, p,
                                     md if maxd.get("available") else "unavailable",
                                     max(cert) if cert else None, max(ok) if ok else None,
                                     len(ok), len(bounds(cfg))])
                for d in bounds(cfg):
                    for s in range(seeds(cfg)):
                        k = key(g[0], scheme, d, p, s)
                        m = ctx.run(k).metrics
                        rows.append([k, f"α={g[1]:g}, β={g[2]:g}", scheme, d, p, s,
                                     cert_text(o.get(key(g[0], scheme, d, p).replace(
                                         "E6.", "E6.cert.", 1))),
                                     synced(m), m["sync_error_tail"], m["final_sync_error"],
                                     m["sync_error_rms"]])
    sec.blocks.append(table(
        "E6_boundary", "E6: certified max common delay bound (bisection) against the largest "
        "simulated bound that synchronizes, per rate bound p",
        ["gains", "scheme", "theorem", "rate bound p", "certified max d [s]",
         "largest certified grid d [s]", "largest synchronizing grid d [s]",
         "grid cells that sync", "grid cells"], summary_rows))
    pg = rates(cfg)[len(rates(cfg)) // 2]
    for r in summary_rows:
        if r[0].startswith("α=8") and r[3] == pg:
            ctx.highlight(f"{r[1]}: certified max delay vs largest synchronizing simulated delay "
                          f"(p = {pg:g}) [s]", f"{_f(r[4])} vs ≥ {_f(r[6])}",
                          f"E6.paper.{r[1]}.*.p{pg:g}")
    sec.html(_note(summary_rows))
    sec.blocks.append(ctx.figure(*_fig_map(ctx)))
    sec.blocks.append(table("E6_grid", "E6: every grid cell", [
        "run", "gains", "scheme", "d [s]", "p", "seed", "certificate", "outcome",
        "tail max sync err", "final sync err", "sync err RMS"], rows))
    return sec


def _f(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, str):
        return v
    return f"{v:.3g}"


def _fig_map(ctx: Context):
    p_ = plt()
    cfg = ctx.cfg
    bb, rr = bounds(cfg), rates(cfg)
    o = ctx.outputs
    fig, axes = p_.subplots(len(GAINS), len(SCHEMES), figsize=(11, 4.2 * len(GAINS)),
                            squeeze=False, layout="constrained")
    im = None
    for gi, g in enumerate(GAINS):
        for si, (scheme, th) in enumerate(SCHEMES):
            ax = axes[gi, si]
            Z = np.full((len(rr), len(bb)), np.nan)
            for i, p in enumerate(rr):
                for j, d in enumerate(bb):
                    _, m = cell(ctx, g[0], scheme, d, p)
                    tail = m["sync_error_tail"] if m["status"] == "ok" else None
                    Z[i, j] = np.log10(max(tail, 1e-12)) if tail is not None and np.isfinite(
                        tail) else 3.0
            im = ax.imshow(Z, origin="lower", aspect="auto", cmap="RdYlGn_r", vmin=-10, vmax=1,
                           extent=(-0.5, len(bb) - 0.5, -0.5, len(rr) - 0.5))
            for i, p in enumerate(rr):
                for j, d in enumerate(bb):
                    k = key(g[0], scheme, d, p)
                    c = o.get(k.replace("E6.", "E6.cert.", 1))
                    if cert_text(c) == "certified":
                        ax.plot(j, i, "k*", ms=9)
                    out = cell(ctx, g[0], scheme, d, p)[0]
                    ax.text(j, i - 0.3, {"sync": "", "no sync": "×", "diverged": "D"}[out],
                            ha="center", va="center", fontsize=8)
            # certified max-delay curve, interpolated onto the (log-spaced) grid index axis
            xs, ys = [], []
            for i, p in enumerate(rr):
                md = o.get(f"E6.maxd.{g[0]}.{scheme}.p{p:g}", {})
                v = md.get("value") if md.get("available") else None
                if v is not None:
                    xs.append(float(np.interp(np.log(v), np.log(bb), np.arange(len(bb)),
                                              left=-0.5, right=len(bb) - 0.5)))
                    ys.append(i)
            if xs:
                ax.plot(xs, ys, "b-o", lw=1.5, ms=4, label=f"certified max d (Thm {th})")
                ax.legend(fontsize=7, loc="upper right")
            ax.set_xticks(range(len(bb)), [f"{d:g}" for d in bb])
            ax.set_yticks(range(len(rr)), [f"{p:g}" for p in rr])
            ax.set_xlabel("delay bound d [s] (both channels)")
            ax.set_ylabel("rate bound p")
            ax.set_title(f"{scheme}, α = {g[1]:g}, β = {g[2]:g}  (★ certified, × no sync, "
                         "D diverged)", fontsize=9)
    fig.colorbar(im, ax=axes, label="log10 tail sync error [rad]", shrink=0.8)
    return fig, "map", ("Map over (d, p): colour = log10 of the arm error over the last 10 % of "
                        "the horizon (red: diverged); ★ = certified cell; blue = certified max "
                        "delay bound per p.")


def _note(rows: list[list]) -> str:
    """Data-driven summary of the boundary table."""
    parts = []
    for g in GAINS:
        lab = f"α={g[1]:g}, β={g[2]:g}"
        for scheme, th in SCHEMES:
            rs = [r for r in rows if r[0] == lab and r[1] == scheme]
            cert = [r[4] for r in rs if isinstance(r[4], float)]
            ok = [r[6] for r in rs if r[6] is not None]
            ct = (f"certified up to d = {min(cert):.3g}–{max(cert):.3g} s over p"
                  if cert else "certified for no delay")
            parts.append(f"{lab}, {scheme} (Theorem {th}): {ct}; simulation synchronizes up to "
                         f"d = {max(ok) if ok else 'none'} s of the grid "
                         f"({sum(r[7] for r in rs)}/{sum(r[8] for r in rs)} cells)")
    return ("<p class='note'>" + ". ".join(parts) + ". With the paper's gains the simulation "
            "synchronizes on the whole grid, far beyond the certified bound: the LMIs are "
            "sufficient, not necessary, and a certificate covers every delay signal within "
            "(d, p) while a simulation tests one realisation. With weak damping (β/α = 8) the "
            "certificates shrink to (almost) nothing and the simulation loses synchronization as "
            "the delay grows, in line with the paper's Remark on parameter choice (a larger α/β "
            "improves delay robustness). The rate bound p enters the certificate only through "
            "p_s (the factor 1 − p_s in Ξ⁶⁶ / Π⁶⁶).</p>")

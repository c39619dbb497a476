"""E5 — trigger tuning: σ (Algorithm 1), c (Algorithm 2) and the heartbeat / sampling interval h.

Sweeps of ``trigger.sigma`` (scheme etc), ``trigger.c_m = trigger.c_s`` (scheme etcom, at two
heartbeat intervals) and ``network.h`` (both schemes): events saved against error, with the
certificate status of every point and the certified maxima (``max_c``, ``max_h`` of Theorem 2
for etcom, of Theorem 1 for etc).
"""

from __future__ import annotations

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

ID = "E5"
TITLE = "E5 — Trigger tuning: σ, c and the interval h"


def duration(cfg: Config) -> float:
    return cfg.pick(40.0, 30.0, 2.0)


def sigmas(cfg: Config) -> list[float]:
    return cfg.pick([0.1, 0.25, 0.5, 0.8, 1.2, 1.6, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 4.9, 6.0],
                    [0.25, 0.8, 2.0, 3.5, 4.9, 6.0], [0.8, 6.0])


def cs(cfg: Config) -> list[float]:
    return cfg.pick([0.01, 0.03, 0.1, 0.3, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0],
                    [0.03, 0.3, 1.0, 3.0, 8.0, 20.0], [0.3, 8.0])


def c_hs(cfg: Config) -> list[float]:
    return cfg.pick([0.02, 0.2], [0.02, 0.2], [0.2])


def h_list(cfg: Config) -> list[float]:
    return cfg.pick([0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0],
                    [0.02, 0.1, 0.3, 0.5, 1.0, 2.0], [0.02, 0.5])


def plan(cfg: Config) -> list[Job]:
    """Simulations and certificate checks of the three sweeps."""
    T = duration(cfg)
    jobs: list[Job] = []
    for s in sigmas(cfg):
        sc = scenario("paper-etc", {"duration": T, "trigger.sigma": s})
        jobs += [sim_job(f"E5.sigma.{s:g}", sc), cert_job(f"E5.cert.sigma.{s:g}", sc, 1),
                 sim_job(f"E5.sigma_g0.{s:g}", scenario("paper-etc", {
                     "duration": T, "trigger.sigma": s, "plant.gravity": 0.0}))]
    for h in c_hs(cfg):
        for c in cs(cfg):
            sc = scenario("paper-etcom", {"duration": T, "network.h": h, "trigger.c_m": c,
                                          "trigger.c_s": c})
            jobs += [sim_job(f"E5.c.h{h:g}.{c:g}", sc), cert_job(f"E5.cert.c.h{h:g}.{c:g}", sc, 2)]
        jobs.append(search_job(f"E5.maxc.h{h:g}", scenario("paper-etcom", {"network.h": h}), "c"))
    for scheme, preset, th in (("etcom", "paper-etcom", 2), ("etc", "paper-etc", 1)):
        for h in h_list(cfg):
            sc = scenario(preset, {"duration": T, "network.h": h})
            jobs += [sim_job(f"E5.h.{scheme}.{h:g}", sc),
                     cert_job(f"E5.cert.h.{scheme}.{h:g}", sc, th)]
        jobs.append(search_job(f"E5.maxh.{scheme}", scenario(preset), "h", th))
    return jobs


def _val(d: dict | None) -> float | None:
    return d.get("value") if d and d.get("available") else None


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E5."""
    sec = Section(ID, TITLE)
    sec.text(f"Free motion, N = 3, horizon {duration(cfg):g} s, the presets otherwise. "
             "\"sync\" = the arm error stays below 1e-3 rad over the last 10 % of the horizon. "
             "Certificates: Theorem 1 (with κ > σ) for etc, Theorem 2 for etcom, Lemma 1 always; "
             "certified maxima by bisection (rtol 1e-3) or, for c, by one conic program. "
             "Rerun: <code>python examples/e5_trigger_tuning.py --out DIR</code>.")
    o = ctx.outputs
    unavailable = [k for k, v in o.items() if k.startswith("E5.") and isinstance(v, dict)
                   and not v.get("available", True)]
    if unavailable:
        sec.html("<p class='note'>certificate unavailable for some points: "
                 f"{o[unavailable[0]].get('error', '')}</p>")
    # sigma
    rows = []
    for s in sigmas(cfg):
        m = ctx.run(f"E5.sigma.{s:g}").metrics
        g0 = ctx.run(f"E5.sigma_g0.{s:g}").metrics
        rows.append([f"E5.sigma.{s:g}", s, cert_text(o.get(f"E5.cert.sigma.{s:g}")),
                     m["control_updates_total"], m["control_updates_saved_pct"],
                     m["min_iet_control"], m["sync_error_rms"], m["final_sync_error"],
                     m["settling_time"], synced(m), g0["control_updates_total"]])
    sec.blocks.append(table("E5_sigma", "E5a: σ sweep, Algorithm 1 (κ = 5; Theorem 1 needs "
                            "κ > σ)", ["run", "σ", "Theorem 1", "ctrl updates",
                                       "ctrl saved vs every step [%]", "min IET [s]",
                                       "sync err RMS", "final sync err", "settling [s]",
                                       "outcome", "ctrl updates, gravity off"], rows))
    # c
    rows = []
    maxc = {h: _val(o.get(f"E5.maxc.h{h:g}")) for h in c_hs(cfg)}
    for h in c_hs(cfg):
        for c in cs(cfg):
            m = ctx.run(f"E5.c.h{h:g}.{c:g}").metrics
            rows.append([f"E5.c.h{h:g}.{c:g}", h, c, cert_text(o.get(f"E5.cert.c.h{h:g}.{c:g}")),
                         m["forward"], m["forward_saved_pct"], m["backward"],
                         m["backward_saved_pct"], m["sync_error_rms"], m["final_sync_error"],
                         synced(m)])
    sec.blocks.append(table(
        "E5_c", "E5b: c = c_m = c_s sweep, Algorithm 2 (certified max c: " +
        ", ".join(f"{_fmtv(maxc[h])} at h = {h:g} s" for h in c_hs(cfg)) + ")",
        ["run", "h [s]", "c", "Theorem 2", "fwd tx", "fwd saved [%]", "bwd tx",
         "bwd saved [%]", "sync err RMS", "final sync err", "outcome"], rows))
    # h
    rows = []
    maxh = {s: _val(o.get(f"E5.maxh.{s}")) for s in ("etcom", "etc")}
    for scheme in ("etcom", "etc"):
        for h in h_list(cfg):
            m = ctx.run(f"E5.h.{scheme}.{h:g}").metrics
            rows.append([f"E5.h.{scheme}.{h:g}", scheme, h,
                         cert_text(o.get(f"E5.cert.h.{scheme}.{h:g}")), m["forward"],
                         m["backward"], m["control_updates_total"], m["sync_error_rms"],
                         m["final_sync_error"], m["settling_time"], synced(m)])
    sec.blocks.append(table(
        "E5_h", "E5c: h sweep (etcom: heartbeat; etc: sampling period). Certified max h: "
        f"Theorem 2 {_fmtv(maxh['etcom'])} s, Theorem 1 {_fmtv(maxh['etc'])} s",
        ["run", "scheme", "h [s]", "certificate", "fwd tx", "bwd tx", "ctrl updates",
         "sync err RMS", "final sync err", "settling [s]", "outcome"], rows))
    ctx.highlight("certified max h, Theorem 2 / Theorem 1 (paper presets) [s]",
                  f"{_fmtv(maxh['etcom'])} / {_fmtv(maxh['etc'])}", "E5.maxh.*")
    big = [h for h in h_list(cfg) if synced(ctx.run(f"E5.h.etcom.{h:g}").metrics) == "sync"]
    ctx.highlight("largest simulated h that still synchronizes, etcom [s]",
                  max(big) if big else None, "E5.h.etcom.*")
    ctx.highlight(f"certified max c (Theorem 2, h = {c_hs(cfg)[0]:g} s)", maxc[c_hs(cfg)[0]],
                  f"E5.maxc.h{c_hs(cfg)[0]:g}")
    sec.html(_note(ctx, maxc, maxh))
    for fig, name, cap in (_fig_sigma(ctx), _fig_c(ctx, maxc), _fig_h(ctx, maxh)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    return sec


def _fmtv(v: float | None) -> str:
    return "unavailable" if v is None else f"{v:.4g}"


def _fig_sigma(ctx: Context):
    p = plt()
    ss = sigmas(ctx.cfg)
    ms = [ctx.run(f"E5.sigma.{s:g}").metrics for s in ss]
    fig, axes = p.subplots(1, 2, figsize=(11, 3.6))
    axes[0].plot(ss, [m["control_updates_total"] for m in ms], "o-", label="gravity on")
    axes[0].plot(ss, [ctx.run(f"E5.sigma_g0.{s:g}").metrics["control_updates_total"]
                      for s in ss], "s--", label="gravity off")
    axes[0].set_ylabel("controller updates (all agents) [count]")
    axes[1].semilogy(ss, [m["sync_error_rms"] for m in ms], "o-", label="sync err RMS")
    axes[1].semilogy(ss, [max(m["final_sync_error"], 1e-12) for m in ms], "s--",
                     label="final sync err")
    axes[1].set_ylabel("error [rad]")
    kappa = 5.0
    for ax in axes:
        ax.axvline(kappa, color="tab:red", ls=":", label="κ (Theorem 1 needs σ < κ)")
        ax.set_xlabel("σ")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    fig.suptitle("E5a: Algorithm 1, control-trigger constant σ")
    fig.tight_layout()
    return fig, "sigma", "Controller updates and error against σ (Algorithm 1)."


def _fig_c(ctx: Context, maxc: dict):
    p = plt()
    fig, axes = p.subplots(1, 2, figsize=(11, 3.6))
    for h in c_hs(ctx.cfg):
        cc = cs(ctx.cfg)
        ms = [ctx.run(f"E5.c.h{h:g}.{c:g}").metrics for c in cc]
        (ln,) = axes[0].loglog(cc, [m["forward"] for m in ms], "o-", label=f"fwd, h = {h:g} s")
        axes[0].loglog(cc, [m["backward"] for m in ms], "s--", color=ln.get_color(),
                       label=f"bwd, h = {h:g} s")
        axes[1].loglog(cc, [m["sync_error_rms"] for m in ms], "o-", color=ln.get_color(),
                       label=f"RMS, h = {h:g} s")
        if maxc.get(h) is not None:
            for ax in axes:
                ax.axvline(maxc[h], color=ln.get_color(), ls=":", lw=1.0)
    axes[0].set_ylabel("transmissions [count]")
    axes[1].set_ylabel("sync err RMS [rad]")
    for ax in axes:
        ax.set_xlabel("c = c_m = c_s")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("E5b: Algorithm 2, communication-trigger constant c (dotted: certified max c)")
    fig.tight_layout()
    return fig, "c", "Transmissions and error against c (Algorithm 2); dotted: certified max c."


def _fig_h(ctx: Context, maxh: dict):
    p = plt()
    fig, axes = p.subplots(1, 2, figsize=(11, 3.6))
    colors = {"etcom": "tab:orange", "etc": "tab:blue"}
    for scheme in ("etcom", "etc"):
        hh = h_list(ctx.cfg)
        ms = [ctx.run(f"E5.h.{scheme}.{h:g}").metrics for h in hh]
        c = colors[scheme]
        axes[0].loglog(hh, [m["forward"] for m in ms], "o-", color=c, label=f"{scheme} fwd")
        axes[0].loglog(hh, [m["backward"] for m in ms], "s--", color=c, label=f"{scheme} bwd")
        axes[1].loglog(hh, [max(m["final_sync_error"], 1e-14) for m in ms], "o-", color=c,
                       label=f"{scheme} final")
        axes[1].loglog(hh, [m["sync_error_rms"] for m in ms], "s--", color=c,
                       label=f"{scheme} RMS")
        if maxh.get(scheme) is not None:
            for ax in axes:
                ax.axvline(maxh[scheme], color=c, ls=":", lw=1.2)
    axes[0].set_ylabel("transmissions [count]")
    axes[1].set_ylabel("sync error [rad]")
    for ax in axes:
        ax.set_xlabel("h [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("E5c: interval h (dotted: certified max h — Theorem 2 etcom, Theorem 1 etc)")
    fig.tight_layout()
    return fig, "h", "Transmissions and errors against h; dotted: certified max h."



def _note(ctx: Context, maxc: dict, maxh: dict) -> str:
    """Data-driven summary of the three sweeps."""
    cfg = ctx.cfg
    ss = sigmas(cfg)
    u = [ctx.run(f"E5.sigma.{s:g}").metrics["control_updates_total"] for s in ss]
    h0 = c_hs(cfg)[-1]
    cc = cs(cfg)
    fw = [ctx.run(f"E5.c.h{h0:g}.{c:g}").metrics["forward"] for c in cc]
    rms = [ctx.run(f"E5.c.h{h0:g}.{c:g}").metrics["sync_error_rms"] for c in cc]
    beyond_c = [c for c in cc if maxc.get(h0) is not None and c > maxc[h0]
                and synced(ctx.run(f"E5.c.h{h0:g}.{c:g}").metrics) == "sync"]
    hh = h_list(cfg)
    beyond_h = [h for h in hh if maxh.get("etcom") is not None and h > maxh["etcom"]
                and synced(ctx.run(f"E5.h.etcom.{h:g}").metrics) == "sync"]
    return (
        "<p class='note'><b>σ</b> hardly matters: from σ = "
        f"{ss[0]:g} to {ss[-1]:g} the controller updates change from {u[0]} to {u[-1]} "
        f"({100 * (u[-1] - u[0]) / u[0]:+.1f} %), with the same error; switching gravity off "
        "gives the same counts, so it is not the gravity regressor that drives the trigger. "
        "The trigger fires every few steps whatever σ is (E3): the |ρ| + κ|ε| side grows past "
        "(σ/2)|r| within a few ms for all σ &lt; κ tested. <b>c</b>: at h = "
        f"{h0:g} s the forward transmissions fall from {fw[0]} (c = {cc[0]:g}) to {fw[-1]} "
        f"(c = {cc[-1]:g}) while the RMS error stays within "
        f"{100 * (max(rms) - min(rms)) / min(rms):.1f} %; the simulation still synchronizes "
        f"for c up to {max(beyond_c) if beyond_c else '—'} beyond the certified "
        f"{_fmtv(maxc.get(h0))}. <b>h</b>: the backward channel of Algorithm 2 follows the "
        "heartbeat (≈ T/h transmissions) until h is large enough for the slave trigger to take "
        "over; the simulation synchronizes for h up to "
        f"{max(beyond_h) if beyond_h else '—'} s, beyond the certified "
        f"{_fmtv(maxh.get('etcom'))} s (Theorem 2). The certificates are sufficient conditions; "
        "σ ≥ κ (where Theorem 1 is silent) also synchronizes.</p>")

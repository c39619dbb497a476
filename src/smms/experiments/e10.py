"""E10 — events versus performance: the trigger families (``trigger.kind`` / ``comm_kind``).

Every family of ``docs/semantics.md`` ("Trigger families") over its own parameter, on
``paper-etc`` (control trigger, Algorithm 1), ``panda-etc`` (the same on 7-DOF arms with
armature) and ``paper-etcom`` (communication triggers, Algorithm 2). Per run: controller
updates per second and agent, and transmissions per second, in a transient window (the first
seconds) and an at-rest window (the last seconds), against the arms' sync-error RMS and the
settling time; Pareto fronts per family; the observed minimum inter-event time next to the
guaranteed one of ``regularized`` (τ_min). Two levers that are not families are swept beside
them because they explain the at-rest rate: the gain κ on ``paper-etc`` and the heartbeat h on
``paper-etcom``.

=============  ================================================================================
window         definition (horizon T)
=============  ================================================================================
transient      ``[0, min(5 s, T/4)]``
at rest        ``[T − min(10 s, T/3), T]``
=============  ================================================================================

References: Girard, IEEE TAC 2015 (dynamic); Donkers & Heemels 2012 (mixed); Tabuada 2007,
Borgers & Heemels 2014 (time regularization); the paper's eqs. (eq:event_iota1/2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smms.analysis.metrics import rate_by_window, window_rate
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table

ID = "E10"
TITLE = "E10 — Events versus performance: trigger families"
RMS_TOL = 0.05  # "same RMS": within 5 % of the paper family at its default parameter


@dataclass(frozen=True)
class Series:
    """One Pareto front: a family (or a lever) swept over one parameter on one preset."""

    preset: str      # preset name
    tag: str         # short key
    family: str      # trigger family (or "paper" for the levers)
    label: str       # legend label
    param: str       # the dotted key that is swept
    values: tuple    # its values (full level)
    fixed: tuple = ()  # further (key, value) overrides

    def overrides(self, v: float) -> dict:
        kind = "trigger.comm_kind" if self.preset.endswith("etcom") else "trigger.kind"
        out = {kind: self.family, self.param: v, **dict(self.fixed)}
        if self.param == "trigger.c_s":
            out["trigger.c_m"] = v
        if self.param == "gains.kappa":  # keep σ < κ (Theorem 1 needs κ > σ)
            out["trigger.sigma"] = min(0.8, 0.5 * v)
        return out


def series(cfg: Config) -> list[Series]:
    """The fronts of this level (tiny: one or two points per front, same code paths)."""
    p = cfg.pick
    lam = (("trigger.lambda_eta", 0.01),)
    lam_c = (("trigger.lambda_eta_c", 0.01),)
    out = [
        Series("paper-etc", "etc", "paper", "paper (σ)", "trigger.sigma",
               p((0.2, 0.8, 2.0, 4.0), (0.8, 4.0), (0.8,))),
        Series("paper-etc", "etc", "mixed", "mixed (floor)", "trigger.floor",
               p((0.01, 0.05, 0.2, 1.0), (0.05, 1.0), (0.2,))),
        Series("paper-etc", "etc", "regularized", "regularized (τ_min)", "trigger.tau_min",
               p((0.001, 0.002, 0.003), (0.002, 0.003), (0.002,))),
        Series("paper-etc", "etc", "dynamic", "dynamic (θ_η, λ_η = 0.01)", "trigger.theta_eta",
               p((1e-4, 1e-3, 0.1, 1.0), (1e-3, 1.0), (1e-3,)), lam),
        Series("paper-etc", "etc", "paper", "paper, lower κ (lever)", "gains.kappa",
               p((1.0, 2.0), (1.0,), (1.0,))),
        Series("paper-etc", "etc", "dynamic", "dynamic θ_η = 0.001, lower κ", "gains.kappa",
               p((1.0, 2.0), (1.0,), ()), (("trigger.theta_eta", 1e-3), *lam)),
        Series("panda-etc", "panda", "paper", "paper", "trigger.sigma", (0.8,)),
        Series("panda-etc", "panda", "mixed", "mixed (floor)", "trigger.floor",
               p((0.5, 2.0, 5.0), (2.0,), (2.0,))),
        Series("panda-etc", "panda", "regularized", "regularized (τ_min)", "trigger.tau_min",
               p((0.005, 0.02, 0.05), (0.02,), ())),
        Series("panda-etc", "panda", "dynamic", "dynamic (θ_η, λ_η = 0.01)", "trigger.theta_eta",
               p((1e-3,), (1e-3,), ()), lam),
        Series("paper-etcom", "etcom", "paper", "paper (c_m = c_s)", "trigger.c_s",
               p((0.1, 0.3, 1.0), (0.3, 1.0), (0.3,))),
        Series("paper-etcom", "etcom", "mixed", "mixed (floor_c)", "trigger.floor_c",
               p((1e-3, 1e-2, 3e-2), (1e-2,), (1e-2,))),
        Series("paper-etcom", "etcom", "regularized", "regularized (τ_min,c)",
               "trigger.tau_min_c", p((0.005, 0.01, 0.02), (0.01,), (0.01,))),
        Series("paper-etcom", "etcom", "dynamic", "dynamic (θ_η,c, λ_η,c = 0.01)",
               "trigger.theta_eta_c", p((1e-3, 0.1, 10.0), (0.1,), (0.1,)), lam_c),
        Series("paper-etcom", "etcom", "paper", "paper, longer heartbeat h (lever)",
               "network.h", p((0.05, 0.2), (0.2,), ())),
    ]
    return [s for s in out if s.values]


def duration(cfg: Config, preset: str) -> float:
    if preset.startswith("panda"):
        return cfg.pick(60.0, 20.0, 0.5)
    return cfg.pick(30.0, 15.0, 2.0)


def windows(T: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(transient, at rest) windows of a horizon ``T`` (module docstring)."""
    return (0.0, min(5.0, T / 4)), (T - min(10.0, T / 3), T)


def key(s: Series, i: int) -> str:
    pk = s.param.split(".")[-1]
    return f"E10.{s.tag}.{s.family}.{pk}.{i}"


def plan(cfg: Config) -> list[Job]:
    """Every front × parameter value; every result is kept (windows and figures need it)."""
    jobs = []
    for s in series(cfg):
        T = duration(cfg, s.preset)
        for i, v in enumerate(s.values):
            sc = scenario(s.preset, {"duration": T, **s.overrides(v)})
            jobs.append(sim_job(key(s, i), sc, keep=True))
    return jobs


def _is_ref(s: Series, v: float) -> bool:
    """The paper family at the preset's own parameter (the reference of every ratio)."""
    return s.family == "paper" and ((s.param == "trigger.sigma" and v == 0.8)
                                    or (s.param == "trigger.c_s" and v == 0.3))


def rows_of(cfg: Config, ctx: Context) -> list[dict]:
    """One record per run with the windowed rates (from the kept results)."""
    out = []
    for s in series(cfg):
        T = duration(cfg, s.preset)
        (a0, a1), (b0, b1) = windows(T)
        for i, v in enumerate(s.values):
            r = ctx.run(key(s, i))
            res, m = r.result, r.metrics
            rec = {"key": key(s, i), "series": s, "value": v, "status": m["status"],
                   "rms": m["sync_error_rms"], "settle": m["settling_time"],
                   "final": m["final_sync_error"], "ref": _is_ref(s, v),
                   "min_iet_c": m["min_iet_control"], "min_iet_f": m["min_iet_forward"],
                   "min_iet_b": m["min_iet_backward"]}
            for w, (t0, t1) in (("tr", (a0, a1)), ("rest", (b0, b1))):
                rec[f"ctrl_{w}"] = window_rate(res, "control", t0, t1)
                rec[f"fwd_{w}"] = window_rate(res, "forward", t0, t1)
                rec[f"bwd_{w}"] = window_rate(res, "backward", t0, t1)
            rec["guarantee"] = (v if s.param in ("trigger.tau_min", "trigger.tau_min_c")
                                else None)
            out.append(rec)
    return out


def _rate(rec: dict, w: str) -> float | None:
    """The event rate the front is about: controller updates (etc), transmissions (etcom)."""
    if rec["series"].preset.endswith("etcom"):
        f, b = rec[f"fwd_{w}"], rec[f"bwd_{w}"]
        return None if f is None or b is None else f + b
    return rec[f"ctrl_{w}"]


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables, fronts and conclusions of E10."""
    sec = Section(ID, TITLE)
    recs = rows_of(cfg, ctx)
    Tp, Tq = duration(cfg, "paper-etc"), duration(cfg, "panda-etc")
    (a0, a1), (b0, b1) = windows(Tp)
    (c0, c1), (d0, d1) = windows(Tq)
    sec.text(
        f"Horizons: paper-etc and paper-etcom {Tp:g} s (transient window [{a0:g}, {a1:g}] s, "
        f"at rest [{b0:g}, {b1:g}] s), panda-etc {Tq:g} s (operator on for 0–10 s; transient "
        f"[{c0:g}, {c1:g}] s, at rest [{d0:g}, {d1:g}] s). Rates: controller updates per second "
        "and agent (Algorithm 1; Algorithm 2's controller is continuous) and slave-to-master / "
        "master-to-slave transmissions per second (Algorithm 2). \"RMS vs paper\" compares with "
        "the paper family at the preset's own parameter (σ = 0.8, c = 0.3, h = 20 ms). Every "
        "family other than paper is not covered by Theorem 1/2 (docs/semantics.md). Rerun: "
        "<code>python examples/e10_trigger_families.py --out DIR</code>; one point: "
        "<code>smms run paper-etc --set trigger.kind=dynamic --set trigger.theta_eta=0.001 "
        "--set trigger.lambda_eta=0.01</code>.")
    refs = {r["series"].preset: r for r in recs if r["ref"]}
    rows = []
    for r in recs:
        s = r["series"]
        ref = refs.get(s.preset)
        rel = (100 * (r["rms"] / ref["rms"] - 1)
               if ref and r["status"] == "ok" and r["rms"] is not None else None)
        ratio = _ratio(ref, r, "rest")
        rows.append([r["key"], s.preset, s.label, s.param, r["value"], r["status"], r["rms"],
                     rel, r["settle"], r["final"], r["ctrl_tr"], r["ctrl_rest"], r["fwd_tr"],
                     r["fwd_rest"], r["bwd_tr"], r["bwd_rest"], ratio, r["min_iet_c"],
                     r["min_iet_f"], r["min_iet_b"], r["guarantee"]])
    sec.blocks.append(table(
        "E10_fronts", "E10: every run (errors in rad, times in s, rates per second; ctrl rates "
        "per agent; 'rest cut' = at-rest rate of the paper reference / this run's, for the "
        "front's rate: ctrl for etc, fwd + bwd for etcom)",
        ["run", "preset", "front", "parameter", "value", "status", "sync err RMS",
         "RMS vs paper [%]", "settling time", "final sync err", "ctrl/s transient",
         "ctrl/s at rest", "fwd/s transient", "fwd/s at rest", "bwd/s transient",
         "bwd/s at rest", "rest cut [×]", "min IET ctrl", "min IET fwd", "min IET bwd",
         "guaranteed min IET"], rows))
    best = _best(recs, refs)
    for preset, b in best.items():
        if b is None:
            continue
        ctx.highlight(f"{preset}: largest at-rest event-rate cut at RMS within 5 % of paper",
                      f"{b['cut']:.2f}× ({b['label']} = {b['value']:g})", b["key"])
    sec.html(_note(recs, refs, best))
    for fig, name, cap in (_fig_fronts(recs), _fig_iet(recs), _fig_rates(ctx, cfg)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    return sec


def _ratio(ref: dict | None, r: dict, w: str) -> float | None:
    if ref is None or r["status"] != "ok":
        return None
    a, b = _rate(ref, w), _rate(r, w)
    if a is None or b is None or b <= 0:
        return None
    return a / b


def _best(recs: list[dict], refs: dict) -> dict[str, dict | None]:
    """Per preset: the run with the largest at-rest cut among runs within 5 % RMS of paper."""
    out: dict[str, dict | None] = {}
    for preset, ref in refs.items():
        cands = []
        for r in recs:
            if r["series"].preset != preset or r["status"] != "ok" or r["ref"]:
                continue
            if abs(r["rms"] / ref["rms"] - 1) > RMS_TOL:
                continue
            cut = _ratio(ref, r, "rest")
            if cut is not None:
                cands.append({"key": r["key"], "cut": cut, "label": r["series"].label,
                              "settle": r["settle"],
                              "value": r["value"], "family": r["series"].family,
                              "param": r["series"].param})
        out[preset] = max(cands, key=lambda c: c["cut"]) if cands else None
    return out


def _fmt(v: float | None, d: int = 3) -> str:
    return "—" if v is None else f"{v:.{d}g}"


def _note(recs: list[dict], refs: dict, best: dict) -> str:
    """Data-driven conclusions (every number below is a cell of the table above)."""
    parts = []
    for preset, ref in refs.items():
        scheme = "transmissions (fwd + bwd)" if preset.endswith("etcom") else "controller updates"
        fam_best = {}
        for r in recs:
            s = r["series"]
            if s.preset != preset or s.family == "paper" or s.param.startswith(("gains",
                                                                                 "network")):
                continue
            if r["status"] != "ok" or abs(r["rms"] / ref["rms"] - 1) > RMS_TOL:
                continue
            c = _ratio(ref, r, "rest")
            if c is not None and (s.family not in fam_best or c > fam_best[s.family][0]):
                fam_best[s.family] = (c, s.param.split(".")[-1], r["value"])
        div = sorted({f"{r['series'].family} {r['series'].param.split('.')[-1]} = "
                      f"{r['value']:g}" for r in recs
                      if r["series"].preset == preset and r["status"] != "ok"})
        fams = "; ".join(f"{f}: {c:.2f}× ({p} = {v:g})" for f, (c, p, v) in fam_best.items())
        tr = [(c, r["series"].label, r["value"], r["settle"]) for r in recs
              if r["series"].preset == preset and r["status"] == "ok" and not r["ref"]
              and abs(r["rms"] / ref["rms"] - 1) <= RMS_TOL
              and (c := _ratio(ref, r, "tr")) is not None]
        tr_txt = ""
        if tr:
            c, lab, v, st = max(tr, key=lambda x: x[0])
            tr_txt = (f" Largest transient cut within 5 % RMS: {c:.2f}× ({lab} = {v:g}; "
                      f"settling time {_fmt(st)} s against paper's {_fmt(ref['settle'])} s).")
        b = best.get(preset)
        reach = (b is not None and b["cut"] >= 10 and b["family"] != "paper"
                 and not b["param"].startswith(("gains", "network")))
        parts.append(
            f"<li><b>{preset}</b> (at-rest {scheme} of paper: {_fmt(_rate(ref, 'rest'))}/s, "
            f"transient {_fmt(_rate(ref, 'tr'))}/s, sync RMS {_fmt(ref['rms'], 4)} rad). "
            f"Best at-rest cut per family within 5 % RMS: {fams or 'none'}. Overall best "
            + (f"{b['label']} = {b['value']:g}: {b['cut']:.2f}× (settling time "
               f"{_fmt(b['settle'])} s against {_fmt(ref['settle'])} s)" if b else "none")
            + f". The issue's 10× target is {'reached' if reach else '<b>not</b> reached'} by a "
            "trigger family here." + tr_txt
            + (f" Diverged: {', '.join(div)}." if div else "") + "</li>")
    return (
        "<p class='note'>Findings (the table's numbers):</p><ul>" + "".join(parts) + "</ul>"
        + _explain(recs, refs))


def _explain(recs: list[dict], refs: dict) -> str:
    """The limit-cycle paragraph, with the numbers it cites taken from the runs."""
    kap = sorted((r["value"], r["ctrl_rest"]) for r in recs
                 if r["series"].preset == "paper-etc" and r["series"].family == "paper"
                 and r["series"].param == "gains.kappa" and r["status"] == "ok")
    ref = refs.get("paper-etc")
    if ref is not None:
        kap.append((float(scenario("paper-etc").data["gains"]["kappa"]), ref["ctrl_rest"]))
    kap_txt = ", ".join(f"κ = {k:g}: {_fmt(v)}/s" for k, v in sorted(kap, reverse=True))
    pan = refs.get("panda-etc")
    pan_txt = (f"the Panda's at-rest rate is {_fmt(pan['ctrl_rest'])}/s against planar2's "
               f"{_fmt(ref['ctrl_rest'])}/s" if pan is not None and ref is not None else "")
    return (
        "<p class='note'><b>What the at-rest rate is.</b> On Algorithm 1 the controllers keep "
        "updating after the team has converged because the held torque and the arm's fast "
        "velocity mode form a relay-like limit cycle: between updates the torque error drives "
        "ε = r − r(t_k) at a rate set by κ/M (κ/M₂₂ ≈ 230 1/s on planar2), so ε reaches any "
        "threshold proportional to the previous correction after a time of order M/κ, whatever "
        "the threshold's size. That is why on planar2 σ, the mixed floor and the dynamic "
        f"variable change the at-rest rate by {_spread(recs, refs, 'paper-etc')} (a floor "
        "enlarges the cycle and the final error, it does not slow it), and why a τ_min beyond "
        "the fast mode's time constant destabilizes the loop (the held torque outlasts it). "
        f"The rate follows κ/M instead (paper-etc, {kap_txt}); the armature slows the Panda's "
        f"fast mode ({pan_txt}), so there a regularized τ_min of 20 ms and floors of a few "
        "N m stay stable and cut the transient rate most. On Algorithm 2 the controller is "
        "continuous; at rest the master sends nothing and the slave channel sends only "
        "heartbeats (1/h), so every family leaves the at-rest rate at 1/h and only the "
        "heartbeat h (the interval of Theorem 2) changes it.</p>")


def _spread(recs: list[dict], refs: dict, preset: str) -> str:
    """The largest relative change of the at-rest rate among a preset's converged family runs."""
    ref = refs.get(preset)
    ch = [abs(1.0 / c - 1.0) for r in recs if r["series"].preset == preset
          and not r["series"].param.startswith(("gains", "network"))
          and (c := _ratio(ref, r, "rest")) is not None]
    return f"at most {100 * max(ch):.0f} %" if ch else "—"


_MARK = {"paper": "o", "mixed": "s", "regularized": "^", "dynamic": "D"}
_PANELS = (("paper-etc", "planar2, Algorithm 1: ctrl updates / s / agent"),
           ("panda-etc", "Panda, Algorithm 1: ctrl updates / s / agent"),
           ("paper-etcom", "planar2, Algorithm 2: transmissions / s (fwd + bwd)"))


def _fig_fronts(recs: list[dict]):
    p = plt()
    fig, axes = p.subplots(2, 3, figsize=(15, 7.5))
    for col, (preset, title) in enumerate(_PANELS):
        for row, w in enumerate(("rest", "tr")):
            ax = axes[row, col]
            by: dict[str, list[dict]] = {}
            for r in recs:
                if r["series"].preset == preset and r["status"] == "ok":
                    by.setdefault(r["series"].label, []).append(r)
            for label, rs in by.items():
                xs = [_rate(r, w) for r in rs]
                ys = [r["rms"] for r in rs]
                ok = [(x, y) for x, y in zip(xs, ys, strict=True) if x is not None and x > 0]
                if not ok:
                    continue
                ax.plot(*zip(*ok, strict=True), marker=_MARK[rs[0]["series"].family], lw=1.0,
                        ls="--" if rs[0]["series"].param.startswith(("gains", "network"))
                        else "-", label=label)
            ax.set_xscale("log")
            ax.set_title(f"{title}\n({'at rest' if w == 'rest' else 'transient'})", fontsize=9)
            ax.set_xlabel("events per second")
            ax.set_ylabel("sync error RMS [rad]")
            ax.grid(alpha=0.3, which="both")
            if row == 0:
                ax.legend(fontsize=6)
    fig.suptitle("E10: sync-error RMS against event rate per family (points: the family's "
                 "parameter; dashed: levers; diverged runs omitted)")
    fig.tight_layout()
    return fig, "fronts", ("Pareto fronts: sync-error RMS against the at-rest (top) and transient "
                           "(bottom) event rate, one line per family over its parameter.")


def _fig_iet(recs: list[dict]):
    p = plt()
    rs = [r for r in recs if r["status"] == "ok"]
    fig, ax = p.subplots(figsize=(13, 4.2))
    labels, obs, gua = [], [], []
    for r in rs:
        s = r["series"]
        etcom = s.preset.endswith("etcom")
        labels.append(f"{s.tag}:{s.family}\n{s.param.split('.')[-1]}={r['value']:g}")
        v = r["min_iet_b"] if etcom else r["min_iet_c"]
        obs.append(np.nan if v is None else 1e3 * v)
        gua.append(np.nan if r["guarantee"] is None else 1e3 * r["guarantee"])
    x = np.arange(len(rs))
    ax.bar(x, obs, color=["C2" if np.isfinite(g) else "C0" for g in gua],
           label="observed min inter-event time (ctrl for etc, bwd for etcom)")
    gx = [i for i, g in enumerate(gua) if np.isfinite(g)]
    ax.scatter(gx, [gua[i] for i in gx], marker="_", s=400, color="k", zorder=3,
               label="guaranteed by regularized: τ_min")
    ax.axhline(1.0, color="C3", ls=":", lw=1.0, label="dt = 1 ms (the loop's smallest)")
    ax.set_xticks(x, labels, rotation=90, fontsize=6)
    ax.set_yscale("log")
    ax.set_ylabel("min inter-event time [ms]")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig, "min_iet", ("Observed minimum inter-event time of every converged run and the "
                            "guaranteed lower bound τ_min of regularized (black ticks).")


def _fig_rates(ctx: Context, cfg: Config):
    p = plt()
    fig, ax = p.subplots(figsize=(9, 3.6))
    T = duration(cfg, "paper-etc")
    win = cfg.pick(1.0, 1.0, 0.25)
    for s in series(cfg):
        if s.preset != "paper-etc":
            continue
        i = len(s.values) // 2 if s.family != "paper" or s.param != "trigger.sigma" else \
            list(s.values).index(0.8)
        r = ctx.run(key(s, i))
        if r.metrics["status"] != "ok":
            continue
        A = len(r.summary["control_updates"])
        tt = np.zeros(0)
        rate = None
        for a in range(A):
            tt, ra = rate_by_window(r.result, "control", a, window=win)
            rate = ra if rate is None else rate + ra
        ax.plot(tt, rate / A, lw=1.0, marker=".", label=f"{s.label} = {s.values[i]:g}")
    ax.set_xlim(0, T)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ctrl updates / s / agent")
    ax.set_title(f"paper-etc: update rate in {win:g} s windows (it does not decay at rest)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    return fig, "rate_series", ("Controller update rate over time, one run per front: the rate "
                                "stays at its limit-cycle value after convergence.")

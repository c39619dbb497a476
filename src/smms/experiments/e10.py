"""E10 — events versus accuracy: the trigger families and what Algorithm 1 holds.

Every family of ``docs/semantics.md`` ("Trigger families") over its own parameter, on
``paper-etc`` (control trigger, Algorithm 1), ``panda-etc`` (the same on 7-DOF arms with
armature) and ``paper-etcom`` (communication triggers, Algorithm 2), and beside them the two
holds of Algorithm 1 (``trigger.hold = "torque"``, the paper, and ``"model"``: only Y θ̂(t_k)
held, −κ r every step). Per run: controller updates per second and agent, and transmissions
per second, in a transient window and an at-rest window that starts after the run's own
settling time, against the errors that matter — the sync error at rest (max over the window),
the final error, and (panda-etc) the error while the operator moves. Two levers that are not
families are swept beside them because they explain the at-rest rate: the gain κ on
``paper-etc`` and the heartbeat h on ``paper-etcom``. The fast-mode table checks the cause
(the held −κ r against the mode of rate a = κ·λ_max(M⁻¹)); the dt table, the loop rate.

=============  ================================================================================
window         definition (horizon T, the run's settling time t_s: 2 % of the initial error)
=============  ================================================================================
transient      ``[0, min(5 s, T/4)]``
at rest        ``(t_s + REST_MARGIN, T]``, when at least 2 s long (else none: not at rest)
=============  ================================================================================

"Same accuracy" (the cut's condition): the at-rest max and the final sync error each within
``ACC_TOL`` × the reference's (the paper family at σ = 0.8, c = 0.3, hold = torque). The RMS
over the whole run is no test of that: it is dominated by the first seconds (every variant of
paper-etc is within 0.1 % of it, even floors that raise the final error 30×).

References: Girard, IEEE TAC 2015 (dynamic); Donkers & Heemels 2012 (mixed); Tabuada 2007,
Borgers & Heemels 2014 (time regularization); the paper's eqs. (eq:event_iota1/2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smms.analysis.metrics import rate_by_window, window_max, window_rate
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table

ID = "E10"
TITLE = "E10 — Events versus accuracy: trigger families and the hold of Algorithm 1"
ACC_TOL = 1.25  # "same accuracy": at-rest max and final error ≤ 1.25 × the reference's
REST_MARGIN = 5.0  # s after the settling time before the at-rest window starts
MODEL = (("trigger.hold", "model"),)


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
        Series("paper-etc", "etc", "paper", "hold = model (σ)", "trigger.sigma",
               p((0.2, 0.8, 2.0, 4.0), (0.8, 4.0), (0.8,)), MODEL),
        Series("paper-etc", "etc", "dynamic", "hold = model, dynamic (θ_η, λ_η = 0.01)",
               "trigger.theta_eta", p((1e-3, 1.0), (), ()), (*MODEL, *lam)),
        Series("paper-etc", "etc", "regularized", "hold = model, regularized (τ_min)",
               "trigger.tau_min", p((0.005, 0.02), (0.02,), ()), MODEL),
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
        Series("paper-etc", "etc", "paper", "paper, loop period dt (lever)", "dt",
               p((0.0005, 0.002), (0.0005,), ())),
        Series("paper-etc", "etc", "paper", "hold = model, loop period dt (lever)", "dt",
               p((0.0005, 0.002), (0.0005,), ()), MODEL),
        Series("panda-etc", "panda", "paper", "paper", "trigger.sigma", (0.8,)),
        Series("panda-etc", "panda", "paper", "hold = model", "trigger.sigma", (0.8,), MODEL),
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
    return cfg.pick(30.0, 30.0, 20.0)  # planar2: settling ≈ 11 s; runs take ~0.1 s


def windows(T: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(transient, last third) windows of a horizon ``T``; the at-rest window of a run is
    :func:`rest_window` (after its settling time)."""
    return (0.0, min(5.0, T / 4)), (T - min(10.0, T / 3), T)


def rest_window(settle: float | None, T: float) -> tuple[float, float] | None:
    """The at-rest window ``(t_s + REST_MARGIN, T]`` of a run with settling time ``settle``,
    or None when the run has not settled or the window would be shorter than 2 s."""
    if settle is None or settle + REST_MARGIN > T - 2.0:
        return None
    return settle + REST_MARGIN, T


def operator_window(sc) -> tuple[float, float] | None:
    """While the operator moves the master (``[t_on, t_off]`` of a spring operator)."""
    op = sc.data["operator"]
    if op.get("kind") != "spring":
        return None
    return float(op["t_on"]), float(op["t_off"])


def key(s: Series, i: int) -> str:
    pk = s.param.split(".")[-1]
    hold = "model." if dict(s.fixed).get("trigger.hold") == "model" else ""
    return f"E10.{s.tag}.{hold}{s.family}.{pk}.{i}"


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
    """The paper family at the preset's own parameter and hold (the reference of every
    ratio)."""
    return s.family == "paper" and not s.fixed and (
        (s.param == "trigger.sigma" and v == 0.8) or (s.param == "trigger.c_s" and v == 0.3))


def _same_accuracy(ref: dict, r: dict) -> bool:
    """At-rest max and final sync error each within ``ACC_TOL`` × the reference's."""
    if r["status"] != "ok" or r["rest_max"] is None or ref["rest_max"] is None:
        return False
    return (r["rest_max"] <= ACC_TOL * ref["rest_max"]
            and r["final"] <= ACC_TOL * ref["final"])


def rows_of(cfg: Config, ctx: Context) -> list[dict]:
    """One record per run with the windowed rates and errors (from the kept results)."""
    out = []
    for s in series(cfg):
        T = duration(cfg, s.preset)
        (a0, a1), _ = windows(T)
        opw = operator_window(scenario(s.preset))
        for i, v in enumerate(s.values):
            r = ctx.run(key(s, i))
            res, m = r.result, r.metrics
            rest = rest_window(m["settling_time"], T) if m["status"] == "ok" else None
            rec = {"key": key(s, i), "series": s, "value": v, "status": m["status"],
                   "rms": m["sync_error_rms"], "settle": m["settling_time"],
                   "final": m["final_sync_error"], "ref": _is_ref(s, v),
                   "min_iet_c": m["min_iet_control"], "min_iet_f": m["min_iet_forward"],
                   "min_iet_b": m["min_iet_backward"],
                   "rest_from": None if rest is None else rest[0],
                   "rest_max": None if rest is None else window_max(res.t, res.sync_max, *rest),
                   "op_max": None}
            if opw is not None and min(opw[1], T) > opw[0]:
                rec["op_max"] = window_max(res.t, res.sync_max, opw[0], min(opw[1], T))
            for w, win in (("tr", (a0, a1)), ("rest", rest)):
                for kind, col in (("control", "ctrl"), ("forward", "fwd"), ("backward", "bwd")):
                    rec[f"{col}_{w}"] = (None if win is None
                                         else window_rate(res, kind, win[0], win[1]))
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
        f"Horizons: paper-etc and paper-etcom {Tp:g} s, panda-etc {Tq:g} s (operator on for "
        f"0–10 s). Windows: transient [{a0:g}, {a1:g}] s (panda [{c0:g}, {c1:g}] s); at rest "
        f"from each run's settling time + {REST_MARGIN:g} s to the end (none if the run has not "
        "settled by then: '—'). Rates: controller updates per second and agent (Algorithm 1; "
        "Algorithm 2's controller is continuous) and master-to-slave / slave-to-master "
        "transmissions per second (Algorithm 2). Accuracy: the sync error's max at rest, its "
        "final value, and (panda-etc) its max while the operator moves. A cut counts only at "
        f"the same accuracy: at-rest max and final error within {ACC_TOL:g}× the reference's "
        "(the paper's trigger at σ = 0.8 / c = 0.3 with hold = torque). 'hold = model' is "
        "Algorithm 1 holding only Y θ̂(t_k) (−κ r every step; certified by Theorem 1 with "
        "ε_z ≡ 0, docs/certificates.md); every family other than paper is not covered by "
        "Theorem 1/2 (docs/semantics.md). Rerun: <code>python examples/e10_trigger_families.py "
        "--out DIR</code>; one point: <code>smms run paper-etc --set trigger.hold=model</code>.")
    refs = {r["series"].preset: r for r in recs if r["ref"]}
    rows = []
    for r in recs:
        s = r["series"]
        ref = refs.get(s.preset)
        ratio = _ratio(ref, r, "rest")
        same = _same_accuracy(ref, r) if ref else False
        rows.append([r["key"], s.preset, s.label, s.param, r["value"], r["status"], r["rms"],
                     r["settle"], r["rest_from"], r["rest_max"], r["final"], r["op_max"],
                     same, r["ctrl_tr"], r["ctrl_rest"], r["fwd_tr"], r["fwd_rest"],
                     r["bwd_tr"], r["bwd_rest"], ratio, r["min_iet_c"], r["min_iet_f"],
                     r["min_iet_b"], r["guarantee"]])
    sec.blocks.append(table(
        "E10_fronts", "E10: every run (errors in rad, times in s, rates per second; ctrl rates "
        "per agent; 'rest cut' = at-rest rate of the reference / this run's, for the front's "
        "rate: ctrl for etc, fwd + bwd for etcom)",
        ["run", "preset", "front", "parameter", "value", "status", "sync err RMS",
         "settling time", "at rest from", "max err at rest", "final sync err",
         "max err operator on", "same accuracy", "ctrl/s transient", "ctrl/s at rest",
         "fwd/s transient", "fwd/s at rest", "bwd/s transient", "bwd/s at rest",
         "rest cut [×]", "min IET ctrl", "min IET fwd", "min IET bwd", "guaranteed min IET"],
        rows))
    fast, fast_rows = _fast_table(recs, ctx)
    sec.blocks.append(fast)
    best = _best(recs, refs)
    for preset, b in best.items():
        if b is None:
            continue
        ctx.highlight(f"{preset}: largest at-rest event-rate cut at the same accuracy",
                      f"{b['cut']:.2f}× ({b['label']} = {b['value']:g})", b["key"])
    sec.html(_note(recs, refs, best) + _fast_note(fast_rows, recs))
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
    """Per preset: the run with the largest at-rest cut among runs at the same accuracy."""
    out: dict[str, dict | None] = {}
    for preset, ref in refs.items():
        cands = []
        for r in recs:
            if r["series"].preset != preset or r["status"] != "ok" or r["ref"]:
                continue
            if not _same_accuracy(ref, r):
                continue
            cut = _ratio(ref, r, "rest")
            if cut is not None:
                cands.append({"key": r["key"], "cut": cut, "label": r["series"].label,
                              "settle": r["settle"],
                              "value": r["value"], "family": r["series"].family,
                              "param": r["series"].param})
        out[preset] = max(cands, key=lambda c: c["cut"]) if cands else None
    return out


def _lever(s: Series) -> bool:
    """A swept lever (κ, h, dt), not a trigger parameter."""
    return s.param.startswith(("gains", "network")) or s.param == "dt"


def _hold(s: Series) -> str:
    """The series' ``trigger.hold`` (``torque`` unless fixed)."""
    return dict(s.fixed).get("trigger.hold", "torque")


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
            hold = _hold(s)
            if (s.preset != preset or (s.family == "paper" and hold == "torque")
                    or _lever(s)):
                continue
            if not _same_accuracy(ref, r):
                continue
            c = _ratio(ref, r, "rest")
            name = s.family if hold == "torque" else f"hold = model + {s.family} trigger"
            if c is not None and (name not in fam_best or c > fam_best[name][0]):
                fam_best[name] = (c, s.param.split(".")[-1], r["value"])
        div = sorted({f"{r['series'].family} {r['series'].param.split('.')[-1]} = "
                      f"{r['value']:g}" for r in recs
                      if r["series"].preset == preset and r["status"] != "ok"})
        fams = "; ".join(f"{f}: {c:.2f}× ({p} = {v:g})" for f, (c, p, v) in fam_best.items())
        tr = [(c, r["series"].label, r["value"], r["settle"]) for r in recs
              if r["series"].preset == preset and not r["ref"] and _same_accuracy(ref, r)
              and (c := _ratio(ref, r, "tr")) is not None]
        tr_txt = ""
        if tr:
            c, lab, v, st = max(tr, key=lambda x: x[0])
            tr_txt = (f" Largest transient cut at the same accuracy: {c:.2f}× ({lab} = {v:g}; "
                      f"settling time {_fmt(st)} s against paper's {_fmt(ref['settle'])} s).")
        b = best.get(preset)
        fam_cut = max((c for n, (c, _, _) in fam_best.items() if not n.startswith("hold")),
                      default=None)
        hold_cut = max((c for n, (c, _, _) in fam_best.items() if n.startswith("hold")),
                       default=None)
        parts.append(
            f"<li><b>{preset}</b> (at-rest {scheme} of paper: {_fmt(_rate(ref, 'rest'))}/s, "
            f"transient {_fmt(_rate(ref, 'tr'))}/s, max error at rest "
            f"{_fmt(ref['rest_max'])} rad, final {_fmt(ref['final'])} rad). "
            f"Best at-rest cut per family at the same accuracy: {fams or 'none'}. Overall best "
            + (f"{b['label']} = {b['value']:g}: {b['cut']:.2f}× (settling time "
               f"{_fmt(b['settle'])} s against {_fmt(ref['settle'])} s)" if b else "none")
            + ". The 10× target at the same accuracy is "
            + ("reached" if fam_cut is not None and fam_cut >= 10 else "<b>not</b> reached")
            + " by a trigger family with the paper's hold"
            + ("" if preset.endswith("etcom") else
               (", and " + ("reached" if hold_cut is not None and hold_cut >= 10
                            else "<b>not</b> reached") + " by hold = model"
                + (f" ({hold_cut:.1f}×)" if hold_cut is not None else "")))
            + "." + tr_txt
            + (f" Diverged: {', '.join(div)}." if div else "") + "</li>")
    return (
        "<p class='note'>Findings (the table's numbers):</p><ul>" + "".join(parts) + "</ul>"
        + _explain(recs, refs))


def fast_modes(res) -> np.ndarray:
    """a_k = κ_k · λ_max(M_k⁻¹(q_k)) at each agent's final pose (1/s): the rate of the fast
    velocity mode that a held −κ r(t_k) leaves uncorrected between events (κ: min over
    joints)."""
    sc = res.scenario
    A, n = sc.N + 1, sc.n
    q = np.asarray(res.final_state)[:, :n]
    M = sc.model.mass(np.asarray(res.theta, dtype=float), q).reshape(A, n, n)
    lam_max = np.array([np.linalg.eigvalsh(np.linalg.inv(M[k])).max() for k in range(A)])
    return np.asarray(sc.kappa, dtype=float) * lam_max


def _fast_table(recs: list[dict], ctx: Context):
    """Per agent: the fast mode a, its predicted at-rest rate a/2 and ZOH limit 2/a, against
    the measured at-rest rate of every planar2 / Panda run with a rest window (torque hold,
    and hold = model beside it)."""
    rows = []
    for r in recs:
        s = r["series"]
        if (s.preset == "paper-etcom" or r["rest_from"] is None or s.family != "paper"
                or s.param == "dt"):
            continue
        res = ctx.run(r["key"]).result
        a = fast_modes(res)
        T = float(res.summary["t_end"])
        for k in range(a.size):
            meas = window_rate(res, "control", r["rest_from"], T, agent=k)
            rows.append([r["key"], s.label, r["value"], k, a[k], a[k] / 2, 2e3 / a[k], meas,
                         None if not meas else meas / (a[k] / 2)])
    return table("E10_fast_mode", "E10: the fast velocity mode a = κ·λ_max(M⁻¹(q)) at each "
                 "agent's final pose (agent 0 = master), its predicted at-rest update rate "
                 "a/2 (one update per half period of the relay cycle) and the ZOH limit 2/a "
                 "(a hold longer than 2/a is an unstable explicit step of the mode), against "
                 "the measured at-rest rate of that agent",
                 ["run", "front", "value", "agent", "a [1/s]", "a/2 [1/s]", "2/a [ms]",
                  "measured ctrl/s at rest", "measured / (a/2)"], rows), rows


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
        "ε = r − r(t_k) at the rate a = κ·λ_max(M⁻¹) of the fast velocity mode (the table "
        "above; not κ/M₂₂), so ε reaches any threshold proportional to the previous correction "
        "after a time of order 1/a, whatever the threshold's size. Holding only Y θ̂ (hold = "
        "model) removes the cause: −κ r is not held, ε ≡ 0. That is why on planar2 σ, the "
        "mixed floor and the dynamic "
        f"variable change the at-rest rate by {_spread(recs, refs, 'paper-etc')} (a floor "
        "enlarges the cycle and the final error, it does not slow it), and why a τ_min beyond "
        "the fast mode's time constant destabilizes the loop (the held torque outlasts it). "
        f"The rate follows a ∝ κ instead (paper-etc, {kap_txt}); the armature slows the Panda's "
        f"fast mode ({pan_txt}), so there a regularized τ_min of 20 ms and floors of a few "
        "N m stay stable and cut the transient rate most. On Algorithm 2 the controller is "
        "continuous; at rest the master sends nothing and the slave channel sends only "
        "heartbeats (1/h), so every family leaves the at-rest rate at 1/h and only the "
        "heartbeat h (the interval of Theorem 2) changes it.</p>")


def _fast_note(rows: list[list], recs: list[dict]) -> str:
    """The fast-mode check and the dt dependence, in the tables' numbers."""
    ref = [r for r in rows if r[1] == "paper (σ)" and r[2] == 0.8]
    mod = [r for r in rows if r[1] == "hold = model (σ)" and r[2] == 0.8]
    out = []
    if ref:
        ratios = [r[8] for r in ref if r[8] is not None]
        out.append(
            f"paper-etc, paper's hold: a = {min(r[4] for r in ref):.0f}–"
            f"{max(r[4] for r in ref):.0f} 1/s over the four arms, so a/2 predicts "
            f"{min(r[5] for r in ref):.0f}–{max(r[5] for r in ref):.0f} updates/s; measured "
            f"{min(r[7] or 0 for r in ref):.0f}–{max(r[7] or 0 for r in ref):.0f}/s "
            + (f"(measured/predicted {min(ratios):.2f}–{max(ratios):.2f})" if ratios else "")
            + f"; the ZOH limit 2/a is {min(r[6] for r in ref):.2f}–"
            f"{max(r[6] for r in ref):.2f} ms.")
    if mod:
        out.append("With hold = model the same arms update "
                   f"{min(r[7] or 0 for r in mod):.1f}–{max(r[7] or 0 for r in mod):.1f}/s at "
                   "rest: the mode is no longer excited by a stale −κ r.")
    reg = sorted((r["value"], r["status"]) for r in recs
                 if r["series"].preset == "paper-etc" and r["series"].family == "regularized"
                 and _hold(r["series"]) == "torque")
    if reg:
        out.append("Regularized τ_min against 2/a (paper's hold): " + ", ".join(
            f"{1e3 * v:g} ms: {st}" for v, st in reg) + ".")
    dts = sorted((r["value"], _hold(r["series"]), r["ctrl_rest"]) for r in recs
                 if r["series"].param == "dt" and r["status"] == "ok")
    base = {h: r["ctrl_rest"] for r in recs if r["series"].preset == "paper-etc"
            and r["series"].param == "trigger.sigma" and r["value"] == 0.8
            for h in (_hold(r["series"]),)}
    if dts:
        out.append("Loop period (at-rest ctrl/s per agent): " + "; ".join(
            f"hold = {h}, dt = {1e3 * v:g} ms: {_fmt(c)}" for v, h, c in dts)
            + "; at dt = 1 ms: " + ", ".join(f"hold = {h}: {_fmt(c)}"
                                            for h, c in sorted(base.items())) + ".")
    return ("<p class='note'><b>The fast mode.</b> " + " ".join(out) + "</p>") if out else ""


def _spread(recs: list[dict], refs: dict, preset: str) -> str:
    """The largest relative change of the at-rest rate among a preset's converged family runs."""
    ref = refs.get(preset)
    ch = [abs(1.0 / c - 1.0) for r in recs if r["series"].preset == preset
          and not _lever(r["series"]) and _hold(r["series"]) == "torque"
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
                        ls="--" if _lever(rs[0]["series"])
                        else "-", label=label)
            ax.set_xscale("log")
            ax.set_title(f"{title}\n({'at rest' if w == 'rest' else 'transient'})", fontsize=9)
            ax.set_xlabel("events per second")
            ax.set_ylabel("sync error RMS [rad]")
            ax.grid(alpha=0.3, which="both")
            if not ax.get_lines():  # every run of this panel diverged or had no events
                ax.text(0.5, 0.5, "no run to show", transform=ax.transAxes, ha="center",
                        fontsize=8)
            elif row == 0:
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

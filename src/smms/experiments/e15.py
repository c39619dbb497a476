"""E15 — the paper against the baseline it improves on: P+d at equal bandwidth.

The paper's adaptive, velocity-free controller (Algorithm 1, ``paper-etc``; with the paper's
hold and with ``trigger.hold = "model"``; and the same controller updated every step,
``paper-periodic``) against the P+d controller of SMMS teleoperation under RR/TOD scheduling
(the paper's reference li2019bilateral; ``controller.kind = "pd"``, ``smms.laws.control.pd_law_s``:
τ = −κ q̇ − κλ (q − q_d^recv) + Ĝ(q), the same κ and λ). Equal bandwidth: every variant sends
one n-vector per channel every h = 20 ms, one slave per slave-side instant (TOD or RR), so the
transmission counts are equal by construction — the paper sends its virtual systems' x, the
P+d the arms' q; neither sends a velocity.

Cases (planar2, N = 3, the paper-etc arms and delays):

=============  ==============================================================================
case           what changes
=============  ==============================================================================
free           paper-etc as shipped (TOD), and with Round-Robin
delay ×m       both delay bounds × m (sine delays; forward 0.05 m s, backward 0.08 m s)
payload        every slave's second link 0.5 kg heavier than the model: the P+d compensates
               the master's (nominal) gravity for every arm (``controller.gravity =
               "theta0"``), the paper's controller adapts from θ̂(0) = 0 as always
=============  ==============================================================================

panda          Panda team (``panda-etc-ideal``: master and three slaves carrying 0, 0.5 and 1 kg,
               operator 0–10 s); the payloads are unknown to both controllers: the P+d
               compensates the master's (payload-free) gravity for every arm
               (``controller.gravity = "theta0"``, θ̂ = the master's θ), and as a reference
               the true gravity of each arm (``controller.gravity = "true"``); the paper's
               controller adapts from θ̂(0) = 0

Metrics: final sync error, max error at rest (after the run's settling time + 5 s), settling
time, sync RMS, controller updates per second and agent, transmissions.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.metrics import window_max, window_rate
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table
from smms.robots.planar2 import theta_from_physical

ID = "E15"
TITLE = "E15 — The paper against the P+d baseline at equal bandwidth"
#: (tag, label, preset, overrides): the controllers compared
CONTROLLERS = (
    ("paper", "paper (Algorithm 1, hold = torque)", "paper-etc", {}),
    ("model", "paper, hold = model", "paper-etc", {"trigger.hold": "model"}),
    ("every", "paper, updated every step", "paper-periodic", {}),
    ("pd", "P+d (li2019bilateral)", "paper-periodic", {"controller.kind": "pd"}),
)
REST_MARGIN = 5.0
PAYLOAD = 0.5  # kg added to every slave's second link in the payload case


def duration(cfg: Config) -> float:
    return cfg.pick(30.0, 30.0, 20.0)


def delay_scales(cfg: Config) -> tuple[float, ...]:
    return cfg.pick((2.0, 4.0, 8.0), (4.0,), (4.0,))


def panda_duration(cfg: Config) -> float:
    return cfg.pick(40.0, 15.0, 1.0)


#: (tag, label, overrides) of the Panda case: the payloads are unknown to every controller
PANDA = (
    ("paper", "paper (Algorithm 1, hold = torque)", {}),
    ("model", "paper, hold = model", {"trigger.hold": "model"}),
    ("every", "paper, updated every step", {"scheme": "periodic"}),
    ("pd", "P+d, gravity of the payload-free master", {"scheme": "periodic",
                                                      "controller.kind": "pd",
                                                      "controller.gravity": "theta0"}),
    ("pdtrue", "P+d, each arm's true gravity (payload known)", {
        "scheme": "periodic", "controller.kind": "pd"}),
)


def _panda_jobs(cfg: Config) -> list[Job]:
    base = scenario("panda-etc-ideal")
    nominal = [float(v) for v in np.asarray(base.theta)[0]]  # the master's θ: no payload
    T = panda_duration(cfg)
    jobs = []
    for c, _, ov in PANDA:
        over = {"duration": T, **ov}
        if ov.get("controller.gravity") == "theta0":
            over["gains.theta0"] = nominal
        jobs.append(sim_job(key(c, "panda"), scenario("panda-etc-ideal", over), keep=True))
    return jobs


def cases(cfg: Config) -> list[tuple[str, str, dict]]:
    """(tag, label, overrides on top of the controller's) of this level."""
    base = scenario("paper-etc")
    out = [("free", "free, TOD", {}), ("rr", "free, Round-Robin", {"network.protocol": "rr"})]
    fw, bw = base.data["network"]["forward"], base.data["network"]["backward"]
    def scaled(t: dict, m: float) -> dict:  # the rate bound follows from the new bound
        return {**{k: v for k, v in t.items() if k != "rate"}, "bound": t["bound"] * m}

    for m in delay_scales(cfg):
        out.append((f"d{m:g}", f"delays × {m:g}", {"network.forward": scaled(fw, m),
                                                  "network.backward": scaled(bw, m)}))
    if cfg.mode != "quick":
        out.append(("payload", f"slaves' link 2 + {PAYLOAD:g} kg", _payload(base)))
    return out


def _payload(base) -> dict:
    """Heavier slave links (the plant), and the P+d's gravity of the nominal (master) arm."""
    slaves = [dict(a) for a in base.data["plant"]["slaves"]]
    for a in slaves:
        a["m2"] = float(a["m2"]) + PAYLOAD
    m = base.data["plant"]["master"]
    nominal = theta_from_physical(*(float(m[k]) for k in ("m1", "m2", "l1", "lc1", "lc2",
                                                          "I1", "I2")))
    return {"plant.slaves": slaves, "gains.theta0": [float(v) for v in nominal]}


def key(c: str, case: str) -> str:
    return f"E15.{case}.{c}"


def _overrides(ctrl: dict, case: dict, tag: str, T: float) -> dict:
    over = {"duration": T, **ctrl, **case}
    if "gains.theta0" in over:  # the payload case: only the P+d uses the nominal θ
        if ctrl.get("controller.kind") == "pd":
            over["controller.gravity"] = "theta0"
        else:
            del over["gains.theta0"]
    return over


def plan(cfg: Config) -> list[Job]:
    T = duration(cfg)
    return [sim_job(key(c, tag), scenario(preset, _overrides(ov, cov, tag, T)),
                    keep=tag == "free")
            for tag, _, cov in cases(cfg) for c, _, preset, ov in CONTROLLERS] + _panda_jobs(cfg)


def _rest_max(r, T: float) -> float | None:
    ts = r.metrics["settling_time"]
    if r.result is None or ts is None or ts + REST_MARGIN > T - 2.0:
        return None
    return window_max(r.result.t, r.result.sync_max, ts + REST_MARGIN, T)


def analyze(cfg: Config, ctx: Context) -> Section:
    sec = Section(ID, TITLE)
    T = duration(cfg)
    sec.text(
        f"planar2, N = 3, {T:g} s, h = 20 ms; controllers: "
        + "; ".join(label for _, label, _, _ in CONTROLLERS)
        + ". The P+d: τ = −κ q̇ − κλ (q − q_d^recv) + Ĝ(q) (κ = 5, λ = 1.5 as the paper's), "
        "gravity of the true θ except in the payload case (the master's θ for every arm). Rerun: "
        "<code>smms run paper-periodic --set controller.kind=pd</code>.")
    rows = []
    for tag, label, _ in cases(cfg):
        for c, clabel, _, _ in CONTROLLERS:
            r = ctx.run(key(c, tag))
            m, s = r.metrics, r.summary
            A = len(s["control_updates"])
            rows.append([key(c, tag), label, clabel, m["status"], m["final_sync_error"],
                         _rest_max(r, T) if tag == "free" else None, m["settling_time"],
                         m["sync_error_rms"], m["sync_error_max"],
                         m["control_updates_total"] / A / T, m["forward"], m["backward"],
                         "q (n values)" if c == "pd" else "x (n values)"])
    sec.blocks.append(table(
        "E15_runs", "E15: every run (errors in rad, times in s; ctrl/s per agent; 'max err at "
        "rest' after the settling time + 5 s, free TOD runs only)",
        ["run", "case", "controller", "status", "final sync err", "max err at rest",
         "settling time", "sync err RMS", "max sync err", "ctrl updates/s/agent", "fwd tx",
         "bwd tx", "sent per message"], rows))
    sec.html(_note(rows, cfg))
    prow = _panda_rows(cfg, ctx)
    sec.blocks.append(table(
        "E15_panda", "E15: Panda team, payloads 0 / 0.5 / 1 kg unknown to the controllers "
        "(errors in rad; the operator moves the master for 0–10 s; per-slave final errors)",
        ["run", "controller", "status", "final sync err", "final err s1 (0 kg)",
         "final err s2 (0.5 kg)", "final err s3 (1 kg)", "max err operator on", "settling time",
         "ctrl updates/s/agent", "fwd tx", "bwd tx"], prow))
    sec.html(_panda_note(prow))
    sec.blocks.append(ctx.figure(*_fig(ctx)))
    return sec


def _panda_rows(cfg: Config, ctx: Context) -> list[list]:
    from smms.analysis.metrics import per_slave_sync_error

    T = panda_duration(cfg)
    rows = []
    for c, label, _ in PANDA:
        r = ctx.run(key(c, "panda"))
        m, s = r.metrics, r.summary
        ps = per_slave_sync_error(r.result)
        fin = [float(v) for v in ps[-1]] if ps.size else [None] * 3
        op_t = min(10.0, T)
        rows.append([key(c, "panda"), label, m["status"], m["final_sync_error"], *fin[:3],
                     window_max(r.result.t, r.result.sync_max, 0.0, op_t), m["settling_time"],
                     m["control_updates_total"] / len(s["control_updates"]) / T, m["forward"],
                     m["backward"]])
    return rows


def _panda_note(rows: list[list]) -> str:
    by = {r[0].split(".")[1]: r for r in rows}
    cells = [f"{r[1]}: final {_g(r[3])} (slaves {_g(r[4])}, {_g(r[5])}, {_g(r[6])}), "
             f"{_g(r[9])} updates/s" for r in rows]
    pd, pdt, pa = by.get("pd"), by.get("pdtrue"), by.get("paper")
    verdict = ""
    if pd and pa and pd[3] is not None and pa[3] is not None:
        verdict = (f" With the payloads unknown the P+d ends {pd[3] / pa[3]:.3g}× the paper's "
                   f"final error (its error grows with the payload: {_g(pd[4])} → {_g(pd[6])} "
                   "rad from the 0 kg to the 1 kg slave: a fixed gravity compensation leaves a "
                   "steady offset, the adaptive θ̂ removes it)")
        if pdt and pdt[3] is not None:
            verdict += (f"; with each arm's true gravity the P+d reaches {_g(pdt[3])} rad, "
                        f"{pdt[3] / pa[3]:.3g}× the paper's")
        verdict += "."
    return ("<p class='note'>Panda, unknown payloads: " + "; ".join(cells) + "." + verdict
            + "</p>")


def _note(rows: list[list], cfg: Config) -> str:
    """Findings in the table's numbers: where each controller wins and loses."""
    by = {(r[1], r[2]): r for r in rows}
    parts = []
    for _tag, label, _ in cases(cfg):
        cells = []
        for _, clabel, _, _ in CONTROLLERS:
            r = by[(label, clabel)]
            st = "" if r[3] == "ok" else f" ({r[3]})"
            cells.append(f"{clabel}: final {_g(r[4])}, settling {_g(r[6])} s, "
                         f"{_g(r[9])} updates/s{st}")
        parts.append(f"<li><b>{label}</b>: " + "; ".join(cells) + ".</li>")
    f = {c: by[("free, TOD", lab)] for c, lab, _, _ in CONTROLLERS}
    same_tx = len({(r[10], r[11]) for r in f.values()}) == 1
    return ("<p class='note'>Findings (the table's numbers):</p><ul>" + "".join(parts)
            + "</ul><p class='note'>Transmissions are " + ("equal" if same_tx else "<b>not</b> "
            "equal") + " across the controllers (fwd, bwd per run; equal bandwidth by "
            "construction), and none sends a velocity: the P+d's damping uses the arm's own q̇, "
            "the paper's controller its own virtual system. The P+d has no model to learn and "
            "updates every step; the paper's Algorithm 1 trades updates for an adaptive model "
            "(see the payload case for what the fixed gravity of the P+d costs).</p>")


def _g(v) -> str:
    return "—" if v is None else f"{v:.3g}"


def _fig(ctx: Context):
    p = plt()
    fig, ax = p.subplots(figsize=(9, 3.6))
    for c, clabel, _, _ in CONTROLLERS:
        res = ctx.run(key(c, "free")).result
        ax.semilogy(res.t, np.maximum(res.sync_max, 1e-12), lw=1.0, label=clabel)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\max_i|q_m-(q_{si}-\gamma_i)|$ [rad]")
    ax.set_title("E15: free motion, TOD, equal bandwidth (h = 20 ms)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig, "sync", "Sync error of the four controllers in free motion (TOD)."


__all__ = ["ID", "TITLE", "analyze", "plan", "window_rate"]

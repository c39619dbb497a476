"""E14 — robustness to what the model leaves out: friction, sensors, effort limits.

The paper's controllers are built on the plant's model (eqs. (1)-(2)); a lab's arm has more
(``docs/plants.md``, "Unmodelled physics"). Each unmodelled term is added to the plant only
(the controller, observer, adaptation law and θ̂ never see it) and swept, one at a time, on
two teams, for both schemes and both holds of Algorithm 1:

============  ================================================================================
team          base
============  ================================================================================
planar2       paper-etc written as a DH chain (every arm the master's: the sensor model runs on
              the robot-generic engine only), the operator pulling the master for 0–8 s
panda         ``panda-etc-ideal`` (Panda master and three payload-carrying slaves, operator
              0–10 s); friction levels scale the Gaz et al. friction of ``panda-etc``, effort
              levels scale Franka's limits (87 N m joints 1–4, 12 N m joints 5–7)
============  ================================================================================

Controllers: Algorithm 1 with ``trigger.hold = "torque"`` (the paper) and ``"model"``
(issue 20), Algorithm 2 (scheme ``etcom``; its controller is continuous, nothing is held).
Factors: Coulomb friction (``plant.friction``), encoder quantization and sensor noise
(``plant.sensor``), per-joint effort limits (``plant.effort_limit``). **Packet loss is not
swept**: the compiled simulator has no loss model (``network.faults`` is applied by the live
runtime's network emulator only, ``smms live``), so a loss sweep needs the live runtime.

Metrics per run: final sync error, max sync error over the late window (the last 5 s, after
the operator stops), RMS sync error over the second half of the operator window (during
motion), controller updates per second and agent in the late window, transmissions per
second (forward + backward, whole run), step ends with a saturated torque (the limit books),
settling time.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.metrics import window_max, window_rate, window_rms
from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, plt, scenario, sim_job, table

ID = "E14"
TITLE = "E14 — Robustness to what the model leaves out: friction, sensors, effort limits"
#: (tag, label, overrides) of the controllers compared
CONTROLLERS = (
    ("torque", "Algorithm 1, hold = torque", {}),
    ("model", "Algorithm 1, hold = model", {"trigger.hold": "model"}),
    ("etcom", "Algorithm 2", {"scheme": "etcom"}),
)
TEAMS = ("planar2", "panda")
LATE = 5.0  # s: the late window is the run's last LATE seconds
#: planar2 written as a DH chain (joints about z, gravity along −y; rods along x)
_P2 = {"m1": 1.2, "m2": 1.0, "l1": 0.3, "l2": 0.25, "lc1": 0.15, "lc2": 0.12, "I1": 0.01,
       "I2": 0.008}
PANDA_EFFORT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


def duration(cfg: Config, team: str) -> float:
    return cfg.pick(30.0, 20.0, 2.0) if team == "planar2" else cfg.pick(40.0, 15.0, 1.0)


def levels(cfg: Config, team: str) -> dict[str, tuple]:
    """The swept values of each factor (the ideal plant is always run)."""
    if team == "planar2":
        return {"coulomb": cfg.pick((0.02, 0.05, 0.1), (0.1,), (0.1,)),
                "counts": cfg.pick((2 ** 20, 2 ** 16, 2 ** 12), (2 ** 16,), (2 ** 16,)),
                "noise": cfg.pick((1e-5, 1e-4, 1e-3), (1e-4,), (1e-4,)),
                "effort": cfg.pick((6.0, 4.0, 3.0), (3.0,), (3.0,))}
    return {"coulomb": cfg.pick((0.5, 1.0, 2.0), (1.0,), (1.0,)),
            "counts": cfg.pick((2 ** 20, 2 ** 16), (2 ** 16,), ()),
            "noise": cfg.pick((1e-5, 1e-4), (1e-4,), ()),
            "effort": cfg.pick((1.0, 0.5, 0.25), (0.25,), (0.25,))}


def _planar2_base(T: float) -> dict:
    """paper-etc's raw table with every arm the master's, as a DH chain, operator 0–8 s."""
    raw = scenario("paper-etc", {"duration": T}).data
    p = _P2
    links = [{"a": p["l1"], "alpha": 0.0, "d": 0.0, "theta": 0.0, "mass": p["m1"],
              "com": [p["lc1"] - p["l1"], 0.0, 0.0], "inertia": [0.0, p["I1"], p["I1"], 0.0,
                                                                 0.0, 0.0]},
             {"a": p["l2"], "alpha": 0.0, "d": 0.0, "theta": 0.0, "mass": p["m2"],
              "com": [p["lc2"] - p["l2"], 0.0, 0.0], "inertia": [0.0, p["I2"], p["I2"], 0.0,
                                                                 0.0, 0.0]}]
    keep = ("q0", "dq0")
    arms = [raw["plant"]["master"], *raw["plant"]["slaves"]]
    plant = {"model": "dh", "gravity": 9.81,
             "dh": {"convention": "standard", "links": links, "gravity_dir": [0.0, -1.0, 0.0]},
             "master": {k: arms[0][k] for k in keep if k in arms[0]},
             "slaves": [{k: a[k] for k in keep if k in a} for a in arms[1:]]}
    op = {"kind": "spring", "stiffness": 20.0, "damping": 2.0, "amplitude": [0.3, 0.2],
          "frequency": 0.2, "t_on": 0.0, "t_off": min(8.0, 0.5 * T)}
    return {**{k: v for k, v in raw.items() if k not in ("plant", "operator")},
            "plant": plant, "operator": op}


def _physics(team: str, factor: str, v) -> dict:
    """The ``[plant]`` keys of one factor level."""
    if factor == "ideal":
        return {}
    if factor == "coulomb":
        if team == "planar2":
            return {"friction": {"coulomb": float(v), "smoothing": 0.01}}
        fr = scenario("panda-etc").data["plant"]["friction"]
        return {"friction": {"coulomb": [float(v) * c for c in fr["coulomb"]],
                             "smoothing": list(fr["smoothing"])}}
    if factor == "counts":
        return {"sensor": {"counts_per_rev": int(v)}}
    if factor == "noise":
        return {"sensor": {"noise": float(v)}}
    if team == "planar2":
        return {"effort_limit": float(v)}
    return {"effort_limit": [float(v) * e for e in PANDA_EFFORT]}


def cases(cfg: Config, team: str) -> list[tuple[str, str, object]]:
    """(tag, factor, value) of every plant of this team."""
    out = [("ideal", "ideal", None)]
    for f, vals in levels(cfg, team).items():
        out += [(f"{f}{v:g}", f, v) for v in vals]
    return out


def key(team: str, case: str, ctl: str) -> str:
    return f"E14.{team}.{case}.{ctl}"


def _scenario(cfg: Config, team: str, factor: str, v, ctl_over: dict):
    T = duration(cfg, team)
    phys = _physics(team, factor, v)
    if team == "planar2":
        from smms.scenario import from_dict

        raw = _planar2_base(T)
        raw["plant"] = {**raw["plant"], **phys}
        if "scheme" in ctl_over:
            raw["scheme"] = ctl_over["scheme"]
        if "trigger.hold" in ctl_over:
            raw["trigger"] = {**raw["trigger"], "hold": ctl_over["trigger.hold"]}
        return from_dict(raw, source=f"E14 planar2 {factor} {v}")
    over = {"duration": T, **ctl_over, **{f"plant.{k}": val for k, val in phys.items()}}
    return scenario("panda-etc-ideal", over)


def plan(cfg: Config) -> list[Job]:
    return [sim_job(key(team, tag, c), _scenario(cfg, team, f, v, ov),
                    keep=True)
            for team in TEAMS for tag, f, v in cases(cfg, team) for c, _, ov in CONTROLLERS]


def _saturated(summary: dict) -> int:
    """Step ends with |τ| above the effort bound, summed over agents and joints."""
    lim = (summary.get("plant") or {}).get("limits") or {}
    return int(sum(e.get("saturated", {}).get("steps", 0) for arm in lim.values()
                   for e in arm.values()))


def metrics(r, T: float) -> dict:
    """The E14 metrics of one run (see the module docstring)."""
    res, s, m = r.result, r.summary, r.metrics
    op = res.scenario.data["operator"]
    t1 = min(float(op["t_off"]), T)
    late = (T - LATE, T)
    tx = s["transmissions"]
    return {"status": m["status"], "final": m["final_sync_error"],
            "late_max": window_max(res.t, res.sync_max, *late),
            "motion_rms": window_rms(res.t, res.sync_max, 0.5 * t1, t1),
            # Algorithm 2's controller is continuous: no controller events to count
            "ctrl_late": None if s["scheme"] == "etcom" else window_rate(res, "control", *late),
            "tx_per_s": (tx["forward"] + tx["backward"]) / T, "saturated": _saturated(s),
            "settling": m["settling_time"]}


def analyze(cfg: Config, ctx: Context) -> Section:
    sec = Section(ID, TITLE)
    sec.text(
        "One unmodelled term at a time, in the plant only; planar2 (paper-etc as a DH chain, "
        f"operator 0–8 s, {duration(cfg, 'planar2'):g} s) and Panda (panda-etc-ideal, operator "
        f"0–10 s, {duration(cfg, 'panda'):g} s); Algorithm 1 with both holds and Algorithm 2. "
        "Late window: the last 5 s. Packet loss is not swept: the simulator has no loss model "
        "(network.faults is the live runtime's). Rerun a row: <code>smms run "
        "OUT/E14/scenarios/RUN.toml --json</code>.")
    rows = []
    for team in TEAMS:
        T = duration(cfg, team)
        for tag, f, v in cases(cfg, team):
            for c, clabel, _ in CONTROLLERS:
                d = metrics(ctx.run(key(team, tag, c)), T)
                rows.append([key(team, tag, c), team, f, v, clabel, d["status"], d["final"],
                             d["late_max"], d["motion_rms"], d["ctrl_late"], d["tx_per_s"],
                             d["saturated"], d["settling"]])
    sec.blocks.append(table(
        "E14_runs", "E14: every run (errors in rad; ctrl/s per agent in the last 5 s; tx/s "
        "forward + backward over the run; saturated: agent-joint step ends with |τ| above the "
        "effort bound, for Algorithm 2 counted at logged steps only)",
        ["run", "team", "factor", "value", "controller", "status", "final sync err",
         "late max err", "motion RMS err", "ctrl/s late", "tx/s", "saturated steps",
         "settling time"], rows))
    sec.html(_note(rows))
    sec.blocks.append(ctx.figure(*_fig(ctx, cfg)))
    return sec


def _g(v) -> str:
    return "—" if v is None else f"{v:.3g}"


def _note(rows: list[list]) -> str:
    """Findings in the table's numbers: per team and factor, each controller's late update
    rate, final error and transmissions against its ideal plant; where hold = torque loses."""
    by = {(r[1], r[2], r[3], r[4]): r for r in rows}
    labels = [lab for _, lab, _ in CONTROLLERS]
    parts = []
    for team in TEAMS:
        ideal = {lab: by.get((team, "ideal", None, lab)) for lab in labels}
        items = []
        for (tm, f, v, lab), r in by.items():
            if tm != team or f == "ideal" or lab == labels[2]:
                continue
            i = ideal[lab]
            items.append(f"{f} {v:g}, {lab.split(', ')[1]}: {_g(r[9])} updates/s late (ideal "
                         f"{_g(i[9])}), final {_g(r[6])} rad (ideal {_g(i[6])}), "
                         f"{r[11]} saturated steps")
        for (tm, f, v, lab), r in by.items():
            if tm == team and lab == labels[2] and f != "ideal":
                i = ideal[lab]
                items.append(f"{f} {v:g}, Algorithm 2: {_g(r[10])} tx/s (ideal {_g(i[10])}), "
                             f"final {_g(r[6])} rad (ideal {_g(i[6])})")
        parts.append(f"<li><b>{team}</b>: " + "; ".join(items) + ".</li>")
    return ("<p class='note'>Findings (the table's numbers; hold = torque is the paper's "
            "Algorithm 1):</p><ul>" + "".join(parts) + "</ul>")


def _fig(ctx: Context, cfg: Config):
    p = plt()
    fig, axes = p.subplots(1, len(TEAMS), figsize=(12, 3.6))
    for ax, team in zip(np.atleast_1d(axes), TEAMS, strict=True):
        for tag, f, v in cases(cfg, team):
            res = ctx.run(key(team, tag, "torque")).result
            ax.semilogy(res.t, np.maximum(res.sync_max, 1e-12), lw=0.9,
                        label=f if v is None else f"{f} {v:g}")
        ax.set_title(f"{team}: Algorithm 1 (hold = torque), each unmodelled term")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    np.atleast_1d(axes)[0].set_ylabel(r"$\max_i|q_m-(q_{si}-\gamma_i)|$ [rad]")
    fig.tight_layout()
    return fig, "sync", "Sync error of Algorithm 1 with each unmodelled plant term."


__all__ = ["ID", "TITLE", "analyze", "cases", "duration", "key", "levels", "metrics", "plan"]

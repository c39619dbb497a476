"""E9 — 7-DOF teleoperation: Franka Panda arms with payload-heterogeneous slaves.

Preset ``panda-etc`` under Algorithm 1 and (``scheme = "etcom"``) Algorithm 2: a Panda master
and three Panda slaves carrying 0, 0.5 and 1 kg, the motors' reflected inertia, sine/random
delays, an operator pulling the master for 10 s, then free motion; the plant has Franka's
per-joint effort limits (87 N m joints 1–4, 12 N m joints 5–7, ``plant.effort_limit = "urdf"``)
and the Coulomb friction Gaz et al. identified (issue 19), which the controller does not know.
Both schemes under TOD and Round-Robin, several seeds (the seed changes the random backward
delay), and the certificate of Lemma 1 with Theorem 1/2 for the same gains: its LMIs do not
depend on n (every block is a scalar multiple of Iₙ, so the n-joint problem is the scalar one
⊗ Iₙ), so the certificate of the 2-link presets' gains is the certificate of the 7-DOF team.

Seeds (issue 20): seed 0 is the preset as shipped; every seed ≥ 1 also draws, from its own
stream, each slave's initial joint positions (q0 + U(±0.15) rad per joint) and payload
(U[0, 1.5] kg at the preset's 5 cm offset), so the spread over seeds is a spread over teams, not
only over delay realisations (6e-6 rad before). Per run: the error while the operator moves
(max over the operator window 0–10 s: the master is dragged and the slaves follow through the
delayed, sampled network, so this is the teleoperation tracking error, not a convergence
error), per-slave final errors, the step ends with a saturated torque (the limit books), and
the same team on the ideal plant of the paper (``panda-etc-ideal``: no effort limits, no
friction).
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
    pm,
    scenario,
    sim_job,
    table,
)

ID = "E9"
TITLE = "E9 — 7-DOF teleoperation: Panda arms with payload-heterogeneous slaves"
SCHEMES = (("etc", "panda-etc"), ("etcom", "panda-etc"))  # etcom: scheme = "etcom" on top
PROTOCOLS = (("tod", "TOD"), ("rr", "Round-Robin"))


def duration(cfg: Config) -> float:
    return cfg.pick(60.0, 30.0, 1.0)


def seeds(cfg: Config) -> int:
    return cfg.pick(3, 2, 1)


def key(s: str, pr: str, sd: int) -> str:
    return f"E9.{s}.{pr}.s{sd}"


IDEAL = "panda-etc-ideal"  # the same team on the paper's ideal plant


def _saturated(summary: dict) -> int:
    """Step ends with |τ| above the effort bound, summed over agents and joints."""
    lim = (summary.get("plant") or {}).get("limits") or {}
    return int(sum(e.get("saturated", {}).get("steps", 0) for arm in lim.values()
                   for e in arm.values()))


def team(preset: str, seed: int) -> dict:
    """Overrides of one seed's team: seed 0 the preset; seeds ≥ 1 draw q0 and payloads."""
    if seed == 0:
        return {}
    rng = np.random.default_rng([9, seed])
    slaves = [dict(a) for a in scenario(preset).data["plant"]["slaves"]]
    for a in slaves:
        a["q0"] = [float(v) + float(rng.uniform(-0.15, 0.15)) for v in a["q0"]]
        a["payload_mass"] = float(rng.uniform(0.0, 1.5))
        a["payload_com"] = [0.0, 0.0, 0.05]
    return {"plant.slaves": slaves}


def plan(cfg: Config) -> list[Job]:
    """Both schemes × TOD/RR × seeds (seed 0 kept for figures), the TOD runs with torque
    limits (seed 0), and the two certificates."""
    T = duration(cfg)
    jobs = [sim_job(key(s, pr, sd), scenario(p, {"duration": T, "network.protocol": pr,
                                                 "seed": sd, "scheme": s, **team(p, sd)}),
                    keep=True)
            for s, p in SCHEMES for pr, _ in PROTOCOLS for sd in range(seeds(cfg))]
    jobs += [sim_job(key(s, "tod", 0) + ".ideal", scenario(IDEAL, {
        "duration": T, "scheme": s}), keep=True) for s, _ in SCHEMES]
    jobs += [cert_job(f"E9.cert.{s}", scenario(p, {"duration": T, "scheme": s}))
             for s, p in SCHEMES]
    return jobs


def _operator_errors(r) -> tuple[float | None, float | None, float | None]:
    """The arm sync error while the operator moves the master (its [t_on, t_off]): the max
    over the window, the RMS over its second half (after the initial transient has had half
    the window), and the value at t_off."""
    from smms.analysis.metrics import window_max, window_rms

    res = r.result
    op = res.scenario.data["operator"]
    if op.get("kind") != "spring":
        return None, None, None
    t0, t1 = float(op["t_on"]), min(float(op["t_off"]), float(res.t[-1]))
    at = res.sync_max[int(np.searchsorted(res.t, t1 - 1e-9))]
    return (window_max(res.t, res.sync_max, t0, t1),
            window_rms(res.t, res.sync_max, 0.5 * (t0 + t1), t1), float(at))


def _per_slave_final(r) -> list[float]:
    from smms.analysis.metrics import per_slave_sync_error

    ps = per_slave_sync_error(r.result)
    return [float(v) for v in ps[-1]] if ps.size else []


def analyze(cfg: Config, ctx: Context) -> Section:
    """Table, certificate and figure of E9."""
    sec = Section(ID, TITLE)
    S = seeds(cfg)
    sec.text(f"Franka Panda master and N = 3 Panda slaves (payloads 0, 0.5, 1 kg; armature from "
             f"Franka's FR3 data), horizon {duration(cfg):g} s, operator on for 0–10 s, {S} "
             "seed(s) per point; Franka's per-joint effort limits and Gaz et al.'s friction in "
             "the plant. Rerun: <code>smms run panda-etc</code> and "
             "<code>smms run panda-etc --set scheme=etcom --set network.protocol=rr</code>.")
    rows = []
    for s, _ in SCHEMES:
        cert = ctx.outputs.get(f"E9.cert.{s}")
        for pr, label in PROTOCOLS:
            ms = [ctx.run(key(s, pr, sd)).metrics for sd in range(S)]
            rows.append([s, label, S, pm([m["sync_error_rms"] for m in ms], 4),
                         pm([m["final_sync_error"] for m in ms]),
                         pm([m["settling_time"] for m in ms]),
                         pm([m["virtual_sync_rms"] for m in ms], 4),
                         pm([m["control_updates_total"] for m in ms], 4),
                         pm([m["forward"] for m in ms], 4), pm([m["backward"] for m in ms], 4),
                         cert_text(cert)])
    sec.blocks.append(table(
        "E9_summary", "E9: 7-DOF team, mean ± std over seeds (errors in rad, times in s)",
        ["scheme", "protocol", "seeds", "sync err RMS", "final sync err", "settling time",
         "virtual sync err RMS", "ctrl updates", "fwd tx", "bwd tx", "certificate"], rows))
    runs = []
    for s, _ in SCHEMES:
        for pr, label in (*PROTOCOLS, ("tod.ideal", "TOD, ideal plant")):
            for sd in range(1 if pr == "tod.ideal" else S):
                k = (key(s, "tod", sd) + ".ideal") if pr == "tod.ideal" else key(s, pr, sd)
                r = ctx.run(k)
                m = r.metrics
                fin = _per_slave_final(r)
                runs.append([k, s, label, sd, m["status"], *_operator_errors(r),
                             m["final_sync_error"], *(fin + [None] * (3 - len(fin)))[:3],
                             m["settling_time"], m["worst_slave"], _saturated(r.summary)])
    sec.blocks.append(table(
        "E9_runs", "E9: every run (seed ≥ 1: drawn initial positions and payloads; errors in "
        "rad): the error while the operator moves (0–10 s: max, RMS over 5–10 s, value at "
        "10 s), final error per slave, step ends with a saturated torque",
        ["run", "scheme", "protocol", "seed", "status", "max err operator on",
         "RMS err operator 2nd half", "err at operator off", "final sync err", "final err s1",
         "final err s2", "final err s3", "settling time", "worst slave", "saturated steps"],
        runs))
    sec.html(_note(runs))
    for s, _ in SCHEMES:
        m = ctx.run(key(s, "tod", 0)).metrics
        ctx.highlight(f"Panda team, {s}, TOD: final sync error [rad]",
                      f"{m['final_sync_error']:.3g} (initial "
                      f"{ctx.run(key(s, 'tod', 0)).summary['sync_error_initial']:.3g})",
                      key(s, "tod", 0))
    sec.blocks.append(ctx.figure(*_fig(ctx)))
    return sec


def _note(runs: list[list]) -> str:
    """Findings in the table's numbers."""
    ok = [r for r in runs if r[4] == "ok" and r[5] is not None]
    if not ok:
        return ""
    ideal = {r[1]: r for r in runs if r[0].endswith(".ideal")}
    lab = {r[1]: r for r in runs if r[0] == key(r[1], "tod", 0)}
    cmp = "; ".join(
        f"{s}: final {lab[s][8]:.3g} rad with effort limits and friction against "
        f"{ideal[s][8]:.3g} on the ideal plant, settling {lab[s][12]} s against "
        f"{ideal[s][12]} s, {lab[s][14]} saturated step ends"
        for s in lab if s in ideal and lab[s][8] is not None and ideal[s][8] is not None)

    def rng(i: int) -> str:
        v = [r[i] for r in ok if r[i] is not None]
        return f"{min(v):.3g}–{max(v):.3g}" if v else "—"

    return ("<p class='note'>While the operator drags the master (0–10 s) the arms' error is "
            f"{rng(5)} rad at its max, {rng(6)} rad RMS over 5–10 s and {rng(7)} rad at 10 s: "
            "the operator starts at t = 0, when the team has not synchronized from its "
            "initial offsets, and the team's settling time (" + rng(12) + " s) is longer than "
            "the window, so this is mostly the initial convergence plus the lag of the slow "
            "virtual-system consensus behind a moving master, not a steady tracking error. "
            f"Final errors {rng(8)} rad (per slave {rng(9)}, {rng(10)}, {rng(11)}). "
            + (f"The lab's plant against the ideal one (TOD, seed 0): {cmp}." if cmp else "")
            + "</p>")


def _fig(ctx: Context):
    p = plt()
    fig, axes = p.subplots(1, len(SCHEMES), figsize=(12, 3.6), sharey=True)
    for ax, (s, _) in zip(np.atleast_1d(axes), SCHEMES, strict=True):
        for pr, label in PROTOCOLS:
            res = ctx.run(key(s, pr, 0)).result
            ax.semilogy(res.t, np.maximum(res.sync_max, 1e-12), lw=1.0, label=label)
        ax.set_title(f"{s}: Panda team (7 DOF)")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
    np.atleast_1d(axes)[0].set_ylabel(r"$\max_i|q_m-(q_{si}-\gamma_i)|$ [rad]")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.tight_layout()
    return fig, "sync", "Synchronization error of the 7-DOF team, TOD vs Round-Robin (seed 0)."

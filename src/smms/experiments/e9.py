"""E9 — 7-DOF teleoperation: Franka Panda arms with payload-heterogeneous slaves.

Presets ``panda-etc`` (Algorithm 1) and ``panda-etcom`` (Algorithm 2): a Panda master and three
Panda slaves carrying 0, 0.5 and 1 kg, the motors' reflected inertia, sine/random delays, an
operator pulling the master for 10 s, then free motion. Both schemes under TOD and
Round-Robin, several seeds (the seed changes the random backward delay), and the certificate of
Lemma 1 with Theorem 1/2 for the same gains: its LMIs do not depend on n (every block is a
scalar multiple of Iₙ, so the n-joint problem is the scalar one ⊗ Iₙ), so the certificate of the
2-link presets' gains is the certificate of the 7-DOF team.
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
SCHEMES = (("etc", "panda-etc"), ("etcom", "panda-etcom"))
PROTOCOLS = (("tod", "TOD"), ("rr", "Round-Robin"))


def duration(cfg: Config) -> float:
    return cfg.pick(60.0, 30.0, 1.0)


def seeds(cfg: Config) -> int:
    return cfg.pick(3, 2, 1)


def key(s: str, pr: str, sd: int) -> str:
    return f"E9.{s}.{pr}.s{sd}"


def plan(cfg: Config) -> list[Job]:
    """Both schemes × TOD/RR × seeds (seed 0 kept for figures), and the two certificates."""
    T = duration(cfg)
    jobs = [sim_job(key(s, pr, sd), scenario(p, {"duration": T, "network.protocol": pr,
                                                 "seed": sd}), keep=sd == 0)
            for s, p in SCHEMES for pr, _ in PROTOCOLS for sd in range(seeds(cfg))]
    jobs += [cert_job(f"E9.cert.{s}", scenario(p, {"duration": T})) for s, p in SCHEMES]
    return jobs


def analyze(cfg: Config, ctx: Context) -> Section:
    """Table, certificate and figure of E9."""
    sec = Section(ID, TITLE)
    S = seeds(cfg)
    sec.text(f"Franka Panda master and N = 3 Panda slaves (payloads 0, 0.5, 1 kg; armature from "
             f"Franka's FR3 data), horizon {duration(cfg):g} s, operator on for 0–10 s, {S} "
             "seed(s) per point. Rerun: <code>smms run panda-etc</code> and "
             "<code>smms run panda-etcom --set network.protocol=rr</code>.")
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
    for s, _ in SCHEMES:
        m = ctx.run(key(s, "tod", 0)).metrics
        ctx.highlight(f"Panda team, {s}, TOD: final sync error [rad]",
                      f"{m['final_sync_error']:.3g} (initial "
                      f"{ctx.run(key(s, 'tod', 0)).summary['sync_error_initial']:.3g})",
                      key(s, "tod", 0))
    sec.blocks.append(ctx.figure(*_fig(ctx)))
    return sec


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

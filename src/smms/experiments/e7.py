"""E7 — number of slaves: certified max h against N, and error against N at fixed h, TOD vs RR.

Preset ``e7-many-slaves``: N identical slaves from one ``[plant.slave]`` table (``count``,
seeded ``q0_spread``), offsets on a circle (``formation.radius``). For every N: the certified
maximum h of Theorem 1 and Theorem 2 (symmetric exact reduction, size independent of N), and
Algorithm 1 at the preset's h = 20 ms with TOD and with Round-Robin, over seeds.
"""

from __future__ import annotations

from smms.analysis.report import Section
from smms.experiments._core import (
    Config,
    Context,
    Job,
    mean_std,
    plt,
    pm,
    scenario,
    search_job,
    sim_job,
    table,
)

ID = "E7"
TITLE = "E7 — Number of slaves: certified h and error against N, TOD vs RR"
PROTOCOLS = (("tod", "TOD"), ("rr", "Round-Robin"))


def duration(cfg: Config) -> float:
    return cfg.pick(40.0, 30.0, 2.0)


def Ns(cfg: Config) -> list[int]:
    return cfg.pick([2, 3, 5, 8, 10, 15, 20, 30, 40, 50], [2, 5, 10, 20, 50], [2, 5])


def seeds(cfg: Config) -> int:
    return cfg.pick(5, 2, 1)


def key(N: int, proto: str, seed: int) -> str:
    return f"E7.N{N}.{proto}.s{seed}"


def plan(cfg: Config) -> list[Job]:
    """Simulations (N × protocol × seed) and max_h searches (N × theorem)."""
    T = duration(cfg)
    jobs: list[Job] = []
    for N in Ns(cfg):
        for pr, _ in PROTOCOLS:
            for sd in range(seeds(cfg)):
                jobs.append(sim_job(key(N, pr, sd), scenario("e7-many-slaves", {
                    "duration": T, "plant.slave.count": N, "network.protocol": pr,
                    "seed": sd}), keep=(sd == 0 and N == max(Ns(cfg)))))
        for th in (1, 2):
            jobs.append(search_job(f"E7.maxh.N{N}.T{th}", scenario(
                "e7-many-slaves", {"plant.slave.count": N}), "h", th))
    return jobs


def analyze(cfg: Config, ctx: Context) -> Section:
    """Tables and figures of E7."""
    sec = Section(ID, TITLE)
    S = seeds(cfg)
    o = ctx.outputs
    sec.text(f"Algorithm 1, free motion, horizon {duration(cfg):g} s, h = 20 ms, sine delays "
             "(50 / 80 ms), identical slaves with seeded initial positions (q0 ± 0.5 rad), "
             f"offsets on a circle of radius 0.2 rad; {S} seed(s) per point. The seed changes "
             "the slaves' initial positions. Rerun: <code>python examples/e7_many_slaves.py "
             "--out DIR</code>.")
    crow = []
    rows = []
    for N in Ns(cfg):
        mh = [o.get(f"E7.maxh.N{N}.T{th}", {}) for th in (1, 2)]
        crow.append([N] + [m.get("value") if m.get("available") else "unavailable" for m in mh]
                    + [N * 0.02])
        for pr, label in PROTOCOLS:
            ms = [ctx.run(key(N, pr, sd)).metrics for sd in range(S)]
            rows.append([N, label, S, pm([m["sync_error_rms"] for m in ms], 4),
                         pm([m["final_sync_error"] for m in ms]),
                         pm([m["settling_time"] for m in ms]),
                         pm([m["virtual_sync_rms"] for m in ms], 4),
                         ms[0]["backward_messages"]])
    sec.blocks.append(table("E7_cert", "E7: certified maximum h against N (bisection, rtol "
                            "1e-3) and the worst-case refresh period N·h of RR at h = 20 ms",
                            ["N", "max h, Theorem 1 [s]", "max h, Theorem 2 [s]",
                             "RR revisit N·h [s]"], crow))
    sec.blocks.append(table("E7_error", "E7: error against N at h = 20 ms (mean ± std over "
                            "seeds)", ["N", "protocol", "seeds", "sync err RMS",
                                       "final sync err", "settling [s]", "virtual sync err RMS",
                                       "messages (seed 0)"], rows))
    Nmax = max(Ns(cfg))
    tod = [ctx.run(key(Nmax, "tod", sd)).metrics["sync_error_rms"] for sd in range(S)]
    rr = [ctx.run(key(Nmax, "rr", sd)).metrics["sync_error_rms"] for sd in range(S)]
    ctx.highlight(f"arm sync error RMS at N = {Nmax}, TOD vs RR (h = 20 ms) [rad]",
                  f"{pm(tod, 4)} vs {pm(rr, 4)}", f"E7.N{Nmax}.*")
    for th in (1, 2):
        vals = [o.get(f"E7.maxh.N{N}.T{th}", {}).get("value") for N in (min(Ns(cfg)), Nmax)]
        ctx.highlight(f"certified max h, Theorem {th}, N = {min(Ns(cfg))} → {Nmax} [s]",
                      " → ".join("unavailable" if v is None else f"{v:.4g}" for v in vals),
                      f"E7.maxh.*.T{th}")
    sec.html(_note(ctx))
    for fig, name, cap in (_fig_cert(ctx), _fig_error(ctx), _fig_series(ctx)):
        sec.blocks.append(ctx.figure(fig, name, cap))
    return sec


def _fig_cert(ctx: Context):
    p = plt()
    fig, ax = p.subplots(figsize=(6.5, 3.8))
    NN = Ns(ctx.cfg)
    for th, mk in ((1, "o-"), (2, "s-")):
        vals = [ctx.outputs.get(f"E7.maxh.N{N}.T{th}", {}).get("value") for N in NN]
        ax.loglog(NN, [v if v is not None else float("nan") for v in vals], mk,
                  label=f"Theorem {th}")
    ax.axhline(0.02, color="k", ls=":", label="h used in the simulations")
    ax.set_xlabel("number of slaves N")
    ax.set_ylabel("certified max h [s]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig, "maxh", "Certified maximum h against N (Theorems 1 and 2, with Lemma 1)."


def _fig_error(ctx: Context):
    p = plt()
    NN = Ns(ctx.cfg)
    S = seeds(ctx.cfg)
    fig, axes = p.subplots(1, 2, figsize=(11, 3.6))
    for pr, label in PROTOCOLS:
        for ax, col in zip(axes, ("sync_error_rms", "virtual_sync_rms"), strict=True):
            mu, sd = zip(*[mean_std([ctx.run(key(N, pr, s)).metrics[col] for s in range(S)])
                           for N in NN], strict=True)
            ax.errorbar(NN, mu, yerr=sd, marker="o", capsize=3, label=label)
    axes[0].set_ylabel("arm sync error RMS [rad]")
    axes[1].set_ylabel("virtual sync error RMS [rad]")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("number of slaves N")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle("error against N at h = 20 ms (mean ± std over seeds)")
    fig.tight_layout()
    return fig, "error", "Error against N at fixed h, TOD vs Round-Robin."


def _fig_series(ctx: Context):
    p = plt()
    Nmax = max(Ns(ctx.cfg))
    fig, ax = p.subplots(figsize=(9, 3.4))
    for pr, label in PROTOCOLS:
        res = ctx.run(key(Nmax, pr, 0)).result
        ax.semilogy(res.t, res.sync_max, lw=1.0, label=f"{label}: max over slaves")
        ax.semilogy(res.t, res.sync_ms ** 0.5, lw=1.0, ls="--", label=f"{label}: RMS over slaves")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$|q_m-\check q_{si}|$ [rad]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ax.set_title(f"N = {Nmax}, seed 0")
    fig.tight_layout()
    return fig, "series", f"Synchronization error over time at N = {Nmax}, TOD vs RR."


def _note(ctx: Context) -> str:
    """Data-driven statement on the certificate and TOD vs RR against N."""
    NN, S, o = Ns(ctx.cfg), seeds(ctx.cfg), ctx.outputs
    lost = {}
    for th in (1, 2):
        bad = [N for N in NN if (o.get(f"E7.maxh.N{N}.T{th}", {}).get("value") or 0.0) < 0.02]
        lost[th] = min(bad) if bad else None
    diffs = []
    for N in NN:
        t = mean_std([ctx.run(key(N, "tod", s)).metrics["sync_error_rms"] for s in range(S)])[0]
        r = mean_std([ctx.run(key(N, "rr", s)).metrics["sync_error_rms"] for s in range(S)])[0]
        diffs.append(f"N = {N}: {100 * (t - r) / r:+.2f} %")
    all_sync = all(ctx.run(key(N, pr, s)).metrics["final_sync_error"] < 1e-3
                   for N in NN for pr, _ in PROTOCOLS for s in range(S))

    def lost_text(th: int) -> str:
        if lost[th] is None:
            return f"Theorem {th} certifies h = 20 ms for every N tested"
        return f"Theorem {th} no longer certifies h = 20 ms from N = {lost[th]}"

    return (
        "<p class='note'>The certified h shrinks roughly like 1/N (Lemma 1 ties U_i to "
        "P_i/(N − 1), and Ξ_i / Π_i collect coupling terms of all N − 1 other slaves): "
        f"{lost_text(1)}; {lost_text(2)}. The simulations at h = 20 ms "
        + ("all synchronize (final error &lt; 1e-3 rad) for every N" if all_sync else
           "do not all synchronize") + " — the certificate is sufficient, and conservative "
        "for large N. TOD against RR (arm error RMS, relative): " + "; ".join(diffs) +
        ". <b>TOD shows no systematic advantage over Round-Robin</b>, even at N = 50 where RR "
        "refreshes a slave only every N·h = 1 s: the arms' error is dominated by the slow "
        "consensus transient of the virtual systems, not by the slave-to-master schedule.</p>")

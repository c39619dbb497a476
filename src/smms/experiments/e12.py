"""E12 — certificates at any N: certified max h against the number of identical slaves.

The design of ``paper-etc`` (Theorem 1) and of ``paper-etcom`` (Theorem 2) with N identical
slaves, N from 2 to 10⁵: :func:`smms.certify.search.max_h_versus_N` (exact symmetric reduction, a
margin scaled to the LMI terms, a search bracket that widens until it finds the boundary) and
the fitted growth laws ``a N^b`` (all N) and ``a g(N)^b``, ``g(N) = (N−1)(√N + √(N−1))/2``
(N ≥ 100; the closed form of docs/certificates.md predicts b = −1 there, i.e. h ~ N^(−3/2)).
The figure is :func:`smms.analysis.cert_scaling.plot_max_h_vs_N`.

Beside it, the truth the certificate bounds: the **simulated** stability boundary, the largest
h (a whole number of dt) for which the team of ``e7-many-slaves`` (the same arms, gains and
delays, N identical slaves) still synchronizes — the arms' error below ``SYNC_TOL`` over the
last 10 % of a ``SIM_T`` run — found by bisection on simulation (:func:`sim_boundary`), for
both schemes (Algorithm 1 and Algorithm 2, whose h is the heartbeat).

The N^(−3/2) law comes from Lemma 1: for identical slaves its LMI Ω_i < 0 forces
θ_N ≈ 1/(4 (N − 1)²) in the TOD term, so K_N = β_m² (N − 1)/(4 (1 − p_s) θ_N) grows like N³
and h* ~ K_N^(−1/2) ~ N^(−3/2) (docs/certificates.md).

References: Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
"""

from __future__ import annotations

import numpy as np

from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, scenario, table

ID = "E12"
TITLE = "E12 — Certificates at any N: certified max h against N, and the simulated boundary"
CASES = ((1, "paper-etc"), (2, "paper-etcom"))
SIM_PRESET = "e7-many-slaves"
SIM_T = 30.0  # s, horizon of a boundary run
SYNC_TOL = 1e-3  # rad: synchronized = the arms' error below this over the last 10 %
SIM_SCHEMES = ((1, "etc"), (2, "etcom"))


def Ns(cfg: Config) -> list[int]:
    return cfg.pick([2, 3, 5, 10, 30, 100, 200, 300, 1000, 3000, 10000, 30000, 100000],
                    [2, 10, 100, 1000, 10000], [2, 10, 100, 1000])


def sim_Ns(cfg: Config) -> list[int]:  # noqa: N802
    """N of the simulated boundary (each also in :func:`Ns`: the certificate beside it)."""
    return cfg.pick([2, 3, 5, 10, 30, 100, 200], [2, 10], [2])


def sim_key(scheme: str, N: int) -> str:  # noqa: N803
    return f"E12.sim.{scheme}.N{N}"


def _synced(data: dict, h_steps: int) -> tuple[bool, float | None]:
    """One boundary run: (synchronized, max arm error over the last 10 %)."""
    from smms.analysis.metrics import run_metrics
    from smms.scenario import apply_overrides, from_dict
    from smms.simulate import simulate

    dt = float(data["dt"])
    res = simulate(from_dict(apply_overrides(data, {"network.h": h_steps * dt})),
                   progress=False)
    m = run_metrics(res)
    tail = m["sync_error_tail"]
    return m["status"] == "ok" and tail is not None and tail < SYNC_TOL, tail


def sim_boundary(data: dict, lo_steps: int = 20, rtol: float = 0.05) -> dict:
    """Worker: the largest h (whole dt) at which the scenario ``data`` still synchronizes,
    by bisection between a synchronizing ``lo`` and a doubling ``hi`` (monotonic in h
    assumed; every probe is returned). ``h_sync`` the largest synchronizing h found,
    ``h_fail`` the smallest failing one (None: none failed up to 32 s)."""
    dt = float(data["dt"])
    probes = []

    def probe(k: int) -> bool:
        ok, tail = _synced(data, k)
        probes.append({"h": k * dt, "synced": ok, "tail": tail})
        return ok

    lo, hi = lo_steps, None
    while not probe(lo) and lo > 1:  # the preset's h fails: look below it
        hi, lo = lo, max(1, lo // 2)
    if hi is None:
        k = lo * 2
        while k * dt <= 32.0:
            if not probe(k):
                hi = k
                break
            lo, k = k, k * 2
    while hi is not None and hi - lo > max(1, int(rtol * lo)):
        mid = (lo + hi) // 2
        if probe(mid):
            lo = mid
        else:
            hi = mid
    synced_lo = any(p["synced"] and abs(p["h"] - lo * dt) < 1e-12 for p in probes)
    return {"h_sync": lo * dt if synced_lo else None,
            "h_fail": None if hi is None else hi * dt, "probes": probes}


def key(theorem: int) -> str:
    return f"E12.scaling.th{theorem}"


def _scaling(data: dict, theorem: int, ns: list[int]) -> dict:
    """Worker: the scaling study of one design (JSON-safe), or why it failed."""
    try:
        from smms.certify import search
        from smms.certify.certificates import design_from_scenario
        from smms.scenario import from_dict

        r = search.max_h_versus_N(design_from_scenario(from_dict(data)), ns, theorem=theorem)
        return {"available": True, **r.to_dict()}
    except Exception as exc:  # noqa: BLE001 - the report must say why, not crash
        return {"available": False, "theorem": theorem, "error": f"{type(exc).__name__}: {exc}"}


def plan(cfg: Config) -> list[Job]:
    """One scaling study per theorem (each a sequence of max-h searches), and one boundary
    bisection per scheme and simulated N."""
    jobs = [Job(key=key(th), fn=_scaling, args=(scenario(p).data, th, Ns(cfg)))
            for th, p in CASES]
    for _, scheme in SIM_SCHEMES:
        for N in sim_Ns(cfg):
            sc = scenario(SIM_PRESET, {"plant.slave.count": N, "scheme": scheme,
                                       "duration": SIM_T})
            jobs.append(Job(key=sim_key(scheme, N), fn=sim_boundary, args=(sc.data,),
                            toml=sc.to_toml()))
    return jobs


def _result(d: dict):
    from smms.certify.search import ScalingResult

    return ScalingResult(
        N=np.asarray(d["N"], dtype=int),
        max_h=np.asarray([np.nan if v is None else v for v in d["max_h"]], dtype=float),
        tol=np.asarray([np.nan if v is None else v for v in d["tol"]], dtype=float),
        status=list(d["status"]), time_s=np.asarray(d["time_s"], dtype=float),
        evaluations=np.asarray(d["evaluations"], dtype=int), fit=d["fit"] or {},
        fit_large=d["fit_large"] or {}, theorem=int(d["theorem"]), design=d.get("design", {}))


def _law(fit: dict, name: str) -> dict | None:
    if not fit:
        return None
    return next((x for x in fit.get("laws", []) if x["law"] == name), None)


def analyze(cfg: Config, ctx: Context) -> Section:
    """Table, figures and the fitted laws of E12."""
    sec = Section(ID, TITLE)
    sec.text("Certified max h for N identical slaves (the first slave of each preset, "
             "repeated), Theorem 1 with the gains of paper-etc and Theorem 2 with those of "
             "paper-etcom; each point a widening-bracket bisection to relative tolerance 1e-6 "
             "(docs/certificates.md). Rerun: <code>python examples/e12_certificates_any_n.py "
             "--out DIR</code>; one point: <code>smms certify paper-etc --set "
             "plant.slave.count=1000 --max h</code> (with a [plant.slave] table).")
    rows, laws = [], []
    for th, preset in CASES:
        d = ctx.outputs[key(th)]
        if not d.get("available"):
            sec.text(f"Theorem {th} ({preset}): the scaling study failed: {d.get('error')}")
            continue
        for N, h, st, ts, ev in zip(d["N"], d["max_h"], d["status"], d["time_s"],
                                    d["evaluations"], strict=True):
            rows.append([f"{key(th)}.N{N}", th, preset, N, h, st, ts, ev])
        for fit, lab in ((d["fit"], "all N"), (d["fit_large"], "N ≥ 100")):
            for name in ("a*N^b", "a*g(N)^b"):
                law = _law(fit, name)
                if law is not None:
                    laws.append([th, lab, name, law["a"], law["b"], law["rms_log10_residual"],
                                 law["max_rel_residual"], f"{fit['N_range'][0]}–"
                                 f"{fit['N_range'][1]}"])
        res = _result(d)
        fig = _plot(res)
        sec.blocks.append(ctx.figure(fig, f"max_h_th{th}", (
            f"Theorem {th} ({preset}): certified max h against N and the fitted growth laws "
            "(bottom: relative residuals).")))
        big = [r for r in rows if r[1] == th and r[3] == max(d["N"])]
        gl = _law(d["fit_large"], "a*g(N)^b")
        if big and big[0][4] is not None:
            ctx.highlight(f"Theorem {th}: certified max h at N = {big[0][3]} [s]",
                          f"{big[0][4]:.3g} (search {big[0][6]:.2g} s)", big[0][0])
        if gl is not None:
            ctx.highlight(f"Theorem {th}: growth law for N ≥ 100", f"h ≈ {gl['a']:.4g} "
                          f"g(N)^{gl['b']:.4f} (max residual {100 * gl['max_rel_residual']:.2g} "
                          "%)", key(th))
    sec.blocks.append(table("E12_maxh", "E12: certified max h per N (s; search wall time in s)",
                            ["run", "theorem", "design", "N", "max h [s]", "status",
                             "search time [s]", "certificates solved"], rows))
    sec.blocks.append(table("E12_laws", "E12: fitted growth laws (log-space least squares)",
                            ["theorem", "points", "law", "a", "b", "RMS log10 residual",
                             "max rel. residual", "N range"], laws))
    sim = _sim_table(cfg, ctx)
    sec.blocks.append(sim)
    sec.html(_crossings(ctx) + _sim_note(sim.rows))
    slow = max((r[6] for r in rows), default=None)
    sec.html("<p class='note'>Every N certifies at a positive h (status column), the largest "
             "search took " + (f"{slow:.2g} s" if slow is not None else "—") +
             ". For N ≥ 100 the certified h follows a g(N)^b with b close to −1 (the table "
             "above), i.e. h ~ N^(−3/2), as the closed form of docs/certificates.md predicts: "
             "the TOD term of the LMIs carries K_N = β_m² g(N)²/(1 − p_s), and once h ≪ d the "
             "rest does not depend on h. This is what the certificate guarantees, a sufficient "
             "condition; the simulated boundary above shows how far the teams synchronize "
             "beyond it.</p>")
    return sec


def _sim_table(cfg: Config, ctx: Context):
    """The simulated boundary beside the certified max h at the same N."""
    rows = []
    for th, scheme in SIM_SCHEMES:
        d = ctx.outputs.get(key(th), {})
        cert = dict(zip(d.get("N", []), d.get("max_h", []), strict=False))
        for N in sim_Ns(cfg):
            b = ctx.outputs[sim_key(scheme, N)]
            c = cert.get(N)
            hs = b["h_sync"]
            rows.append([sim_key(scheme, N), scheme, th, N, hs, b["h_fail"], c,
                         None if hs is None or not c else hs / c, len(b["probes"])])
    return table("E12_sim", f"E12: simulated stability boundary ({SIM_PRESET}, {SIM_T:g} s "
                 f"runs; synchronized = arms' error < {SYNC_TOL:g} rad over the last 10 %) "
                 "beside the certified max h of the same design (s)",
                 ["run", "scheme", "theorem", "N", "largest synced h", "smallest failing h",
                  "certified max h", "synced / certified", "runs"], rows)


def _sim_note(rows: list[list]) -> str:
    """The simulated boundary's growth law and its distance to the certificate, per scheme."""
    out = []
    for _, scheme in SIM_SCHEMES:
        pts = [(r[3], r[4], r[7]) for r in rows if r[1] == scheme and r[4] is not None
               and r[5] is not None]  # bracketed points only
        if len(pts) >= 2:
            n, h = np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float)
            b = float(np.polyfit(np.log(n), np.log(h), 1)[0])
            out.append(f"{scheme}: the simulated boundary falls like N^{b:.2f} over N = "
                       f"{int(n.min())}–{int(n.max())} (bracketed points), the certificate like "
                       f"N^(−3/2); the ratio synced/certified grows from {pts[0][2]:.3g} to "
                       f"{pts[-1][2]:.3g}")
        unb = [r[3] for r in rows if r[1] == scheme and r[4] is not None and r[5] is None]
        if unb:
            out.append(f"{scheme}: no failure up to 32 s at N = {', '.join(map(str, unb))} "
                       "(the largest h tried still synchronizes)")
    return ("<p class='note'><b>Simulated boundary.</b> " + "; ".join(out) + ".</p>"
            if out else "")


def _crossings(ctx: Context) -> str:
    """Where the certified max h falls below the presets' h = 20 ms and below dt = 1 ms
    (log-linear interpolation between the scaling study's points)."""
    out = []
    for th, preset in CASES:
        d = ctx.outputs.get(key(th), {})
        pts = [(n, h) for n, h in zip(d.get("N", []), d.get("max_h", []), strict=False)
               if h is not None and h > 0]
        for level, name in ((0.02, "the presets' h = 20 ms"), (1e-3, "dt = 1 ms")):
            n_x = _cross(pts, level)
            if n_x is not None:
                out.append(f"Theorem {th} ({preset}): the certified max h falls below {name} "
                           f"at N ≈ {n_x:.0f}")
    return ("<p class='note'>" + "; ".join(out) + ".</p>") if out else ""


def _cross(pts: list[tuple[int, float]], level: float) -> float | None:
    """N at which h(N) crosses ``level`` downwards (log-log interpolation), or None."""
    for (n0, h0), (n1, h1) in zip(pts, pts[1:], strict=False):
        if h0 >= level > h1:
            f = (np.log(level) - np.log(h0)) / (np.log(h1) - np.log(h0))
            return float(np.exp(np.log(n0) + f * (np.log(n1) - np.log(n0))))
    return None


def _plot(res):
    from smms.analysis.cert_scaling import plot_max_h_vs_N

    return plot_max_h_vs_N(res)

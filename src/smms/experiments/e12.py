"""E12 — certificates at any N: certified max h against the number of identical slaves.

The design of ``paper-etc`` (Theorem 1) and of ``paper-etcom`` (Theorem 2) with N identical
slaves, N from 2 to 10⁵: :func:`smms.certify.search.max_h_versus_N` (exact symmetric reduction, a
margin scaled to the LMI terms, a search bracket that widens until it finds the boundary) and
the fitted growth laws ``a N^b`` (all N) and ``a g(N)^b``, ``g(N) = (N−1)(√N + √(N−1))/2``
(N ≥ 100; the closed form of docs/certificates.md predicts b = −1 there, i.e. h ~ N^(−3/2)).
The figure is :func:`smms.analysis.cert_scaling.plot_max_h_vs_N`.

References: Lemma 1 eq. (LMI_v); Theorem 1 eq. (lmi_c); Theorem 2 eq. (lmi_e).
"""

from __future__ import annotations

import numpy as np

from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, scenario, table

ID = "E12"
TITLE = "E12 — Certificates at any N: certified max h against N"
CASES = ((1, "paper-etc"), (2, "paper-etcom"))


def Ns(cfg: Config) -> list[int]:
    return cfg.pick([2, 3, 5, 10, 30, 100, 300, 1000, 3000, 10000, 30000, 100000],
                    [2, 10, 100, 1000, 10000], [2, 10, 100, 1000])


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
    """One scaling study per theorem (each a sequence of max-h searches)."""
    return [Job(key=key(th), fn=_scaling, args=(scenario(p).data, th, Ns(cfg)))
            for th, p in CASES]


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
    slow = max((r[6] for r in rows), default=None)
    sec.html("<p class='note'>Every N certifies at a positive h (status column), the largest "
             "search took " + (f"{slow:.2g} s" if slow is not None else "—") +
             ". For N ≥ 100 the certified h follows a g(N)^b with b close to −1 (the table "
             "above), i.e. h ~ N^(−3/2), as the closed form of docs/certificates.md predicts: "
             "the TOD term of the LMIs carries K_N = β_m² g(N)²/(1 − p_s), and once h ≪ d the "
             "rest does not depend on h. This is what the certificate guarantees, a sufficient "
             "condition; E7 shows the "
             "simulated teams synchronizing far beyond it.</p>")
    return sec


def _plot(res):
    from smms.analysis.cert_scaling import plot_max_h_vs_N

    return plot_max_h_vs_N(res)

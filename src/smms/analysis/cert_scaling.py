"""Figure: certified max h against the number of identical slaves N, with the fitted law.

Takes a :class:`~smms.certify.search.ScalingResult` (from
:func:`smms.certify.search.max_h_versus_N`) and
returns the figure; nothing here solves an LMI.
"""

from __future__ import annotations

import numpy as np


def _law_text(law: dict) -> str:
    g = "N" if law["law"] == "a*N^b" else "g(N)"
    return (f"$h \\approx {law['a']:.4g}\\,{g}^{{{law['b']:.4f}}}$  (rms "
            f"{law['rms_log10_residual']:.2g} dec, max {100 * law['max_rel_residual']:.2g} %)")


def plot_max_h_vs_N(result):
    """Log-log plot of certified max h against N, the fitted laws and their residuals.

    Top: the certified values (markers), the power law ``a N^b`` fitted to all points, and the
    law ``a g(N)^b``, ``g(N) = (N-1)(sqrt(N) + sqrt(N-1))/2``, fitted to ``N >= N_large`` (the
    closed form of docs/certificates.md predicts ``b = -1`` there). Bottom: relative residuals.

    Parameters
    ----------
    result : smms.certify.search.ScalingResult

    Returns
    -------
    matplotlib.figure.Figure
    """
    from smms.analysis.plots import _mpl

    plt = _mpl()
    N = np.asarray(result.N, dtype=float)
    h = np.asarray(result.max_h, dtype=float)
    ok = np.isfinite(h) & (h > 0)
    fig, (ax, axr) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.2),
                                  gridspec_kw={"height_ratios": [3, 1.3]})
    ax.loglog(N[ok], h[ok], "ko", ms=4, label="certified max h")
    if (~ok).any():
        ax.plot(N[~ok], np.full((~ok).sum(), np.nanmin(h[ok]) if ok.any() else 1.0), "rx",
                label="no certified h")
    Nf = np.geomspace(max(2.0, N[ok].min() if ok.any() else 2.0), N.max(), 200)
    gf = (Nf - 1) * (np.sqrt(Nf) + np.sqrt(Nf - 1)) / 2
    styles = []
    if result.fit:
        law = next(x for x in result.fit["laws"] if x["law"] == "a*N^b")
        styles.append((law, Nf, law["a"] * Nf ** law["b"], "C0-", "all N: "))
    if result.fit_large:
        law = next(x for x in result.fit_large["laws"] if x["law"] == "a*g(N)^b")
        lo = result.fit_large["N_range"][0]
        styles.append((law, Nf[Nf >= lo], law["a"] * gf[Nf >= lo] ** law["b"], "C3--",
                       f"N ≥ {lo}: "))
    for law, x, y, sty, pre in styles:
        ax.loglog(x, y, sty, lw=1.2, label=pre + _law_text(law))
        g = N if law["law"] == "a*N^b" else (N - 1) * (np.sqrt(N) + np.sqrt(N - 1)) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            res = h / (law["a"] * g ** law["b"]) - 1
        axr.semilogx(N[ok], 100 * res[ok], sty[:2] + "o-", ms=3, lw=0.8)
    ax.set_ylabel("certified max h [s]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower left")
    th = result.theorem
    ax.set_title(f"Certified max h against N (identical slaves, Theorem {th} + Lemma 1)")
    axr.axhline(0.0, color="k", lw=0.6)
    axr.set_xlabel("number of slaves N")
    axr.set_ylabel("residual [%]")
    axr.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig

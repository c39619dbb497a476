"""A finished sweep's outputs: the tables (CSV, Parquet) and the plots of each metric
against each varied key (:func:`plot_sweep`)."""

from __future__ import annotations

import math
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smms.sweep.parts import _partial_dir
from smms.sweep.spec import PLOT_METRICS, _pandas


# --------------------------------------------------------------------------- outputs
def write_tables(df, out: str | Path) -> None:
    """Write ``runs.csv`` and ``runs.parquet`` (atomically) into ``out``."""
    out = Path(out)
    for name, write in (("runs.parquet", lambda p: df.to_parquet(p, index=False)),
                        ("runs.csv", lambda p: df.to_csv(p, index=False, na_rep="NaN"))):
        tmp = out / (name + ".tmp")
        try:
            write(tmp)
            tmp.replace(out / name)
        except BaseException:  # a full disk or Ctrl-C leaves no half-written table
            tmp.unlink(missing_ok=True)
            raise


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
               for v in values)


def _safe(key: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in key)


def plot_sweep(df, vary_keys: Sequence[str], out: str | Path,
               metrics: Sequence[str] = PLOT_METRICS) -> list[Path]:
    """Summary plots: one PNG per varied key, one panel per metric.

    Each panel shows the metric against the varied key: the mean over seeds at each value,
    with bars from the smallest to the largest seed (when more keys are varied than drawn,
    each seed's value is first averaged over the keys not drawn), one line per value of a second
    varied key (the other varied key with the fewest values, if it has ≤ 10). Axes are
    logarithmic when the values are positive and span more than a factor of 20; string values
    are placed at even positions.

    Returns
    -------
    list of Path
        The written files (``plot_<key>.png``; ``plot_summary.png`` without varied keys).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    pd = _pandas()
    out = Path(out)
    metrics = [m for m in metrics if m in df.columns and pd.api.types.is_numeric_dtype(df[m])]
    if not metrics or df.empty:
        return []
    files = []
    for key in list(vary_keys) or [None]:
        others = [k for k in vary_keys if k != key and df[k].nunique() <= 10]
        line = min(others, key=lambda k: df[k].nunique()) if others else None
        ncol = min(3, len(metrics))
        nrow = math.ceil(len(metrics) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False)
        xs = sorted(df[key].unique().tolist(), key=_sort_key) if key else [0]
        for ax, m in zip(axes.flat, metrics, strict=False):
            _panel(ax, df, key, m, line, xs)
        for ax in list(axes.flat)[len(metrics):]:
            ax.set_visible(False)
        if line is not None:
            axes.flat[0].legend(fontsize=7)
        rest = len(vary_keys) > (2 if line else 1)
        note = " (each seed averaged over the other keys)" if rest else ""
        fig.suptitle(f"{len(df)} runs: mean over seeds{note}, bars: seed spread min–max",
                     fontsize=9)
        fig.tight_layout()
        f = out / (f"plot_{_safe(key)}.png" if key else "plot_summary.png")
        tmp = f.with_name(f.name + ".tmp")
        try:
            fig.savefig(tmp, dpi=110, format="png")
            tmp.replace(f)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        finally:
            plt.close(fig)
        files.append(f)
    return files


def _panel(ax, df, key: str | None, m: str, line: str | None, xs: list) -> None:
    """One metric ``m`` against the varied ``key`` (None: one point): the mean over seeds
    with min–max bars, one line per value of ``line``; log axes where the values span > 20×
    (y) or ≥ 10× (x)."""
    numeric_x = key is not None and _numeric(xs)
    pos = {x: (float(x) if numeric_x else i) for i, x in enumerate(xs)}
    groups = [(None, df)] if line is None else \
        [(lv, df[df[line] == lv]) for lv in sorted(df[line].unique(), key=_sort_key)]
    for lv, sub in groups:
        sub = sub if key else sub.assign(_k=0)
        k = key or "_k"
        per_seed = sub.groupby([k, "seed"], sort=False)[m].mean()  # over other keys
        stats = per_seed.groupby(level=0, sort=False).agg(["mean", "min", "max"])
        stats = stats.loc[sorted(stats.index, key=_sort_key)]
        x = np.array([pos[v] for v in stats.index], dtype=float)
        mean = stats["mean"].to_numpy(float)
        lo = np.clip(mean - stats["min"].to_numpy(float), 0.0, None)
        hi = np.clip(stats["max"].to_numpy(float) - mean, 0.0, None)
        label = None if line is None else f"{line} = {lv}"
        ax.errorbar(x, mean, yerr=[lo, hi], marker="o", ms=3.5, capsize=3, lw=1.2,
                    label=label)
    vals = df[m].to_numpy(float)
    vals = vals[np.isfinite(vals)]
    if vals.size and vals.min() > 0 and vals.max() / vals.min() > 20:
        ax.set_yscale("log")
    if numeric_x:
        xv = np.array(xs, dtype=float)
        if xv.min() > 0 and xv.max() / xv.min() >= 10:
            ax.set_xscale("log")
        else:
            ax.locator_params(axis="x", nbins=5)
    elif key:
        ax.set_xticks(range(len(xs)), [str(v) for v in xs])
    ax.set_xlabel(key or "")
    ax.set_ylabel(m)
    ax.grid(True, alpha=0.3)


def _sort_key(v: Any):
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        return (0, float(v), "")
    return (1, 0.0, str(v))


def clear_partial(out: str | Path) -> None:
    """Delete ``OUT/partial`` (the finished chunks kept for resuming)."""
    shutil.rmtree(_partial_dir(Path(out)), ignore_errors=True)

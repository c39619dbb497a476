"""Figures of one :class:`~smms.result.Result` (matplotlib, headless).

Every function takes a result (and optionally an axes) and returns the figure; nothing here
re-runs a simulation. :func:`save_figures` writes them all as PNG (and SVG if asked).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smms.naming import EVENT_KINDS, agent_name


def _mpl():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _slave_cols(res) -> list[tuple[int, int]]:
    """(column in the log, agent index) of the logged slaves."""
    return [(a, int(k)) for a, k in enumerate(res.log_agents) if k > 0]


def plot_positions(res):
    """Master joint positions against the offset-corrected slave positions q_si − γ_i."""
    plt = _mpl()
    n = res.q.shape[2]
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(7, 2.4 * n), squeeze=False)
    for j in range(n):
        ax = axes[j, 0]
        ax.plot(res.t, res.q[:, 0, j], "k-", lw=1.8, label="master $q_m$")
        for a, k in _slave_cols(res):
            ax.plot(res.t, res.q[:, a, j] - res.offsets[k, j], lw=1.0,
                    label=rf"$q_{{s{k}}} - \gamma_{{{k}}}$")
        ax.set_ylabel(f"joint {j + 1} [rad]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{res.summary['name']}: master vs offset-corrected slaves")
    fig.tight_layout()
    return fig


def plot_sync_errors(res):
    """Per-slave synchronization errors |q_m − (q_si − γ_i)| on a log scale."""
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(7, 3.4))
    for i in range(res.sync.shape[1]):
        ax.semilogy(res.t, res.sync[:, i], lw=1.0, label=f"s{i + 1}")
    ax.semilogy(res.t, res.sync_max, "k--", lw=1.2, label="max over slaves")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$|q_m - (q_{si} - \gamma_i)|$ [rad]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title("synchronization error")
    fig.tight_layout()
    return fig


def plot_events(res, window: float = 1.0):
    """Event raster over the first ``window`` seconds, event rates over the whole run, and
    inter-event intervals per agent (controller updates) and channel (transmissions)."""
    plt = _mpl()
    ev = res.events
    A = res.summary["N"] + 1
    shown = list(range(min(A, 12)))
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(7, 7.2),
                                        gridspec_kw={"height_ratios": [1.2, 1, 1]})
    rows = []
    for k in shown:
        t = ev["t"][(ev["kind"] == 0) & (ev["agent"] == k)]
        rows.append((f"ctrl {agent_name(k)}", t))
    rows.append(("fwd m→s", ev["t"][ev["kind"] == 1]))
    rows.append(("bwd s→m", ev["t"][ev["kind"] == 2]))
    T = float(res.t[-1]) if res.t.size else 0.0
    win = min(window, T) if T > 0 else window
    h = res.summary["h"]
    bw = h * max(1, int(np.ceil(T / (100 * h)))) if T > 0 else 1.0  # whole multiples of h
    edges = np.arange(0.0, T + 0.5 * bw, bw) if T > 0 else np.array([0.0, 1.0])
    if edges.size < 2:
        edges = np.array([0.0, max(T, bw)])
    for y, (label, t) in enumerate(rows):
        early = t[t <= win]
        (line,) = ax1.plot(early, np.full(early.size, y), "|", ms=7, mew=0.7)
        if t.size:
            counts, _ = np.histogram(t, bins=edges)
            ax2.semilogy(0.5 * (edges[1:] + edges[:-1]), counts / np.diff(edges), lw=1.0,
                         color=line.get_color(), label=label)
        if t.size > 1:
            ax3.semilogy(t[1:], np.diff(t), ".", ms=2, color=line.get_color(), label=label)
    ax1.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=7)
    ax1.set_xlim(0, win)
    ax1.set_xlabel("time [s]")
    ax1.set_title(f"events in the first {win:g} s (controller updates and transmissions)")
    ax2.set_ylabel("events per second")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=6, ncol=4)
    ax2.set_title("event rates over the run")
    ax3.set_ylabel("inter-event time [s]")
    ax3.set_xlabel("time [s]")
    ax3.grid(alpha=0.3, which="both")
    if res.summary.get("events_truncated"):
        ax1.text(0.01, 0.98, "event log truncated (log.max_events)", transform=ax1.transAxes,
                 va="top", fontsize=7, color="red")
    fig.tight_layout()
    return fig


def plot_tod_picks(res):
    """Which slave was granted the slave-to-master channel at each instant."""
    plt = _mpl()
    ev = res.events
    m = ev["kind"] == EVENT_KINDS.index("backward")
    fig, ax = plt.subplots(figsize=(7, 2.8))
    ax.plot(ev["t"][m], ev["slave"][m], ".", ms=2)
    N = res.summary["N"]
    ax.set_yticks(range(1, min(N, 20) + 1))
    ax.set_ylabel("slave picked")
    ax.set_xlabel("time [s]")
    picks = res.summary["tod_picks"][:10]
    ax.set_title(f"{res.summary['protocol'].upper()} picks per slave: {picks}")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_parameters(res):
    """Parameter estimates θ̂ against the true θ for each logged agent (one panel per
    parameter; for serial chains, p = 10 n or 11 n, one panel per link: the link's mass
    estimate against its true mass, and ‖θ̂_link − θ_link‖)."""
    plt = _mpl()
    p = res.theta_hat.shape[2]
    if p > 12:
        return _plot_link_parameters(res, plt)
    fig, axes = plt.subplots(p, 1, sharex=True, figsize=(7, 1.7 * p), squeeze=False)
    for j in range(p):
        ax = axes[j, 0]
        for a, k in enumerate(res.log_agents[:6]):
            (line,) = ax.plot(res.t, res.theta_hat[:, a, j], lw=1.0, label=agent_name(int(k)))
            ax.axhline(res.theta[int(k), j], color=line.get_color(), ls=":", lw=0.8)
        ax.set_ylabel(rf"$\theta_{j + 1}$")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=6)
    axes[0, 0].set_title(r"$\hat\theta$ (solid) against the true $\theta$ (dotted)")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def _plot_link_parameters(res, plt):
    n = res.q.shape[2]
    fig, axes = plt.subplots(n, 2, sharex=True, figsize=(10, 1.8 * n), squeeze=False)
    for i in range(n):
        blk = slice(10 * i, 10 * i + 10)
        for a, k in enumerate(res.log_agents[:6]):
            (line,) = axes[i, 0].plot(res.t, res.theta_hat[:, a, 10 * i], lw=1.0,
                                      label=agent_name(int(k)))
            axes[i, 0].axhline(res.theta[int(k), 10 * i], color=line.get_color(), ls=":",
                               lw=0.8)
            err = np.linalg.norm(res.theta_hat[:, a, blk] - res.theta[int(k), blk], axis=1)
            axes[i, 1].plot(res.t, err, lw=1.0, color=line.get_color())
        axes[i, 0].set_ylabel(rf"$\hat m_{i + 1}$ [kg]")
        axes[i, 1].set_ylabel(rf"$\|\hat\theta_{i + 1} - \theta_{i + 1}\|$")
        for ax in axes[i]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=6)
    axes[0, 0].set_title(r"link masses: $\hat m$ (solid) against the true $m$ (dotted)")
    axes[0, 1].set_title("parameter error per link")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def plot_torques(res):
    """Applied controller torques τ of the logged agents."""
    plt = _mpl()
    n = res.tau.shape[2]
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(7, 2.2 * n), squeeze=False)
    for j in range(n):
        for a, k in enumerate(res.log_agents[:6]):
            axes[j, 0].plot(res.t, res.tau[:, a, j], lw=0.9, label=agent_name(int(k)))
        axes[j, 0].set_ylabel(rf"$\tau_{j + 1}$ [N m]")
        axes[j, 0].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=6)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].set_title("controller torques")
    fig.tight_layout()
    return fig


FIGURES = {
    "positions": plot_positions,
    "sync_errors": plot_sync_errors,
    "events": plot_events,
    "tod_picks": plot_tod_picks,
    "parameters": plot_parameters,
    "torques": plot_torques,
}


def save_figures(res, out: str | Path, formats: tuple[str, ...] = ("png",)) -> list[Path]:
    """Write every figure of :data:`FIGURES` into ``out``; returns the paths."""
    plt = _mpl()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    from smms.analysis.ticks import plain_log_ticks

    for name, fn in FIGURES.items():
        fig = fn(res)
        plain_log_ticks(fig)
        for fmt in formats:
            path = out / f"{name}.{fmt}"
            fig.savefig(path, dpi=110)
            paths.append(path)
        plt.close(fig)
    return paths

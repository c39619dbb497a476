"""E13 — against physics no one here wrote: the same controllers on MuJoCo arms.

Presets ``ur5-etc`` (Algorithm 1) and ``panda-etcom`` (Algorithm 2) run twice through
:func:`smms.sim.local.run_local` — the simulator's own kernels with the network bookkeeping in
Python, equal to ``smms run`` bit for bit on the smms model — once with ``plant.engine =
"model"`` and once with ``"mujoco"``: the arms built into MuJoCo from the same description and
true parameters (:mod:`smms.plants.mujoco_plant`) and driven through the sampled-data
:class:`~smms.plants.interface.RobotInterface` loop (docs/plants.md). The table compares
events, transmissions, synchronization and the largest distance between the two runs'
trajectories; the figure overlays the synchronization errors.

What it answers: whether the closed-loop results of the other experiments are properties of the
controllers or artefacts of smms integrating its own model. MuJoCo is an optional extra; without
it the section says so.
"""

from __future__ import annotations

import numpy as np

from smms.analysis.report import Section
from smms.experiments._core import Config, Context, Job, RunOut, plt, scenario, table

ID = "E13"
TITLE = "E13 — Against physics no one here wrote: the controllers on MuJoCo arms"
CASES = (("etc", "ur5-etc"), ("etcom", "panda-etcom"))
ENGINES = ("model", "mujoco")


def duration(cfg: Config) -> float:
    return cfg.pick(20.0, 5.0, 0.5)


def key(preset: str, engine: str) -> str:
    return f"E13.{preset}.{engine}"


def _sync(states: np.ndarray, offsets: np.ndarray, n: int) -> np.ndarray:
    """max_i |q_m − (q_si − γ_i)| per sample (the arms, not the virtual systems)."""
    q = states[:, :, :n]
    d = q[:, :1, :] - (q[:, 1:, :] - offsets[None, 1:, :])
    return np.linalg.norm(d, axis=2).max(axis=1)


def _run(data: dict, every: int, key_: str) -> RunOut:
    """Worker: one run_local run; the traces (every ``every`` steps) in ``result``."""
    import time

    try:
        from smms.scenario import from_dict
        from smms.sim.local import run_local

        sc = from_dict(data)
        t0 = time.perf_counter()
        r = run_local(sc, trace=True)
        wall = time.perf_counter() - t0
    except ImportError as exc:  # the mujoco extra
        return RunOut(key=key_, summary={"available": False, "error": str(exc)}, metrics={})
    states = r["states"][::every]
    n = sc.n
    sync = _sync(states, sc.offsets, n)
    summary = {"available": True, "plant_engine": sc.data["plant"]["engine"],
               "wall_time_s": wall, "control_updates": r["control_updates"],
               "transmissions": r["transmissions"], "tod_picks": r["tod_picks"]}
    metrics = {"sync_error_initial": float(sync[0]), "final_sync_error": float(sync[-1]),
               "sync_error_rms": float(np.sqrt(np.mean(sync ** 2))),
               "control_updates_total": int(sum(r["control_updates"])),
               "forward": r["transmissions"]["forward"],
               "backward": r["transmissions"]["backward"]}
    return RunOut(key=key_, summary=summary, metrics=metrics,
                  result={"dt": sc.dt * every, "sync": sync, "q": states[:, :, :n]})


def plan(cfg: Config) -> list[Job]:
    """Each preset on each engine, states kept every 10 ms."""
    jobs = []
    for _, p in CASES:
        for eng in ENGINES:
            sc = scenario(p, {"duration": duration(cfg), "plant.engine": eng})
            k = key(p, eng)
            jobs.append(Job(key=k, fn=_run, args=(sc.data, 10, k), toml=sc.to_toml()))
    return jobs


def analyze(cfg: Config, ctx: Context) -> Section:
    """Table and figure of E13."""
    sec = Section(ID, TITLE)
    sec.text(f"Each preset for {duration(cfg):g} s through <code>smms.sim.local.run_local</code> "
             "with the smms model and with MuJoCo plants (RK4 at dt = 1 ms in both; MuJoCo "
             "holds the torque and the operator's force over each period, docs/plants.md). "
             "Sync error: max over slaves of |q_m − (q_si − γ_i)| [rad], the arms' joints. "
             "Rerun: <code>smms live ur5-etc --lockstep --set plant.engine=mujoco</code>.")
    out = {k: ctx.run(k) for _, p in CASES for k in (key(p, e) for e in ENGINES)}
    missing = [r.summary["error"] for r in out.values() if not r.summary["available"]]
    if missing:
        sec.text(f"Not run: {missing[0]}")
        return sec
    rows = []
    for s, p in CASES:
        a, b = out[key(p, "model")], out[key(p, "mujoco")]
        dq = float(np.max(np.abs(a.result["q"] - b.result["q"])))
        for eng, r in (("smms model", a), ("MuJoCo", b)):
            m = r.metrics
            rows.append([p, s, eng, m["control_updates_total"], m["forward"], m["backward"],
                         m["sync_error_initial"], m["final_sync_error"], m["sync_error_rms"],
                         dq, r.summary["wall_time_s"]])
        ctx.highlight(f"{p}: max |q_MuJoCo − q_model| over the run [rad]", f"{dq:.2g}",
                      key(p, "mujoco"))
    sec.blocks.append(table(
        "E13_engines", "E13: the same controllers on the smms model and on MuJoCo",
        ["preset", "scheme", "plant", "ctrl updates", "fwd tx", "bwd tx", "initial sync err",
         "final sync err", "sync err RMS", "max |Δq| between plants", "wall time [s]"], rows))
    sec.blocks.append(ctx.figure(*_fig(out)))
    return sec


def _fig(out: dict):
    p = plt()
    fig, axes = p.subplots(1, len(CASES), figsize=(12, 3.6))
    for ax, (s, preset) in zip(np.atleast_1d(axes), CASES, strict=True):
        for eng, style in (("model", "-"), ("mujoco", "--")):
            r = out[key(preset, eng)].result
            sync = r["sync"]
            t = np.arange(sync.shape[0]) * r["dt"]
            ax.semilogy(t, np.maximum(sync, 1e-12), style, lw=1.0,
                        label="smms model" if eng == "model" else "MuJoCo")
        ax.set_title(f"{preset} ({s})")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
    np.atleast_1d(axes)[0].set_ylabel(r"$\max_i|q_m-(q_{si}-\gamma_i)|$ [rad]")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.tight_layout()
    return fig, "engines", "Synchronization error of the arms on the smms model and on MuJoCo."

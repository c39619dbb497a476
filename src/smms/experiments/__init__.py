"""The experimental evaluation of smms: experiments E1–E15 and the reproducible HTML report.

:func:`reproduce` (``smms reproduce``) plans the jobs of the selected experiments, runs them in a
process pool (independent simulations and certificate searches), lets every experiment build
its tables and figures, and writes ``report.html`` with the raw numbers next to it::

    OUT/report.html               self-contained (figures base64, scenario TOMLs, metadata)
    OUT/summary.json              the one-page summary table, timings and metadata
    OUT/figures/E*_*.png|svg      every figure
    OUT/E*/runs.json|csv          per run: scenario file, summary, standard metrics
    OUT/E*/tables/*.csv|json      every report table (raw values)
    OUT/E*/certificates.json      certificate checks and searches
    OUT/E*/scenarios/*.toml       the exact scenario of every run (``Scenario.to_toml()``)

=====  ===============================================================  ======================
id     experiment                                                        example script
=====  ===============================================================  ======================
E1     free motion: synchronization, observers, θ̂ (both schemes)         e1_free_motion.py
E2     teleoperation: operator, stiff wall, disturbance                  e2_teleop.py
E3     bandwidth: events vs periodic, inter-event times, Zeno check      e3_bandwidth.py
E4     protocols: TOD / RR / random / all over seeds                     e4_protocols.py
E5     trigger tuning: σ, c, h and the certified maxima                  e5_trigger_tuning.py
E6     delays: certificate region vs simulated synchronization           e6_delays.py
E7     number of slaves: certified h and error vs N, TOD vs RR           e7_many_slaves.py
E8     adaptive vs exact parameters                                      e8_adaptive.py
E9     7-DOF Panda team, payload-heterogeneous slaves, both schemes      e9_panda_team.py
E10    events vs accuracy: trigger families, the hold, the fast mode     e10_trigger_families.py
E11    where TOD helps: heterogeneous slaves, crowded channels           e11_where_tod_helps.py
E12    certificates at any N: certified max h vs N (2 … 10⁵), growth law e12_certificates_any_n.py
E13    the controllers on MuJoCo arms against the smms model              e13_mujoco_plants.py
E14    robustness to what the model leaves out: friction, sensors, limits e14_robustness.py
E15    the paper against the P+d baseline at equal bandwidth             e15_paper_vs_pd.py
=====  ===============================================================  ======================
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path
from types import ModuleType

from smms.analysis.report import Report, Section, Table
from smms.experiments import e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11, e12, e13, e14, e15
from smms.experiments._core import MODES, Config, Context, _json, run_jobs, write_outputs

__all__ = ["EXPERIMENTS", "MODES", "Config", "example_main", "reproduce"]

EXPERIMENTS: dict[str, ModuleType] = {
    m.ID: m for m in (e1, e2, e3, e4, e5, e6, e7, e8, e9, e10, e11, e12, e13, e14, e15)}


def _select(only: list[str] | None) -> list[str]:
    if not only:
        return list(EXPERIMENTS)
    out = []
    for s in only:
        s = s.strip().upper()
        if s and not s.startswith("E"):
            s = "E" + s
        if s not in EXPERIMENTS:
            raise ValueError(f"unknown experiment {s!r}; known: {', '.join(EXPERIMENTS)}")
        if s not in out:
            out.append(s)
    return sorted(out, key=lambda e: int(e[1:]))


def _machine() -> dict[str, str | int]:
    import numba
    import numpy

    from smms import __version__

    try:
        cpu = platform.processor() or ""
        if not cpu and Path("/proc/cpuinfo").exists():
            for line in Path("/proc/cpuinfo").read_text().splitlines():
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        cpu = ""
    return {"smms version": __version__,
            "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
            "platform": platform.platform(), "python": platform.python_version(),
            "numpy / numba": f"{numpy.__version__} / {numba.__version__}",
            "CPU": cpu or "unknown", "CPU count": os.cpu_count() or 1}


_SEMANTICS = """
<h3>Discrete-time semantics (what was simulated)</h3>
<ul>
<li>One base step <b>dt = 1 ms</b> (the usual haptic loop rate); continuous states (arms, virtual
systems, θ̂) are integrated with classic RK4; held torques and every received network value are
evaluated at the start of a step and held over it; delays are evaluated at the start of a
step.</li>
<li><b>Triggers are checked once per control-loop tick</b>, at step ends: the control trigger ι_z
(Algorithm 1), the communication triggers ι′ (Algorithm 2) and the heartbeat. An event instant is
the step-end time, so no stream can have two events in one step: the smallest possible
inter-event time is dt. Zeno behaviour in the continuous-time sense cannot occur by construction;
the meaningful check is how often the interval <i>equals</i> dt (chattering at the loop rate,
E3).</li>
<li>h is a whole multiple of dt; periodic instants are k·h; at t = 0 both channels transmit and
every controller computes its first torque (these count as events). Received values are the
delayed zero-order hold of what was sent (latest value sent at or before t − T(t); before any
arrival the hold is zero, Definition 1).</li>
<li>Algorithm 2 runs with a <b>heartbeat</b>: a slave-side instant also happens when h has passed
since the last one, so Assumption 2 (transmission intervals ≤ h) holds; Theorem 2's h is that
heartbeat.</li>
</ul>
<h3>Deviation from the paper's trigger definition</h3>
<p>The slave threshold of Algorithm 2 is |δ_si|² ≥ (2c_s(1 − p_s)/<b>β_m</b>)|ẋ_si|² +
ε′e^(−ν′t). The paper's trigger definition writes β_z (β_si for a slave), but its proof of
Theorem 2 uses β_m for the slaves too; smms follows the proof (DESIGN §1). In every experiment here
β_m = β_s = 4, so the two readings coincide numerically.</p>
<h3>Where the results differ from what the theorems promise, and why</h3>
<ul>
<li><b>Asymptotic claims vs finite horizons.</b> Theorems 1–2 claim q_m − q̌_si → 0; a simulation
shows the error on a finite horizon (final errors of order 1e-5–1e-6 rad, not 0) and a settling
time. A "sync" verdict (E5–E6) means the error stayed below 1e-3 rad over the last 10 % of the
horizon.</li>
<li><b>Minimum inter-event time.</b> Zeno-freeness is proven, but no uniform lower bound (Remark on
the minimum IET, and the Discussion): in the simulation the minimum inter-event time of Algorithm
1 is dt for every agent (reached in the initial transient), and the update rate does not decay
as the errors converge: once ε e^(−νt) has decayed the trigger is purely relative and keeps
firing every few steps (E3). σ barely changes this (E5). E10 shows why: the held torque and
the arm's fast velocity mode form a limit cycle whose period is of order M/κ whatever the
threshold, so the trigger families beyond the paper (dynamic, mixed, regularized) change the
at-rest rate by at most about a factor of two, not by a factor of 10; what moves it is κ/M
(lower κ, or the Panda's armature) on Algorithm 1 and the heartbeat h on Algorithm 2.</li>
<li><b>TOD vs Round-Robin.</b> The paper motivates TOD as the better scheduler; here TOD is not
better than RR for the arms' error (E4, E7): the differences are at most a few percent, and where
they exceed the seed spread (E4 at the largest h) they favour RR. The synchronization transient
is set by the virtual systems' slow consensus pole, not by the schedule; what the paper proves
for TOD is a stability certificate, not an optimality property. E11 finds where TOD does
help: with 10–20 slaves sharing the channel at h = 0.1–0.25 s it lowers the network-induced
error |x̂_i − x_si| (what TOD weighs and the proofs bound) in every seed, while the arms' error
stays within about a percent; with three slaves at h = 0.2 s it loses, because its greedy order
lets a moving slave wait longer than Round-Robin's N·h.</li>
<li><b>Certificates are sufficient conditions.</b> The simulation synchronizes well beyond the
certified h, delay bound d and threshold c (E5–E7), and for σ ≥ κ where Theorem 1 does not apply;
conversely a certificate covers every delay realisation within (d, p), while a simulation tests
one.</li>
<li><b>Parameter estimates.</b> θ̂ stays bounded but does not converge to θ (no persistent
excitation); the theorems only claim boundedness (E1, E8).</li>
</ul>
"""


def _rerun_html(mode: str) -> str:
    flag = {"full": "", "quick": " --quick", "tiny": " --quick"}[mode]
    return (f"<p>Whole report: <code>smms reproduce --out DIR{flag}</code>; a subset: "
            f"<code>smms reproduce --only E3,E4{flag}</code>; one experiment: "
            f"<code>python examples/e3_bandwidth.py{flag} --out DIR</code>. A single run: "
            "<code>smms run OUT/E3/scenarios/E3.etc.h0.02.toml --json</code> reproduces the "
            "numbers of that row (every table number is a field of that summary or a metric of "
            "<code>smms.analysis.metrics</code> on that result).</p>")


def reproduce(out: Path | str = Path("report"), quick: bool = False,
              only: list[str] | None = None, *, mode: str | None = None,
              workers: int = 2) -> Path:
    """Run the experiments and write ``out/report.html`` plus the raw numbers and figures.

    Parameters
    ----------
    out : path
        Output directory (created).
    quick : bool
        Shorter runs and fewer seeds / sweep points (CI; under 2 minutes on 2 cores).
    only : list of str, optional
        Experiment ids to run (``["E3", "E4"]``); default all of E1–E15.
    mode : {"full", "quick", "tiny"}, optional
        Overrides ``quick``; ``"tiny"`` is for unit tests (seconds-long runs, same code paths).
    workers : int
        Worker processes for the independent jobs (default 2, this machine's core count).

    Returns
    -------
    Path
        The path of ``report.html``.
    """
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = Config(mode or ("quick" if quick else "full"))
    ids = _select(only)
    jobs = []
    for e in ids:
        jobs += EXPERIMENTS[e].plan(cfg)
    outputs = run_jobs(jobs, workers=workers, label=f"{cfg.mode} {','.join(ids)}")
    t_jobs = time.perf_counter() - t_start
    sections: list[Section] = []
    highlights: list[list] = []
    timings = {"jobs_s": t_jobs}
    for e in ids:
        t0 = time.perf_counter()
        ctx = Context(cfg=cfg, outputs=outputs, out=out, eid=e)
        sec = EXPERIMENTS[e].analyze(cfg, ctx)
        write_outputs(ctx, sec)
        sec.wall_time_s = time.perf_counter() - t0
        timings[f"{e}_analysis_s"] = sec.wall_time_s
        sys.stderr.write(f"[smms reproduce] {e}: tables and figures in {sec.wall_time_s:.1f} s\n")
        sections.append(sec)
        highlights += ctx.highlights
    total = time.perf_counter() - t_start
    meta = {**_machine(), "mode": cfg.mode, "experiments": ", ".join(ids), "jobs": len(jobs),
            "workers": workers, "wall time [s]": round(total, 1)}
    summary = Section("Summary", "Summary (one page)")
    summary.text("Key numbers of every experiment; the column \"source\" names the run(s) "
                 "(see each section and <code>OUT/&lt;E&gt;/scenarios/</code>).")
    summary.blocks.append(Table("summary", "Summary of the evaluation",
                                ["exp.", "quantity", "value", "source"], highlights))
    summary.html(_rerun_html(cfg.mode))
    front = Section("Semantics", "Semantics, deviations and differences from the paper")
    front.html(_SEMANTICS)
    report = Report(title="smms — experimental evaluation (E1–E15)", meta=meta,
                    sections=[summary, front, *sections])
    path = report.write(out / "report.html")
    (out / "summary.json").write_text(json.dumps(
        {"meta": meta, "summary": highlights, "timings": timings}, indent=1, default=_json))
    sys.stderr.write(f"[smms reproduce] report {path} ({total:.1f} s)\n")
    return path


def example_main(eid: str, doc: str | None = None, argv: list[str] | None = None) -> Path:
    """Command line of the example scripts: ``--quick``, ``--tiny``, ``--out``, ``--workers``.

    Runs experiment ``eid`` alone (``reproduce(only=[eid])``) and prints the report path.
    """
    p = argparse.ArgumentParser(description=(doc or "").strip().splitlines()[0] if doc else eid)
    p.add_argument("--out", type=Path, default=Path(f"{eid.lower()}-out"))
    p.add_argument("--quick", action="store_true", help="short runs (CI level)")
    p.add_argument("--tiny", action="store_true", help="seconds-long smoke run (tests)")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args(argv)
    mode = "tiny" if a.tiny else ("quick" if a.quick else "full")
    path = reproduce(out=a.out, only=[eid], mode=mode, workers=a.workers)
    print(f"report: {path}")
    return path

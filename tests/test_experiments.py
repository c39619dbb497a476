"""Tests of the experiments and the report (``smms reproduce``), in the test-only tiny mode.

The report is built once per module (all of E1–E15, seconds-long runs). Table cells
are checked against fresh simulations of the exact scenario files the report recorded, through
the API and through ``smms run --json``.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smms.analysis.metrics import run_metrics
from smms.analysis.report import fmt
from smms.experiments import EXPERIMENTS, reproduce
from smms.scenario import load_scenario
from smms.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SMMS = Path(sys.executable).with_name("smms")


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    return reproduce(out=out, mode="tiny", workers=2)


def _table(out: Path, eid: str, key: str) -> dict:
    return json.loads((out / eid / "tables" / f"{key}.json").read_text())


def _row(tab: dict, run: str) -> dict:
    for r in tab["rows"]:
        if r[0] == run:
            return dict(zip(tab["columns"], r, strict=True))
    raise KeyError(run)


def test_report_has_every_section(report: Path):
    text = report.read_text(encoding="utf-8")
    for eid in EXPERIMENTS:
        assert f'<section id="{eid}">' in text, eid
        assert (report.parent / eid / "runs.json").exists()
    assert '<table id="summary">' in text
    # front matter: semantics, the trigger deviation, metadata
    for needle in ("Discrete-time semantics", "β_m", "checked once per control-loop tick",
                   "Certificates are sufficient", "CPU count", "smms version", "[network]"):
        assert needle in text, needle
    assert text.count("data:image/png;base64,") >= 16
    meta = json.loads((report.parent / "summary.json").read_text())
    assert meta["summary"] and meta["meta"]["mode"] == "tiny"


def test_figures_written(report: Path):
    figdir = report.parent / "figures"
    pngs = sorted(figdir.glob("E*.png"))
    assert len(pngs) >= 16
    for eid in EXPERIMENTS:
        assert any(p.name.startswith(f"{eid}_") for p in pngs), eid
    for p in pngs:
        svg = p.with_suffix(".svg")
        assert p.stat().st_size > 1000 and svg.exists() and svg.stat().st_size > 1000


@pytest.mark.parametrize("eid,key,run,cols", [
    ("E3", "E3_counts", "E3.etc.h0.02", {"ctrl updates (all agents)": "control_updates_total",
                                         "fwd tx": "forward", "bwd tx": "backward",
                                         "final sync err [rad]": "final_sync_error",
                                         "sync err RMS [rad]": "sync_error_rms"}),
    ("E1", "E1_summary", "E1.etcom", {"final sync err": "final_sync_error",
                                      "final observer err |q−x|": "observer_error_final",
                                      "controller updates": "control_updates_total"}),
    ("E4", "E4_runs", "E4.random.h0.1.s1", {"sync err RMS": "sync_error_rms",
                                            "virtual sync err RMS": "virtual_sync_rms",
                                            "messages": "backward_messages"}),
    ("E5", "E5_c", "E5.c.h0.2.8", {"fwd tx": "forward", "bwd tx": "backward",
                                   "final sync err": "final_sync_error"}),
])
def test_table_cells_equal_fresh_simulation(report: Path, eid, key, run, cols):
    out = report.parent
    html_text = report.read_text(encoding="utf-8")
    row = _row(_table(out, eid, key), run)
    sc = load_scenario(out / eid / "scenarios" / f"{run}.toml")
    m = run_metrics(simulate(sc, progress=False))
    stored = json.loads((out / eid / "runs.json").read_text())[run]["metrics"]
    for col, metric in cols.items():
        assert row[col] == m[metric], (run, col)
        assert stored[metric] == m[metric]
        assert f"<td>{fmt(m[metric])}</td>" in html_text


def test_table_cells_equal_cli_json(report: Path):
    out = report.parent
    run = "E3.etcom.h0.02"
    row = _row(_table(out, "E3", "E3_counts"), run)
    toml = out / "E3" / "scenarios" / f"{run}.toml"
    cp = subprocess.run([str(SMMS), "run", str(toml), "--json", "--no-certify"],
                        capture_output=True, text=True, check=True, timeout=120)
    s = json.loads(cp.stdout)
    assert row["fwd tx"] == s["transmissions"]["forward"]
    assert row["bwd tx"] == s["transmissions"]["backward"]
    assert row["ctrl updates (all agents)"] == sum(s["control_updates"])
    assert row["final sync err [rad]"] == s["final_sync_error"]


def test_certificate_cells_recorded(report: Path):
    certs = json.loads((report.parent / "E7" / "certificates.json").read_text())
    vals = [v for k, v in certs.items() if k.startswith("E7.maxh.")]
    assert vals
    for v in vals:
        if v.get("available"):
            assert v["value"] is None or v["value"] > 0
        else:  # the certificate module failed: the report must say so, not invent numbers
            assert "error" in v


def test_example_subprocess(tmp_path: Path):
    """One example script end to end in its own interpreter (E6, the cheapest in tiny mode:
    6.7 s against E3's 9.3 s on this machine; every experiment runs in ``report``)."""
    cp = subprocess.run([sys.executable, str(ROOT / "examples" / "e6_delays.py"), "--tiny",
                         "--out", str(tmp_path)], capture_output=True, text=True, timeout=180,
                        check=True)
    assert "report:" in cp.stdout
    text = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert '<section id="E6">' in text and '<section id="E7">' not in text
    assert (tmp_path / "figures" / "E6_map.svg").exists()


def test_examples_main(tmp_path: Path, monkeypatch):
    """Every example script is its experiment alone: ``main`` parses the example flags and
    calls ``reproduce(only=[eid])`` with the mode and workers asked for. The experiments
    themselves run in the ``report`` fixture (the same tiny mode, every section), and one
    example runs end to end in a subprocess (:func:`test_example_subprocess`), so running
    all 13 again here would only repeat that work."""
    import importlib.util

    import smms.experiments as experiments

    calls = []

    def fake_reproduce(**kw):
        calls.append(kw)
        return Path(kw["out"]) / "report.html"

    monkeypatch.setattr(experiments, "reproduce", fake_reproduce)
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    names = sorted(p.stem for p in (ROOT / "examples").glob("e[0-9]*_*.py"))
    assert {"E" + re.match(r"e(\d+)", n).group(1) for n in names} == set(EXPERIMENTS)
    for name in names:
        spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        assert mod.__doc__ and "Usage" in mod.__doc__
        eid = "E" + re.match(r"e(\d+)", name).group(1)
        for flags, mode in ((["--tiny"], "tiny"), (["--quick"], "quick"), ([], "full")):
            calls.clear()
            assert mod.main([*flags, "--out", str(tmp_path / name), "--workers", "3"]) == 0
            assert calls == [dict(out=tmp_path / name, only=[eid], mode=mode, workers=3)], name


def test_select_rejects_unknown(tmp_path: Path):
    with pytest.raises(ValueError, match="unknown experiment"):
        reproduce(out=tmp_path, only=["E99"], mode="tiny")


# --------------------------------------------------------------------------- E10–E12
def test_e10_window_rates_equal_fresh_simulation(report: Path):
    from smms.analysis.metrics import window_rate
    from smms.experiments import e10
    from smms.experiments._core import Config

    out = report.parent
    tab = _table(out, "E10", "E10_fronts")
    runs = [r[0] for r in tab["rows"]]
    assert any(".mixed." in r for r in runs) and any(".regularized." in r for r in runs)
    assert any(".dynamic." in r for r in runs) and any(".paper." in r for r in runs)
    assert any(r.startswith("E10.etcom.") for r in runs)
    run = next(r for r in runs if r.startswith("E10.etc.dynamic."))
    row = _row(tab, run)
    res = simulate(load_scenario(out / "E10" / "scenarios" / f"{run}.toml"), progress=False)
    T = e10.duration(Config("tiny"), "paper-etc")
    (a0, a1), _ = e10.windows(T)
    m = run_metrics(res)
    rest = e10.rest_window(m["settling_time"], T)  # after the run's own settling time
    assert rest is not None and rest[0] == row["at rest from"]
    assert row["ctrl/s transient"] == window_rate(res, "control", a0, a1)
    assert row["ctrl/s at rest"] == window_rate(res, "control", *rest)
    assert row["bwd/s at rest"] == window_rate(res, "backward", *rest)
    assert row["sync err RMS"] == m["sync_error_rms"]
    assert row["final sync err"] == m["final_sync_error"]
    # the paper reference has a cut of exactly 1; regularized honours its guarantee
    model = None
    for r in tab["rows"]:
        d = dict(zip(tab["columns"], r, strict=True))
        if d["front"] == "paper (σ)" and d["value"] == 0.8:
            assert d["rest cut [×]"] == 1.0 and d["same accuracy"]
        if d["front"] == "hold = model (σ)" and d["value"] == 0.8:
            model = d
        if d["guaranteed min IET"] is not None:
            cols = ("min IET fwd", "min IET bwd") if d["preset"].endswith("etcom") else (
                "min IET ctrl",)
            for col in cols:
                if d[col] is not None:
                    assert d[col] >= d["guaranteed min IET"] - 1e-9, (d["run"], col)
    # hold = model: ≥ 10× fewer updates at rest at the same accuracy (issue 20)
    assert model is not None and model["same accuracy"] and model["rest cut [×]"] >= 10
    fast = _table(out, "E10", "E10_fast_mode")
    ref = [dict(zip(fast["columns"], r, strict=True)) for r in fast["rows"]
           if r[1] == "paper (σ)" and r[2] == 0.8]
    assert len(ref) == 4 and all(400 < d["a [1/s]"] < 1200 for d in ref)


def test_e11_cells_equal_fresh_simulation(report: Path):
    out = report.parent
    tab = _table(out, "E11", "E11_runs")
    protos = {r[2] for r in tab["rows"]}
    assert protos == {"TOD", "Round-Robin", "random"}
    run = next(r[0] for r in tab["rows"] if ".rr." in r[0] and r[0].startswith("E11.N"))
    row = _row(tab, run)
    res = simulate(load_scenario(out / "E11" / "scenarios" / f"{run}.toml"), progress=False)
    m = run_metrics(res)
    for col, k in (("net err RMS of max", "net_err_rms_of_max_late"),
                   ("net err max", "net_err_max_late"), ("net err mean", "net_err_mean_late"),
                   ("worst-slave sync RMS", "worst_slave_sync_rms"),
                   ("worst slave", "worst_slave"), ("longest wait of a slave [s]",
                                                    "slave_wait_max")):
        assert row[col] == m[k], col
    # Round-Robin refreshes every slave every N·h (None if the horizon is shorter than that)
    N, h = res.summary["N"], res.summary["h"]
    if res.summary["t_end"] >= 2 * N * h:
        assert m["slave_wait_max"] == pytest.approx(N * h, abs=1.5 * res.summary["dt"])
    else:
        assert m["slave_wait_max"] is None or m["slave_wait_max"] <= res.summary["t_end"]
    paired = _table(out, "E11", "E11_paired")
    assert len(paired["rows"]) == len({r[1] for r in tab["rows"]})


def test_e12_certified_h_falls_with_N(report: Path):
    out = report.parent
    tab = _table(out, "E12", "E12_maxh")
    for th in (1, 2):
        rows = sorted((r for r in tab["rows"] if r[1] == th), key=lambda r: r[3])
        assert len(rows) >= 3
        hs = [r[4] for r in rows]
        assert all(h is not None and h > 0 for h in hs), hs
        assert all(a > b for a, b in zip(hs, hs[1:], strict=False)), hs
        assert max(r[3] for r in rows) >= 1000
    laws = _table(out, "E12", "E12_laws")
    large = [r for r in laws["rows"] if r[1] == "N ≥ 100" and r[2] == "a*g(N)^b"]
    assert large and all(abs(r[4] + 1) < 0.05 for r in large), large
    assert (out / "figures" / "E12_max_h_th1.png").exists()


def test_e13_mujoco_agrees_with_the_model(report: Path):
    """E13's table: both presets on both plants; the MuJoCo runs' events within 1 % of the
    model's, transmissions equal, the arms' trajectories within 1e-2 rad; its MuJoCo row
    equals a fresh run_local of the recorded scenario file."""
    pytest.importorskip("mujoco", reason="the mujoco extra is not installed")
    from smms.sim.local import run_local

    out = report.parent
    tab = _table(out, "E13", "E13_engines")
    rows = {(r[0], r[2]): dict(zip(tab["columns"], r, strict=True)) for r in tab["rows"]}
    for preset in ("ur5-etc", "panda-etcom"):
        a, b = rows[(preset, "smms model")], rows[(preset, "MuJoCo")]
        assert abs(a["ctrl updates"] - b["ctrl updates"]) <= max(2, 0.01 * a["ctrl updates"])
        assert (a["fwd tx"], a["bwd tx"]) == (b["fwd tx"], b["bwd tx"])
        assert 0 < b["max |Δq| between plants"] < 1e-2
    sc = load_scenario(str(out / "E13" / "scenarios" / "E13.ur5-etc.mujoco.toml"))
    assert sc.data["plant"]["engine"] == "mujoco"
    r = run_local(sc)
    assert sum(r["control_updates"]) == rows[("ur5-etc", "MuJoCo")]["ctrl updates"]
    assert (out / "figures" / "E13_engines.png").exists()


def test_window_rate_and_network_metrics():
    from smms.analysis.metrics import network_error_metrics, refresh_intervals, window_rate

    res = simulate(load_scenario("paper-etc", {"duration": 1.0, "network.protocol": "rr"}),
                   progress=False)
    s = res.summary
    A = len(s["control_updates"])
    assert window_rate(res, "control", 0.0, 1.0) == pytest.approx(sum(s["control_updates"]) / A)
    assert window_rate(res, "backward", 0.0, 1.0) == s["transmissions"]["backward"]
    assert window_rate(res, "control", 0.5, 1.0, agent=0) * 0.5 == pytest.approx(
        np.count_nonzero(res.event_times("control", 0) > 0.5))
    assert window_rate(res, "control", 2.0, 3.0) is None
    nm = network_error_metrics(res, t_skip=0.0)
    assert nm["net_err_rms_of_max"] == pytest.approx(s["network_error"]["rms_of_max"])
    assert nm["net_err_mean"] == pytest.approx(s["network_error"]["mean"])
    assert nm["net_err_max_late"] == pytest.approx(s["network_error"]["max"])
    assert network_error_metrics(res, t_skip=0.5)["net_err_max_late"] <= nm["net_err_max_late"]
    iv = refresh_intervals(res)
    assert sorted(iv) == [1, 2, 3]
    for d in iv.values():
        assert np.allclose(d, 3 * s["h"], atol=1e-9)


def test_e12_simulated_boundary_brackets(report: Path):
    """E12's simulated boundary: the recorded largest synchronizing h synchronizes and the
    smallest failing h fails, on a fresh simulation of the same scenario."""
    from smms.experiments import e12

    out = report.parent
    tab = _table(out, "E12", "E12_sim")
    row = _row(tab, "E12.sim.etc.N2")
    assert row["largest synced h"] is not None and row["smallest failing h"] is not None
    assert row["largest synced h"] < row["smallest failing h"]
    assert row["synced / certified"] > 1  # the certificate is sufficient, not necessary
    sc = load_scenario(e12.SIM_PRESET, {"plant.slave.count": 2, "scheme": "etc",
                                         "duration": e12.SIM_T})
    dt = sc.dt
    assert e12._synced(sc.data, round(row["largest synced h"] / dt))[0]
    assert not e12._synced(sc.data, round(row["smallest failing h"] / dt))[0]


def test_e15_equal_bandwidth_and_cells(report: Path):
    """E15: every controller sends the same number of messages; the P+d sends q; a P+d cell
    equals a fresh simulation of its recorded scenario."""
    out = report.parent
    tab = _table(out, "E15", "E15_runs")
    rows = [dict(zip(tab["columns"], r, strict=True)) for r in tab["rows"]]
    free = [r for r in rows if r["case"] == "free, TOD"]
    assert len(free) == 4 and len({(r["fwd tx"], r["bwd tx"]) for r in free}) == 1
    pd = next(r for r in free if r["run"] == "E15.free.pd")
    assert pd["sent per message"].startswith("q")
    res = simulate(load_scenario(out / "E15" / "scenarios" / "E15.free.pd.toml"), progress=False)
    assert pd["final sync err"] == run_metrics(res)["final_sync_error"]


def test_e14_cells_equal_fresh_simulation(report: Path):
    """E14: a sensor-noise cell equals a fresh simulation of its recorded scenario; the model
    hold updates less often than the paper's hold on the ideal planar2 team; Algorithm 2 has
    no controller events to count."""
    from smms.experiments import e14
    from smms.experiments._core import Config, RunOut

    out = report.parent
    tab = _table(out, "E14", "E14_runs")
    rows = {r[0]: dict(zip(tab["columns"], r, strict=True)) for r in tab["rows"]}
    assert {r["factor"] for r in rows.values()} == {"ideal", "coulomb", "counts", "noise",
                                                    "effort"}
    run = "E14.planar2.noise0.0001.model"
    res = simulate(load_scenario(out / "E14" / "scenarios" / f"{run}.toml"), progress=False)
    d = e14.metrics(RunOut(run, res.summary, run_metrics(res), res),
                    e14.duration(Config("tiny"), "planar2"))
    for col, k in (("final sync err", "final"), ("late max err", "late_max"),
                   ("ctrl/s late", "ctrl_late"), ("tx/s", "tx_per_s")):
        assert rows[run][col] == d[k], col
    ideal = {c: rows[f"E14.planar2.ideal.{c}"] for c in ("torque", "model", "etcom")}
    assert ideal["model"]["ctrl/s late"] < 0.5 * ideal["torque"]["ctrl/s late"]
    assert ideal["etcom"]["ctrl/s late"] is None
    assert rows["E14.planar2.effort3.torque"]["saturated steps"] > 0
    assert ideal["torque"]["saturated steps"] == 0

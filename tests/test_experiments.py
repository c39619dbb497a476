"""Tests of the experiments and the report (``smms reproduce``), in the test-only tiny mode.

The report is built once per module (all of E1–E9, seconds-long runs). Table cells are checked
against fresh simulations of the exact scenario files the report recorded, through the API and
through ``smms run --json``.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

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
    cp = subprocess.run([sys.executable, str(ROOT / "examples" / "e3_bandwidth.py"), "--tiny",
                         "--out", str(tmp_path)], capture_output=True, text=True, timeout=180,
                        check=True)
    assert "report:" in cp.stdout
    text = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert '<section id="E3">' in text and '<section id="E4">' not in text
    assert (tmp_path / "figures" / "E3_counts.svg").exists()


def test_examples_main(tmp_path: Path, monkeypatch):
    import importlib.util

    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    names = sorted(p.stem for p in (ROOT / "examples").glob("e[0-9]_*.py"))
    assert len(names) == 9
    for name in names:
        spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        assert mod.__doc__ and "Usage" in mod.__doc__
        eid = "E" + re.match(r"e(\d)", name).group(1)
        if eid in ("E3",):  # run by test_example_subprocess
            continue
        assert mod.main(["--tiny", "--out", str(tmp_path / name), "--workers", "2"]) == 0
        assert (tmp_path / name / "report.html").exists()
        assert any((tmp_path / name / "figures").glob(f"{eid}_*.png"))


def test_select_rejects_unknown(tmp_path: Path):
    with pytest.raises(ValueError, match="unknown experiment"):
        reproduce(out=tmp_path, only=["E99"], mode="tiny")

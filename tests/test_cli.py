"""The command line, end to end (subprocess, as a user runs it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from smms.result import Result

DESIGN_FIELDS = {"final_sync_error", "sync_error_rms", "control_updates", "transmissions",
                 "tod_picks", "min_inter_event", "wall_time_s", "robot_steps_per_s"}


def smms(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    cp = subprocess.run([sys.executable, "-m", "smms.cli", *args], capture_output=True,
                        text=True, env=env, timeout=300)
    if check and cp.returncode != 0:
        raise AssertionError(f"smms {' '.join(args)} failed ({cp.returncode}):\n{cp.stderr}")
    return cp


def test_run_json_has_every_design_field(tmp_path):
    cp = smms("run", "--set", "duration=1.0", "--json", "--no-certify")
    s = json.loads(cp.stdout)
    assert DESIGN_FIELDS <= set(s)
    assert set(s["transmissions"]) == {"forward", "backward"}
    assert set(s["min_inter_event"]) == {"control", "forward", "backward"}
    assert len(s["control_updates"]) == s["N"] + 1 == 4
    assert len(s["tod_picks"]) == 3


def test_run_out_writes_results_and_figures(tmp_path):
    out = tmp_path / "out"
    cp = smms("run", "paper-etcom", "--set", "duration=1.0", "--set", "network.h=0.04",
              "--out", str(out), "--no-certify")
    assert "scenario   paper-etcom" in cp.stdout
    for f in ("summary.json", "result.npz", "scenario.toml", "positions.png", "sync_errors.png",
              "events.png", "tod_picks.png", "parameters.png", "torques.png"):
        assert (out / f).stat().st_size > 0, f
    res = Result.load(out)
    assert res.scenario.h == 0.04 and res.scenario.scheme == "etcom"
    assert res.summary["transmissions"] == json.loads((out / "summary.json").read_text())[
        "transmissions"]


def test_run_no_plots(tmp_path):
    out = tmp_path / "o"
    smms("run", "--set", "duration=0.2", "--out", str(out), "--no-plots", "--no-certify")
    assert (out / "summary.json").exists() and not list(out.glob("*.png"))


def test_run_scenario_file(tmp_path):
    ref = Path(__file__).parent / "reference" / "golden-etc.toml"
    cp = smms("run", str(ref), "--set", "duration=0.5", "--json", "--no-certify")
    assert json.loads(cp.stdout)["name"] == "golden-etc"


@pytest.mark.parametrize("args,key", [
    (["--set", "network.h=0.0125"], "network.h"),
    (["--set", "gains.kapa=1"], "gains.kapa"),
    (["--set", 'network.backward={kind="random", bound=0.1, rate=1.5}'],
     "network.backward.rate"),
    (["--set", "network.backward.kind=random"], "network.backward.period"),
    (["no-such-preset"], "scenario"),
])
def test_bad_input_exits_2_naming_the_key(args, key):
    cp = smms("run", *args, check=False)
    assert cp.returncode == 2
    assert f"'{key}'" in cp.stderr and "Traceback" not in cp.stderr


def test_diverging_run_exits_3_and_keeps_partial(tmp_path):
    out = tmp_path / "d"
    cp = smms("run", "--set", "gains.Gamma=[1.0, 1.0, 1e9, 1.0]", "--set", "duration=1",
              "--out", str(out), "--no-plots", "--no-certify", check=False)
    assert cp.returncode == 3
    assert "diverged at t =" in cp.stdout and "agent s2" in cp.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "diverged" and s["divergence"]["agent"] == "s2"


def test_presets_lists_the_default():
    cp = smms("presets")
    assert "paper-etc" in cp.stdout and "(default)" in cp.stdout
    names = {p["name"] for p in json.loads(smms("presets", "--json").stdout)}
    assert {"paper-etc", "paper-etcom", "paper-periodic", "paper-etc-rr"} <= names


def test_json_stays_strict_when_a_run_goes_non_finite():
    """A run whose state jumps to NaN still prints valid JSON (NaN → null)."""
    cp = smms("run", "--set", "gains.Gamma=1e9", "--set", "duration=1", "--json",
              "--no-certify", check=False)
    s = json.loads(cp.stdout, parse_constant=lambda c: pytest.fail(f"non-strict JSON: {c}"))
    assert s["status"] == "diverged"


def test_schema_command_validates_presets():
    """`smms schema` prints a JSON Schema that every shipped preset satisfies (jsonschema)."""
    import tomllib

    jsonschema = pytest.importorskip("jsonschema", reason="the 'test' extra has jsonschema")
    from smms.scenario import preset_names, preset_path

    cp = subprocess.run([sys.executable, "-m", "smms.cli", "schema"], capture_output=True,
                        text=True, timeout=120)
    assert cp.returncode == 0, cp.stderr
    schema = json.loads(cp.stdout)
    validator = jsonschema.Draft202012Validator(schema)
    for name in preset_names():
        validator.validate(tomllib.loads(preset_path(name).read_text()))
    assert not validator.is_valid({"plant": {"model": "planar2"}, "bogus": 1})


def test_certify_names_an_uncovered_trigger_family():
    cp = subprocess.run([sys.executable, "-m", "smms.cli", "certify", "paper-etc", "--set",
                         "trigger.kind=dynamic"], capture_output=True, text=True, timeout=300)
    assert cp.returncode == 0, cp.stderr
    assert "not covered by Theorem 1" in cp.stdout


def test_certify_reports_the_hold_and_the_pd_baseline():
    """trigger.hold = "model": the same Theorem 1 certificate, with a note (ε_z ≡ 0);
    controller.kind = "pd": the virtual-system design of the gains, with a note that the P+d
    itself is not what Theorem 1 covers."""
    for over, needle in (("trigger.hold=model", "ε_z ≡ 0"), ("controller.kind=pd", "P+d")):
        args = ["certify", "paper-periodic" if "pd" in over else "paper-etc", "--set", over,
                "--json"]
        cp = subprocess.run([sys.executable, "-m", "smms.cli", *args], capture_output=True,
                            text=True, timeout=300)
        assert cp.returncode == 0, cp.stderr
        d = json.loads(cp.stdout)
        assert d["feasible"] and needle in d["note"], d
    assert d["controller"] == "pd"


def test_run_mcap_writes_the_live_layout(tmp_path):
    """`smms run --mcap FILE`: the offline run in the live MCAP layout; state rows every
    log_dt, one forward message per transmission."""
    pytest.importorskip("mcap", reason="the 'live' extra writes MCAP")
    from smms.live.recording import read_counts

    path = tmp_path / "run.mcap"
    cp = subprocess.run([sys.executable, "-m", "smms.cli", "run", "--set", "duration=0.5",
                         "--mcap", str(path), "--json"], capture_output=True, text=True,
                        timeout=300)
    assert cp.returncode == 0, cp.stderr
    s = json.loads(cp.stdout)
    counts = read_counts(path)
    assert counts["/master/state"] == 51  # 0.5 s at log_dt = 0.01, t = 0 included
    assert counts["/master/tx"] == s["transmissions"]["forward"]
    assert counts["/gateway/tx"] == s["transmissions"]["backward"]

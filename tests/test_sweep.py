"""Sweeps: the file format and its validation, Dask vs in-process equality, resume, outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

from smms.sweep import (  # noqa: E402
    TIMING_COLUMNS,
    SweepError,
    flatten_summary,
    load_sweep,
    read_runs_csv,
    run_sweep,
)

TINY = """
name = "tiny"
base = "paper-etc"
seeds = 2
certify = {certify}
chunk = 2

[set]
duration = 0.3

[vary]
"network.h" = [0.01, 0.02]
"network.protocol" = ["tod", "random"]
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _untimed(df):
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns])


@pytest.fixture()
def tiny(tmp_path) -> Path:
    return _write(tmp_path, TINY.format(certify="true"))


# --------------------------------------------------------------------------- format
def test_grid_is_the_product_in_file_order(tiny):
    sw = load_sweep(tiny)
    assert sw.n_points == 4 and sw.n_runs == 8
    assert sw.points[0] == {"network.h": 0.01, "network.protocol": "tod"}
    assert sw.points[1] == {"network.h": 0.01, "network.protocol": "random"}
    assert sw.fixed == {"duration": 0.3}
    assert sw.overrides(3, 1) == {"duration": 0.3, "network.h": 0.02,
                                  "network.protocol": "random", "seed": 1}
    assert sw.scenario(3, 1).seed == 1


def test_ranges_random_draws_and_dotted_tables(tmp_path):
    p = _write(tmp_path, """
base = "paper-etc"
[set]
network.h = 0.01                      # unquoted dotted key: a nested table in TOML
[vary]
"trigger.sigma" = { from = 0.5, to = 2.0, num = 4 }
"gains.beta_m" = { from = 1.0, to = 100.0, num = 3, log = true }
trigger.c_m = { random = "uniform", low = 0.1, high = 0.5, count = 3, seed = 7 }
"gains.Gamma" = { random = "loguniform", low = 0.1, high = 10.0, count = 2 }
"network.protocol" = { random = "choice", values = ["tod", "rr"], count = 2, seed = 1 }
""")
    sw = load_sweep(p, validate=False)
    assert sw.fixed == {"network.h": 0.01}
    assert sw.vary["trigger.sigma"] == pytest.approx([0.5, 1.0, 1.5, 2.0])
    assert sw.vary["gains.beta_m"] == pytest.approx([1.0, 10.0, 100.0])
    c = sw.vary["trigger.c_m"]
    assert len(c) == 3 and all(0.1 <= v < 0.5 for v in c)
    assert c == load_sweep(p, validate=False).vary["trigger.c_m"]  # seeded
    assert all(0.1 <= v < 10 for v in sw.vary["gains.Gamma"])
    assert set(sw.vary["network.protocol"]) <= {"tod", "rr"}
    assert sw.n_points == 4 * 3 * 3 * 2 * 2


def test_integer_range_stays_integer(tmp_path):
    p = _write(tmp_path, 'base = "paper-etc"\n[vary]\n'
               '"plant.slave.count" = { from = 2, to = 8, num = 4 }\n')
    assert load_sweep(p, validate=False).vary["plant.slave.count"] == [2, 4, 6, 8]


def test_base_path_is_relative_to_the_sweep_file(tmp_path):
    from smms.scenario import preset_path

    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.toml").write_text(preset_path("paper-etc").read_text())
    p = _write(tmp_path, 'base = "sub/mine.toml"\nseeds = 1\n[set]\nduration = 0.2\n')
    sw = load_sweep(p)
    assert Path(sw.base_source) == tmp_path / "sub" / "mine.toml"
    assert sw.n_runs == 1


@pytest.mark.parametrize(("text", "key", "reason"), [
    ('base = "paper-etc"\n[vary]\n"network.h" = { from = 0.01, to = 0.02, num = 0 }\n',
     "vary.network.h.num", "≥ 1"),
    ('base = "paper-etc"\n[vary]\n"network.h" = { from = 0.01, num = 3 }\n',
     "vary.network.h.to", "required"),
    ('base = "paper-etc"\n[vary]\n"network.h" = { from = 0.01, to = 0.02, num = 2, step = 1 }\n',
     "vary.network.h.step", "unknown range key"),
    ('base = "paper-etc"\n[vary]\n"gains.kappa" = { from = -1.0, to = 2.0, num = 3, log = true}\n',
     "vary.gains.kappa", "log = true"),
    ('base = "paper-etc"\n[vary]\n"network.h" = []\n', "vary.network.h", "empty"),
    ('base = "paper-etc"\n[vary]\n"network.h" = 0.01\n', "vary.network.h", "must be a list"),
    ('base = "paper-etc"\n[vary]\n"network.hh" = [0.01, 0.02]\n', "vary.network.hh",
     "unknown key"),
    ('base = "paper-etc"\n[vary]\n"netwrk.h" = [0.01]\n', "vary.netwrk.h", "unknown key"),
    ('base = "paper-etc"\n[vary]\n"network.h" = [0.01, 0.0105]\n', "vary.network.h",
     "multiple of dt"),
    ('base = "paper-etc"\n[vary]\n"network.protocol" = ["tod", "fifo"]\n',
     "vary.network.protocol", "must be one of"),
    ('base = "paper-etc"\n[vary]\n"x" = { random = "normal", low = 0, high = 1, count = 2 }\n',
     "vary.x.random", "must be one of"),
    ('base = "paper-etc"\n[vary]\n"gains.kappa" = { random = "uniform", low = 2, high = 1, '
     'count = 2 }\n', "vary.gains.kappa", "low < high"),
    ('base = "paper-etc"\n[vary]\n"seed" = [1, 2]\n', "vary.seed", "seeds"),
    ('base = "paper-etc"\n[set]\n"gains.kapa" = 1.0\n', "set.gains.kapa", "unknown key"),
    ('base = "paper-etc"\n[set]\nduration = -1.0\n', "set.duration", "> 0"),
    ('base = "no-such-preset"\n', "base", "no preset"),
    ('base = "missing/file.toml"\n', "base", "not found"),
    ('seeds = 2\n', "base", "required"),
    ('base = "paper-etc"\nseeds = 0\n', "seeds", "≥ 1"),
    ('base = "paper-etc"\nseeds = 1.5\n', "seeds", "integer"),
    ('base = "paper-etc"\nchunk = 0\n', "chunk", "≥ 1"),
    ('base = "paper-etc"\ncertify = "yes"\n', "certify", "true or false"),
    ('base = "paper-etc"\nvary_typo = 1\n', "vary_typo", "unknown sweep key"),
])
def test_validation_errors_name_the_sweep_key(tmp_path, text, key, reason):
    p = _write(tmp_path, text)
    with pytest.raises(SweepError) as info:
        run_sweep(p, out=tmp_path / "out", scheduler="local-sync", progress=False)
    assert info.value.key == key, str(info.value)
    assert reason in info.value.reason, info.value.reason
    assert f"sweep key '{key}'" in str(info.value)
    assert not (tmp_path / "out").exists()  # failed before any work


def test_bad_value_in_the_last_grid_point_fails_before_any_run(tmp_path):
    p = _write(tmp_path, 'base = "paper-etc"\n[set]\nduration = 0.2\n[vary]\n'
               '"network.protocol" = ["tod", "rr"]\n"trigger.sigma" = [0.5, 1.0, -2.0]\n')
    with pytest.raises(SweepError) as info:
        run_sweep(p, out=tmp_path / "out", scheduler="local-sync", progress=False)
    assert info.value.key == "vary.trigger.sigma"
    assert "-2.0" in info.value.reason and "grid point 2" in info.value.reason
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- outputs
def test_flatten_summary():
    row = flatten_summary({"a": 1, "transmissions": {"forward": 3, "backward": 2},
                           "control_updates": [1, 2], "wall_time_s": 0.5, "x": None,
                           "certified": {"certified": True, "status": "feasible",
                                         "margin": -0.1, "theorem": 1, "reason": ""}})
    assert row["transmissions.forward"] == 3 and row["transmissions.backward"] == 2
    assert json.loads(row["control_updates"]) == [1, 2]
    assert row["certified"] is True and row["certificate_status"] == "feasible"
    assert row["certificate_margin"] == -0.1
    assert list(row)[-1] == "wall_time_s"


def test_local_sweep_outputs_and_resume(tmp_path):
    sweep = _write(tmp_path, TINY.format(certify="true"))
    full = run_sweep(sweep, out=tmp_path / "full", scheduler="local-sync", progress=False)
    assert full.attrs["sweep"]["complete"] and len(full) == 8
    assert list(full.columns[:4]) == ["point", "seed", "network.h", "network.protocol"]
    assert list(zip(full["point"], full["seed"], strict=True)) == \
        [(p, s) for p in range(4) for s in range(2)]
    for col in ("final_sync_error", "sync_error_rms", "transmissions.forward",
                "transmissions.backward", "control_updates_total", "control_updates",
                "certified", "certificate_status", "certificate_margin", "wall_time_s"):
        assert col in full.columns, col
    assert full["certified"].dtype == bool
    assert (full["status"] == "ok").all()
    assert len(json.loads(full["control_updates"].iloc[0])) == 4  # master + 3 slaves
    out = tmp_path / "full"
    assert (out / "sweep.toml").read_text() == sweep.read_text()
    assert {"plot_network.h.png", "plot_network.protocol.png"} <= {f.name for f in
                                                                   out.glob("*.png")}
    # CSV and Parquet agree, value for value
    pq = pd.read_parquet(out / "runs.parquet")
    csv = read_runs_csv(out / "runs.csv")
    pd.testing.assert_frame_equal(csv, pq, check_dtype=False)
    pd.testing.assert_frame_equal(pq, full, check_dtype=False)

    # interrupted after 2 chunks (of 2 runs): 4 runs done, no final tables yet
    part = tmp_path / "part"
    first = run_sweep(sweep, out=part, scheduler="local-sync", progress=False, max_chunks=2)
    assert first.attrs["sweep"]["runs_executed"] == 4 and not first.attrs["sweep"]["complete"]
    assert not (part / "runs.parquet").exists()
    # lose one finished chunk, as if it had never been written
    parts = sorted((part / "partial").glob("runs-*.jsonl"))
    assert len(parts) == 2
    parts[0].unlink()
    again = run_sweep(sweep, out=part, scheduler="local-sync", progress=False)
    info = again.attrs["sweep"]
    assert info["runs_skipped"] == 2 and info["runs_executed"] == 6 and info["complete"]
    pd.testing.assert_frame_equal(_untimed(again), _untimed(full))
    # a finished sweep reruns nothing
    assert run_sweep(sweep, out=part, scheduler="local-sync",
                     progress=False).attrs["sweep"]["runs_executed"] == 0


def test_a_changed_sweep_file_does_not_reuse_stale_results(tmp_path):
    sweep = _write(tmp_path, TINY.format(certify="false"))
    run_sweep(sweep, out=tmp_path / "o", scheduler="local-sync", progress=False, max_chunks=1)
    sweep.write_text(sweep.read_text().replace("duration = 0.3", "duration = 0.4"))
    with pytest.raises(SweepError) as info:
        run_sweep(sweep, out=tmp_path / "o", scheduler="local-sync", progress=False)
    assert info.value.key == "sweep" and "different sweep definition" in info.value.reason
    # name and chunk do not change the results: the same identity
    a = load_sweep(_write(tmp_path, TINY.format(certify="false"), "a.toml")).digest
    b = load_sweep(_write(tmp_path, TINY.format(certify="false").replace("chunk = 2", "chunk = 3")
                          .replace('"tiny"', '"other"'), "b.toml")).digest
    assert a == b


def test_no_certify_leaves_certificate_columns_empty(tmp_path):
    sweep = _write(tmp_path, TINY.format(certify="false").replace("seeds = 2", "seeds = 1"))
    df = run_sweep(sweep, out=tmp_path / "o", scheduler="local-sync", progress=False,
                   plots=False)
    assert df["certified"].isna().all() and df["certificate_margin"].isna().all()
    pd.testing.assert_frame_equal(read_runs_csv(tmp_path / "o" / "runs.csv"),
                                  pd.read_parquet(tmp_path / "o" / "runs.parquet"),
                                  check_dtype=False)


# --------------------------------------------------------------------------- Dask
def test_dask_cluster_interrupted_and_resumed_equals_in_process(tmp_path):
    pytest.importorskip("distributed")
    sweep = _write(tmp_path, TINY.format(certify="true"))
    local = run_sweep(sweep, out=tmp_path / "local", scheduler="local-sync", progress=False,
                      plots=False)
    out = tmp_path / "dask"
    first = run_sweep(sweep, out=out, workers=2, progress=False, max_chunks=1, plots=False)
    done = first.attrs["sweep"]["runs_executed"]
    assert 2 <= done < 8 and not first.attrs["sweep"]["complete"]
    rest = run_sweep(sweep, out=out, workers=2, progress=False, plots=False)
    assert rest.attrs["sweep"]["runs_skipped"] == done
    assert rest.attrs["sweep"]["runs_executed"] == 8 - done
    pd.testing.assert_frame_equal(_untimed(rest), _untimed(local))
    assert np.isfinite(rest["final_sync_error"]).all()


# --------------------------------------------------------------------------- reliability
def test_a_changed_trace_file_changes_the_identity(tmp_path):
    """A file the base scenario refers to is part of the sweep's identity (docs/sweeps.md)."""
    trace = tmp_path / "delay.csv"
    trace.write_text("0,0.01\n1,0.01\n")
    import tomli_w

    from smms.scenario import preset_path, read_toml

    data = read_toml(preset_path("paper-etc"))
    data["network"]["backward"] = {"kind": "trace", "file": "delay.csv"}
    (tmp_path / "base.toml").write_text(tomli_w.dumps(data))
    sweep = _write(tmp_path, 'base = "base.toml"\ncertify = false\n[set]\nduration = 0.3\n',
                   "t.toml")
    first = load_sweep(sweep).digest
    assert load_sweep(sweep).digest == first  # deterministic
    run_sweep(sweep, out=tmp_path / "o", scheduler="local-sync", progress=False, plots=False)
    trace.write_text("0,0.02\n1,0.02\n")
    assert load_sweep(sweep).digest != first
    with pytest.raises(SweepError, match="different sweep definition"):
        run_sweep(sweep, out=tmp_path / "o", scheduler="local-sync", progress=False)


def test_a_corrupt_manifest_is_named_as_such(tmp_path):
    sweep = _write(tmp_path, TINY.format(certify="false"))
    out = tmp_path / "o"
    run_sweep(sweep, out=out, scheduler="local-sync", progress=False, max_chunks=1)
    (out / "partial" / "manifest.json").write_bytes(b"\x00{not json")
    with pytest.raises(SweepError) as info:
        run_sweep(sweep, out=out, scheduler="local-sync", progress=False)
    assert "not a valid sweep manifest" in info.value.reason and "hash None" not in str(
        info.value)
    # without finished runs beside it, a corrupt manifest is simply replaced
    for f in (out / "partial").glob("runs-*.jsonl"):
        f.unlink()
    df = run_sweep(sweep, out=out, scheduler="local-sync", progress=False, plots=False)
    assert df.attrs["sweep"]["complete"]


def test_a_failed_start_leaves_nothing_that_blocks_the_corrected_sweep(tmp_path, monkeypatch):
    import smms.sweep as S
    import smms.sweep.execute as S_execute

    sweep = _write(tmp_path, TINY.format(certify="false"))
    out = tmp_path / "new" / "o"

    def broken(*a, **k):
        raise S.SweepOptionError("--scheduler", "tcp://nowhere:1", "could not connect")

    monkeypatch.setattr(S_execute, "_execute", broken)
    with pytest.raises(S.SweepOptionError):
        run_sweep(sweep, out=out, progress=False)
    assert not (tmp_path / "new").exists()  # no manifest, no sweep.toml, no directories
    monkeypatch.undo()
    sweep.write_text(sweep.read_text().replace("duration = 0.3", "duration = 0.2"))
    df = run_sweep(sweep, out=out, scheduler="local-sync", progress=False, plots=False)
    assert df.attrs["sweep"]["complete"]


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_workers_must_be_a_positive_whole_number(tiny, tmp_path, workers):
    from smms.sweep import SweepOptionError

    with pytest.raises(SweepOptionError, match="--workers"):
        run_sweep(tiny, out=tmp_path / "o", workers=workers, progress=False)
    assert not (tmp_path / "o").exists()


def test_a_directory_that_holds_no_sweep_is_refused(tiny, tmp_path):
    from smms.sweep import SweepOptionError

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(SweepOptionError, match="holds no sweep"):
        run_sweep(tiny, out=mine, scheduler="local-sync", progress=False)
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


def test_a_failed_table_write_leaves_no_temporary(tmp_path, monkeypatch):
    import errno

    from smms.sweep import SweepOptionError

    sweep = _write(tmp_path, TINY.format(certify="false"))
    out = tmp_path / "o"

    def full(self, path, *a, **k):
        Path(path).write_text("half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_csv", full)
    with pytest.raises(SweepOptionError, match="no space left|No space left"):
        run_sweep(sweep, out=out, scheduler="local-sync", progress=False, plots=False)
    assert not list(out.glob("*.tmp")) and not (out / "runs.csv").exists()
    assert list((out / "partial").glob("runs-*.jsonl"))  # the finished runs are kept

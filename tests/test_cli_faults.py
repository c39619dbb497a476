"""The command line at its edges (issue 10): whatever the user types, one line, no traceback,
no hang, nothing lost.

Each class of the issue runs through the real CLI in a subprocess (``python -m smms.cli``):
the exit code (2 bad input, 130 Ctrl-C), no ``Traceback`` on stderr, the one-line message
naming the key, path or flag; an existing results directory is byte-identical after a refused
or interrupted run. Faults that a subprocess cannot stage (a full disk, a missing extra) and
the property tests run in-process through :func:`smms.cli.main`.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import tomli_w
from forked_cli import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smms import cli
from smms.scenario import preset_path, read_toml

TINY = ["--set", "duration=0.05", "--no-certify"]
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def smms(*args: str, timeout: float = 120, cwd: Path | None = None
         ) -> subprocess.CompletedProcess:
    """`smms ARGS` in a process of its own (forked_cli: forked from the preloaded server)."""
    return run_cli(args, env=ENV, timeout=timeout, cwd=cwd)


def refused(cp: subprocess.CompletedProcess, *words: str, code: int = 2) -> str:
    """Assert a clean one-line refusal naming every word; return the message."""
    assert "Traceback" not in cp.stderr, cp.stderr
    assert cp.returncode == code, (cp.returncode, cp.stderr)
    lines = [ln for ln in cp.stderr.splitlines() if ln.startswith("smms: error:")]
    assert len(lines) == 1, cp.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def snapshot(d: Path) -> dict[str, str]:
    """Every file under ``d`` with its SHA-256 (the byte-identical check)."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def no_temporaries(parent: Path) -> None:
    left = [p.name for p in parent.iterdir() if ".smms-" in p.name or p.name.endswith(".tmp")]
    assert not left, left


@pytest.fixture
def earlier(tmp_path) -> Path:
    """An earlier run's results directory."""
    d = tmp_path / "earlier"
    d.mkdir()
    (d / "summary.json").write_text('{"earlier": true}')
    (d / "positions.png").write_bytes(b"\x89PNG earlier")
    return d


# --------------------------------------------------------------------------- 1 OS errors
def test_scenario_that_is_a_directory_or_binary(tmp_path):
    refused(smms("run", str(tmp_path)), "scenario", str(tmp_path), "is a directory")
    binary = tmp_path / "scan.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    refused(smms("run", str(binary)), str(binary), "not a TOML text file", "0xff")


@pytest.mark.parametrize("where", ["file", "inside-file", "empty", "dot"])
def test_out_checked_before_any_work(tmp_path, where):
    f = tmp_path / "afile"
    f.write_text("mine")
    out = {"file": f, "inside-file": f / "sub", "empty": "", "dot": "."}[where]
    t0 = time.perf_counter()
    cp = smms("run", *TINY, "--out", str(out), cwd=tmp_path)
    refused(cp, "--out")
    assert time.perf_counter() - t0 < 30  # refused before simulating
    assert f.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_unwritable_out_names_the_reason(tmp_path, monkeypatch, capsys):
    """Staged in-process (the tests may run as root, who can write anywhere)."""
    import tempfile

    def denied(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path))

    monkeypatch.setattr(tempfile, "mkdtemp", denied)
    code = cli.main(["run", *TINY, "--out", str(tmp_path / "new" / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "permission denied" in err and "--out" in err
    assert not (tmp_path / "new").exists()  # the parent it made is gone again


def test_full_disk_while_saving_keeps_nothing_half_written(tmp_path, monkeypatch, capsys):
    from smms.result import Result

    def full(self, out, plots=True):
        (Path(out) / "summary.json").write_text("{}")
        (Path(out) / "result.npz").write_bytes(b"trunc")
        raise OSError(errno.ENOSPC, "No space left on device", str(Path(out) / "result.npz"))

    monkeypatch.setattr(Result, "save", full)
    code = cli.main(["run", *TINY, "--no-plots", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "no space left on device" in err and "nothing was kept" in err
    assert list(tmp_path.iterdir()) == []


def test_sweep_out_and_unreachable_scheduler(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "paper-etc"\ncertify = false\n[set]\nduration = 0.05\n')
    f = tmp_path / "afile"
    f.write_text("x")
    refused(smms("sweep", str(sweep), "--out", str(f)), "--out", "is a file")
    out = tmp_path / "out"
    t0 = time.perf_counter()
    cp = smms("sweep", str(sweep), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9",
              "--connect-timeout", "1")
    refused(cp, "--scheduler", "tcp://127.0.0.1:9", "could not connect")
    assert time.perf_counter() - t0 < 40
    assert not out.exists()  # no manifest left to block the corrected command


# --------------------------------------------------------------------------- 2 nothing lost
def test_existing_results_directory_is_refused_and_untouched(tmp_path, earlier):
    before = snapshot(earlier)
    refused(smms("run", *TINY, "--out", str(earlier)), "--out", "non-empty", "--force")
    assert snapshot(earlier) == before
    no_temporaries(tmp_path)


def test_force_replaces_only_a_results_directory_and_never_mixes(tmp_path, earlier):
    cp = smms("run", *TINY, "--no-plots", "--out", str(earlier), "--force")
    assert cp.returncode == 0, cp.stderr
    assert sorted(p.name for p in earlier.iterdir()) == ["result.npz", "scenario.toml",
                                                          "summary.json"]  # no old figure
    assert "earlier" not in (earlier / "summary.json").read_text()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    refused(smms("run", *TINY, "--out", str(mine), "--force"), "did not write", "thesis.tex")
    assert (mine / "thesis.tex").read_text() == "years of work"
    no_temporaries(tmp_path)


def test_reproduce_error_leaves_no_directory(tmp_path):
    refused(smms("reproduce", "--out", str(tmp_path / "rep"), "--only", "E99"), "E99")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- 3, 4 sizes
@pytest.mark.parametrize("args,key", [
    (["e7-many-slaves", "--set", "plant.slave.count=1000000000"], "plant.slave.count"),
    (["e7-many-slaves", "--set", "plant.slave.count=" + "9" * 40], "plant.slave.count"),
    (["--set", "dt=1e-12"], "scenario key '"),
    (["--set", 'network.backward={kind="random", bound=0.01, rate=0.5, interval=1e-9}'],
     "network.backward.interval"),
    (["--set", "duration=" + "9" * 400], "'duration'"),
    (["--set", "gains.kappa=" + "9" * 400], "'gains.kappa'"),
    (["--set", "dt=1e-300"], "'dt'"),
    (["--set", "duration=1e308", "--set", "dt=1e-3"], "'dt'"),
    (["--max-memory", "1M"], "--max-memory"),
    (["--set", "duration=1000000", "--max-time", "10s"], "--max-time"),
])
def test_size_and_overflow_refused_before_allocation(args, key):
    t0 = time.perf_counter()
    msg = refused(smms("run", "--no-certify", *args), key)
    assert time.perf_counter() - t0 < 30, "allocated or ran before refusing"
    if "memory" in msg:
        assert "needs about" in msg  # the estimate is given


def test_an_address_space_limit_is_the_budget():
    """Under ``ulimit -v`` the guard refuses before allocating, instead of a MemoryError."""
    import resource

    cp = subprocess.run([sys.executable, "-m", "smms.cli", "run", "e7-many-slaves", "--set",
                         "plant.slave.count=3000000", *TINY], capture_output=True, text=True,
                        env=ENV, timeout=120, preexec_fn=lambda: resource.setrlimit(
                            resource.RLIMIT_AS, (4 << 30, 4 << 30)))
    refused(cp, "'plant.slave.count'", "needs about", "available now")


@pytest.mark.parametrize("body,key", [
    ('seeds = 1000000000\n', "seeds"),
    ('[vary]\n"trigger.sigma" = { from = 0.5, to = 3.0, num = 1000000000 }\n',
     "vary.trigger.sigma"),
    ('[vary]\n"plant.slave.count" = [3, 1000000000]\n', "vary.plant.slave.count"),
])
def test_sweep_counted_before_expanding(tmp_path, body, key):
    base = preset_path("e7-many-slaves")
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "{base}"\n' + body)
    refused(smms("sweep", str(sweep), "--out", str(tmp_path / "o"), timeout=60), key)
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- 5 Ctrl-C
def _interrupt(args: list[str], ready: str | None, wait: float, cwd: Path
               ) -> subprocess.CompletedProcess:
    """Start the CLI in its own process group, send SIGINT to the group when ``ready``
    appears on stderr (or after ``wait`` s), and collect it (every wait bounded)."""
    import threading

    def own_group_default_sigint() -> None:  # a shell's background job ignores SIGINT
        os.setsid()
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    p = subprocess.Popen([sys.executable, "-m", "smms.cli", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=ENV, cwd=cwd,
                         preexec_fn=own_group_default_sigint)
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.extend(iter(p.stderr.readline, "")),
                              daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and p.poll() is None:
            if ready is not None and ready in "".join(err):
                break
            time.sleep(0.1)
        ready_seen = ready is not None and ready in "".join(err)
        os.killpg(p.pid, signal.SIGINT)
        p.wait(timeout=60)
        out = p.stdout.read()
        reader.join(timeout=10)
        cp = subprocess.CompletedProcess(p.args, p.returncode, out, "".join(err))
        cp.ready_seen = ready_seen
        return cp
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def test_ctrl_c_during_a_forced_run_keeps_the_earlier_results(tmp_path, earlier):
    before = snapshot(earlier)
    cp = _interrupt(["run", "e7-many-slaves", "--set", "plant.slave.count=3000",
                     "--set", "duration=200", "--no-certify", "--no-plots", "--out",
                     str(earlier), "--force"], None, 4.0, tmp_path)
    assert cp.returncode == 130, cp.stderr
    assert "Traceback" not in cp.stderr and "interrupted" in cp.stderr
    assert "unchanged" in cp.stderr
    assert snapshot(earlier) == before
    no_temporaries(tmp_path)


def test_ctrl_c_during_a_sweep_says_what_was_kept(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "paper-etc"\ncertify = false\nseeds = 400\nchunk = 1\n'
                     '[set]\nduration = 2.0\n')
    out = tmp_path / "out"
    cp = _interrupt(["sweep", str(sweep), "--out", str(out), "--workers", "1"],
                    "runs/s", 180.0, tmp_path)
    assert cp.returncode == 130, cp.stderr
    assert "Traceback" not in cp.stderr and "interrupted:" in cp.stderr
    if cp.ready_seen:  # a chunk had finished: it is kept, complete, for the resume
        assert list((out / "partial").glob("runs-*.jsonl")) and not list(out.rglob("*.tmp"))
    else:  # interrupted while the workers still compiled: nothing left to block a new start
        assert "no run had finished" in cp.stderr and not out.exists()


def test_ctrl_c_in_certify_is_one_line(monkeypatch, capsys):
    import smms.certify.certificates

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(smms.certify.certificates, "certify_scenario", interrupted)
    code = cli.main(["certify", "paper-etc"])
    err = capsys.readouterr().err
    assert code == 130 and "smms: interrupted; nothing was written" in err
    assert "Traceback" not in err


# --------------------------------------------------------------------------- 6 certify
def test_certify_search_that_finds_nothing_prints_a_sentence():
    cp = smms("certify", "paper-etc", "--set", "gains.kappa=0.5", "--max", "h")
    assert "Traceback" not in cp.stderr and cp.returncode in (0, 1), cp.stderr
    assert "largest certified h: none certified" in cp.stdout


def test_certify_method_full_at_large_n_is_refused_with_an_estimate():
    t0 = time.perf_counter()
    refused(smms("certify", "e7-many-slaves", "--method", "full", "--set",
                 "plant.slave.count=2000"), "--method", "--method auto")
    assert time.perf_counter() - t0 < 30


def test_certify_json_stdout_holds_only_the_object():
    cp = smms("certify", "paper-etcom", "--max", "c", "--json")
    assert "Traceback" not in cp.stderr
    d = json.loads(cp.stdout)
    assert d["scenario"] == "paper-etcom" and "max_c" in d


def test_run_json_stdout_holds_only_the_object():
    cp = smms("run", *TINY, "--json")
    assert cp.returncode == 0, cp.stderr
    assert json.loads(cp.stdout)["name"] == "paper-etc"


# --------------------------------------------------------------------------- 7, 8 silence
@pytest.mark.parametrize("args,key", [
    (["--set", "network.h=0.02\nfoo=1"], "'network.h'"),
    (["--set", "log_dt=1.0"], "'log_dt'"),
    (["--set", "network.h=1.0"], "'network.h'"),
])
def test_values_that_would_be_accepted_silently(args, key):
    refused(smms("run", *TINY, *args), key)


def test_a_trace_shorter_than_the_run_is_named(tmp_path):
    trace = tmp_path / "t.csv"
    trace.write_text("0,0.01\n0.02,0.01\n")
    refused(smms("run", "--no-certify", "--set", "duration=0.5", "--set",
                 f'network.backward={{kind="trace", file="{trace}"}}'),
            "'network.backward.file'", "ends at")


@pytest.mark.parametrize("workers", ["0", "-1", "two"])
def test_sweep_workers_must_be_positive(tmp_path, workers):
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "paper-etc"\n')
    cp = smms("sweep", str(sweep), "--workers", workers, "--out", str(tmp_path / "o"),
              timeout=30)
    assert cp.returncode == 2 and "--workers" in cp.stderr and "Traceback" not in cp.stderr
    assert not (tmp_path / "o").exists()


def test_an_existing_file_that_is_not_a_scenario_names_its_key(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("hello = 1\n")
    refused(smms("run", str(f)), "'hello'", "unknown key")


def test_no_warnings_around_a_clean_error(monkeypatch, capsys):
    import warnings

    import smms.scenario

    real = smms.scenario.from_dict

    def noisy(*a, **k):
        warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        return real(*a, **k)

    monkeypatch.setattr(smms.scenario, "from_dict", noisy)
    assert cli.main(["run", "--set", "network.h=0.0125"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [ln for ln in err.strip().splitlines()
                                        if ln.startswith("smms: error:")]
    assert "overflow" not in err


# --------------------------------------------------------------------------- 9 the extra
def test_sweep_without_dask_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed → ImportError
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "paper-etc"\n')
    code = cli.main(["sweep", str(sweep), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 1 and "pip install 'smms[sweep]'" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- properties
KEYS = ["duration", "dt", "log_dt", "seed", "scheme", "name", "network.h", "network.protocol",
        "network.Q", "network.heartbeat", "network.backward", "network.forward.bound",
        "gains.kappa", "gains.Gamma", "gains.theta0", "trigger.sigma", "trigger.c_s",
        "formation.radius", "plant.gravity", "plant.master.m1", "plant.slaves.0.q0",
        "log.max_rows", "log.max_events", "log.agents", "limits.tau_max", "operator.kind",
        "disturbance.agents", "nosuch.key", "plant", "network.backward.interval"]
LITERALS = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.integers(min_value=10**300, max_value=10**400).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e-300", "1e308", "0", "-0.0", "true", "[]", "{}",
                     '"tod"', "etcom", "rr", "periodic", "0.01", "0.02", "2.0", "[1, 2]",
                     '{kind="random", bound=0.01, rate=0.5}',
                     "[[1]]", "'", '"', "\n", "1\n2", "a=b", "[1,", "{kind=", "\x00"]),
    st.text(max_size=12),
)


def _quiet_main(argv: list[str], capsys) -> tuple[int, str]:
    code = cli.main(argv)
    err = capsys.readouterr().err
    return code, err


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(items=st.lists(st.tuples(st.sampled_from(KEYS), LITERALS), min_size=1, max_size=3))
def test_any_set_value_exits_0_2_or_3_never_a_traceback(items, capsys):
    sets = [a for k, v in items for a in ("--set", f"{k}={v}")]
    code, err = _quiet_main(["run", "--set", "duration=0.05", *sets, "--no-certify",
                             "--max-time", "3", "--max-memory", "2G"], capsys)
    assert code in (0, 2, 3), err  # 3: a diverged run, reported
    assert "Traceback" not in err and "internal error" not in err, err


def _paths(d: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for k, v in d.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out += _paths(v, (*prefix, k))
    return out


TOML_VALUES = st.recursive(
    st.one_of(st.integers(min_value=-(2**63), max_value=2**63 - 1),
              st.floats(allow_nan=True), st.booleans(), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=3),
                            st.dictionaries(st.text(min_size=1, max_size=6), inner, max_size=3)),
    max_leaves=6)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_toml_document_exits_0_2_or_3(tmp_path, capsys, data):
    doc = read_toml(preset_path("paper-etc"))
    doc["duration"] = 0.05
    paths = _paths(doc)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        node = doc
        for k in path[:-1]:
            node = node.get(k, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            if data.draw(st.booleans()):
                node.pop(path[-1], None)
            else:
                node[path[-1]] = data.draw(TOML_VALUES)
    f = tmp_path / "doc.toml"
    try:
        f.write_text(tomli_w.dumps(doc))
    except (TypeError, ValueError):  # not representable in TOML (e.g. a NaN key order)
        f.write_text("not toml = = =\n")
    code, err = _quiet_main(["run", str(f), "--no-certify", "--max-time", "3",
                             "--max-memory", "2G"], capsys)
    assert code in (0, 2, 3), err
    assert "Traceback" not in err and "internal error" not in err, err


# --------------------------------------------------------------------------- the estimates
@given(v=st.integers(1, 10**6), unit=st.sampled_from(["", "K", "M", "G", "KB", "mb", "g"]))
def test_parse_size_reads_what_it_is_told(v, unit):
    from smms.scenario.guards import parse_size

    factor = {"": 1, "K": 1024, "M": 1024**2, "G": 1024**3}[unit[:1].upper()]
    assert parse_size(f"{v}{unit}") == v * factor


@pytest.mark.parametrize("bad", ["", "-1G", "0", "4Q", "nanG", "1e999"])
def test_parse_size_refuses_nonsense(bad):
    from smms.scenario.guards import parse_size

    with pytest.raises(ValueError):
        parse_size(bad)


def test_run_estimate_follows_the_sizes_not_planar2_constants():
    """Memory grows with N, with the joints n and the parameters p, with the log rows and
    with the ring buffers (delay bound / dt) — the terms an n-DOF arm changes."""
    from smms.scenario import load_scenario
    from smms.scenario.guards import estimate_run

    base = estimate_run(load_scenario("e7-many-slaves", {"duration": 1.0}))
    more = estimate_run(load_scenario("e7-many-slaves", {"duration": 1.0,
                                                         "plant.slave.count": 1000}))
    assert more.parts["agents"][0] > 50 * base.parts["agents"][0]
    longer = estimate_run(load_scenario("e7-many-slaves", {"duration": 10.0}))
    assert longer.parts["logs"][0] > 5 * base.parts["logs"][0]
    assert longer.seconds == pytest.approx(10 * base.seconds)
    delayed = estimate_run(load_scenario("e7-many-slaves", {
        "duration": 1.0, "network.forward": {"kind": "constant", "value": 0.9}}))
    assert delayed.parts["ring buffers"][0] > 5 * base.parts["ring buffers"][0]
    panda = estimate_run(load_scenario("panda-etc", {"duration": 1.0}))
    assert panda.parts["agents"][0] / 4 > base.parts["agents"][0] / 11  # per agent: n = 7

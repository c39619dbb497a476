"""How `smms live` starts its nodes (smms.live.launch): forked from a preloaded server, or
executed. The forked node must behave as the executed one — its own log, working directory
and environment (never the session key), its exit code and signals as Popen reports them —
and a script that would re-run in every fork must get fresh interpreters instead.

Every process here is started and stopped by the test, with bounded waits; nothing listens.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("zenoh", reason="the 'live' extra")

from smms.live.launch import (  # noqa: E402
    ForkedNode,
    check_node_start,
    default_node_start,
    start_node,
)
from smms.live.run import child_env  # noqa: E402

FORK = pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(),
                          reason="no forkserver on this platform")


def _comm(pid: int) -> str:
    with open(f"/proc/{pid}/comm") as f:
        return f.read().strip()


@FORK
def test_forked_node_has_its_log_name_and_exit_code(tmp_path):
    """A bad key file: the forked `smms node` refuses with exit 2 and its one-line error in
    its own log (no traceback)."""
    log = tmp_path / "master.log"
    argv = ["node", "master", "paper-etc", "--run", "launch", "--key-file",
            str(tmp_path / "no-such.key"), "--out", str(tmp_path / "nodes")]
    p = start_node(argv, log, child_env(), "fork", "master")
    assert isinstance(p, ForkedNode) and p.pid > 0
    assert p.wait(60) == 2 and p.returncode == 2 and p.poll() == 2
    text = log.read_text()
    assert "no-such.key" in text and "Traceback" not in text, text


@FORK
def test_a_long_tmpdir_still_forks(tmp_path):
    """TMPDIR longer than an AF_UNIX path allows for the fork server's socket (as a test's
    tmp_path can be): the server listens in a short directory instead, and the node runs."""
    long_dir = tmp_path / ("d" * 60) / ("e" * 40)
    long_dir.mkdir(parents=True)
    code = ("import pathlib, sys, tempfile; from smms.live.launch import start_node; "
            "from smms.live.run import child_env; "
            "p = start_node(['node', 'master', 'paper-etc', '--run', 'x', '--key-file', "
            "sys.argv[1], '--out', sys.argv[2]], pathlib.Path(sys.argv[3]), child_env(), 'fork', "
            "'master'); "
            "code = p.wait(60); from multiprocessing import util; "
            "print(code, util.get_temp_dir(), tempfile.gettempdir())")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "no.key"),
                        str(tmp_path / "nodes"), str(tmp_path / "m.log")],
                       env={**os.environ, "TMPDIR": str(long_dir)}, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    code, mp_dir, temp = r.stdout.split()
    assert code == "2" and "no.key" in (tmp_path / "m.log").read_text()  # the node ran
    assert temp == str(long_dir) and not mp_dir.startswith(str(long_dir))


@FORK
def test_forked_node_runs_in_the_launchers_cwd_and_never_holds_the_key(tmp_path):
    """A launcher with SMMS_KEY in its environment (and another working directory than the
    server's) forks a waiting node: its relative --out lands in the launcher's working
    directory, and neither the node's environment block nor its server's holds the key
    (the per-node environment itself reaching the node: test_skewed_clocks_… in
    test_live_safety, whose clock offsets travel that way)."""
    r = subprocess.run([sys.executable, "-c", _PROBE], env={**os.environ, "SMMS_KEY": "ab" * 32},
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    seen = dict(line.split("=", 1) for line in r.stdout.split())
    assert seen == {"report": "yes", "node_key": "absent", "server_key": "absent",
                    "code": "143"}, (seen, r.stderr[-2000:])


#: the launcher of the test above (its cwd: the test's tmp_path)
_PROBE = r"""
import os, signal, sys, time
from pathlib import Path
from smms.live.launch import start_node
from smms.live.messages import generate_key, write_key
from smms.live.run import child_env
from smms.live.transport import free_port

kf = write_key(Path("k.hex").resolve(), generate_key())
p = start_node(["node", "master", "paper-etc", "--run", "probe", "--key-file", str(kf),
                "--out", "nodes", "--timeout", "60", "--lockstep",
                "--listen", f"tcp/127.0.0.1:{free_port()}"], Path("master.log"), child_env(),
               "fork", "master")
deadline = time.monotonic() + 60
while not Path("nodes/master.json").exists() and time.monotonic() < deadline:
    time.sleep(0.02)
node = Path(f"/proc/{p.pid}/environ").read_bytes()
server = Path(f"/proc/{Path(f'/proc/{p.pid}/stat').read_text().split()[3]}/environ").read_bytes()
p.send_signal(signal.SIGTERM)
code = p.wait(30)
print("report=" + ("yes" if Path("nodes/master.json").exists() else "no"))
print("node_key=" + ("present" if b"SMMS_KEY=" in node else "absent"))
print("server_key=" + ("present" if b"SMMS_KEY=" in server else "absent"))
print(f"code={code}")
"""


@FORK
def test_forked_node_signals_and_kill_read_as_popen(tmp_path):
    """A node waiting for its run (named after its node in ps/top): SIGTERM ends it cleanly
    with 143 (its report says interrupted), SIGKILL reads as returncode −9, and wait() times
    out as Popen's does."""
    from smms.live.messages import generate_key, write_key
    from smms.live.transport import free_port

    kf = write_key(tmp_path / "k.hex", generate_key())

    def waiting(out):
        return start_node(["node", "master", "paper-etc", "--run", "alone", "--key-file",
                           str(kf), "--out", str(out), "--timeout", "60", "--lockstep",
                           "--listen", f"tcp/127.0.0.1:{free_port()}"],
                          tmp_path / f"{out.name}.log", child_env(), "fork", "master")

    def until_built(out, p):
        deadline = time.monotonic() + 60
        while not (out / "master.json").exists():
            assert p.poll() is None and time.monotonic() < deadline, \
                (tmp_path / f"{out.name}.log").read_text()[-2000:]
            time.sleep(0.02)

    out = tmp_path / "term"
    p = waiting(out)
    until_built(out, p)
    assert _comm(p.pid) == "smms-master"
    with pytest.raises(subprocess.TimeoutExpired):
        p.wait(0.2)
    p.send_signal(signal.SIGTERM)  # at once after its first report: no lost stop
    assert p.wait(30) == 143
    import json

    assert json.loads((out / "master.json").read_text())["status"] == "interrupted"
    out = tmp_path / "kill"
    p = waiting(out)
    until_built(out, p)
    p.kill()
    assert p.wait(30) == -signal.SIGKILL
    p.send_signal(signal.SIGTERM)  # an ended node: no error


def test_node_start_choice_is_checked_and_scripts_get_exec(tmp_path, monkeypatch):
    """A bad choice is refused naming where it came from; a plain script (which a fork would
    re-run) gets exec, `python -c` gets fork where the platform has a forkserver."""
    with pytest.raises(ValueError, match="--node-start 'spawn'"):
        check_node_start("spawn")
    monkeypatch.setenv("SMMS_NODE_START", "thread")
    with pytest.raises(ValueError, match=r"\$SMMS_NODE_START 'thread'"):
        default_node_start()
    monkeypatch.setenv("SMMS_NODE_START", "exec")
    assert default_node_start() == "exec"
    monkeypatch.delenv("SMMS_NODE_START")
    code = "from smms.live.launch import default_node_start; print(default_node_start())"
    script = tmp_path / "experiment.py"
    script.write_text(code + "\n")
    env = {k: v for k, v in os.environ.items() if k != "SMMS_NODE_START"}
    as_script = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                               env=env, timeout=60)
    as_c = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=60)
    fork = "forkserver" in multiprocessing.get_all_start_methods()
    assert as_script.stdout.strip() == "exec", as_script.stderr
    assert as_c.stdout.strip() == ("fork" if fork else "exec"), as_c.stderr


_LOADED = ("import json, os; from smms.sim import agents; "
           "print(json.dumps([len(agents._step_planar2.signatures), "
           "'SMMS_FORKSERVER_WARM' in os.environ]))")


def test_the_preload_warms_the_run_it_is_given():
    """smms.live.preload with ``SMMS_FORKSERVER_WARM`` (what a new fork server gets from
    ensure_server) loads that run's per-agent kernels before any fork and removes the
    variable; without it, it loads none (a fresh interpreter each)."""
    import json

    from smms.live.launch import WARM_ENV

    warm = json.dumps({"scenario": "paper-etc", "overrides": ["duration=0.1"],
                       "groups": [[1], [2], [3]]})
    got = {}
    for name, extra in (("with", {WARM_ENV: warm}), ("without", {})):
        cp = subprocess.run([sys.executable, "-c", "import smms.live.preload; " + _LOADED],
                            capture_output=True, text=True, timeout=120,
                            env={**child_env(), **extra})
        assert cp.returncode == 0, cp.stderr[-2000:]
        got[name] = json.loads(cp.stdout.strip().splitlines()[-1])
    assert got["with"][0] >= 1 and got["with"][1] is False
    assert got["without"] == [0, False]


@FORK
def test_the_launcher_warms_only_when_no_new_server_did(tmp_path):
    """LiveRun.start in fork mode: the first run of a process starts the fork server, which
    warms the run's kernels (the launcher loads none); a second run finds the server
    running and warms its kernels itself (the server had them loaded for the first run
    only). Each run is closed right after its nodes were forked."""
    import json

    code = (
        "import json, sys\n"
        "from pathlib import Path\n"
        "import smms.live.run as R\n"
        "calls = []\n"
        "orig = R.warm_kernels\n"
        "def spy(sc, groups=()):\n"
        "    calls.append(sc.N)\n"
        "    orig(sc, groups)\n"
        "R.warm_kernels = spy\n"
        "if __name__ == '__main__':\n"
        "    for i in range(2):\n"
        "        live = R.LiveRun('paper-etc', ['duration=0.05'], lockstep=True,\n"
        "                         nodes_dir=Path(sys.argv[1]) / f'n{i}', node_start='fork')\n"
        "        try:\n"
        "            live.start()\n"
        "            calls.append('started')\n"
        "        finally:\n"
        "            live.close()\n"
        "        calls.append(sorted(n for n, p in live.procs.items() if p.returncode == -9))\n"
        "    print(json.dumps(calls))\n")
    script = tmp_path / "two_runs.py"
    script.write_text(code)
    cp = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                        text=True, timeout=120, env={**child_env(), "TMPDIR": "/tmp"})
    assert cp.returncode == 0, cp.stderr[-3000:]
    # stopped right after the forks: every node ends on close's SIGINT, none needs the SIGKILL
    # (a SIGINT lost while multiprocessing still ignored it in the fork is repeated)
    assert json.loads(cp.stdout.strip().splitlines()[-1]) == ["started", [], 3, "started", []]

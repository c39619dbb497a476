"""Issue 22, classes 2, 3, 5 and 6 through the real CLI in subprocesses (``python -m
smms.cli``) and a real console server process:

* key files (class 2): `smms key new` writes 0600 and refuses an existing file or a symlink;
  `smms node` refuses a device, a FIFO (without blocking), a file of two keys, a binary file
  and a 0644 file (accepted with ``--insecure-key`` and a warning) — each exit 2 naming the
  file, before any Zenoh session;
* the console server (class 3): idle and slow connections time out and are bounded, a deep
  JSON body is a 400 (no RecursionError), client resets are counted and never printed, a
  target outside the arm's limits or a stiffness above the documented maximum is refused;
* outputs (class 5): `--mcap` checked before the run (an existing file without --force, a
  symlink, a device, a missing directory), written whole or not at all, inside `--out` it
  moves with the directory; a result directory of a URDF run replays after the URDF moves,
  and `smms view` refuses files of two runs put together;
* exit codes (class 6): bad input to `smms live`, `smms node` and `smms view` is 2, as
  `smms run`, with the reason on stderr.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import stat
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from forked_cli import run_cli

ENV = {**os.environ, "MPLBACKEND": "Agg"}
TINY = ["--set", "duration=0.05", "--no-certify", "--no-plots"]


def smms(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """`smms ARGS` in a process of its own (forked_cli: forked from the preloaded server)."""
    return run_cli(args, env=ENV, timeout=timeout)


def refused(cp: subprocess.CompletedProcess, *words: str, code: int = 2) -> str:
    assert "Traceback" not in cp.stderr, cp.stderr
    assert cp.returncode == code, (cp.returncode, cp.stderr)
    lines = [ln for ln in cp.stderr.splitlines() if ln.startswith("smms: error:")]
    assert len(lines) == 1, cp.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# --------------------------------------------------------------------------- class 2
def test_key_files_are_checked_before_use(tmp_path):
    pytest.importorskip("zenoh", reason="the 'live' extra")
    kf = tmp_path / "k.key"
    cp = smms("key", "new", str(kf))
    assert cp.returncode == 0 and "fingerprint" in cp.stdout, cp.stderr
    assert stat.S_IMODE(os.stat(kf).st_mode) == 0o600
    text = kf.read_text()
    refused(smms("key", "new", str(kf)), str(kf), "exists", "--force")
    assert kf.read_text() == text
    link = tmp_path / "link.key"
    link.symlink_to(tmp_path / "elsewhere")
    refused(smms("key", "new", str(link)), "symlink")
    assert not (tmp_path / "elsewhere").exists()
    assert smms("key", "new", str(kf), "--force").returncode == 0 and kf.read_text() != text

    def node(path: Path | str, *extra: str) -> subprocess.CompletedProcess:
        return smms("node", "gateway", "paper-etc", "--run", "k", "--key-file", str(path),
                    "--listen", "tcp/127.0.0.1:1", *extra, timeout=60)

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    two = tmp_path / "two.key"
    two.write_text(os.urandom(32).hex() + "\n" + os.urandom(32).hex() + "\n")
    binary = tmp_path / "bin.key"
    binary.write_bytes(b"\xff\xfe" + os.urandom(40))
    big = tmp_path / "big.key"
    big.write_text("ab" * 400)
    for p in (two, binary, big):
        p.chmod(0o600)
    t0 = time.monotonic()
    for path, why in (("/dev/zero", "not a regular file"), (fifo, "not a regular file"),
                      (tmp_path, "not a regular file"), (two, "holds 2 keys"),
                      (binary, "not a text file"), (big, "at most 512"),
                      (tmp_path / "missing", "cannot read")):
        refused(node(path), f"key file {path}", why)
    assert time.monotonic() - t0 < 60  # nothing blocked (a FIFO, /dev/zero)
    open_ = tmp_path / "open.key"
    shutil.copy(kf, open_)
    open_.chmod(0o644)
    refused(node(open_), "mode 0644", "--insecure-key")
    # accepted with --insecure-key and a warning; then fails on the scenario for another
    # reason (a bad key) — i.e. the key was read
    cp = node(open_, "--insecure-key", "--set", "network.nokey=1")
    assert "warning" in cp.stderr and "mode 0644" in cp.stderr, cp.stderr
    refused(cp, "network.nokey")


# --------------------------------------------------------------------------- class 3
def _serve(result: Path, *args: str) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "smms.cli", "view", str(result), *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    deadline = time.monotonic() + 60
    url = ""
    while time.monotonic() < deadline and not url.startswith("http"):
        url = p.stdout.readline().strip()
        if p.poll() is not None:
            break
    assert url.startswith("http"), p.stderr.read() if p.poll() is not None else url
    return p, url


def test_console_server_bounds_connections_bodies_and_resets(tmp_path):
    from smms.console.server import IO_TIMEOUT, MAX_CONNECTIONS, ConsoleServer, json_depth_ok

    assert IO_TIMEOUT == 10.0  # the default; this test serves with a shorter one
    io_timeout = 2.0
    assert smms("run", "paper-etc", "--out", str(tmp_path / "r"), *TINY).returncode == 0
    refused(smms("view", str(tmp_path / "r"), "--io-timeout", "0"), "--io-timeout", "positive")
    refused(smms("view", str(tmp_path / "r"), "--io-timeout", "nan"), "--io-timeout", "positive")
    with pytest.raises(ValueError, match="io_timeout"):
        ConsoleServer(None, io_timeout=-1.0)
    p, url = _serve(tmp_path / "r", "--io-timeout", str(io_timeout))
    host, port = url.split("//")[1].split("/")[0].split(":")
    token = url.split("token=")[1]
    try:
        idle = [socket.create_connection((host, int(port)), timeout=5)
                for _ in range(MAX_CONNECTIONS + 20)]
        time.sleep(0.5)
        # over the bound: closed at once (a read sees EOF or a reset, never a hang)
        closed = 0
        for s in idle[MAX_CONNECTIONS:]:
            try:
                closed += s.recv(1) == b""
            except (ConnectionResetError, TimeoutError):
                closed += 1
        assert closed == 20
        # the idle ones are closed after the I/O timeout; then the server answers again
        time.sleep(io_timeout + 1.0)
        assert all(s.recv(1) == b"" for s in idle[:5])  # closed by the server, not by us
        for s in idle:
            s.close()
        base = f"http://{host}:{port}"
        with urllib.request.urlopen(f"{base}/api/meta?token={token}", timeout=10) as r:
            assert r.status == 200
        # client resets: RST before reading the answer, many times
        for _ in range(30):
            s = socket.create_connection((host, int(port)), timeout=5)
            s.sendall(f"GET /api/meta?token={token} HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n"
                      .encode())
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
            s.close()
        time.sleep(0.5)
    finally:
        p.terminate()
        _, err = p.communicate(timeout=30)
    assert "Traceback" not in err and "ConnectionReset" not in err and "BrokenPipe" not in err
    assert not json_depth_ok(b"[" * 60_000) and json_depth_ok(b'{"a": "[[[[[[[[[[[[[[[[[["}')


def test_console_commands_bound_target_and_stiffness():
    from smms.console.commands import MAX_STIFFNESS, CommandError, validate

    lim = ([-1.0, -2.0], [1.0, float("inf")])
    assert validate({"cmd": "target", "q": [0.5, 50.0]}, n=2, limits=lim)["q"] == [0.5, 50.0]
    for bad, word in ((({"cmd": "target", "q": [1e6, 0.0]}), "target.q[0]"),
                      ({"cmd": "target", "q": [0.0, 1e6]}, "target.q[1]"),
                      ({"cmd": "target", "q": [0.0, 0.0], "stiffness": 1e12}, "stiffness"),
                      ({"cmd": "target", "q": [0.0, 0.0], "damping": 1e9}, "damping"),
                      ({"cmd": "trigger", "sigma": 10**400}, "sigma")):
        with pytest.raises(CommandError, match=word.replace("[", r"\[").replace("]", r"\]")):
            validate(bad, n=2, limits=lim)
    assert MAX_STIFFNESS == 1e4


# --------------------------------------------------------------------------- class 5
def test_mcap_and_result_outputs(tmp_path):
    pytest.importorskip("mcap", reason="the 'live' extra")
    m = tmp_path / "run.mcap"
    m.write_bytes(b"earlier")
    refused(smms("run", "paper-etc", *TINY, "--mcap", str(m)), "--mcap", "exists", "--force")
    assert m.read_bytes() == b"earlier"
    link = tmp_path / "link.mcap"
    link.symlink_to(m)
    refused(smms("run", "paper-etc", *TINY, "--mcap", str(link), "--force"), "symlink")
    assert m.read_bytes() == b"earlier"
    refused(smms("run", "paper-etc", *TINY, "--mcap", "/dev/full"), "/dev/full",
            "not a regular file")
    refused(smms("run", "paper-etc", *TINY, "--mcap", str(tmp_path / "no" / "x.mcap")),
            "does not exist")
    cp = smms("run", "paper-etc", *TINY, "--mcap", str(m), "--force")
    assert cp.returncode == 0, cp.stderr
    assert m.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert [p.name for p in tmp_path.iterdir() if ".smms-tmp" in p.name] == []
    # inside the --out being created: written there, moved with the directory
    out = tmp_path / "res"
    cp = smms("run", "paper-etc", *TINY, "--out", str(out), "--mcap", str(out / "run.mcap"))
    assert cp.returncode == 0, cp.stderr
    assert (out / "run.mcap").is_file()


def test_result_directory_is_self_contained_and_fingerprinted(tmp_path):
    ref = Path(__file__).parent / "reference"
    (tmp_path / "robots").mkdir()
    u = tmp_path / "robots" / "ur5_robot.urdf"
    shutil.copy(ref / "robots" / "ur5_robot.urdf", u)
    sc = tmp_path / "s.toml"  # the UR5 reference case, its URDF beside it
    shutil.copy(ref / "golden-ur5-etc.toml", sc)
    out = tmp_path / "r"
    cp = smms("run", str(sc), "--out", str(out), *TINY)
    assert cp.returncode in (0, 3), cp.stderr
    u.unlink()  # the original moves away: the directory still loads, from its copy
    assert (out / "files" / "ur5_robot.urdf").is_file()
    from smms.result import Result

    res = Result.load(out)
    assert res.scenario.data["plant"]["model"] == "urdf"
    # files of two runs put together: refused by smms view, naming the files
    other = tmp_path / "o"
    assert smms("run", "paper-etc", "--out", str(other), *TINY).returncode == 0
    shutil.copy(other / "result.npz", out / "result.npz")
    refused(smms("view", str(out)), "not of one run", "fingerprints")
    (other / "summary.json").write_text("[1, 2, 3]")
    refused(smms("view", str(other)), "summary.json", "not a JSON object")
    for blob in (os.urandom(300), (out / "result.npz").read_bytes()[:3000]):  # truncated
        (other / "result.npz").write_bytes(blob)
        cp = subprocess.run([sys.executable, "-W", "default", "-m", "smms.cli", "view",
                             str(other)], capture_output=True, text=True, env=ENV, timeout=60)
        refused(cp, "result.npz")
        assert "allow_pickle" not in cp.stderr and "unclosed file" not in cp.stderr


# --------------------------------------------------------------------------- class 6
def test_bad_input_exits_2_on_every_command(tmp_path):
    pytest.importorskip("zenoh", reason="the 'live' extra")
    f = tmp_path / "f"
    f.write_text("x")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    bport = busy.getsockname()[1]
    try:
        for args, words in (
                (("live", "paper-etc", "--set", "network.nokey=1"), ("network.nokey",)),
                (("live", "paper-etc", "--out", str(f)), ("--out",)),
                (("live", "paper-etc", "--out", "/proc/smms-x"), ("--out", "/proc/smms-x")),
                (("live", "paper-etc", "--ui", "--ui-port", str(bport)), ("--ui-port",)),
                (("live", "paper-etc", "--ui", "--ui-port", "40123", "--foxglove", "40123"),
                 ("--ui-port and --foxglove",)),
                (("node", "slave", "paper-etc", "--run", "x"), ("SMMS_KEY",)),
                (("view", str(tmp_path)), ("no summary.json",)),
        ):
            refused(smms(*args, timeout=90), *words)
    finally:
        busy.close()
    assert not Path("/proc/smms-x").exists()


def test_live_and_node_option_values_one_validator(monkeypatch, capsys):
    """Numbers finite and in range, names, tags, ranges bounded before expansion, slaves
    against N, --absent-after against h, durations through the --max-time estimate, node
    --out: exit 2, the option named, at once (nothing started, nothing expanded). In-process
    through smms.cli.main (the parser and commands the CLI runs)."""
    from smms.cli import main

    pytest.importorskip("zenoh", reason="the 'live' extra")
    monkeypatch.setenv("SMMS_KEY", "ab" * 32)
    node = ("node", "slave", "paper-etc", "--run", "x", "--slaves", "1")
    t0 = time.monotonic()
    for args, word in (
            (("live", "paper-etc", "--lockstep", "--duration", "1e9"), "duration"),
            (("live", "paper-etc", "--duration", "2e5"), "--max-time"),
            (("live", "paper-etc", "--absent-after", "1e-9"), "--absent-after"),
            (("live", "paper-etc", "--run=-x"), "--run"),
            (("live", "paper-etc", "--slaves-per-process", "0"), "--slaves-per-process"),
            (("node", "slave", "paper-etc", "--run", "x", "--slaves", "1-100000000"),
             "--slaves"),
            (("node", "slave", "paper-etc", "--run", "x", "--slaves", "7"), "N = 3"),
            ((*node, "--t0", "nan"), "--t0"), ((*node, "--t0", "1"), "--t0"),
            ((*node, "--t0", "1e12"), "--t0"), ((*node, "--paused-s", "-100"), "--paused-s"),
            ((*node, "--tag", "../../escaped"), "--tag"),
            ((*node, "--slave-processes", "-3"), "--slave-processes"),
            ((*node, "--out", "/proc/smms-y"), "--out")):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse: the option's type refused the value
            code = exc.code
        err = capsys.readouterr().err
        assert code == 2 and word in err, (args, code, err)
        assert "Traceback" not in err
    assert time.monotonic() - t0 < 60


def test_view_port_in_use_is_bad_input(tmp_path):
    assert smms("run", "paper-etc", "--out", str(tmp_path / "r"), *TINY).returncode == 0
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        refused(smms("view", str(tmp_path / "r"), "--port", str(busy.getsockname()[1])),
                "console port", "in use")
    finally:
        busy.close()


# --------------------------------------------------------------------------- class 7
def _dh(tmp_path: Path, name: str, mass2: float = 1.0, **plant) -> Path:
    """A 2-link DH arm with one slave (n = N + 1 = 2), link 2 of mass ``mass2``."""
    import tomli_w

    def link(m: float) -> dict:
        return {"a": 0.5, "alpha": 0.0, "d": 0.0, "mass": m,
                "com": [-0.25, 0.0, 0.0] if m else [0.0, 0.0, 0.0],
                "inertia": [0.01, 0.01, 0.02, 0.0, 0.0, 0.0] if m else [0.0] * 6}

    dh = {"convention": "standard", "links": [link(1.0), link(mass2)]}
    dh.update(plant.pop("dh", {}))
    doc = {"name": "dh2", "scheme": "etc", "duration": 0.05,
           "plant": {"model": "dh", "dh": dh, "master": {"q0": [0.1, 0.2]},
                     "slaves": [{"q0": [0.0, 0.1]}], **plant}}
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


def test_messages_name_the_key_and_why(tmp_path):
    run = ("--no-certify",)
    refused(smms("run", str(_dh(tmp_path, "zero", 0.0)), *run), "plant.master", "singular",
            "joint2")
    refused(smms("live", str(_dh(tmp_path, "zero", 0.0))), "plant.master", "singular")
    refused(smms("run", str(_dh(tmp_path, "huge", 1e300)), *run), "plant.master",
            "out of range")
    refused(smms("run", str(_dh(tmp_path, "down", dh={"gravity_dir": "down"})), *run),
            "plant.dh.gravity_dir", "3 numbers")
    refused(smms("run", str(_dh(tmp_path, "typo", dh={"gravity": [0, 0, -1]})), *run),
            "plant.dh.gravity", "unknown key", "gravity_dir")
    refused(smms("run", str(_dh(tmp_path, "amb")), "--set", "gains.kappa=[5, 6]", *run),
            "gains.kappa", "ambiguous", "[[5, 5], [6, 6]]", "[[5, 6], [5, 6]]")
    refused(smms("run", "paper-etc", "--set", "plant.model='urdf'", "--set", "plant.urdf=42"),
            "plant.urdf", "path string", "42")
    refused(smms("run", "paper-etc", "--set", "gains.theta0=true"), "gains.theta0",
            "TOML boolean")
    for preset, over, key in (("paper-etc", "trigger.comm_kind='regularized'", "comm_kind"),
                              ("paper-etcom", "trigger.kind='dynamic'", "trigger.kind"),
                              ("paper-etc", "scheme='periodic'", "trigger.kind")):
        extra = ("--set", "trigger.kind='mixed'") if "periodic" in over else ()
        refused(smms("run", preset, "--set", over, *extra, *run), key, "does not use")
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    refused(smms("run", str(fifo), timeout=60), "FIFO")
    urdf_fifo = tmp_path / "arm.urdf"
    os.mkfifo(urdf_fifo)
    refused(smms("run", "paper-etc", "--set", "plant.model='urdf'", "--set",
                 f"plant.urdf='{urdf_fifo}'", timeout=60), "plant.urdf", "FIFO")


def test_certify_json_summarizes_a_uniform_q(tmp_path):
    src = Path(__file__).parents[1] / "src" / "smms" / "presets" / "e7-many-slaves.toml"
    sc = tmp_path / "many.toml"
    sc.write_text(src.read_text().replace("count = 10", "count = 20"))
    cp = smms("certify", str(sc), "--set", "network.h=0.002", "--json")
    assert cp.returncode == 0, cp.stderr
    d = json.loads(cp.stdout)
    assert d["Q"] == {"uniform": 1.0, "count": 20}
    full = json.loads(smms("certify", str(sc), "--set", "network.h=0.002", "--json",
                           "--full-q").stdout)
    assert full["Q"] == [1.0] * 20

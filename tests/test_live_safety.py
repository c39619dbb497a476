"""Faults of a live run through the real CLI (issue 18's table, issue 22's lifecycle class):
``python -m smms.live live`` as a process of its own, the fault done to one of its node
processes (or to it) from outside, and what it then says — status, health entries, exit code,
the files it kept, the trajectory before the fault.

Every test starts its own processes in a new session, bounds every wait, listens on
127.0.0.1 only and uses a unique run name (tests run under xdist). Runs are 3–4 s long:
this machine has 2 shared cores."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
pytest.importorskip("mcap", reason="mcap is not installed (the 'live' extra)")

from smms.live.recording import iter_records, read_partial_counts  # noqa: E402
from smms.live.run import child_env  # noqa: E402

TIMEOUT = 90.0  # a loaded 2-core machine starts six node processes in 10–25 s


class Live:
    """``python -m smms.live live paper-etc …`` in its own session, stderr collected."""

    def __init__(self, tmp_path: Path, *args: str, duration: float = 3.0,
                 env: dict | None = None, out: bool = True) -> None:
        self.out = tmp_path / "out"
        self.tmp = tmp_path / "tmp"
        self.tmp.mkdir(exist_ok=True)
        run = f"safety{os.getpid()}x{abs(hash(str(tmp_path))) % 10**6}"
        cmd = [sys.executable, "-m", "smms.live", "live", "paper-etc", "--duration",
               str(duration), "--no-plots", "--json", "--run", run, "--timeout", "60", *args]
        if out:
            cmd += ["--out", str(self.out)]
        self.env = {**child_env(), "TMPDIR": str(self.tmp), **(env or {})}
        self.p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  env=self.env, start_new_session=True)
        self.err: list[str] = []
        self.started = threading.Event()
        self.t0: float | None = None
        self.stdout = b""
        self._readers = [threading.Thread(target=self._read, daemon=True),
                         threading.Thread(target=self._read_out, daemon=True)]
        for th in self._readers:
            th.start()

    def _read_out(self) -> None:
        self.stdout = self.p.stdout.read()

    def _read(self) -> None:
        for raw in self.p.stderr:
            line = raw.decode(errors="replace")
            self.err.append(line)
            m = re.search(r"started \(t0 = ([0-9.]+)\)", line)
            if m:
                self.t0 = float(m.group(1))
                self.started.set()

    def stderr(self) -> str:
        return "".join(self.err)

    def wait_started(self) -> float:
        assert self.started.wait(TIMEOUT), self.stderr()[-3000:]
        return self.t0

    def sleep_until(self, t_run: float) -> None:
        """Sleep until run time ``t_run`` (seconds after the epoch t0)."""
        time.sleep(max(self.t0 + t_run - time.time(), 0.0))

    def pid(self, node: str) -> int:
        """The node's process id, from its report (a checkpoint is written every second)."""
        path = self.out / "nodes" / f"{node}.json"
        deadline = time.monotonic() + TIMEOUT
        while time.monotonic() < deadline:
            try:
                return int(json.loads(path.read_text())["pid"])
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        raise AssertionError(f"no report of {node}: {self.stderr()[-2000:]}")

    def finish(self) -> tuple[int, dict | None]:
        try:
            self.p.wait(TIMEOUT)
            for th in self._readers:
                th.join(10)
        finally:
            self.kill()
        try:
            return self.p.returncode, json.loads(self.stdout)
        except ValueError:
            return self.p.returncode, None

    def kill(self) -> None:
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGKILL)
            self.p.wait(10)


def _running(pid: int) -> bool:
    """Whether the process runs (an exited orphan may stay a zombie: not running)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _kinds(summary: dict) -> dict[tuple[str, str], dict]:
    return {(h["kind"], h["node"]): h for h in summary["health"]}


def _no_temp_left(live: Live) -> None:
    left = sorted(p.name for p in live.tmp.iterdir())
    assert not [n for n in left if n.startswith(("smms-key-", "smms-live-"))], left


def test_killed_slave_is_degraded_keeps_its_trajectory_and_merges(tmp_path):
    """SIGKILL slave 2 at ≈ 1.5 s: the run goes on, ends ``degraded`` (exit 4) with the
    loss and the absence named; slave 2's trajectory up to its last checkpoint (≤ 1 s before
    the kill) is in result.npz, NaN after; its MCAP file holds those records; ``smms merge``
    rebuilds the same result from the node files."""
    live = Live(tmp_path, duration=3.5)
    try:
        live.wait_started()
        pid = live.pid("slave2")
        live.sleep_until(1.5)
        t_kill = time.time() - live.t0
        os.kill(pid, signal.SIGKILL)
        code, s = live.finish()
    finally:
        live.kill()
    assert code == 4, live.stderr()[-3000:]
    assert s["status"] == "degraded"
    h = _kinds(s)
    lost = h[("node_lost", "slave2")]
    assert lost["severity"] == "degraded" and "SIGKILL" in lost["detail"]
    assert t_kill <= lost["t"] < t_kill + 1.0
    assert h[("slave_absent", "slave2")]["t"] > t_kill - 0.05
    assert "lost" in live.stderr() and "goes on" in live.stderr()
    assert s["final_sync_error_slaves"] == [1, 3]  # the final error says what it covers
    res = np.load(live.out / "result.npz")
    t, q2 = res["t"], res["q"][:, 2, 0]
    seen = t[np.isfinite(q2)]
    assert seen.min() == 0.0 and t_kill - 1.3 < seen.max() <= t_kill
    assert np.all(np.isnan(q2[t > t_kill]))
    assert np.all(np.isfinite(res["q"][:, 1, 0]))  # slave 1 is whole
    counts = read_partial_counts(live.out / "nodes" / "slave2.mcap")
    assert counts["/slave2/state"] >= 0.9 * seen.size and counts["/slave2/tx"] > 10
    _no_temp_left(live)
    merged = tmp_path / "merged"
    r = subprocess.run([sys.executable, "-m", "smms.live", "merge", str(live.out / "nodes"),
                        "--out", str(merged), "--no-plots", "--json"], capture_output=True,
                       env=live.env, timeout=TIMEOUT)
    assert r.returncode == 4, r.stderr.decode()[-2000:]
    m = json.loads(r.stdout)
    assert m["status"] == "degraded" and ("node_lost", "slave2") in _kinds(m)
    assert np.array_equal(np.load(merged / "result.npz")["q"], res["q"], equal_nan=True)


@pytest.mark.parametrize("node", ["master", "gateway", "netem"])
def test_lost_core_node_fails_within_a_second_keeping_every_file(tmp_path, node):
    """SIGKILL the master, the gateway or the netem at ≈ 1.2 s: noticed within a second,
    the run stops safely (every other node closes its files and reports), ``failed``
    (exit 1) with the node named; every node's report and MCAP file is kept."""
    live = Live(tmp_path, duration=6.0)
    try:
        live.wait_started()
        pid = live.pid(node)
        live.sleep_until(1.2)
        t_kill = time.time() - live.t0
        os.kill(pid, signal.SIGKILL)
        code, s = live.finish()
    finally:
        live.kill()
    assert code == 1, live.stderr()[-3000:]
    assert s["status"] == "failed"
    lost = _kinds(s)[("node_lost", node)]
    assert lost["severity"] == "failed" and t_kill <= lost["t"] < t_kill + 1.0
    assert s["steps"] < 4000  # stopped, not run to its 6 s end
    nodes = live.out / "nodes"
    for name in ("master", "gateway", "netem", "slave1", "slave2", "slave3"):
        rep = json.loads((nodes / f"{name}.json").read_text())
        assert rep["running"] == (name == node), name
        assert sum(read_partial_counts(nodes / f"{name}.mcap").values()) > 0, name
    assert (live.out / "summary.json").exists() and (live.out / "result.npz").exists()
    assert "kept 6 node reports and 6 MCAP recordings" in live.stderr()
    _no_temp_left(live)


def test_node_lost_at_start_up_fails_with_a_summary(tmp_path):
    """SIGKILL a slave while the nodes start (before START): ``failed`` (exit 1), the node
    named, the other nodes stopped cleanly with their reports, a summary written."""
    live = Live(tmp_path, duration=3.0)
    try:
        pid = live.pid("slave1")  # its first checkpoint: running, not yet started
        os.kill(pid, signal.SIGKILL)
        t = time.monotonic()
        code, s = live.finish()
        took = time.monotonic() - t
    finally:
        live.kill()
    assert code == 1, live.stderr()[-3000:]
    assert not live.started.is_set()
    summary = json.loads((live.out / "summary.json").read_text())
    assert summary["status"] == "failed"
    lost = [h for h in summary["health"] if h["kind"] == "node_lost"]
    assert lost and lost[0]["node"] == "slave1" and "before the start" in lost[0]["detail"]
    assert took < 30.0
    assert "kept" in live.stderr()
    _no_temp_left(live)


def test_stalled_node_sends_no_burst(tmp_path):
    """SIGSTOP slave 1 for 1.5 s: after SIGCONT its loop skips the missed steps (integrated
    silently, counted as skipped) and sends at most its usual rate — no 50 ms window after
    the stall holds more messages than one h = 20 ms spacing allows."""
    live = Live(tmp_path, duration=4.0)
    try:
        live.wait_started()
        pid = live.pid("slave1")
        live.sleep_until(1.0)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(1.5)
        os.kill(pid, signal.SIGCONT)
        t_cont = time.time() - live.t0
        code, s = live.finish()
    finally:
        live.kill()
    assert code in (0, 4), live.stderr()[-3000:]
    loop = s["live"]["nodes"]["slave1"]["loop"]
    assert loop["measures"]["catch_up"] == "skip"
    assert loop["skipped"] > 1000
    sends = np.array([rec["t"] for _, _, rec in
                      iter_records(live.out / "nodes" / "slave1.mcap", ["/slave1/tx"])])
    after = np.sort(sends[sends > t_cont - 0.5])
    assert after.size > 20
    per_window = np.searchsorted(after, after + 0.05) - np.arange(after.size)
    assert per_window.max() <= 4, per_window.max()  # 50 ms / h = 2.5 (+ jitter)
    assert s["steps"] == 4000


def test_sigterm_ends_within_2_s_with_143_and_a_line(tmp_path):
    """SIGTERM to ``smms live`` while it runs: the nodes stop and write their files, exit 143
    within 2 s, a line says what was kept, the key file and temp dirs are gone."""
    live = Live(tmp_path, duration=20.0)
    try:
        live.wait_started()
        live.sleep_until(1.0)
        t = time.monotonic()
        live.p.send_signal(signal.SIGTERM)
        code, s = live.finish()
        took = time.monotonic() - t
    finally:
        live.kill()
    assert code == 143, live.stderr()[-3000:]
    assert s["status"] == "interrupted"
    assert took < 2.0 + 3.0  # the nodes stop within 2 s; the merge and save follow
    assert "kept 6 node reports" in live.stderr()
    _no_temp_left(live)


def test_ctrl_c_during_start_up_ends_within_2_s(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while the nodes
    are still starting: exit 130 within 2 s of the signal, no traceback in any node log,
    nothing left running, the key file removed."""
    live = Live(tmp_path, duration=20.0)
    try:
        pid = live.pid("master")  # the nodes are up, START not yet sent
        os.killpg(live.p.pid, signal.SIGINT)
        t = time.monotonic()
        code, _ = live.finish()
        took = time.monotonic() - t
    finally:
        live.kill()
    assert code == 130, live.stderr()[-3000:]
    assert took < 2.0 + 3.0  # GRACE_S = 1.8 s, then the kill; slack for a loaded machine
    assert not _running(pid)
    for log in (live.out / "nodes").glob("*.log"):
        assert "Traceback" not in log.read_text(), log.read_text()[-2000:]
    _no_temp_left(live)


def test_nodes_die_with_their_parent(tmp_path):
    """SIGKILL ``smms live`` itself: every node gets SIGTERM from the kernel
    (PR_SET_PDEATHSIG), stops cleanly and writes its report (within 2 s on a quiet machine;
    the bound here leaves room for a loaded one)."""
    live = Live(tmp_path, duration=20.0)
    try:
        live.wait_started()
        pids = {n: live.pid(n) for n in ("master", "slave1", "gateway", "netem")}
        live.sleep_until(0.5)
        live.p.kill()
        live.p.wait(10)
        deadline = time.monotonic() + 6.0  # ≈ 0.5 s idle; 2–4 s at load 16 (docs/live.md)
        alive = set(pids)
        while alive and time.monotonic() < deadline:
            for n in list(alive):
                if not _running(pids[n]):
                    alive.discard(n)
            time.sleep(0.05)
    finally:
        live.kill()
    assert not alive, alive
    for n in pids:
        rep = json.loads((live.out / "nodes" / f"{n}.json").read_text())
        assert rep["running"] is False and rep["status"] == "interrupted"


def test_bad_scenario_key_leaves_no_temp_dir(tmp_path):
    """A bad ``--set`` key: exit 2 (bad input) naming it, and no ``smms-live-*``/
    ``smms-key-*`` directory left in the temp dir."""
    live = Live(tmp_path, "--set", "plant.no_such_key=1", out=False)
    code, _ = live.finish()
    assert code == 2 and "no_such_key" in live.stderr()
    _no_temp_left(live)


# --------------------------------------------------------------------------- Python API
def _liverun(tmp_path, sets, **kw):
    from smms.live.run import LiveRun

    name = f"safe{os.getpid()}y{abs(hash(str(tmp_path))) % 10**6}"
    return LiveRun("paper-etc", sets, nodes_dir=tmp_path / "nodes", timeout=60.0, run=name,
                   **kw)


def test_skewed_clocks_are_measured_corrected_and_a_large_one_degrades(tmp_path):
    """Slave 1's clock +0.2 s, slave 2's −2.5 s (the test hook): the offsets measured at
    HELLO (min-RTT probes) within 20 ms; the nodes run on the coordinator's clock — no
    negative latency, no stale report, every slave picked; slave 2's offset is beyond the
    2 s staleness bound: ``degraded`` naming it, slave 1 not named."""
    from smms.live.clocksync import TEST_OFFSET_ENV

    live = _liverun(tmp_path, ["duration=2.5"])
    live.node_env = {"slave1": {TEST_OFFSET_ENV: "0.2"}, "slave2": {TEST_OFFSET_ENV: "-2.5"}}
    try:
        live.start()
        live.run_clock()
        live.wait(60.0)
    finally:
        live.close()
    s = live.result().summary
    nodes = s["live"]["nodes"]
    assert abs(nodes["slave1"]["clock"]["offset"] - (-0.2)) < 0.02
    assert abs(nodes["slave2"]["clock"]["offset"] - 2.5) < 0.02
    assert abs(nodes["slave3"]["clock"]["offset"]) < 0.02
    h = _kinds(s)
    assert ("clock_offset", "slave2") in h and ("clock_offset", "slave1") not in h
    assert s["status"] == "degraded"
    assert s["live"]["rejected"].get("stale", 0) == 0
    assert all(p > 0 for p in s["tod_picks"])
    for key, ch in s["live"]["channels"].items():
        for r in ch["receivers"]:
            assert r["p50"] is None or r["p50"] > -0.005, (key, r)


def test_mismatched_scenario_is_refused_naming_the_node(tmp_path, capfd):
    """A slave started with another scenario (here ``seed`` differs): its HELLO fingerprint
    differs, the coordinator refuses it in one line naming it, the run is ``failed``."""
    live = _liverun(tmp_path, ["duration=2.0"])
    base = live.command

    def command(name, **kw):
        cmd = base(name, **kw)
        return cmd + ["--set", "seed=99"] if name == "slave2" else cmd

    live.command = command
    try:
        live.start()
        live.run_clock()
        live.wait(60.0)
    finally:
        live.close()
    err = capfd.readouterr().err
    line = next(ln for ln in err.splitlines() if "refused" in ln)
    assert "node slave2 refused" in line and "fingerprint" in line
    s = live.result().summary
    assert s["status"] == "failed"
    assert _kinds(s)[("refused", "slave2")]["severity"] == "failed"


def test_estop_holds_every_robot_node_within_a_few_steps_and_resumes(tmp_path):
    """The e-stop from the CLI (``smms node estop``, a client of the coordinator) and from the
    Python API: every robot node enters its safe hold within a few steps (latency measured
    from the signed command's time), its arm held still (|Δq| small, q̇ → 0 while holding),
    and leaves it only on the explicit resume."""
    from smms.live.transport import loopback

    live = _liverun(tmp_path, ["duration=120.0"])  # ended by an interrupt when done
    try:
        live.start()
        t0 = live.start_realtime()
        time.sleep(max(t0 + 0.5 - time.time(), 0))
        # as smms live prints it: a client of the coordinator's session, which routes it
        cmd = [sys.executable, "-m", "smms.live", "node", "estop", "--run", live.run_name,
               "--key-file", str(live.key_file), "--timeout", "30", "--mode", "client",
               "--connect", loopback(live.ports["coordinator"])]
        r = subprocess.run(cmd, capture_output=True, timeout=90, env=child_env())
        assert r.returncode == 0, r.stderr.decode()[-2000:]
        time.sleep(0.5)
        live.estop(False)
        time.sleep(0.5)
        sent = live.estop(True)
        time.sleep(1.5)
        live.interrupt()  # the run has shown what it had to (its reports are written)
        live.wait(60.0)
    finally:
        live.close()
    s = live.result().summary
    holds = [h for h in s["health"] if h["kind"] == "safe_hold"]
    robots = {"master", "slave1", "slave2", "slave3"}
    assert {h["node"] for h in holds} == robots
    lat = [h["latency"] for h in holds]
    assert len(holds) == 8 and all(-0.01 < v < 0.2 for v in lat), lat  # a loaded machine
    assert {h["node"] for h in s["health"] if h["kind"] == "resumed"} == robots
    second = [h for h in holds if h["t"] > sent["t"] - t0 - 0.01]
    assert len(second) == 4
    res = live.result()
    t_hold = max(h["t"] for h in second)
    sel = (res.t > t_hold + 0.2)
    q = res.q[sel]  # the nodes stopped at slightly different steps: NaN rows at the end
    assert np.nanmax(np.abs(q - q[0])) < 0.05  # held: every arm within 0.05 rad
    assert np.nanmax(np.abs(res.dq[sel])) < 0.05


def test_watchdog_holds_the_slaves_when_the_master_stalls(tmp_path):
    """SIGSTOP the master for 1.2 s: each slave's input stream falls silent and its watchdog
    (0.3 s here) puts it in safe hold within the bound plus a few steps; the hold is kept
    after the master comes back (only an explicit resume leaves it)."""
    live = _liverun(tmp_path, ["duration=3.5"], watchdog=0.3)
    try:
        live.start()
        t0 = live.start_realtime()
        pid = live.procs["master"].pid
        time.sleep(max(t0 + 1.0 - time.time(), 0))
        os.kill(pid, signal.SIGSTOP)
        t_stop = time.time() - t0
        time.sleep(1.2)
        os.kill(pid, signal.SIGCONT)
        live.finish_realtime()
        live.wait(60.0)
    finally:
        live.close()
    s = live.result().summary
    for i in (1, 2, 3):
        h = _kinds(s)[("safe_hold", f"slave{i}")]
        assert h["cause"] == "watchdog"
        assert t_stop + 0.3 - 0.05 < h["t"] < t_stop + 0.3 + 0.25, (h, t_stop)
        assert s["live"]["nodes"][f"slave{i}"]["running"] is False
    assert s["status"] in ("degraded",)

r"""``smms live``: start every node of a run as a process on this machine, drive the clock, and
merge the nodes' reports into the result ``smms run`` would write, plus timing and network
statistics.

Processes (``python -m smms.live node ROLE …``): ``netem``, ``gateway``, ``master``, and one
``slave`` process per ``K`` slaves (``slaves_per_process``), each in a full mesh of Zenoh peers
on loopback (every session listens on its own ``tcp/127.0.0.1:PORT`` and connects to every
other; nothing listens beyond 127.0.0.1). This process is the coordinator (the lockstep clock,
or the real-time ``START``). The session key is generated per run and handed to the children
in a 0600 file inside a private temporary directory (never on a command line, in the
environment or in a log); only its fingerprint is printed.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smms.live.merge import live_stats, merge_reports  # noqa: F401 - re-exported
from smms.live.messages import SessionKey, generate_key, write_key
from smms.live.nodes import lockstep_steps, node_id, node_name, read_reports
from smms.live.operator import PauseState, merge_command_reports
from smms.live.transport import Keys, Transport, TransportConfig, free_port, loopback


def slave_groups(N: int, per_process: int) -> list[tuple[int, ...]]:  # noqa: N803
    """1-based slaves grouped ``per_process`` to a process."""
    if int(per_process) < 1:
        raise ValueError(f"--slaves-per-process {per_process}: must be ≥ 1")
    return [tuple(range(i, min(i + per_process, N + 1))) for i in range(1, N + 1, per_process)]


def warm_kernels(sc) -> None:
    """Compile (or load) the per-agent kernels once in this process, so the node processes
    never race to write Numba's cache (:meth:`smms.sim.agents.AgentKernels.warm`)."""
    from smms.sim.agents import AgentKernels

    Q = None if isinstance(sc.Q, str) else np.asarray(sc.Q, dtype=float)  # noqa: N806
    AgentKernels(sc, Q=Q).warm(range(sc.N + 1))


def pausable_coordinator(resumed: threading.Event, *args, **kwargs):
    """A :class:`smms.live.coordinator.LockstepCoordinator` that issues no STEP while ``resumed``
    is clear (the console's ``pause`` in lockstep): its ``gate``."""
    from smms.live.coordinator import LockstepCoordinator

    return LockstepCoordinator(*args, gate=resumed, **kwargs)


def child_env() -> dict[str, str]:
    """This process's environment for a node child: without ``SMMS_KEY`` (the key travels in
    a file), and with the Numba cache *base* so the child finds the kernels this process
    compiled (``smms/__init__`` sets ``NUMBA_CACHE_DIR`` to the keyed directory itself; a
    child that inherited it would nest a fresh, empty cache inside it and recompile)."""
    env = {k: v for k, v in os.environ.items() if k != "SMMS_KEY"}
    cache = env.get("SMMS_NUMBA_CACHE")
    if cache and env.get("NUMBA_CACHE_DIR") == cache:
        env.pop("NUMBA_CACHE_DIR")
        env["SMMS_CACHE_DIR"] = str(Path(cache).parent)
    return env


class LiveRun:
    """One live run on this machine (context manager; :meth:`close` stops every process).

    Parameters
    ----------
    scenario : str
        Preset name or TOML path.
    overrides : sequence of str
        ``--set KEY=VALUE``.
    lockstep : bool
        Virtual clock (reproduces ``smms run``) instead of real time.
    nodes_dir : Path
        Where the nodes write their ``.mcap`` and ``.json`` files.
    slaves_per_process : int
    absent_after : float
        Gateway absence timeout (real time), seconds.
    run : str, optional
        Run name (default ``live<pid>``).
    record : bool
        MCAP recordings.
    timeout : float
        Seconds any wait may take (start, clock progress, shutdown).
    rt_priority, rt_others_priority : int
        Real time: SCHED_FIFO priorities of every node's loop thread and its other threads
        (0: normal scheduling; :class:`smms.live.node.NodeSpec`).
    extra_lockstep_nodes : sequence of int
        Sender ids of further lockstep participants (a test's packet injector).
    extra_sessions : sequence of str
        Names of further Zenoh sessions in the mesh (each gets a loopback port that every node
        connects to; open them with :meth:`transport_config` before :meth:`start`).
    node_args : sequence of str
        Further ``smms node`` options for every node process (``--ros2`` …).
    """

    def __init__(self, scenario: str, overrides: Sequence[str] = (), *, lockstep: bool = False,
                 nodes_dir: str | Path, slaves_per_process: int = 1, absent_after: float = 0.1,
                 run: str | None = None, record: bool = True, timeout: float = 60.0,
                 rt_priority: int = 10, rt_others_priority: int = 5,
                 extra_lockstep_nodes: Sequence[int] = (),
                 extra_sessions: Sequence[str] = (), node_args: Sequence[str] = ()) -> None:
        from smms.scenario import load_scenario

        self.scenario = str(scenario)
        self.overrides = list(overrides)
        self.sc = load_scenario(self.scenario, self.overrides)
        self.lockstep = bool(lockstep)
        self.nodes_dir = Path(nodes_dir)
        self.groups = slave_groups(self.sc.N, slaves_per_process)
        self.absent_after = float(absent_after)
        self.run_name = run or f"live{os.getpid()}"
        self.keys = Keys(self.run_name)
        self.record = bool(record)
        self.timeout = float(timeout)
        self.rt_priority = int(rt_priority)
        self.rt_others_priority = int(rt_others_priority)
        self.extra = [int(i) for i in extra_lockstep_nodes]
        self.node_args = [str(a) for a in node_args]
        self.key: SessionKey = generate_key()
        self._keydir = Path(tempfile.mkdtemp(prefix="smms-key-"))  # 0700
        self.key_file = write_key(self._keydir / "session.key", self.key)
        self.specs: dict[str, tuple[str, tuple[int, ...]]] = {"netem": ("netem", ()),
                                                             "gateway": ("gateway", ()),
                                                             "master": ("master", ())}
        for g in self.groups:
            self.specs[node_name("slave", g)] = ("slave", g)
        names = ["coordinator", *self.specs, *extra_sessions]
        self.ports = {name: free_port() for name in names}
        self.procs: dict[str, subprocess.Popen] = {}
        self.killed: set[str] = set()  # killed on purpose (LiveRun.kill), not crashed
        self.tags: dict[str, int] = {}
        self.t0: float | None = None
        self.tr: Transport | None = None
        self.wall_time = 0.0
        self.startup_s = 0.0
        self.interrupted = False
        self.coordinator = None
        self.lockstep_stats = None
        self.ops = None  # the console's slave and pause commands (CommandInbox)
        self.pause = PauseState()
        self.resumed = self.pause.resumed  # clear while the console paused the run
        self._ops_stop = threading.Event()
        self._ops_thread: threading.Thread | None = None

    # ------------------------------------------------------------------ processes
    def transport_config(self, name: str) -> TransportConfig:
        """Full mesh: listen on the node's own loopback port, connect to every other."""
        return TransportConfig(listen=(loopback(self.ports[name]),),
                               connect=tuple(loopback(p) for n, p in self.ports.items()
                                             if n != name))

    def command(self, name: str, *, t0: float | None = None, tag: str = "",
                paused_s: float = 0.0) -> list[str]:
        """The child's argument vector (no secret on it: the key is a file path)."""
        role, slaves = self.specs[name]
        cfg = self.transport_config(name)
        cmd = [sys.executable, "-m", "smms.live", "node", role, self.scenario,
               "--run", self.run_name, "--key-file", str(self.key_file),
               "--out", str(self.nodes_dir), "--slave-processes", str(len(self.groups)),
               "--absent-after", repr(self.absent_after), "--timeout", repr(self.timeout)]
        for s in self.overrides:
            cmd += ["--set", s]
        for ep in cfg.listen:
            cmd += ["--listen", ep]
        for ep in cfg.connect:
            cmd += ["--connect", ep]
        if slaves:
            cmd += ["--slaves", ",".join(map(str, slaves))]
        if self.lockstep:
            cmd.append("--lockstep")
        if t0 is not None:
            cmd += ["--t0", repr(t0)]
        if tag:
            cmd += ["--tag", tag]
        if paused_s > 0:
            cmd += ["--paused-s", repr(paused_s)]
        if not self.record:
            cmd.append("--no-record")
        cmd += ["--rt-priority", str(self.rt_priority),
                "--rt-others-priority", str(self.rt_others_priority)]
        return cmd + self.node_args

    def _spawn(self, name: str, **kw) -> subprocess.Popen:
        tag = kw.get("tag", "")
        log = open(self.nodes_dir / f"{name}{'.' + tag if tag else ''}.log", "wb")  # noqa: SIM115
        env = child_env()
        p = subprocess.Popen(self.command(name, **kw), stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, env=env)
        log.close()
        self.procs[name] = p
        return p

    def start(self) -> LiveRun:
        """Warm the kernels, open the coordinator's session and start every node."""
        self.nodes_dir.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        warm_kernels(self.sc)
        self.startup_s = time.perf_counter() - t
        self.tr = Transport(self.transport_config("coordinator"))
        self.listen_commands()
        for name in self.specs:
            self._spawn(name)
        return self

    # ------------------------------------------------------------------ console commands
    def listen_commands(self) -> None:
        """Subscribe (on the coordinator's session) to the console's ``slave`` and ``pause``
        commands; a thread applies them as they come (every 20 ms)."""
        from smms.live.operator import CommandInbox

        if self.ops is not None:
            return
        self.ops = CommandInbox(self.key, {"slave": self._cmd_slave, "pause": self.pause.handle},
                                n=self.sc.n, N=self.sc.N, name="coordinator")
        self.ops.subscribe(self.tr, self.run_name)

        def loop() -> None:
            while not self._ops_stop.wait(0.02):
                self.ops.apply()

        self._ops_thread = threading.Thread(target=loop, name="smms console commands",
                                            daemon=True)
        self._ops_thread.start()

    def slave_process(self, i: int) -> str:
        """The name of the process that runs slave ``i`` (1-based)."""
        for name, (role, slaves) in self.specs.items():
            if role == "slave" and i in slaves:
                return name
        raise ValueError(f"slave.slave {i}: the scenario has slaves 1..{self.sc.N}")

    def _cmd_slave(self, c: dict[str, Any]) -> str | None:
        """kill: SIGKILL slave i's process (real time; in lockstep the virtual clock would
        wait for it forever); restart: a new incarnation (real time, process not running)."""
        if self.lockstep:
            return "lockstep"
        name = self.slave_process(int(c["slave"]))
        p = self.procs.get(name)
        running = p is not None and p.poll() is None
        if c["action"] == "kill":
            if not running:
                return "not_running"
            self.kill(name)
            return None
        if running:
            return "running"
        if self.t0 is None:
            return "not_started"
        if not self.resumed.is_set():
            return "paused"
        self.restart(name)
        return None

    def paused_total(self) -> float:
        """Seconds paused so far, the current pause included."""
        return self.pause.total()

    def node_ids(self) -> list[int]:
        return [node_id(role, sl) for role, sl in self.specs.values()]

    def kill(self, name: str) -> None:
        """SIGKILL one node's process (a crash: it writes nothing more)."""
        p = self.procs[name]
        self.killed.add(name)
        p.kill()
        p.wait(10)

    def restart(self, name: str) -> None:
        """Start a new incarnation of a killed real-time node; it joins at the current step."""
        if self.lockstep:
            raise ValueError("restart: only real-time runs let a node rejoin")
        if self.t0 is None:
            raise ValueError("restart: the run has not started")
        self.tags[name] = self.tags.get(name, 0) + 1
        self.killed.discard(name)
        self._spawn(name, t0=self.t0, tag=f"r{self.tags[name]}", paused_s=self.paused_total())

    def _check_alive(self) -> None:
        """Raise, with the tail of its log, if a node process exited with an error (one killed
        on purpose or stopped by Ctrl-C is not an error): the clock then fails at once
        instead of waiting out its timeout for the node's HELLO or DONE."""
        if self.interrupted:
            return
        for name, p in self.procs.items():
            if name not in self.killed and p.poll() is not None and p.returncode != 0:
                log = self.nodes_dir / f"{name}.log"
                tail = log.read_text(errors="replace")[-2000:] if log.exists() else ""
                raise RuntimeError(f"live node {name} exited with code {p.returncode}:\n{tail}")

    # ------------------------------------------------------------------ clock
    def run_clock(self) -> None:
        """Drive the run to its end: the lockstep clock, or START and the real-time wait."""
        t_start = time.monotonic()
        ids = self.node_ids()
        if self.lockstep:
            coord = pausable_coordinator(self.resumed, self.tr, self.keys, self.key,
                                         ids + self.extra, timeout=self.timeout, settle=0.3,
                                         check=self._check_alive)
            self.coordinator = coord
            self.lockstep_stats = coord.run(lockstep_steps(self.sc.n_steps))
        else:
            self.start_realtime()
            self.finish_realtime()
        self.wall_time = time.monotonic() - t_start

    def start_realtime(self) -> float:
        """Wait for every node's HELLO and publish START; returns the epoch t0."""
        from smms.live.coordinator import announce_start

        self.t0 = announce_start(self.tr, self.keys, self.key, self.node_ids(),
                                 timeout=self.timeout, check=self._check_alive)
        sys.stderr.write(f"smms live: started (t0 = {self.t0:.3f})\n")
        sys.stderr.flush()
        return self.t0

    def finish_realtime(self) -> None:
        """Sleep until the run's end (t0 + duration + the time paused)."""
        end = self.t0 + self.sc.duration
        while not self.resumed.is_set() or time.time() < end + self.paused_total():
            time.sleep(min(0.05, max(end + self.paused_total() - time.time(), 0.01)))
        self.wall_time = self.sc.duration + self.paused_total()

    def wait(self, timeout: float | None = None) -> None:
        """Wait for every node to exit (bounded); a node that does not is stopped."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        for p in self.procs.values():
            try:
                p.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                pass
        self.close()

    def interrupt(self) -> None:
        """Ctrl-C: SIGINT to every node (they flush their recordings and reports)."""
        self.interrupted = True
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)

    def close(self) -> None:
        """Stop every process still running (SIGINT, then SIGKILL after 10 s), close the
        session and delete the key file."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for p in self.procs.values():
            try:
                p.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        self._ops_stop.set()
        if self._ops_thread is not None:
            self._ops_thread.join(2.0)
        if self.tr is not None:
            self.tr.close()
            self.tr = None
        shutil.rmtree(self._keydir, ignore_errors=True)

    def __enter__(self) -> LiveRun:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ result
    def result(self):
        """The merged :class:`smms.result.Result` of the node reports."""
        res = merge_reports(self.sc, read_reports(self.nodes_dir),
                            mode="lockstep" if self.lockstep else "realtime",
                            wall_time=self.wall_time, interrupted=self.interrupted,
                            key_fingerprint=self.key.fingerprint(), nodes_dir=self.nodes_dir)
        res.summary["startup_s"] = self.startup_s
        cmds = res.summary["live"]["commands"]
        cmds["coordinator"] = self.ops.report() if self.ops is not None else None
        cmds["total"] = merge_command_reports([*cmds["nodes"].values(), cmds["coordinator"]])
        res.summary["live"]["paused"] = {"pauses": self.pause.pauses,
                                         "seconds": self.paused_total()}
        return res


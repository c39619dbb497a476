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
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from smms.live.health import CORE, entry
from smms.live.launch import child_env  # also imported from here (its first home)
from smms.live.merge import live_stats, merge_reports  # noqa: F401 - re-exported
from smms.live.messages import SessionKey, generate_key, write_key
from smms.live.nodes import lockstep_steps, node_id, node_name, read_reports
from smms.live.operator import PauseState, merge_command_reports
from smms.live.transport import Keys, Transport, TransportConfig, free_port, loopback

SUPERVISE_S = 0.05  #: how often the coordinator checks its node processes (real time)
GRACE_S = 1.8  #: s the nodes get to stop after Ctrl-C or SIGTERM before they are killed
RESIGNAL_S = 0.5  #: s between two SIGINTs to a forked node that has not stopped yet
#: nice value of a restarted node's process (its main thread; until its real-time loop takes
#: SCHED_FIFO): under two busy cores a restart at nice 0 took over 9 s to link, past its run's
#: end, and so never rejoined
RESTART_NICE = -10


class NodeLost(RuntimeError):
    """A node process ended before the run did and the run cannot go on without it."""


def _exit_text(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _span(slaves: Sequence[int]) -> str:
    """1-based slaves in words: ``3`` or ``1–50``."""
    return f"{slaves[0]}" if len(slaves) == 1 else f"{slaves[0]}–{slaves[-1]}"


def slave_groups(N: int, per_process: int) -> list[tuple[int, ...]]:  # noqa: N803
    """1-based slaves grouped ``per_process`` to a process."""
    if int(per_process) < 1:
        raise ValueError(f"--slaves-per-process {per_process}: must be ≥ 1")
    return [tuple(range(i, min(i + per_process, N + 1))) for i in range(1, N + 1, per_process)]


def warm_kernels(sc, groups: Sequence[Sequence[int]] = ()) -> None:
    """Compile (or load) the per-agent kernels once in this process, so the node processes
    never race to write Numba's cache (:meth:`smms.sim.agents.AgentKernels.warm`), and the
    slave groups' kernels when a group has more than one slave
    (:func:`smms.live.slave_group.warm_group`)."""
    from smms.sim.agents import AgentKernels

    Q = None if isinstance(sc.Q, str) else np.asarray(sc.Q, dtype=float)  # noqa: N806
    AgentKernels(sc, Q=Q).warm(range(sc.N + 1))
    big = [g for g in groups if len(g) > 1]
    if big:
        from smms.live.slave_group import warm_group

        warm_group(sc, big[0])


def pausable_coordinator(resumed: threading.Event, *args, **kwargs):
    """A :class:`smms.live.coordinator.LockstepCoordinator` that issues no STEP while ``resumed``
    is clear (the console's ``pause`` in lockstep): its ``gate``."""
    from smms.live.coordinator import LockstepCoordinator

    return LockstepCoordinator(*args, gate=resumed, **kwargs)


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
    node_start : {"fork", "exec"}, optional
        How the node processes start (:mod:`smms.live.launch`): forked from a preloaded server
        (fast) or as fresh interpreters; default :func:`smms.live.launch.default_node_start`.
    """

    def __init__(self, scenario: str, overrides: Sequence[str] = (), *, lockstep: bool = False,
                 nodes_dir: str | Path, slaves_per_process: int = 1, absent_after: float = 0.1,
                 run: str | None = None, record: bool = True, timeout: float = 60.0,
                 rt_priority: int = 10, rt_others_priority: int = 5,
                 extra_lockstep_nodes: Sequence[int] = (),
                 extra_sessions: Sequence[str] = (), node_args: Sequence[str] = (),
                 max_miss: float = 0.01, catch_up: str = "skip",
                 watchdog: float | None = None, node_start: str | None = None) -> None:
        from smms.live.launch import check_node_start, default_node_start
        from smms.scenario import load_scenario

        self.node_start = default_node_start() if node_start is None else \
            check_node_start(node_start)

        self.scenario = str(scenario)
        self.overrides = list(overrides)
        self.sc = load_scenario(self.scenario, self.overrides)
        self.lockstep = bool(lockstep)
        self.nodes_dir = Path(nodes_dir)
        self.groups = slave_groups(self.sc.N, slaves_per_process)
        from smms.live.slave_group import check_group

        check_group(self.sc, slaves_per_process)
        self.absent_after = float(absent_after)
        self.run_name = run or f"live{os.getpid()}"
        self.keys = Keys(self.run_name)
        self.record = bool(record)
        self.timeout = float(timeout)
        self.rt_priority = int(rt_priority)
        self.rt_others_priority = int(rt_others_priority)
        self.extra = [int(i) for i in extra_lockstep_nodes]
        self.node_args = [str(a) for a in node_args]
        if not 0.0 <= float(max_miss) <= 1.0:
            raise ValueError(f"--max-miss {max_miss}: must be a fraction in [0, 1]")
        self.max_miss = float(max_miss)
        if catch_up not in ("skip", "burst"):
            raise ValueError(f"--catch-up {catch_up!r}: must be skip or burst")
        self.catch_up = catch_up
        if watchdog is not None and not (watchdog >= 0 and watchdog < float("inf")):
            raise ValueError(f"--watchdog {watchdog}: must be a number of seconds ≥ 0")
        self.watchdog = watchdog
        self._sender = None  # the coordinator's command sender (estop)
        self.health: list[dict[str, Any]] = []  # the coordinator's entries (smms.live.health)
        self.failed: str | None = None  # why the run could not go on
        self._lost: set[str] = set()
        self.stopping = False  # a safe stop in progress: the nodes' ends are no loss
        self.node_env: dict[str, dict[str, str]] = {}  # extra environment per node (tests)
        self.clock_server = None
        from smms.live.clocksync import run_fingerprint

        self.fingerprint = run_fingerprint(self.sc)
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
        self.procs: dict[str, Any] = {}  # name → Popen or smms.live.launch.ForkedNode
        self.killed: set[str] = set()  # killed on purpose (LiveRun.kill), not crashed
        self.tags: dict[str, int] = {}
        self.t0: float | None = None
        self.tr: Transport | None = None
        self.wall_time = 0.0
        self.startup_s = 0.0
        self.interrupted = False
        self._interrupt_t = 0.0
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
        cmd += ["--catch-up", self.catch_up]
        if self.watchdog is not None:
            cmd += ["--watchdog", repr(self.watchdog)]
        cmd += ["--rt-priority", str(self.rt_priority),
                "--rt-others-priority", str(self.rt_others_priority)]
        return cmd + self.node_args

    def _spawn(self, name: str, **kw):
        """Start node ``name`` (:func:`smms.live.launch.start_node`: a Popen-like handle), its
        output in ``NODES_DIR/NAME[.TAG].log``."""
        from smms.live.launch import start_node

        tag = kw.get("tag", "")
        log = self.nodes_dir / f"{name}{'.' + tag if tag else ''}.log"
        env = {**child_env(), **self.node_env.get(name, {})}
        argv = self.command(name, **kw)[3:]  # after `python -m smms.live`
        p = start_node(argv, log, env, self.node_start, name)
        self.procs[name] = p
        return p

    def start(self) -> LiveRun:
        """Warm the kernels, open the coordinator's session and start every node."""
        self.nodes_dir.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        warmed = False
        if self.node_start == "fork":  # a new server warms the run's kernels for its forks
            from smms.live.launch import ensure_server

            warmed = ensure_server({"scenario": self.scenario, "overrides": self.overrides,
                                    "groups": [list(g) for g in self.groups]})
        if not warmed:
            warm_kernels(self.sc, self.groups)
        self.startup_s = time.perf_counter() - t
        # no wait in open: the coordinator waits for every node's HELLO before it sends a step
        self.tr = Transport(replace(self.transport_config("coordinator"), open_wait_ms=0))
        if not self.lockstep:
            from smms.live.clocksync import ClockServer

            self.clock_server = ClockServer(self.tr, self.keys, self.key)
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
        self.ops = CommandInbox(self.key, {"slave": self._cmd_slave, "pause": self.pause.handle,
                                           "estop": self._cmd_estop},
                                n=self.sc.n, N=self.sc.N, name="coordinator")
        self.ops.subscribe(self.tr, self.run_name)

        def loop() -> None:
            while not self._ops_stop.wait(0.02):
                self.ops.apply()

        self._ops_thread = threading.Thread(target=loop, name="smms console commands",
                                            daemon=True)
        self._ops_thread.start()

    def _cmd_estop(self, c: dict[str, Any]) -> str | None:
        """The coordinator's record of an e-stop or resume (the robot nodes act on it)."""
        self.health.append(entry("estop" if c["engaged"] else "resume", "coordinator",
                                 self.run_time(), "e-stop command" if c["engaged"] else
                                 "explicit resume of the safe hold", "info"))
        return None

    def command_refusal(self) -> str | None:
        """Why the console's commands cannot be taken yet (None: they can): before START
        (real time) or before every node's HELLO (lockstep) a node may not be subscribed
        yet, and a command would vanish — the console refuses it with this reason."""
        if self.failed or self.stopping:
            return "the run is stopping"
        if self.lockstep:
            c = self.coordinator
            if c is not None and all(st.hello for st in c.nodes.values()):
                return None
        elif self.t0 is not None:
            return None
        return ("the run has not started yet (its nodes are still starting); send it again "
                "once it runs")

    def estop(self, engaged: bool = True) -> dict[str, Any]:
        """The e-stop (Python API): publish the signed ``estop`` command on the run's
        session; every robot node enters its safe hold at its next step (``engaged=False``:
        the explicit resume). Returns the command body sent (with its ``t``)."""
        from smms.console.commands import Commands

        if self.tr is None:
            raise ValueError("estop: the run has not started")
        if self._sender is None:
            self._sender = Commands(self.tr, self.run_name, self.key, n=self.sc.n,
                                         N=self.sc.N)
        return self._sender.send({"cmd": "estop", "engaged": bool(engaged)})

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

    def node_names(self) -> dict[int, str]:
        """Sender id → node name (for the messages that name a node)."""
        return {node_id(role, sl): name for name, (role, sl) in self.specs.items()}

    def kill(self, name: str) -> None:
        """SIGKILL one node's process (a crash: it writes nothing more); on purpose, so an
        ``info`` health entry, not a loss."""
        p = self.procs[name]
        self.killed.add(name)
        self.health.append(entry("node_killed", name, self.run_time(),
                                 "killed on purpose (LiveRun.kill or the console)", "info"))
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
        self._lost.discard(name)
        self.health.append(entry("node_restarted", name, self.run_time(),
                                 f"incarnation r{self.tags[name]} started", "info"))
        p = self._spawn(name, t0=self.t0, tag=f"r{self.tags[name]}",
                        paused_s=self.paused_total())
        try:  # its start-up (imports, kernels, links) races the run's end: give it the CPU
            os.setpriority(os.PRIO_PROCESS, p.pid, RESTART_NICE)  # ahead of normal processes
        except OSError:  # no privilege: it starts at the normal priority
            pass

    def run_time(self) -> float | None:
        """Seconds since the real-time epoch (None before the start or in lockstep)."""
        return None if self.t0 is None else time.time() - self.t0

    def _log_line(self, name: str) -> str:
        """The last non-empty line of a node's log (its error, if it wrote one)."""
        tag = f".r{self.tags[name]}" if name in self.tags else ""
        log = self.nodes_dir / f"{name}{tag}.log"
        try:
            lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        return lines[-1][-300:] if lines else ""

    def _check_alive(self) -> None:
        """Record every node process that ended before the run did (not killed on purpose,
        not stopped by Ctrl-C or a safe stop) as a health entry; raise :class:`NodeLost` if
        the run cannot go on: before the start, in lockstep, or a core node (master,
        gateway, netem). A lost slave in real time is ``degraded`` and the run goes on."""
        if self.interrupted or self.stopping:
            return
        for name, p in self.procs.items():
            if name in self.killed or name in self._lost or p.poll() is None:
                continue
            self._lost.add(name)
            fatal = self.t0 is None or self.lockstep or self.specs[name][0] in CORE
            why = _exit_text(p.returncode)
            line = self._log_line(name) if p.returncode > 0 else ""  # its error, if any
            phase = "before the start" if self.t0 is None and not self.lockstep else \
                "during the run"
            slaves = list(self.specs[name][1])  # a slave process: every slave it ran is lost
            self.health.append(entry("node_lost", name, self.run_time(),
                                     f"process ended {phase} ({why})" +
                                     (f"; its log ends: {line}" if line else "") +
                                     (f"; slaves lost with it: {_span(slaves)}"
                                      if slaves else ""),
                                     "failed" if fatal else "degraded",
                                     **({"slaves": slaves} if slaves else {})))
            sys.stderr.write(f"smms live: node {name} lost {phase} ({why})"
                             + ("; the run stops safely, keeping every file" if fatal else
                                "; the run goes on without it") + "\n")
            sys.stderr.flush()
            if fatal and self.failed is None:
                self.failed = f"node {name} lost ({why})"
        if self.failed is not None:
            raise NodeLost(self.failed)

    def safe_stop(self) -> None:
        """The run cannot go on: every robot node first enters its safe hold (the e-stop,
        real time), then every node that still runs stops cleanly (SIGINT: each closes its
        MCAP file and writes its report), without marking the run interrupted."""
        self.stopping = True
        if not self.lockstep and self.t0 is not None and self.tr is not None:
            try:
                self.estop()
                time.sleep(0.05)  # a few steps in hold before the loops stop
            except Exception:  # noqa: BLE001 - the stop must happen anyway
                pass
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)

    # ------------------------------------------------------------------ clock
    def run_clock(self) -> None:
        """Drive the run to its end: the lockstep clock, or START and the real-time wait. A
        lost node that the run cannot go on without (:meth:`_check_alive`), or a clock that
        times out, ends it at once with a ``failed`` health entry and a safe stop."""
        from smms.live.coordinator import LockstepTimeout, Refused

        t_start = time.monotonic()
        ids = self.node_ids()
        try:
            if self.lockstep:
                coord = pausable_coordinator(self.resumed, self.tr, self.keys, self.key,
                                             ids + self.extra, timeout=self.timeout,
                                             settle=0.3, check=self._check_alive,
                                             fingerprint=self.fingerprint,
                                             names=self.node_names())
                self.coordinator = coord
                self.lockstep_stats = coord.run(lockstep_steps(self.sc.n_steps))
            else:
                self.start_realtime()
                self.finish_realtime()
        except (NodeLost, LockstepTimeout, Refused) as exc:
            if not isinstance(exc, NodeLost):
                self.failed = str(exc)
                refused = isinstance(exc, Refused)
                who = str(exc).split()[1] if refused else "coordinator"
                self.health.append(entry("refused" if refused else "timeout", who,
                                         self.run_time(), str(exc), "failed"))
                sys.stderr.write(f"smms live: {exc}\n")
            self.safe_stop()
        self.wall_time = time.monotonic() - t_start

    def start_realtime(self) -> float:
        """Wait for every node's HELLO and publish START; returns the epoch t0."""
        from smms.live.coordinator import announce_start

        self.t0 = announce_start(self.tr, self.keys, self.key, self.node_ids(),
                                 timeout=self.timeout, check=self._check_alive,
                                 fingerprint=self.fingerprint, names=self.node_names())
        sys.stderr.write(f"smms live: started (t0 = {self.t0:.3f})\n")
        sys.stderr.flush()
        return self.t0

    def finish_realtime(self) -> None:
        """Sleep until the run's end (t0 + duration + the time paused), checking the node
        processes every :data:`SUPERVISE_S` (:meth:`_check_alive` raises :class:`NodeLost`
        when the run cannot go on)."""
        end = self.t0 + self.sc.duration
        while not self.resumed.is_set() or time.time() < end + self.paused_total():
            self._check_alive()
            time.sleep(min(SUPERVISE_S, max(end + self.paused_total() - time.time(), 0.01)))
        self.wall_time = self.sc.duration + self.paused_total()

    def wait(self, timeout: float | None = None) -> None:
        """Wait for every node to exit (bounded); a node that does not is stopped."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        if self.interrupted:  # Ctrl-C / SIGTERM: the nodes stop at once (close kills the rest)
            deadline = min(deadline, self._interrupt_t + GRACE_S)
        for p in self.procs.values():
            try:
                p.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                pass
        self.close()

    def interrupt(self) -> None:
        """Ctrl-C: SIGINT to every node (they flush their recordings and reports); every
        later wait ends ``GRACE_S`` after the first call."""
        if not self.interrupted:
            self._interrupt_t = time.monotonic()
        self.interrupted = True
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)

    def close(self) -> None:
        """Stop every process still running (SIGINT, then SIGKILL after 10 s; ``GRACE_S`` after
        a Ctrl-C or SIGTERM: a node still starting has nothing to lose), close the session
        and delete the key file (idempotent)."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = (self._interrupt_t + GRACE_S) if self.interrupted else \
            time.monotonic() + 10.0
        self._repeat_sigint_to_forks(deadline)
        for p in self.procs.values():
            try:
                p.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        self._ops_stop.set()
        if self._ops_thread is not None:
            self._ops_thread.join(2.0)
        if self.clock_server is not None:
            self.clock_server.close()
            self.clock_server = None
        if self.tr is not None:
            self.tr.close()
            self.tr = None
        shutil.rmtree(self._keydir, ignore_errors=True)

    def _repeat_sigint_to_forks(self, deadline: float) -> None:
        """Until ``deadline``, SIGINT again every :data:`RESIGNAL_S` to the forked nodes still
        running. A fork ignores SIGINT until multiprocessing restores its handlers, just before
        the node's own code runs (the server's disposition: it protects itself from Ctrl-C); a
        SIGINT that lands there is lost, and the node ran on to the SIGKILL 10 s later (seen
        when a run was stopped right after its nodes were forked). A node that got the first
        SIGINT only sees the repeats as the stop it is already doing."""
        from smms.live.launch import ForkedProcess

        forks = [p for p in self.procs.values() if isinstance(p, ForkedProcess)]
        while True:
            running = [p for p in forks if p.poll() is None]
            left = deadline - time.monotonic()
            if not running or left <= 0:
                return
            try:
                running[0].wait(min(RESIGNAL_S, left))
            except subprocess.TimeoutExpired:
                for p in running:
                    p.send_signal(signal.SIGINT)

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
                            key_fingerprint=self.key.fingerprint(), nodes_dir=self.nodes_dir,
                            health=self.health, max_miss=self.max_miss,
                            expected=list(self.specs))
        res.summary["startup_s"] = self.startup_s
        cmds = res.summary["live"]["commands"]
        cmds["coordinator"] = self.ops.report() if self.ops is not None else None
        cmds["total"] = merge_command_reports([*cmds["nodes"].values(), cmds["coordinator"]])
        res.summary["live"]["paused"] = {"pauses": self.pause.pauses,
                                         "seconds": self.paused_total()}
        return res


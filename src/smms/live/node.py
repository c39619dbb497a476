r"""The node base of the live runtime: what every node process shares — its spec, session,
keys, clocks (lockstep phases or the real-time loop), channel counters, recordings and the
end-of-run report (``<node>.json``). The roles are in :mod:`smms.live.nodes`.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from smms.exitcodes import (
    EXIT_DIVERGED,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
)
from smms.live.clocksync import run_fingerprint, skewed_wall
from smms.live.counters import Channels
from smms.live.journal import CHECKPOINT_S, NodeReport, journal_lines, read_reports  # noqa: F401 - re-exported
from smms.live.messages import (
    Kind,
    Message,
    Receiver,
    Reject,
    Sender,
    SessionKey,
)
from smms.live.spec import (  # noqa: F401 - re-exported (smms.live.node is their old home)
    ROLES,
    NodeSpec,
    load_spec_scenario,
    lockstep_steps,
    node_id,
    node_name,
)
from smms.live.status import StatusPublisher
from smms.live.transport import Keys, Transport, TransportConfig

LINGER = 0.3  # s a real-time node stays subscribed after its last step
LATE_JOIN_GRACE = 5.0  # s after its run's end a node still waiting for its links gives up


class Diverged(RuntimeError):
    """An agent's state left ``limits.divergence``."""


class Node:
    """Shared machinery of a node process: session, keys, clocks, recording, report.

    Subclasses implement :meth:`init_phase`, :meth:`delivery` and :meth:`compute`; each
    returns the deliveries it published (lockstep balance).
    """

    def __init__(self, spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> None:
        self.spec = spec
        self.key = key
        self.sc = load_spec_scenario(spec)
        self.keys = Keys(spec.run)
        from dataclasses import replace

        if spec.lockstep:  # the lockstep clock counts every delivery: nothing may be dropped
            transport = replace(transport, data_qos="reliable")
        # no wait in open: run() waits for every link before the node's first message
        self.tr = Transport(replace(transport, open_wait_ms=0))
        self.id = node_id(spec.role, spec.slaves)
        self.dt = self.sc.dt
        self.n_steps = self.sc.n_steps
        self.t0 = spec.t0
        self.stop_event = threading.Event()
        self.clock_offset = 0.0  # coordinator − own clock (sync_clock), seconds
        self.clock: dict[str, Any] | None = None
        self.fingerprint = run_fingerprint(self.sc)
        self.channels = Channels()
        self.lockstep_node = None
        self.loop = None
        self.loop_stats: dict | None = None
        self.status = "ok"
        self.stop_signal: int | None = None  # the signal that stopped it (run_node)
        self.error: str | None = None
        self.steps_done = 0
        self.start_step = 0
        self.vtime = 0.0  # virtual time (lockstep)
        self.ops = None  # the console's commands (CommandInbox), once linked
        self.paused = False  # real time: the console's pause holds the node
        self.paused_s = float(spec.paused_s)  # seconds paused so far (real time)
        self.pauses = 0
        self._pause_t = 0.0
        self._step_cmds: tuple[str, ...] = ()  # commands applied at the loop's ticks
        self._last_tick = -1  # the loop's last k (a jump: steps skipped after a stall)
        self._loop_done = threading.Event()
        self.receiver = Receiver(key, max_age=None if spec.lockstep else spec.max_age,
                                 clock=self.now)
        self.sender = Sender(key, self.id, clock=self.now)
        self._pubs: dict[str, Any] = {}
        self._fanout: dict[str, int] = {}
        self.recorders: dict[str, Any] = {}
        self.health: list[dict[str, Any]] = []  # this node's entries (docs/live.md, Health)
        self._journal_at: dict[tuple[str, str], int] = {}
        self._ckpt_lock = threading.Lock()
        self._final = False
        spec.out.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ time and io
    def now(self) -> float:
        """Run time: virtual in lockstep, wall − t0 in real time (0 before the start)."""
        if self.spec.lockstep:
            return self.vtime
        return self.wall() - self.t0 if self.t0 is not None else 0.0

    def wall(self) -> float:
        """The coordinator's wall clock as this node estimates it: its own (with the test
        hook's skew, :func:`smms.live.clocksync.skewed_wall`) plus the offset measured at
        HELLO (:meth:`sync_clock`)."""
        return skewed_wall() + self.clock_offset

    def sync_clock(self) -> None:
        """Real time: estimate this node's clock offset to the coordinator (min-RTT probes,
        :func:`smms.live.clocksync.estimate_offset`) and run on the coordinator's clock from
        now on; an offset beyond the staleness bound is a ``clock_offset`` health entry."""
        from smms.live.clocksync import estimate_offset

        est = estimate_offset(self.tr, self.keys, self.key, self.id, wall=skewed_wall)
        if est is None:
            self.clock = {"offset": None, "rtt": None, "samples": 0,
                          "note": "no answer from the coordinator: own clock used"}
            return
        self.clock_offset = float(est["offset"])
        self.clock = est
        if abs(self.clock_offset) > self.spec.max_age:
            self.note_health("clock_offset", f"clock {self.clock_offset:+.3f} s from the "
                             f"coordinator's (RTT {est['rtt'] * 1e3:.1f} ms): beyond the "
                             f"staleness bound {self.spec.max_age:g} s; corrected, but check "
                             f"the machine's time synchronisation", offset=self.clock_offset)

    def recorder(self, name: str, state_fields: dict[str, int] | None = None):
        if not self.spec.record:
            return None
        from smms.live.recording import Recorder

        stem = name + (f".{self.spec.tag}" if self.spec.tag else "")
        if self.spec.record_format == "ros2":
            from smms.live.ros2 import joint_names
            from smms.live.ros2_bag import Ros2Recorder

            rec = Ros2Recorder(self.spec.out / f"{stem}.mcap", name, state_fields=state_fields,
                               epoch=self.spec.record_epoch, joint_names=joint_names(self.sc))
        else:
            rec = Recorder(self.spec.out / f"{stem}.mcap", name, state_fields=state_fields,
                           log_dt=None)
        self.recorders[name] = rec
        return rec

    def publisher(self, key: str, fanout: int):
        self._pubs[key] = self.tr.raw_publisher(key)
        self._fanout[key] = int(fanout)

    def send(self, key: str, kind: Kind, x=None, *, t_send: float, rec=(), **fields) -> tuple[
            Message, int]:
        """Encode, publish, count and record one message; returns it and its deliveries."""
        msg, data = self.sender.encode(kind, x, t_send=t_send, channel=key, **fields)
        self._pubs[key].put(data)
        self.channels.sent(key)
        for r in rec:
            if r is not None:
                r.message("tx", self.now(), key, msg)
        return msg, self._fanout[key]

    def subscribe(self, key: str, handler, recs=()) -> None:
        """Data subscriber: accepted messages to ``handler(msg, key)``; every packet counted
        for the lockstep balance, rejected ones recorded as drops."""

        def on_msg(msg: Message, k: str) -> None:
            t = self.now()
            self.channels.received(k, t - msg.t_send)
            for r in recs:
                if r is not None:
                    r.message("rx", t, k, msg, latency=t - msg.t_send)
            handler(msg, k)
            if self.lockstep_node is not None:
                self.lockstep_node.note_received()

        def on_reject(reason: Reject, k: str) -> None:
            self.channels.rejected(k, reason.value)
            for r in recs:
                if r is not None:
                    r.drop(self.now(), k, reason.value)
            # a misrouted packet is never one of the run's deliveries (the netem signs what
            # it forwards for the key it forwards to), so it stays out of the lockstep balance
            if self.lockstep_node is not None and reason is not Reject.MISROUTED:
                self.lockstep_node.note_received()

        self.tr.subscriber(key, self.receiver, callback=on_msg, on_reject=on_reject)

    # ------------------------------------------------------------------ phases
    def init_phase(self) -> int:
        return 0

    def delivery(self, n: int) -> int:
        return 0

    def compute(self, n: int) -> int:
        return 0

    def on_lockstep(self, k: int) -> int:
        """One lockstep step (module docstring's phase map); the console's commands are
        applied first, at the step boundary."""
        if self.stop_event.is_set():
            return 0
        self.apply_commands()
        try:
            if k == 0:
                self.vtime = 0.0
                return self.init_phase()
            n, phase = divmod(k - 1, 2)
            if phase == 0:
                self.vtime = n * self.dt
                return self.delivery(n)
            self.vtime = (n + 1) * self.dt  # what the step computes is at its end
            out = self.compute(n)
            self.steps_done = n + 1
            return out
        except Diverged as exc:
            self.status, self.error = "diverged", str(exc)
            self.stop_event.set()
            return 0

    def realtime_step(self, n: int) -> None:
        """Base step ``n`` in real time: its delivery phase, then its compute phase."""
        try:
            self.delivery(n)
            if n < self.n_steps:
                self.compute(n)
                self.steps_done = n + 1
        except Diverged as exc:
            self.status, self.error = "diverged", str(exc)
            self.stop_event.set()
            if self.loop is not None:
                self.loop.stop()

    def _tick(self, k: int, _t: float) -> None:
        """One tick of the real-time loop: the console's commands at the step boundary (all
        but ``pause``, which :meth:`_watch_pause` applies), then base step start + k."""
        if k > self._last_tick + 1 and self._last_tick >= 0:
            try:
                self.skip_steps(self.start_step + self._last_tick + 1, self.start_step + k)
            except Diverged as exc:
                self.status, self.error = "diverged", str(exc)
                self.stop_event.set()
                self.loop.stop()
                return
        self._last_tick = k
        if self.ops is not None:
            self.ops.apply(only=self._step_cmds)
        self.realtime_step(self.start_step + k)

    def skip_steps(self, first: int, stop: int) -> None:
        """Steps ``first`` … ``stop`` − 1 that the loop skipped after a stall
        (``catch_up = "skip"``): nothing for a node without a plant (the gateway performs no
        instant for them, the netem is event-driven)."""

    def _watch_pause(self) -> None:
        """Real time: apply ``pause`` commands as they come (every 10 ms), also while the
        loop is paused. :meth:`RealtimeLoop.pause` returns once the step in progress has
        returned, so a pause still lands at a step boundary."""
        while self.ops is not None and not self.stop_event.wait(0.01) and \
                not self._loop_done.is_set():
            self.ops.apply(only=("pause",))

    # ------------------------------------------------------------------ commands
    def command_handlers(self) -> dict[str, Any]:
        """The console commands this node consumes (docs/console.md): ``record`` and
        ``pause`` (real time: the node holds its loop; lockstep: the coordinator holds the
        clock, the node only stops counting its no-step timeout)."""
        return {"record": self._cmd_record, "pause": self._cmd_pause}

    def apply_commands(self) -> int:
        """Apply the queued console commands (call at a step boundary only)."""
        return self.ops.apply() if self.ops is not None else 0

    def _cmd_record(self, c: dict[str, Any]) -> str | None:
        if not self.recorders:
            return "no_recorder"  # --no-record: nothing to start
        for r in self.recorders.values():
            r.recording = bool(c["recording"])
        return None

    def _cmd_pause(self, c: dict[str, Any]) -> str | None:
        from smms.live.operator import IGNORED

        p = bool(c["paused"])
        if p == self.paused:
            return IGNORED
        if p:
            if self.loop is not None:  # no step after the one in progress, torques held
                self.loop.pause()
            self._pause_t = time.monotonic()
            self.pauses += 1
        else:
            d = time.monotonic() - self._pause_t
            self.paused_s += d
            self.on_resume(d)
        self.paused = p
        if not p and self.loop is not None:
            self.loop.resume()  # no catch-up burst: the schedule restarts from now
        return None

    def paused_total(self) -> float:
        """Seconds paused so far, the current pause included."""
        return self.paused_s + (time.monotonic() - self._pause_t if self.paused else 0.0)

    def on_resume(self, duration: float) -> None:
        """Hook: the run resumes after ``duration`` s of pause (real time)."""

    # ------------------------------------------------------------------ run
    def _watch_parent(self) -> None:
        ppid = os.getppid()
        while not self.stop_event.wait(0.5):
            if os.getppid() != ppid:  # the launcher died: never outlive it
                self.stop()
                return

    def stop(self) -> None:
        """Stop the run cleanly (signal handlers call this)."""
        self.stop_event.set()
        if self.loop is not None:
            self.loop.stop()
        if self.lockstep_node is not None:
            self.lockstep_node.stopped.set()

    def note_health(self, kind: str, detail: str, severity: str = "degraded",
                    **extra: Any) -> None:
        """A health entry of this node (run time t; merged into the run's ``health``)."""
        self.health.append({"kind": kind, "node": self.spec.file_stem, "t": self.now(),
                            "severity": severity, "detail": detail, **extra})

    def _checkpoints(self) -> None:
        """Every :data:`CHECKPOINT_S`: MCAP chunks flushed to disk, the report rewritten
        (``running: true``, growing lists appended to the journal) — so a SIGKILL loses at
        most about the last second."""
        while not self._final:
            try:
                self.checkpoint()
            except Exception as exc:  # noqa: BLE001 - a checkpoint never stops the node
                self.error = self.error or f"checkpoint: {type(exc).__name__}: {exc}"
            if self.stop_event.wait(CHECKPOINT_S):
                return

    def checkpoint(self) -> None:
        """One checkpoint (see :meth:`_checkpoints`)."""
        for r in list(self.recorders.values()):
            flush = getattr(r, "flush", None)  # a ROS 2 bag recorder has none
            if flush is not None:
                flush()
        with self._ckpt_lock:
            if self._final:
                return
            for _ in range(3):  # a dict that another thread grows: try again
                try:
                    rep = self.report(checkpoint=True)
                    break
                except RuntimeError:
                    continue
            else:
                return
            self.journal_binary(rep)
            lines = journal_lines(rep, self._journal_at, self.now())
            if lines:
                with open(self.spec.out / f"{self.spec.file_stem}.journal", "a") as fh:
                    fh.write("\n".join(lines) + "\n")
            self._write_report(rep)

    def journal_binary(self, rep: dict[str, Any]) -> None:
        """Hook of a checkpoint: append the new bulk float rows to binary journal files and
        say so in ``rep["binary_journal"]`` (:func:`smms.live.journal.replay_binary`)."""

    def binary_path(self, field: str) -> Path:
        """This node's binary journal file of ``field``."""
        return self.spec.out / f"{self.spec.file_stem}.{field}.f64"

    def _write_report(self, rep: dict[str, Any]) -> None:
        path = self.spec.out / f"{self.spec.file_stem}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(_json_safe(rep), allow_nan=False))
        os.replace(tmp, path)

    def run(self) -> int:
        """Run the node to its end (or a stop); writes the report. Returns an exit code."""
        threading.Thread(target=self._watch_parent, daemon=True).start()
        threading.Thread(target=self._checkpoints, name="checkpoint", daemon=True).start()
        try:
            # HELLO only once linked to every endpoint it connects to (a full mesh on one
            # machine; the router(s) across machines), so no first message is lost
            want = len(self.tr.config.connect)
            deadline = time.monotonic() + self.spec.timeout
            said = time.monotonic()
            while not self.tr.wait_linked(want, 0.2):  # a stop (Ctrl-C) ends the wait
                if self.stop_event.is_set():
                    self.status = "interrupted"
                    return self.exit_code()
                if time.monotonic() - said >= 5.0:  # the wait, in its log
                    said = time.monotonic()
                    sys.stderr.write(f"smms node {self.spec.name}: linked to "
                                     f"{self.tr.linked()} of {want} endpoints, waiting\n")
                    sys.stderr.flush()
                if self._run_over():
                    raise RuntimeError(
                        f"the run (t0 = {self.t0:.3f}, {self.sc.duration:g} s) ended before "
                        f"this node linked ({self.tr.linked()} of {want} endpoints): it "
                        f"started too late to join")
                if time.monotonic() >= deadline:
                    raise TimeoutError(f"--connect: linked to {self.tr.linked()} of {want} "
                                       f"endpoints after {self.spec.timeout} s")
            self.on_linked()
            if self.spec.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        except Exception as exc:  # noqa: BLE001 - reported, then re-raised as exit code
            self.status, self.error = "error", f"{type(exc).__name__}: {exc}"
        finally:
            self.finish()
        return self.exit_code()

    def _run_over(self) -> bool:
        """A real-time node given its run's epoch (a restart, ``--t0``) that is still waiting
        for its links after the run's end (plus :data:`LATE_JOIN_GRACE` s for pauses it
        could not hear): the peers it waits for are gone."""
        if self.spec.lockstep or self.t0 is None:
            return False
        end = self.t0 + self.paused_s + float(self.sc.duration) + LATE_JOIN_GRACE
        return self.wall() > end

    def exit_code(self) -> int:
        """The process's exit code for its status, as ``smms run`` / ``smms live`` give
        theirs: 0 ok, 3 diverged, 130 interrupted (143 when a SIGTERM stopped it), 1 an
        error."""
        if self.status == "interrupted":
            return EXIT_TERMINATED if self.stop_signal == signal.SIGTERM else EXIT_INTERRUPTED
        return {"ok": EXIT_OK, "diverged": EXIT_DIVERGED}.get(self.status, EXIT_ERROR)

    def on_linked(self) -> None:
        """The node is linked to its peers: subscribe to the console's commands it handles
        (declared now, so that the subscriptions propagate)."""
        from smms.live.operator import CommandInbox

        handlers = self.command_handlers()
        if handlers:
            desc = getattr(self.sc.model, "desc", None)  # a serial chain: its joint limits
            self.ops = CommandInbox(self.key, handlers, n=self.sc.n, N=self.sc.N,
                                    clock=self.now, name=self.spec.name,
                                    limits=None if desc is None else (desc.lower, desc.upper))
            self.ops.subscribe(self.tr, self.spec.run)
            self._step_cmds = tuple(c for c in handlers if c != "pause")

    def _run_lockstep(self) -> None:
        from smms.live.coordinator import LockstepNode

        self.lockstep_node = LockstepNode(self.tr, self.keys, self.key, self.id,
                                          self.on_lockstep, fingerprint=self.fingerprint)
        self.lockstep_node.start()
        self.watch_lockstep(self.lockstep_node)
        if self.stop_event.is_set() and self.status == "ok":
            self.status = "interrupted"
        self.lockstep_node.join(2.0)

    def watch_lockstep(self, node: Any) -> None:
        """Wait for a :class:`smms.live.coordinator.LockstepNode` to stop; raise its error, or a
        TimeoutError after ``timeout`` s without a step — not counting a console pause
        (``pause`` commands are applied here every 0.2 s; in lockstep they hold nothing)."""
        last, last_t = -2, time.monotonic()
        while not node.stopped.wait(0.2):
            if self.stop_event.is_set():  # a stop that came before the lockstep node existed
                node.stopped.set()
                break
            if node.error is not None:
                raise node.error
            if self.ops is not None:
                self.ops.apply(only=("pause",))
            if node.done_step != last or self.paused:
                last, last_t = node.done_step, time.monotonic()
            elif time.monotonic() - last_t > self.spec.timeout:
                raise TimeoutError(f"lockstep: no step for {self.spec.timeout} s "
                                   f"(last step {last}); is the coordinator running?")

    def _run_realtime(self) -> None:
        from smms.live.coordinator import await_start

        self.sync_clock()
        if self.t0 is None:
            t0 = await_start(self.tr, self.keys, self.key, self.id, timeout=self.spec.timeout,
                             stop=self.stop_event, fingerprint=self.fingerprint)
            if t0 is None:
                if self.stop_event.is_set():
                    self.status = "interrupted"
                    return
                raise TimeoutError(f"real time: no START within {self.spec.timeout} s")
            self.t0 = t0
        for r in self.recorders.values():
            if hasattr(r, "epoch"):  # a ROS 2 bag: log times in epoch time from t0
                r.epoch = self.t0
        self.start_step = max(0, math.ceil((self.wall() - self.t0 - self.paused_s) / self.dt
                                           - 1e-9))
        self.run_wall(self.start_step)

    def join_phase(self, n: int) -> None:
        """A node that joins a running run at step ``n`` (default: as at t = 0)."""
        self.init_phase()

    def run_wall(self, start: int) -> None:
        from smms.live.clock import RealtimeLoop

        due = self.t0 + self.paused_s + start * self.dt
        while self.wall() < due - 0.002 and not self.stop_event.is_set():
            time.sleep(min(0.05, max(due - self.wall() - 0.002, 0.0)))
        if self.stop_event.is_set():
            self.status = "interrupted"
            return
        if start == 0:  # t = 0 happens at t0, not when START arrived
            self.init_phase()
        else:
            self.join_phase(start)
        spec = self.spec
        self.loop = RealtimeLoop(self.dt, self._tick, priority=spec.rt_priority or None,
                                 others_priority=spec.rt_others_priority or None,
                                 catch_up=spec.catch_up)
        if self.stop_event.is_set():  # a stop that came before the loop existed
            self.loop.stop()
        watcher = threading.Thread(target=self._watch_pause, name="pause", daemon=True)
        watcher.start()
        status = StatusPublisher(self.tr, self.spec.run, self.spec.file_stem, self.key,
                                 self.loop).start()
        try:
            st = self.loop.run(self.n_steps + 1 - start)
        finally:
            self._loop_done.set()
            watcher.join(1.0)
            status.close()
        self.loop_stats = st.as_dict()
        self.stop_event.wait(LINGER)  # late packets of the others are still counted
        if self.stop_event.is_set() and self.status == "ok":
            self.status = "interrupted"

    # ------------------------------------------------------------------ report
    def report(self, checkpoint: bool = False) -> dict[str, Any]:
        """The node's report (``checkpoint``: while it runs, cheap fields only)."""
        from smms import __version__

        loop = self.loop_stats
        if loop is None and self.loop is not None:
            steps, misses, skipped = self.loop.progress()
            loop = {"steps": steps, "deadline_misses": misses, "skipped": skipped,
                    "running": True}
        return {"role": self.spec.role, "name": self.spec.name, "tag": self.spec.tag,
                "pid": os.getpid(), "lockstep": self.spec.lockstep, "status": self.status,
                "running": False, "scenario": self.spec.scenario,
                "overrides": list(self.spec.overrides), "version": __version__,
                "health": list(self.health), "clock": self.clock,
                "fingerprint": f"{self.fingerprint:016x}",
                "error": self.error, "steps": self.steps_done, "start_step": self.start_step,
                "slaves": list(self.spec.slaves), "loop": loop,
                "channels": self.channels.report(latency=not checkpoint),
                "receiver": self.receiver.stats(),
                "key_fingerprint": self.key.fingerprint(),
                "mcap": {n: str(r.path) for n, r in self.recorders.items()},
                "commands": self.ops.report() if self.ops is not None else None,
                "pauses": self.pauses, "paused_s": self.paused_total()}

    def finish(self) -> None:
        """Close the recordings and write ``<node>.json`` (atomically; the journal of the
        checkpoints is then removed); close the session."""
        with self._ckpt_lock:
            self._final = True
        for r in self.recorders.values():
            try:
                r.close()
            except Exception:  # noqa: BLE001 - a recording must not hide the report
                pass
        rep = self.report()
        for name, r in self.recorders.items():
            rep.setdefault("mcap_counts", {})[name] = dict(r.counts)
        self._write_report(rep)
        (self.spec.out / f"{self.spec.file_stem}.journal").unlink(missing_ok=True)
        for p in self.spec.out.glob(f"{self.spec.file_stem}.*.f64"):
            p.unlink(missing_ok=True)
        try:
            self.tr.close()
        except Exception:  # noqa: BLE001
            pass


def _json_safe(obj):
    from smms.result import json_safe

    return json_safe(obj)

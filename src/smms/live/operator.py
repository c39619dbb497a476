r"""The console's commands as the live processes consume them (docs/console.md, "Command
protocol (for the nodes)").

A :class:`CommandInbox` subscribes to ``smms/<run>/ctl/op/<cmd>`` for the commands one process
handles, authenticates and validates each packet on arrival (Zenoh's thread) with one
:class:`smms.console.commands.CommandReceiver` per command, queues the accepted ones, and
applies them when its owner calls :meth:`CommandInbox.apply` — at a step boundary, never
inside a step. A handler returns ``None`` (applied), :data:`IGNORED` (nothing for this
process, e.g. ``c_s`` at the master) or a refusal reason; the inbox counts every outcome by
command and reason and keeps a short log, which the process puts in its end-of-run report.

===========  ==========================  ================================================
cmd          consumer                    applied as
===========  ==========================  ================================================
target       master node                 :meth:`AgentKernels.set_operator_target`
network      netem node                  :func:`smms.live.netem.rescale_delay`, new loss
trigger      master and slave nodes      :meth:`AgentKernels.set_trigger` (σ < κ checked)
protocol     gateway node                :meth:`smms.live.gateway.Gateway.set_protocol`
slave        coordinator                 :meth:`smms.live.run.LiveRun.kill` / ``restart``
pause        coordinator (lockstep);     no STEP while paused (lockstep); the nodes hold
             every node (real time)      their torques and stop stepping (real time)
record       every node                  :attr:`smms.live.recording.Recorder.recording`
===========  ==========================  ================================================
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

IGNORED = "ignored"  # a handler's answer when the command holds nothing for this process
LOG_MAX = 200  # entries of the per-process command log kept for the report

Handler = Callable[[dict[str, Any]], str | None]


class CommandInbox:
    """Authenticated console commands of one process, queued until a step boundary.

    Parameters
    ----------
    key : SessionKey
        The run's session key.
    handlers : dict
        ``{cmd: handler}``; ``handler(cmd_dict)`` returns None (applied), :data:`IGNORED` or
        a refusal reason (a short identifier such as ``sigma_ge_kappa``).
    n, N : int, optional
        Joints per agent and number of slaves (validation of ``target.q``, ``slave.slave``).
    clock : callable, optional
        Run time for the log entries (default: wall clock).
    name : str
        The process's name, for the refusal lines on stderr (the node's log).
    """

    def __init__(self, key: Any, handlers: dict[str, Handler], *, n: int | None = None,
                 N: int | None = None, clock: Callable[[], float] = time.time,  # noqa: N803
                 name: str = "node", limits: tuple[Any, Any] | None = None) -> None:
        from smms.console.commands import COMMANDS, CommandReceiver, CommandReplay

        bad = sorted(set(handlers) - set(COMMANDS))
        if bad:
            raise ValueError(f"command inbox: unknown command(s) {bad} "
                             f"(allowed: {', '.join(COMMANDS)})")
        self.handlers = dict(handlers)
        # one receiver per command key (its counters), each bound to its command, and one
        # replay window per console shared by all: a command replayed on any key is refused
        self.replay = CommandReplay()
        self.receivers = {c: CommandReceiver(key, n=n, N=N, cmd=c, replay=self.replay,
                                             limits=limits) for c in self.handlers}
        self.clock = clock
        self.name = name
        self._lock = threading.Lock()
        self._queue: list[dict[str, Any]] = []
        self.applied: dict[str, int] = {}
        self.ignored: dict[str, int] = {}
        self.refused: dict[str, dict[str, int]] = {}
        self.log: list[dict[str, Any]] = []
        self._subs: list[Any] = []

    # ------------------------------------------------------------------ arrival
    def subscribe(self, transport: Any, run: str) -> None:
        """Subscribe to every handled command's key on ``transport``."""
        from smms.console.commands import command_key

        for cmd in self.handlers:
            self._subs.append(transport.subscribe_raw(
                command_key(run, cmd), lambda data, c=cmd: self.on_packet(c, data)))

    def on_packet(self, cmd: str, data: bytes) -> None:
        """A packet on ``ctl/op/<cmd>``: authenticate and validate, then queue or refuse."""
        rx = self.receivers[cmd]
        out = rx.accept(data)
        if isinstance(out, str):
            self.refuse(cmd, out, rx.last_error if out == "invalid" else "")
            return
        with self._lock:
            self._queue.append(out)

    def pending(self) -> int:
        """Commands queued for the next :meth:`apply`."""
        with self._lock:
            return len(self._queue)

    # ------------------------------------------------------------------ step boundary
    def apply(self, only: Iterable[str] | None = None) -> int:
        """Apply the queued commands in arrival order (``only``: just these commands, the
        others stay queued); returns how many were applied."""
        keep = None if only is None else set(only)
        with self._lock:
            if keep is None:
                todo, self._queue = self._queue, []
            else:
                todo = [c for c in self._queue if c["cmd"] in keep]
                self._queue = [c for c in self._queue if c["cmd"] not in keep]
        done = 0
        for c in todo:
            try:
                why = self.handlers[c["cmd"]](c)
            except ValueError as exc:  # a value the handler cannot take (names the field)
                self.refuse(c["cmd"], "invalid", str(exc))
                continue
            except Exception as exc:  # noqa: BLE001 - a command never ends the run
                self.refuse(c["cmd"], "error", f"{type(exc).__name__}: {exc}")
                continue
            if why is None:
                done += 1
                self._count(self.applied, c["cmd"])
                self._log(c["cmd"], "applied", _fields(c))
            elif why == IGNORED:
                self._count(self.ignored, c["cmd"])
            else:
                self.refuse(c["cmd"], why, _fields(c))
        return done

    def refuse(self, cmd: str, reason: str, detail: str = "") -> None:
        """Count (and log) a refused command."""
        detail = detail if len(detail) <= 200 else detail[:200] + "…"
        with self._lock:
            r = self.refused.setdefault(cmd, {})
            r[reason] = r.get(reason, 0) + 1
        self._log(cmd, f"refused: {reason}", detail)
        sys.stderr.write(f"smms {self.name}: refused console command {cmd}: {reason}"
                         + (f" ({detail})" if detail else "") + "\n")

    def _count(self, d: dict[str, int], cmd: str) -> None:
        with self._lock:
            d[cmd] = d.get(cmd, 0) + 1

    def _log(self, cmd: str, outcome: str, detail: str) -> None:
        with self._lock:
            if len(self.log) < LOG_MAX:
                self.log.append({"t": float(self.clock()), "cmd": cmd, "outcome": outcome,
                                 "detail": detail})

    def report(self) -> dict[str, Any]:
        """``{"applied": {cmd: n}, "ignored": …, "refused": {cmd: {reason: n}}, "log": […]}``
        (the receivers' refusals — forged, replayed, … — are in ``refused``)."""
        with self._lock:
            return {"applied": dict(self.applied), "ignored": dict(self.ignored),
                    "refused": {c: dict(r) for c, r in self.refused.items()},
                    "log": list(self.log)}

    def close(self) -> None:
        """Undeclare the subscribers."""
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - already closed with the session
                pass
        self._subs.clear()


class PauseState:
    """The console's ``pause`` as a coordinator keeps it (``smms live`` and the
    multi-machine ``smms node coordinator``).

    Attributes
    ----------
    resumed : threading.Event
        Clear while paused (the lockstep gate of :func:`smms.live.run.pausable_coordinator`).
    pauses : int
        Pauses so far.
    """

    def __init__(self) -> None:
        self.resumed = threading.Event()
        self.resumed.set()
        self.pauses = 0
        self._since = 0.0
        self._total = 0.0

    def handle(self, c: dict[str, Any]) -> str | None:
        """A validated ``pause`` command (a :class:`CommandInbox` handler)."""
        if bool(c["paused"]) != self.resumed.is_set():
            return IGNORED
        now = time.monotonic()
        if c["paused"]:
            self._since = now
            self.pauses += 1
            self.resumed.clear()
        else:
            self._total += now - self._since
            self.resumed.set()
        return None

    def total(self) -> float:
        """Seconds paused so far, the current pause included."""
        return self._total + (0.0 if self.resumed.is_set() else time.monotonic() - self._since)


def _fields(c: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in c.items() if k not in ("cmd", "seq", "t")
                     and k != "q") or ""


def merge_command_reports(reports: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Totals of several :meth:`CommandInbox.report` (``applied``/``ignored`` by cmd,
    ``refused`` by cmd and reason)."""
    out: dict[str, Any] = {"applied": {}, "ignored": {}, "refused": {}}
    for r in reports:
        if not r:
            continue
        for part in ("applied", "ignored"):
            for c, v in r.get(part, {}).items():
                out[part][c] = out[part].get(c, 0) + v
        for c, rs in r.get("refused", {}).items():
            d = out["refused"].setdefault(c, {})
            for why, v in rs.items():
                d[why] = d.get(why, 0) + v
    return out

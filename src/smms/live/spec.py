"""What one node process runs (:class:`NodeSpec`), and the names and ids of the nodes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from smms.live.messages import SENDER_GATEWAY, SENDER_NETEM

ROLES = ("master", "slave", "gateway", "netem")


def lockstep_steps(n_steps: int) -> int:
    """Lockstep steps of a run of ``n_steps`` base steps (module docstring)."""
    return 2 + 2 * int(n_steps)


def node_name(role: str, slaves: Sequence[int] = ()) -> str:
    """``master``, ``gateway``, ``netem``, ``slave<i>`` (or ``slave<i>-<j>`` for a group)."""
    if role != "slave":
        return role
    s = sorted(slaves)
    return f"slave{s[0]}" if len(s) == 1 else f"slave{s[0]}-{s[-1]}"


def node_id(role: str, slaves: Sequence[int] = ()) -> int:
    """The sender id of a node: master 0, a slave process its first slave i, gateway and
    netem their service ids."""
    return {"master": 0, "gateway": SENDER_GATEWAY, "netem": SENDER_NETEM}.get(
        role, min(slaves) if slaves else -1)


@dataclass
class NodeSpec:
    """What one node process runs.

    Attributes
    ----------
    role : str
        ``master``, ``slave``, ``gateway`` or ``netem``.
    scenario : str
        Preset name or TOML path (every node loads the same scenario the same way).
    overrides : list of str
        ``--set KEY=VALUE`` overrides.
    run : str
        Run name (the key expressions' ``<run>``).
    out : Path
        Directory for this node's ``.mcap`` and ``.json``.
    slaves : tuple of int
        1-based slaves of a slave process.
    slave_processes : int
        Number of slave processes (the fanout of the keys slaves subscribe to, for lockstep).
    lockstep : bool
    t0 : float, optional
        Real-time epoch (wall clock) for a node that joins a running run (a restarted slave);
        otherwise the node waits for ``START``.
    absent_after : float
        Gateway: seconds without a report before a slave is absent (real time).
    max_age : float
        Real time: messages older than this (run time) are ``stale``.
    tag : str
        Suffix of the output files (a restarted incarnation: ``r1``).
    record : bool
        Write MCAP.
    timeout : float
        Seconds a node waits for the clock before it gives up.
    paused_s : float
        Real time: seconds the run has been paused before this node joins (a restarted
        incarnation starts at step (wall − t0 − paused_s)/dt, where the others are).
    rt_priority, rt_others_priority : int
        Real time: SCHED_FIFO priorities of the control loop's thread and of the process's
        other threads while it runs (0: normal scheduling); refused ones are reported in
        the loop's ``measures`` (:class:`smms.live.clock.RealtimeLoop`, docs/realtime.md).
    ros2, ros2_max_force, ros2_watchdog : bool, float, float
        Robot nodes: publish the joint states for a ROS 2 bridge, and (master) take the
        operator force from it, clipped to ±``ros2_max_force``, zeroed after
        ``ros2_watchdog`` s without a packet (:mod:`smms.live.ros2_link`).
    record_format : str
        ``json`` (:mod:`smms.live.recording`) or ``ros2`` (ROS 2 bags, :mod:`smms.live.ros2_bag`).
    record_epoch : float, optional
        ``ros2`` bags: epoch of run time 0 in lockstep (real time uses the START epoch t0).
    catch_up : {"skip", "burst"}
        Real time: what a loop that fell behind does. ``skip`` (default): the missed steps
        are integrated silently (the plant and the controller's own updates; no message, no
        communication trigger; :meth:`Node.skip_steps`), counted as ``skipped``, and the
        loop goes on with the step that is due — never a burst of messages.
        ``burst``: every step runs, back to back.
    watchdog : float, optional
        Real time, robot nodes: seconds without input before a safe hold (None: the default
        bound :func:`smms.live.robot_nodes.watchdog_bound`; 0: off).
    """

    role: str
    scenario: str
    overrides: list[str]
    run: str
    out: Path
    slaves: tuple[int, ...] = ()
    slave_processes: int = 1
    lockstep: bool = False
    t0: float | None = None
    absent_after: float = 0.1
    max_age: float = 2.0
    tag: str = ""
    record: bool = True
    timeout: float = 60.0
    paused_s: float = 0.0
    rt_priority: int = 10
    rt_others_priority: int = 5
    ros2: bool = False
    ros2_max_force: float = 10.0
    ros2_watchdog: float = 0.1
    record_format: str = "json"
    record_epoch: float | None = None
    catch_up: str = "skip"
    watchdog: float | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"node role {self.role!r}: must be one of {', '.join(ROLES)}")
        if self.role == "slave" and not self.slaves:
            raise ValueError("--slaves: a slave node needs at least one slave index")
        if self.record_format not in ("json", "ros2"):
            raise ValueError(f"--record-format {self.record_format!r}: must be json or ros2")
        self.out = Path(self.out)

    @property
    def name(self) -> str:
        return node_name(self.role, self.slaves)

    @property
    def file_stem(self) -> str:
        return self.name + (f".{self.tag}" if self.tag else "")


def load_spec_scenario(spec: NodeSpec):
    """The node's validated scenario (the same loader as ``smms run``)."""
    from smms.scenario import load_scenario

    return load_scenario(spec.scenario, list(spec.overrides))

"""The argument parsers of ``smms live``, ``smms merge`` and ``smms node``
(:func:`smms.live.cli.add_live_commands` registers them with their commands), and the option
types they share."""

from __future__ import annotations

import argparse

from smms.live.outcome import cmd_merge


def _parse_slaves(text: str) -> tuple[int, ...]:
    """``"1,2"`` or ``"1-3"`` → (1, 2, 3) (:func:`smms.live.options.slaves`)."""
    from smms.live.options import slaves

    return slaves(text)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a number") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be > 0")
    return v


def _int_in(option: str, lo: int, hi: int, what: str):
    """An argparse type: an integer in lo..hi; errors name the option and what it is."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} {text!r}: not an integer") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{option} {v}: must be in {lo}..{hi} ({what})")
        return v
    return parse


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted scenario key (repeatable)")
    p.add_argument("--lockstep", action="store_true",
                   help="virtual clock: reproduces smms run of the same scenario")
    p.add_argument("--absent-after", type=_positive, default=0.1, metavar="S",
                   help="gateway: a slave silent this long is absent (real time; default 0.1)")
    p.add_argument("--timeout", type=_positive, default=60.0, metavar="S",
                   help="longest wait for a node or the clock (default 60)")
    p.add_argument("--no-record", action="store_true", help="write no MCAP recordings")
    p.add_argument("--record-format", choices=("json", "ros2"), default="json",
                   help="MCAP layout: json (JSON schemas, default) or ros2 (ROS 2 bags: "
                        "ros2msg schemas, CDR; docs/ros2.md)")
    p.add_argument("--rt-priority", default=10,
                   type=_int_in("--rt-priority", 0, 99, "a SCHED_FIFO priority; 0: off"),
                   metavar="P",
                   help="real time: SCHED_FIFO priority of each node's control loop (1-99; "
                        "0: normal scheduling; default 10; without the permission the node "
                        "runs normally and its report says so; docs/realtime.md)")
    p.add_argument("--watchdog", type=float, default=None, metavar="S",
                   help="real time: a robot node whose inputs are silent this long enters a "
                        "safe hold (default max(0.5, 5h + the larger delay bound); 0: off)")
    p.add_argument("--catch-up", default="skip", choices=("skip", "burst"),
                   help="real time: a loop that fell behind skips the missed steps (integrated "
                        "silently, no message; default) or runs them back to back (burst)")
    p.add_argument("--rt-others-priority", default=5,
                   type=_int_in("--rt-others-priority", 0, 99,
                                "a SCHED_FIFO priority; 0: off"), metavar="Q",
                   help="real time: SCHED_FIFO priority of the node's other threads (Zenoh, "
                        "callbacks) while the loop runs (0: normal; default 5)")
    p.add_argument("--data-qos", choices=("realtime", "reliable"), default="realtime",
                   help="real time: data keys best effort, dropped on congestion, real-time "
                        "priority (realtime, default) or reliable and blocking (reliable); "
                        "lockstep is always reliable (docs/live.md)")
    p.add_argument("--ros2-max-force", type=_positive, default=10.0, metavar="F",
                   help="with --ros2: the master clips the ROS 2 operator force to ±F per "
                        "joint (default 10)")
    p.add_argument("--ros2-watchdog", type=_positive, default=0.1, metavar="S",
                   help="with --ros2: the master zeroes the operator force after S s "
                        "without a packet (default 0.1)")
    p.add_argument("--ros2-domain", default=None, metavar="ID",
                   help="with --ros2: the DDS domain (default $ROS_DOMAIN_ID, else 0)")


def add_live_parser(subparsers, func) -> None:
    """``smms live``: a whole run as processes on this machine."""
    from smms.live import options as opt
    lv = subparsers.add_parser(
        "live", help="run a scenario as networked processes over Zenoh on this machine")
    lv.add_argument("scenario", nargs="?", default=None, help="preset name or TOML path")
    _common(lv)
    lv.add_argument("--out", default=None, metavar="DIR",
                    help="write the results (as smms run) and nodes/ (MCAP, reports, logs) "
                         "into this new directory")
    lv.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    lv.add_argument("--no-plots", action="store_true", help="do not write figures with --out")
    from smms.console.cli import add_ui_arguments

    add_ui_arguments(lv)
    lv.add_argument("--foxglove", nargs="?", const=8765, default=None, metavar="PORT",
                    type=_int_in("--foxglove", 0, 65535, "a port; 0: a free one"),
                    help="serve the run live to Foxglove (WebSocket on 127.0.0.1:PORT, "
                         "default 8765; 0 = a free port; the foxglove extra)")
    lv.add_argument("--ros2", action="store_true",
                    help="bridge the run to ROS 2 over DDS: joint states on "
                         "/smms/<run>/<agent>/joint_states, the operator force from "
                         "/smms/<run>/master/operator (docs/ros2.md; the ros2 extra)")
    lv.add_argument("--duration", type=_positive, default=None, metavar="S",
                    help="run length in seconds (the scenario's duration key)")
    lv.add_argument("--slaves-per-process", default=1, metavar="K",
                    type=_int_in("--slaves-per-process", 1, 10**6, "slaves per process"),
                    help="group K slaves in one process (default 1)")
    lv.add_argument("--run", default=None, metavar="NAME", type=opt.name("--run"),
                    help="run name in the key expressions (default live<pid>)")
    lv.add_argument("--max-miss", type=float, default=0.01, metavar="F",
                    help="a loop missing more than this fraction of its deadlines makes the "
                         "run degraded (default 0.01)")
    lv.add_argument("--max-time", type=opt.seconds, default=None, metavar="DURATION",
                    help="refuse a run estimated to take longer (e.g. 2h; default 24h)")
    lv.add_argument("--node-start", choices=("fork", "exec"), default=None,
                    help="start the node processes forked from a preloaded server (fast; the "
                         "default on Linux and macOS) or as fresh interpreters "
                         "(default $SMMS_NODE_START, else fork where possible)")
    lv.set_defaults(func=func)


def add_merge_parser(subparsers) -> None:
    """``smms merge``: a run's summary and result rebuilt from its node files."""
    mg = subparsers.add_parser("merge", help="rebuild a live run's summary and result from "
                                              "its node files (also of a crashed run)")
    mg.add_argument("nodes_dir", metavar="NODES_DIR", help="the run's node files (nodes/)")
    mg.add_argument("--out", required=True, metavar="DIR", help="new result directory")
    mg.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    mg.add_argument("--no-plots", action="store_true", help="do not write figures")
    mg.add_argument("--max-miss", type=float, default=0.01, metavar="F",
                    help="miss fraction above which a loop makes the run degraded")
    mg.set_defaults(func=cmd_merge)


def add_node_parser(subparsers, func) -> None:
    """``smms node``: one node of a (possibly multi-machine) live run."""
    from smms.live import options as opt
    nd = subparsers.add_parser("node", help="run one node of a live run (multi-machine use)")
    nd.add_argument("role", choices=("master", "slave", "gateway", "netem", "coordinator",
                                      "ros2-bridge", "estop"),
                    help="a node, the coordinator, the ROS 2 bridge, or estop: send the signed "
                         "e-stop command to a running run (--resume: leave the safe hold)")
    nd.add_argument("--resume", action="store_true",
                    help="estop: the explicit resume (every robot node leaves its safe hold)")
    nd.add_argument("scenario", nargs="?", default=None, help="preset name or TOML path")
    _common(nd)
    nd.add_argument("--run", required=True, metavar="NAME", type=opt.name("--run"),
                    help="run name (same on every node)")
    nd.add_argument("--max-time", type=opt.seconds, default=None, metavar="DURATION",
                    help="refuse a run estimated to take longer (e.g. 2h; default 24h)")
    nd.add_argument("--key-file", default=None, metavar="FILE",
                    help="session key file (hex, mode 0600; `smms key new FILE` writes one); "
                         "default $SMMS_KEY")
    nd.add_argument("--insecure-key", action="store_true",
                    help="accept a key file that other users can read (with a warning)")
    nd.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                    help="Zenoh endpoint to listen on (repeatable; default none for client "
                         "mode, tcp/127.0.0.1:7447 otherwise)")
    nd.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                    help="Zenoh endpoint to connect to, e.g. tcp/HOST:7447 (repeatable)")
    nd.add_argument("--mode", default="peer", choices=("peer", "client", "router"))
    nd.add_argument("--gossip", action="store_true", help="gossip scouting over links")
    nd.add_argument("--ros2", action="store_true",
                    help="robot nodes: publish the joint states for a ros2-bridge node and "
                         "(master) take the operator force from it")
    nd.add_argument("--slaves", type=opt.slaves, default=(), metavar="LIST",
                    help="slaves of a slave node: 1,2 or 1-3")
    nd.add_argument("--slave-processes", default=None, metavar="P",
                    type=_int_in("--slave-processes", 1, 10**6, "a process count"),
                    help="number of slave processes in the run (lockstep fanout; default N)")
    nd.add_argument("--slaves-per-process", default=1, metavar="K",
                    type=_int_in("--slaves-per-process", 1, 10**6, "slaves per process"),
                    help="coordinator: the slave grouping of the run (default 1)")
    nd.add_argument("--out", default=".", metavar="DIR",
                    help="directory for this node's .mcap, .json (default .)")
    nd.add_argument("--t0", type=opt.epoch, default=None, metavar="EPOCH",
                    help="join a running real-time run started at this wall-clock time")
    nd.add_argument("--tag", default="", metavar="TAG", type=opt.name("--tag", empty=True),
                    help="suffix of the output files (a restarted incarnation)")
    nd.add_argument("--record-epoch", type=float, default=None, metavar="EPOCH",
                    help="ros2 bags in lockstep: the epoch of run time 0 (real time: the "
                         "START epoch)")
    nd.add_argument("--duration", type=_positive, default=None, metavar="S",
                    help="run length in seconds (the scenario's duration key; the same on "
                         "every node, which the HELLO fingerprint checks)")
    nd.add_argument("--paused-s", type=opt.finite("--paused-s", 0.0), default=0.0, metavar="S",
                    help="real time: seconds the run has been paused before this node "
                         "joins (a restarted incarnation)")
    nd.set_defaults(func=func)

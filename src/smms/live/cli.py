r"""Command line of the live runtime: ``smms live`` (every node on this machine) and ``smms node``
(one node, e.g. on another machine).

``add_live_commands(subparsers)`` registers both on the main parser's subparsers;
``python -m smms.live`` runs the same commands today.

Exit codes follow ``smms run``: 0 ok, 1 error or a ``failed`` run, 2 usage, 3 diverged,
4 a ``degraded`` run (docs/live.md, "Faults and safety"), 130 interrupted (Ctrl-C), 143
terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

from smms.live.outcome import (  # noqa: E402 - after the exit codes it shares
    EXIT_TERMINATED,
    STATUS_EXIT,
    Terminated,
    certify_summary,
    cmd_merge,
    command_lines,  # noqa: F401 - re-exported (smms.live.cli's summary lines)
    ended,
    health_lines,  # noqa: F401 - re-exported
    human_summary,
    kept_line,
    on_sigterm,
    scheduling_lines,  # noqa: F401 - re-exported
)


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


def add_live_commands(subparsers) -> None:
    """Register ``live`` and ``node`` on the main parser's subparsers."""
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
    lv.set_defaults(func=cmd_live)

    mg = subparsers.add_parser("merge", help="rebuild a live run's summary and result from "
                                              "its node files (also of a crashed run)")
    mg.add_argument("nodes_dir", metavar="NODES_DIR", help="the run's node files (nodes/)")
    mg.add_argument("--out", required=True, metavar="DIR", help="new result directory")
    mg.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    mg.add_argument("--no-plots", action="store_true", help="do not write figures")
    mg.add_argument("--max-miss", type=float, default=0.01, metavar="F",
                    help="miss fraction above which a loop makes the run degraded")
    mg.set_defaults(func=cmd_merge)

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
    nd.set_defaults(func=cmd_node)
    from smms.live.keycli import add_key_command

    add_key_command(subparsers)


def _err(msg: str, code: int = EXIT_ERROR) -> int:
    sys.stderr.write(f"smms: error: {msg}\n")
    return code


def _bad(msg: str) -> int:
    """Bad input (an option, a key file, a scenario key, an output path): exit 2, as
    ``smms run``."""
    return _err(msg, EXIT_USAGE)


def cmd_node(args) -> int:
    """``smms node ROLE``: one node in this process until the run ends."""
    from smms.live.messages import load_key
    from smms.live.nodes import NodeSpec, run_node
    from smms.live.transport import TransportConfig, loopback
    from smms.scenario import ScenarioError

    if args.duration is not None:
        args.set = [*args.set, f"duration={args.duration!r}"]
    try:
        key = load_key(args.key_file, insecure=args.insecure_key)
        listen = tuple(args.listen) if args.listen is not None else \
            (() if args.mode == "client" else (loopback(7447),))
        tcfg = TransportConfig(listen=listen, connect=tuple(args.connect), mode=args.mode,
                               gossip=args.gossip, data_qos=args.data_qos)
        if args.role == "coordinator":
            return _coordinate(args, key, tcfg)
        if args.role == "ros2-bridge":
            return _ros2_bridge(args, key, tcfg)
        if args.role == "estop":
            return _estop(args, key, tcfg)
        if args.role == "slave" and not args.slaves:
            return _bad("--slaves: a slave node needs its slave indices (e.g. --slaves 2)")
        from smms.live.nodes import load_spec_scenario

        spec = NodeSpec(role=args.role, scenario=args.scenario or "paper-etc",
                        overrides=list(args.set), run=args.run, out=Path(args.out),
                        slaves=tuple(args.slaves), slave_processes=args.slave_processes or 0,
                        lockstep=args.lockstep, t0=args.t0, absent_after=args.absent_after,
                        tag=args.tag, record=not args.no_record, timeout=args.timeout,
                        paused_s=args.paused_s, rt_priority=args.rt_priority,
                        rt_others_priority=args.rt_others_priority, ros2=args.ros2,
                        ros2_max_force=args.ros2_max_force, ros2_watchdog=args.ros2_watchdog,
                        record_format=args.record_format, record_epoch=args.record_epoch,
                        catch_up=args.catch_up, watchdog=args.watchdog)
        from smms.live.options import check_against, check_node_out

        sc = load_spec_scenario(spec)
        check_against(sc, args)
        check_node_out(spec.out)
        if not spec.slave_processes:
            spec.slave_processes = sc.N
        sys.stderr.write(f"smms node {spec.name}: run {args.run}, key fingerprint "
                         f"{key.fingerprint()}\n")
        return run_node(spec, key, tcfg)
    except (ValueError, ScenarioError) as exc:
        return _bad(str(exc))
    except RuntimeError as exc:
        return _err(str(exc))


def _ros2_bridge(args, key, tcfg) -> int:
    """``smms node ros2-bridge``: the ROS 2 bridge of a run (smms.live.ros2) until it ends."""
    from smms.live.ros2 import domain_id, run_bridge_node
    from smms.scenario import load_scenario

    sc = load_scenario(args.scenario or "paper-etc", list(args.set))
    dom = domain_id(args.ros2_domain)
    sys.stderr.write(f"smms ros2-bridge: run {args.run}, DDS domain {dom}\n")
    try:
        st = run_bridge_node(sc, args.run, key, tcfg, domain=dom, idle_timeout=args.timeout)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except TimeoutError as exc:
        return _err(str(exc))
    sys.stderr.write(f"smms ros2-bridge: {json.dumps(st)}\n")
    return EXIT_OK


def _estop(args, key, tcfg) -> int:
    """``smms node estop --run NAME``: publish the signed ``estop`` command (every robot
    node enters its safe hold at its next step; ``--resume`` leaves it)."""
    import time

    from smms.console.commands import Commands
    from smms.live.transport import Transport

    if args.mode == "peer" and args.listen is None:
        tcfg = type(tcfg)(listen=(), connect=tcfg.connect, mode=tcfg.mode, gossip=tcfg.gossip)
    with Transport(tcfg) as tr:
        if tcfg.connect and not tr.wait_linked(len(tcfg.connect), args.timeout):
            return _err(f"--connect: linked to {tr.linked()} of {len(tcfg.connect)} "
                        f"endpoints ({', '.join(tcfg.connect)}) within {args.timeout:g} s "
                        f"(listening on {', '.join(tcfg.listen) or 'nothing'})")
        sender = Commands(tr, args.run, key)
        sender.match_timeout = min(args.timeout, 5.0)
        # sent 5 times over 0.2 s (each with its own sequence number; a node already in
        # hold ignores the repeats): a subscriber whose route was still being set up gets
        # one of them
        body = sender.send({"cmd": "estop", "engaged": not args.resume})
        for _ in range(4):
            time.sleep(0.05)
            sender.send({"cmd": "estop", "engaged": not args.resume})
        time.sleep(0.5)  # let the packets leave before the session closes
    sys.stderr.write(f"smms node estop: {'resume' if args.resume else 'e-stop'} sent to run "
                     f"{args.run} at {body['t']:.3f} (seq {body['seq']})\n")
    return EXIT_OK


def _coordinate(args, key, tcfg) -> int:
    """The clock of a multi-machine run: lockstep steps, or the real-time START; the
    console's ``pause`` holds it (``slave`` is refused: the nodes run on other machines)."""
    import threading
    import time

    from smms.live.coordinator import announce_start
    from smms.live.nodes import lockstep_steps, node_id, node_name
    from smms.live.operator import CommandInbox, PauseState
    from smms.live.run import pausable_coordinator, slave_groups
    from smms.live.transport import Keys, Transport
    from smms.scenario import load_scenario

    sc = load_scenario(args.scenario, list(args.set))
    groups = slave_groups(sc.N, args.slaves_per_process)
    ids = [node_id(r) for r in ("netem", "gateway", "master")] + \
        [node_id("slave", g) for g in groups]
    names = ["netem", "gateway", "master"] + [node_name("slave", g) for g in groups]
    keys = Keys(args.run)
    pause = PauseState()
    done = threading.Event()
    from smms.live.clocksync import ClockServer, run_fingerprint

    fp = run_fingerprint(sc)
    with Transport(tcfg) as tr:
        clock = None if args.lockstep else ClockServer(tr, keys, key)
        ops = CommandInbox(key, {"pause": pause.handle, "slave": lambda c: "remote"},
                           n=sc.n, N=sc.N, name="coordinator")
        ops.subscribe(tr, args.run)

        def apply_commands() -> None:
            while not done.wait(0.02):
                ops.apply()

        applier = threading.Thread(target=apply_commands, daemon=True)
        applier.start()
        sys.stderr.write(f"smms coordinator: run {args.run}, waiting for {', '.join(names)}\n")
        from smms.live.clock import fifo_process, revert

        # real time: the router's threads get the robots' scheduling (not in lockstep: the
        # virtual clock needs none, and a FIFO thread that polls would starve the nodes)
        sched, undo = fifo_process(0 if args.lockstep else args.rt_priority)
        if sched["refused"]:
            sys.stderr.write(f"smms coordinator: --rt-priority refused: "
                             f"{'; '.join(sched['refused'])}\n")
        try:
            if args.lockstep:
                st = pausable_coordinator(pause.resumed, tr, keys, key, ids,
                                          timeout=args.timeout, settle=0.3, fingerprint=fp,
                                          names=dict(zip(ids, names, strict=True))
                                          ).run(lockstep_steps(sc.n_steps))
                sys.stderr.write(f"smms coordinator: {st.steps} lockstep steps in "
                                 f"{st.wall_time_s:.1f} s\n")
            else:
                t0 = announce_start(tr, keys, key, ids, timeout=args.timeout, fingerprint=fp,
                                    names=dict(zip(ids, names, strict=True)))
                sys.stderr.write(f"smms coordinator: started at epoch {t0:.3f}\n")
                while not pause.resumed.is_set() or \
                        time.time() < t0 + sc.duration + 0.5 + pause.total():
                    time.sleep(0.05)
        finally:
            revert(undo)
            done.set()
            applier.join(1.0)
            if clock is not None:
                clock.close()
        rep = ops.report()
        sys.stderr.write(f"smms coordinator: console commands applied {rep['applied']}, "
                         f"refused {rep['refused']}; paused {pause.pauses} times, "
                         f"{pause.total():.1f} s\n")
    return EXIT_OK


def cmd_live(args) -> int:
    """``smms live``: every node as a process on this machine; prints the summary.

    Ctrl-C (130) and SIGTERM (143) end it in any phase: the nodes stop cleanly (they close
    their MCAP files and write their reports), the session key file and the temporary
    directories are removed, and one line says what was kept."""
    import signal

    from smms.live.run import LiveRun
    from smms.scenario import ScenarioError

    # Ctrl-C must stop the run even when this process was started with SIGINT ignored
    # (a background job); the handler raises KeyboardInterrupt, handled below
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, on_sigterm)
    overrides = list(args.set)
    if args.duration is not None:
        overrides.append(f"duration={args.duration!r}")
    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and (not out.is_dir() or any(out.iterdir())):
        return _bad(f"--out {out}: exists and is not an empty directory")
    try:
        from smms.live.options import check_against
        from smms.scenario import load_scenario

        check_against(load_scenario(args.scenario or "paper-etc", overrides), args)
        check_live_paths(args, out)
    except ValueError as exc:
        return _bad(str(exc))
    ros2 = bool(getattr(args, "ros2", False))
    node_args = ["--ros2", "--ros2-max-force", repr(args.ros2_max_force), "--ros2-watchdog",
                 repr(args.ros2_watchdog)] if ros2 else []
    if args.data_qos != "realtime":
        node_args += ["--data-qos", args.data_qos]
    if args.record_format != "json":
        import time

        node_args += ["--record-format", args.record_format, "--record-epoch", repr(time.time())]
    live = None
    try:
        try:
            dom = None
            if ros2:
                from smms.live.ros2 import domain_id

                dom = domain_id(args.ros2_domain)
            live = LiveRun(args.scenario or "paper-etc", overrides, lockstep=args.lockstep,
                           nodes_dir=out / "nodes" if out is not None else Path("."),
                           slaves_per_process=args.slaves_per_process,
                           absent_after=args.absent_after, run=args.run,
                           record=not args.no_record, timeout=args.timeout,
                           rt_priority=args.rt_priority,
                           rt_others_priority=args.rt_others_priority, node_args=node_args,
                           max_miss=getattr(args, "max_miss", 0.01), catch_up=args.catch_up,
                           watchdog=args.watchdog)
        except (ValueError, ScenarioError) as exc:
            return _bad(str(exc))
        if out is None:  # only now: a bad scenario leaves no temporary directory behind
            live.nodes_dir = Path(tempfile.mkdtemp(prefix="smms-live-"))
        return _drive(args, live, out, ros2=ros2, dom=dom)
    except KeyboardInterrupt as exc:  # before the run's own handling (start-up)
        if live is not None:
            live.interrupt()
            live.close()
        return ended(live, out, exc)


def _drive(args, live, out: Path | None, *, ros2: bool = False, dom=None) -> int:
    """Start, run and stop ``live``; merge, write and print its result."""
    from smms.result import json_safe

    nodes_dir = live.nodes_dir
    if not args.json:
        sys.stderr.write(f"smms live: {len(live.specs)} node processes "
                         f"({', '.join(live.specs)}), "
                         f"{'lockstep' if live.lockstep else 'real time'}, run "
                         f"{live.run_name}, key fingerprint {live.key.fingerprint()}\n")
    console = bridge = ros = None
    stop: KeyboardInterrupt | None = None
    try:
        live.start()
        if not args.json:
            from smms.live.transport import loopback

            sys.stderr.write(f"smms live: e-stop from another terminal: smms node estop --run "
                             f"{live.run_name} --key-file {live.key_file} --mode client "
                             f"--connect {loopback(live.ports['coordinator'])}\n")
        if ros2:
            from smms.live.ros2 import start_ros2

            ros = start_ros2(live, domain=dom)
            sys.stderr.write(f"smms live: ROS 2 bridge on DDS domain {ros.domain}, topics "
                             f"/smms/{ros.run}/… (docs/ros2.md)\n")
            sys.stderr.flush()
        if getattr(args, "foxglove", None) is not None:
            from smms.live.foxglove import start_foxglove

            bridge = start_foxglove(live, port=args.foxglove)
            sys.stderr.write(f"smms live: Foxglove live view at {bridge.url} (open it in "
                             f"Foxglove: Open connection → Foxglove WebSocket)\n")
            sys.stderr.flush()
        if getattr(args, "ui", False):
            from smms.console.cli import start_live_console

            console = start_live_console(live, port=args.ui_port)
            sys.stderr.write(f"smms live: operator console at {console.url}\n")
            sys.stderr.flush()
        try:
            live.run_clock()
        except KeyboardInterrupt as exc:
            stop = exc
            live.interrupt()
        live.wait()
    except KeyboardInterrupt as exc:
        stop = exc
        bridge = _close_bridge(bridge)
        ros = _close_bridge(ros)
        live.interrupt()
        live.close()
    except Exception as exc:  # noqa: BLE001 - every failure is reported with the node logs
        bridge = _close_bridge(bridge)
        ros = _close_bridge(ros)
        live.close()
        return _err(f"live run failed: {exc} (node logs in {nodes_dir})")
    finally:
        if console is not None:
            console.stop()
        _close_bridge(bridge)
        _close_bridge(ros)
        live.close()  # idempotent: the key file and its directory are gone in every case
    if stop is not None and live.t0 is None and not live.lockstep:
        return ended(live, out, stop)  # stopped before START: nothing ran, nothing to merge
    try:
        res = live.result()
    except ValueError as exc:
        if stop is not None or live.failed:
            return ended(live, out, stop)
        return _err(f"{exc} (node logs in {nodes_dir})")
    if ros is not None:
        res.summary["live"]["ros2"] = ros.stats()
    if args.record_format == "ros2" and not args.no_record:
        from smms.live.ros2_bag import write_bag_metadata

        write_bag_metadata(nodes_dir)  # the node files as one ROS 2 bag (docs/ros2.md)
    stopped = res.summary["status"] == "interrupted"
    if stopped:  # Ctrl-C / SIGTERM: end now (no LMI solve, no figures)
        res.summary["certified"] = {"certified": None, "theorem": None, "status": "skipped",
                                    "margin": None, "reason": "the run was interrupted"}
    else:
        certify_summary(res)
    if out is not None:
        res.save(out, plots=not (args.no_plots or stopped))
    if args.json:
        sys.stdout.write(json.dumps(json_safe(res.summary), allow_nan=False) + "\n")
    else:
        print(human_summary(res.summary))
        print(f"recordings {nodes_dir}")
        if out is not None:
            print(f"wrote      {out}")
    st = res.summary["status"]
    if st in ("interrupted", "failed"):
        sys.stderr.write(kept_line(live, out, st) + "\n")
    if st == "interrupted" and isinstance(stop, Terminated):
        return EXIT_TERMINATED
    return STATUS_EXIT.get(st, EXIT_ERROR)


def check_live_paths(args, out: Path | None) -> None:
    """Before any work: ``--out`` can be created (made now, empty), and the ``--ui-port`` and
    ``--foxglove`` ports are free on 127.0.0.1 and not the same one.

    Raises
    ------
    ValueError
        Naming the option, the path or port, and why.
    """
    import socket

    from smms.outputs import check_target, make_dirs

    if out is not None:
        make_dirs(check_target(out, "--out"), "--out")
    ports = []
    if getattr(args, "ui", False) and args.ui_port:
        ports.append(("--ui-port", args.ui_port))
    if getattr(args, "foxglove", None):
        ports.append(("--foxglove", args.foxglove))
    if len(ports) == 2 and ports[0][1] == ports[1][1]:
        raise ValueError(f"--ui-port and --foxglove: both {ports[0][1]}; give two ports "
                         "(or 0 for free ones)")
    for flag, port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError as exc:
                raise ValueError(f"{flag} {port}: cannot listen on 127.0.0.1:{port}: "
                                 f"{(exc.strerror or str(exc)).lower()} (another program "
                                 "uses it? give another port, or 0 for a free one)") from None


def _close_bridge(bridge) -> None:
    """Stop the Foxglove view or the ROS 2 bridge (before the run's session closes); never
    hides the run's end."""
    if bridge is not None:
        try:
            bridge.close()
        except Exception as exc:  # noqa: BLE001
            sys.stderr.write(f"smms live: closing {type(bridge).__name__}: {exc}\n")


def main(argv: list[str] | None = None) -> int:
    """``python -m smms.live {live,node} …``."""
    p = argparse.ArgumentParser(prog="python -m smms.live",
                                description="smms live runtime (Zenoh nodes)")
    sub = p.add_subparsers(dest="cmd", required=True)
    add_live_commands(sub)
    args = p.parse_args(argv)
    return int(args.func(args))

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
import threading
from pathlib import Path

from smms.exitcodes import (  # noqa: F401 - the CLI's exit codes (re-exported)
    EXIT_DIVERGED,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    STARTUP_INTERRUPTED,
    STARTUP_SIGINT,
    caused_by_interrupt,
    exit_if_interrupted_while_starting,
    watch_startup_interrupts,
)
from smms.live.outcome import (
    EXIT_TERMINATED,
    STATUS_EXIT,
    Terminated,
    certify_summary,
    command_lines,  # noqa: F401 - re-exported (smms.live.cli's summary lines)
    ended,
    health_lines,  # noqa: F401 - re-exported
    human_summary,
    kept_line,
    on_sigterm,
    scheduling_lines,  # noqa: F401 - re-exported
)
from smms.live.parsers import (  # noqa: E402
    _parse_slaves,  # noqa: F401 - re-exported (tests)
    add_live_parser,
    add_merge_parser,
    add_node_parser,
)


def add_live_commands(subparsers) -> None:
    """Register ``live``, ``merge``, ``node`` and ``key`` on the main parser's subparsers."""
    from smms.live.keycli import add_key_command

    add_live_parser(subparsers, cmd_live)
    add_merge_parser(subparsers)
    add_node_parser(subparsers, cmd_node)
    add_key_command(subparsers)


def _err(msg: str, code: int = EXIT_ERROR) -> int:
    sys.stderr.write(f"smms: error: {msg}\n")
    return code


def _bad(msg: str) -> int:
    """Bad input (an option, a key file, a scenario key, an output path): exit 2, as
    ``smms run``."""
    return _err(msg, EXIT_USAGE)


def cmd_node(args) -> int:
    """``smms node ROLE``: one node in this process until the run ends (a Ctrl-C before the
    node takes SIGINT over — while it imports, loads and checks — exits 130 with one line,
    no traceback; one lost inside a ctypes callback is seen too: watch_startup_interrupts)."""
    watch_startup_interrupts()
    try:
        return _cmd_node(args)
    except BaseException as exc:  # a KeyboardInterrupt, or an error Python raised from one
        if not caused_by_interrupt(exc):
            raise
    sys.stderr.write(f"smms node {args.role}: interrupted while starting\n")
    STARTUP_INTERRUPTED.set()
    return EXIT_INTERRUPTED


def _cmd_node(args) -> int:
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
    except (ValueError, ScenarioError, RuntimeError) as exc:
        if caused_by_interrupt(exc):  # a Ctrl-C that Python wrapped (while importing)
            raise KeyboardInterrupt from exc
        if isinstance(exc, RuntimeError):
            return _err(str(exc))
        return _bad(str(exc))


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
    if STARTUP_SIGINT.is_set():  # a Ctrl-C while starting whose KeyboardInterrupt was lost
        raise KeyboardInterrupt  # guarded_main: "interrupted while starting", 130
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
                           watchdog=args.watchdog, node_start=args.node_start)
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
    """Start, run and stop ``live`` with the views the options ask for; merge, write and
    print its result (:func:`_finish`)."""
    nodes_dir = live.nodes_dir
    if not args.json:
        sys.stderr.write(f"smms live: {len(live.specs)} node processes "
                         f"({', '.join(live.specs)}), "
                         f"{'lockstep' if live.lockstep else 'real time'}, run "
                         f"{live.run_name}, key fingerprint {live.key.fingerprint()}\n")
    views: dict = {"console": None, "foxglove": None, "ros2": None}
    stop: KeyboardInterrupt | None = None
    try:
        live.start()
        if not args.json:
            from smms.live.transport import loopback

            sys.stderr.write(f"smms live: e-stop from another terminal: smms node estop --run "
                             f"{live.run_name} --key-file {live.key_file} --mode client "
                             f"--connect {loopback(live.ports['coordinator'])}\n")
        _start_views(args, live, views, ros2=ros2, dom=dom)
        try:
            live.run_clock()
        except KeyboardInterrupt as exc:
            stop = exc
            live.interrupt()
        live.wait()
    except KeyboardInterrupt as exc:
        stop = exc
        views["foxglove"] = _close_bridge(views["foxglove"])
        views["ros2"] = _close_bridge(views["ros2"])
        live.interrupt()
        live.close()
    except Exception as exc:  # noqa: BLE001 - every failure is reported with the node logs
        views["foxglove"] = _close_bridge(views["foxglove"])
        views["ros2"] = _close_bridge(views["ros2"])
        live.close()
        return _err(f"live run failed: {exc} (node logs in {nodes_dir})")
    finally:
        if views["console"] is not None:
            views["console"].stop()
        _close_bridge(views["foxglove"])
        _close_bridge(views["ros2"])
        live.close()  # idempotent: the key file and its directory are gone in every case
    return _finish(args, live, out, stop, views["ros2"])


def _start_views(args, live, views: dict, *, ros2: bool, dom) -> None:
    """Start the ROS 2 bridge, the Foxglove server and the operator console the options ask
    for, each into ``views`` as soon as it runs (so that a later failure still closes it)."""
    if ros2:
        from smms.live.ros2 import start_ros2

        ros = views["ros2"] = start_ros2(live, domain=dom)
        sys.stderr.write(f"smms live: ROS 2 bridge on DDS domain {ros.domain}, topics "
                         f"/smms/{ros.run}/… (docs/ros2.md)\n")
        sys.stderr.flush()
    if getattr(args, "foxglove", None) is not None:
        from smms.live.foxglove import start_foxglove

        bridge = views["foxglove"] = start_foxglove(live, port=args.foxglove)
        sys.stderr.write(f"smms live: Foxglove live view at {bridge.url} (open it in "
                         f"Foxglove: Open connection → Foxglove WebSocket)\n")
        sys.stderr.flush()
    if getattr(args, "ui", False):
        from smms.console.cli import start_live_console

        console = views["console"] = start_live_console(live, port=args.ui_port)
        sys.stderr.write(f"smms live: operator console at {console.url}\n")
        sys.stderr.flush()


def _finish(args, live, out: Path | None, stop: KeyboardInterrupt | None, ros) -> int:
    """Merge the stopped run's node files, certify (unless interrupted), write ``out``, print
    the summary and return the exit code of its status."""
    from smms.result import json_safe

    nodes_dir = live.nodes_dir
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


def guarded_main(argv: list[str] | None = None) -> int:
    """:func:`main` as a process's entry point (``python -m smms.live``, a forked node): a
    Ctrl-C that arrives while the command is still starting (parsing its arguments, importing:
    a node process gets the terminal's SIGINT with its whole process group) ends the process
    at once with exit 130 and one line, no traceback
    (:func:`smms.exitcodes.exit_if_interrupted_while_starting`); once running, each command
    handles SIGINT itself."""
    try:
        code = main(argv)
    except BaseException as exc:
        if not caused_by_interrupt(exc):
            raise
        sys.stderr.write("smms: interrupted while starting\n")
        STARTUP_INTERRUPTED.set()
        code = EXIT_INTERRUPTED
    exit_if_interrupted_while_starting()
    return code


def main(argv: list[str] | None = None) -> int:
    """``python -m smms.live {live,node} …``."""
    p = argparse.ArgumentParser(prog="python -m smms.live",
                                description="smms live runtime (Zenoh nodes)")
    sub = p.add_subparsers(dest="cmd", required=True)
    add_live_commands(sub)
    args = p.parse_args(argv)
    return int(args.func(args))

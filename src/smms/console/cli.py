r"""Command line of the console: ``smms view RESULT_DIR`` (a finished run) and the ``--ui``
helpers for ``smms live``.

``add_console_commands(subparsers)`` registers ``view`` on the main parser's subparsers;
``python -m smms.console RESULT_DIR`` runs it today. For ``smms live``,
:func:`add_ui_arguments` adds ``--ui`` / ``--ui-port`` to its parser and
:func:`start_live_console` serves the page of a started :class:`smms.live.run.LiveRun` on the
coordinator's Zenoh session (docs/console.md).

Exit codes: 0 ok, 1 error, 2 bad input (an option, a result directory), 130 interrupted.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import webbrowser
from pathlib import Path
from typing import Any

from smms.exitcodes import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--port {text!r}: not an integer") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"--port {v}: must be in 0..65535 (0: a free port)")
    return v


def add_view_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``view`` (shared by ``smms view`` and ``python -m smms.console``)."""
    p.add_argument("result", metavar="RESULT_DIR",
                   help="a directory written by smms run --out (summary.json, result.npz, "
                        "scenario.toml)")
    p.add_argument("--port", type=_port, default=0, metavar="PORT",
                   help="port on 127.0.0.1 (default: a free one)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    p.add_argument("--max-slaves", type=int, default=16, metavar="K",
                   help="draw at most K slave figures (default 16)")
    p.add_argument("--io-timeout", type=float, default=None, metavar="S",
                   help="close a connection whose read or write waits longer than S seconds "
                        "(default 10)")
    p.set_defaults(func=cmd_view)


def add_console_commands(subparsers: Any) -> None:
    """Register ``view`` on the main parser's subparsers."""
    v = subparsers.add_parser(
        "view", help="replay a finished run in a local browser console",
        description="Serve a local web page (127.0.0.1, access token in the printed URL) that "
                    "replays RESULT_DIR: the master and the slaves, sync error, rates, picks, "
                    "network error and counters, with play, pause, speed and scrub.")
    add_view_arguments(v)


def add_ui_arguments(p: argparse.ArgumentParser) -> None:
    """``--ui`` and ``--ui-port`` for the ``smms live`` parser."""
    p.add_argument("--ui", action="store_true",
                   help="serve the operator console for this run (URL with token printed)")
    p.add_argument("--ui-port", type=_port, default=0, metavar="PORT",
                   help="console port on 127.0.0.1 (default: a free one)")


def _err(msg: str, code: int = EXIT_USAGE) -> int:
    sys.stderr.write(f"smms: error: {msg}\n")
    return code


def load_replay(directory: str | Path, max_slaves: int = 16):
    """A :class:`~smms.console.feeds.ReplayFeed` of a result directory.

    Raises
    ------
    ValueError
        Naming the directory and the missing or unreadable file.
    """
    from smms.console.feeds import ReplayFeed
    from smms.result import Result

    d = Path(directory)
    if not d.is_dir():
        raise ValueError(f"{d}: not a directory (give the --out DIR of smms run)")
    for f in ("summary.json", "result.npz", "scenario.toml"):
        if not (d / f).is_file():
            raise ValueError(f"{d}: no {f} (is this a directory written by smms run --out?)")
    try:
        res = Result.load(d)
    except ValueError as exc:  # names the file and why (Result.load, the scenario's key)
        raise ValueError(str(exc) if str(d) in str(exc) else f"{d}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - any unreadable file is one user error
        raise ValueError(f"{d}: cannot read the result: {exc}") from None
    if res.t.size == 0:
        raise ValueError(f"{d}: the result has no logged samples")
    return ReplayFeed(res, max_slaves=max_slaves)


def cmd_view(args: argparse.Namespace) -> int:
    """``smms view RESULT_DIR``: serve the replay console until Ctrl-C."""
    from smms.console.server import IO_TIMEOUT, ConsoleServer

    if args.max_slaves < 1:
        return _err(f"--max-slaves {args.max_slaves}: must be ≥ 1")
    if args.io_timeout is not None and not (math.isfinite(args.io_timeout)
                                            and args.io_timeout > 0):
        return _err(f"--io-timeout {args.io_timeout}: must be a positive number of seconds")
    try:
        feed = load_replay(args.result, args.max_slaves)
        srv = ConsoleServer(feed, port=args.port, io_timeout=args.io_timeout or IO_TIMEOUT)
    except ValueError as exc:
        return _err(str(exc))
    print(f"smms view: {feed.res.scenario.name}, N = {feed.res.scenario.N} — open\n{srv.url}",
          flush=True)
    if args.open:
        threading.Timer(0.3, webbrowser.open, (srv.url,)).start()
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        srv.httpd.server_close()
    return EXIT_OK


def start_live_console(live: Any, *, port: int = 0):
    """Serve the console of a started :class:`smms.live.run.LiveRun` (``smms live --ui``).

    The feed and the command sink share the coordinator's Zenoh session ``live.tr`` (linked to
    every node of the full mesh) and the run's session key; the caller prints ``srv.url`` and
    calls ``srv.stop()`` when the run ends.

    Returns
    -------
    ConsoleServer
        Started, serving on a daemon thread.
    """
    from smms.console.commands import Commands
    from smms.console.live import LiveFeed
    from smms.console.server import ConsoleServer

    if live.tr is None:
        raise ValueError("start_live_console: start the LiveRun first (its session is closed)")
    feed = LiveFeed(live.sc, live.run_name, live.key, live.tr,
                    recording=bool(getattr(live, "record", True)))
    desc = getattr(live.sc.model, "desc", None)  # a serial chain: its joint limits
    cmds = Commands(live.tr, live.run_name, live.key, n=live.sc.n, N=live.sc.N,
                    limits=None if desc is None else (desc.lower, desc.upper),
                    ready=getattr(live, "command_refusal", None))
    return ConsoleServer(feed, cmds, port=port).start()


def main(argv: list[str] | None = None) -> int:
    """``python -m smms.console RESULT_DIR [--port P] [--open]``."""
    p = argparse.ArgumentParser(prog="python -m smms.console",
                                description="Replay a finished smms run in a local browser "
                                            "console.")
    add_view_arguments(p)
    args = p.parse_args(argv)
    return args.func(args)

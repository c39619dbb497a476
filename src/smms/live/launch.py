"""How ``smms live`` starts its node processes: forked from a preloaded server, or executed.

Every node of a local run is ``python -m smms.live node ROLE …`` (:meth:`LiveRun.command`).
Started as a fresh interpreter (``exec``), each node pays ~1.5 CPU-s before its first step —
Python, NumPy, SciPy and Numba imports, and Numba's CPU target set-up when the first compiled
kernel loads — so six nodes on two cores take ~5 s to start. With ``fork`` (the default where
the platform has it) the nodes are forked from :mod:`multiprocessing`'s *forkserver*, a server
process started once per launcher that has imported the node modules, set Numba's target up
and loaded the first run's kernels (:mod:`smms.live.preload`); a forked node runs the very
same entry point (``smms/live/__main__.py``, run as ``__main__``) with the same arguments, its
own log file, working directory and environment, and starts in a fraction of a second.

The server holds no Zenoh session and no Python thread when it forks (Zenoh is first imported
in the node), so a node opens its own session as an executed one does; its only other threads
are NumPy's and SciPy's OpenBLAS pools, which OpenBLAS shuts down and restarts around a fork
(as for every ``multiprocessing`` fork after ``import numpy``). The secret never reaches the
server's environment either (``SMMS_KEY`` is left out of it, as out of every node's).

A node still dies with its launcher: the forkserver exits when the launcher does (a forked node
gives back its copy of the server's liveness pipe), and a node gets SIGTERM when its parent
dies (:func:`smms.live.journal.die_with_parent`).

``SMMS_NODE_START=exec`` (or ``LiveRun(node_start="exec")``, ``smms live --node-start exec``)
starts fresh interpreters instead.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

#: the ways a node process can start
NODE_STARTS = ("fork", "exec")
#: environment variable that picks the default of :func:`default_node_start`
NODE_START_ENV = "SMMS_NODE_START"
#: the modules the fork server imports before its first fork (:mod:`smms.live.preload`)
PRELOAD = ("smms.live.preload",)
#: environment variable through which :func:`ensure_server` asks a new fork server to warm a
#: run's kernels before its first fork (JSON; read and removed by :mod:`smms.live.preload`)
WARM_ENV = "SMMS_FORKSERVER_WARM"
PR_SET_NAME = 15  #: prctl option: the calling thread's (here the process's) name

_server_lock = threading.Lock()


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


def default_node_start() -> str:
    """``$SMMS_NODE_START`` if set, else ``fork`` where :mod:`multiprocessing` has a forkserver
    (Linux, macOS) and this process's main module is safe to re-import, else ``exec``.

    A forked node re-imports the launcher's main module, as every :mod:`multiprocessing` child
    started by a forkserver does: that is safe for ``smms live``, ``python -m …``, a console
    script, a notebook or ``python -c``, but a plain script (``python my_experiment.py``) that
    starts a :class:`smms.live.run.LiveRun` outside ``if __name__ == "__main__":`` would run
    again in every node; such a script gets ``exec`` unless it asks for ``fork``."""
    want = os.environ.get(NODE_START_ENV, "").strip()
    if want:
        return check_node_start(want, f"${NODE_START_ENV}")
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "exec"
    return "fork" if main_reimport_is_safe() else "exec"


def main_reimport_is_safe() -> bool:
    """Whether a forked child's re-import of ``__main__`` runs no user code: no main file
    (a notebook, ``python -c``), a module run with ``-m`` (its ``__main__`` guard holds), or
    a console script of this environment (``…/bin/smms``, ``…/bin/pytest``)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is None or getattr(main, "__spec__", None) is not None:
        return True
    bindir = Path(sys.prefix) / "bin"
    return Path(path).resolve().parent == bindir.resolve()


def check_node_start(value: str, what: str = "--node-start") -> str:
    """``value`` if it is one of :data:`NODE_STARTS`, else a ValueError naming ``what``."""
    if value not in NODE_STARTS:
        raise ValueError(f"{what} {value!r}: must be one of {', '.join(NODE_STARTS)}")
    if value == "fork":
        import multiprocessing

        if "forkserver" not in multiprocessing.get_all_start_methods():
            raise ValueError(f"{what} fork: this platform has no forkserver; use exec")
    return value


#: bytes of an AF_UNIX socket path on Linux (``sun_path``, its terminating NUL included)
SUN_PATH_MAX = 108
#: what multiprocessing adds to the temporary directory for the fork server's socket
#: (Python 3.11: ``/pymp-XXXXXXXX/listener-XXXXXXXX``)
_SOCKET_SUFFIX = len("/pymp-XXXXXXXX/listener-XXXXXXXX")
#: short directories for the socket, tried in order, when ``TMPDIR`` is too long
SHORT_TEMP_DIRS = ("/tmp", "/var/tmp", "/dev/shm")


def _short_socket_dir() -> None:
    """Put multiprocessing's temporary directory (the fork server's socket) in a short place
    when ``TMPDIR``'s is too long for an AF_UNIX path: Python 3.11 would fail with "AF_UNIX
    path too long" (a test's ``tmp_path`` is ~75 bytes). Only before multiprocessing has made
    the directory (it keeps the first); the socket is private to this process tree."""
    import tempfile
    from multiprocessing import process, util

    if process.current_process()._config.get("tempdir") is not None:  # made already
        return
    if len(os.fsencode(tempfile.gettempdir())) + _SOCKET_SUFFIX < SUN_PATH_MAX:
        return
    short = next((d for d in SHORT_TEMP_DIRS if os.access(d, os.W_OK | os.X_OK)), None)
    if short is None:
        return  # nothing shorter: the server's start names the failure
    saved = tempfile.tempdir
    try:
        tempfile.tempdir = short
        util.get_temp_dir()  # made (and removed at exit) by multiprocessing itself
    finally:
        tempfile.tempdir = saved


def _forkserver_context(warm: Mapping | None = None):
    """The forkserver context, its server started (once per process) with :data:`PRELOAD` and
    an environment without ``SMMS_KEY`` — and, when this call starts it and ``warm`` is given,
    with ``warm`` in :data:`WARM_ENV` (:func:`ensure_server`). Returns ``(context, started)``:
    whether this call started the server."""
    import json
    import multiprocessing
    from multiprocessing import forkserver

    ctx = multiprocessing.get_context("forkserver")
    with _server_lock:
        _short_socket_dir()
        ctx.set_forkserver_preload(list(PRELOAD))
        secret = os.environ.pop("SMMS_KEY", None)  # the server (and so every fork) never has it
        before = _server_pid()
        if warm is not None:
            os.environ[WARM_ENV] = json.dumps(dict(warm))
        try:
            forkserver.ensure_running()
        finally:
            if warm is not None:
                os.environ.pop(WARM_ENV, None)
            if secret is not None:
                os.environ["SMMS_KEY"] = secret
        started = _server_pid() not in (None, before)
    return ctx, started


def _server_pid() -> int | None:
    """The running fork server's pid (multiprocessing's own record), or None."""
    from multiprocessing import forkserver

    return getattr(forkserver._forkserver, "_forkserver_pid", None)  # noqa: SLF001


def ensure_server(warm: Mapping | None = None) -> bool:
    """Start the fork server now (it preloads in the background) if it does not run yet.

    ``warm`` — ``{"scenario": name or TOML path, "overrides": [...], "groups": [[slaves],
    ...]}`` — asks a server started by this call to load (or compile into Numba's cache) that
    run's per-agent kernels too, after its preload and before its first fork
    (:func:`smms.live.preload.warm_run`): every node forked from it then has them loaded (a
    node otherwise loads them from the cache itself, ~0.1 CPU-s each). Returns whether this
    call started the server; when it did not (a server started earlier, for another run),
    ``warm`` was not used and the caller warms the kernels itself."""
    return _forkserver_context(warm)[1]


def _forked_main(entry: str, argv: Sequence[str], out: str, err: str, cwd: str,
                 env: Mapping[str, str], title: str) -> None:
    """A fork's body: stdout to ``out`` and stderr to ``err`` (the same file if equal), the
    launcher's ``cwd`` and ``env``, process name ``title``, then ``entry``: a module run as
    ``python -m MODULE ARGV`` (``"smms.live"``: :mod:`smms.live.__main__` as the main
    module), or ``"module:function"`` called with ``ARGV`` as a console script is; exits with
    its code. A Ctrl-C before the entry takes it over ends the fork with 130 and one line
    (``smms: interrupted while starting``), as an executed node's start does."""
    import signal

    from smms.exitcodes import EXIT_INTERRUPTED, watch_startup_interrupts

    # the server's SIGINT disposition may be "ignored" (a launcher started in the background):
    # a node must stop on its launcher's SIGINT; from here a SIGINT is remembered
    signal.signal(signal.SIGINT, signal.default_int_handler)
    watch_startup_interrupts()
    try:
        _forked_setup(out, err, cwd, env, title)
        module, _, function = entry.partition(":")
        sys.argv = [f"python -m {module}", *argv]
        if function:
            import importlib

            sys.exit(getattr(importlib.import_module(module), function)(list(argv)))
        import runpy

        runpy.run_module(module, run_name="__main__", alter_sys=True)  # exits with its code
    except KeyboardInterrupt:
        sys.stderr.write("smms: interrupted while starting\n")
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_INTERRUPTED)


def _forked_setup(out: str, err: str, cwd: str, env: Mapping[str, str], title: str) -> None:
    """A fork's own files, name, working directory and environment (:func:`_forked_main`)."""
    sys.stdout.flush()
    sys.stderr.flush()
    fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    if err != out:
        os.close(fd)
        fd = os.open(err, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 2)
    os.close(fd)
    import faulthandler
    import signal

    faulthandler.register(signal.SIGUSR1, all_threads=True)  # a stack dump, from the start
    _release_server_liveness()
    _name_process(title)
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)


def _name_process(title: str) -> None:
    """Name this fork ``title`` (``smms-master``, ``smms-slave2``: what ``ps -o comm`` and
    ``top`` show, at most 15 bytes; a fork's command line stays the server's)."""
    try:
        import ctypes
        import ctypes.util

        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_NAME, title.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _release_server_liveness() -> None:
    """Close this fork's copy of the forkserver's liveness pipe: the server exits when every
    holder has closed it, which must mean when the launcher ends (then this node gets its
    parent-death SIGTERM), not when the last node does."""
    try:
        from multiprocessing import forkserver

        fd = forkserver._forkserver._forkserver_alive_fd  # noqa: SLF001 - see the docstring
        if fd is not None:
            os.close(fd)
            forkserver._forkserver._forkserver_alive_fd = None  # noqa: SLF001
    except (AttributeError, OSError):
        pass


class ForkedProcess:
    """A process forked from the server, with the part of :class:`subprocess.Popen` that
    :class:`smms.live.run.LiveRun` uses (``pid``, ``returncode``, ``poll``, ``wait``,
    ``send_signal``, ``kill``, ``terminate``); ``returncode`` is −N after signal N, as Popen's.

    Parameters
    ----------
    entry : str
        What it runs (:func:`_forked_main`): ``"smms.live"`` (``python -m smms.live``) or
        ``"module:function"`` (a console script's entry point, e.g. ``"smms.cli:main"``).
    argv : sequence of str
    out, err : Path
        Its stdout and stderr (may be one file).
    env : mapping
        Its environment.
    title : str
        Its process name (``ps -o comm``).
    cwd : Path, optional
        Its working directory (default: this process's).
    """

    def __init__(self, entry: str, argv: Sequence[str], out: Path, err: Path,
                 env: Mapping[str, str], title: str, cwd: Path | None = None) -> None:
        ctx = _forkserver_context()[0]
        self.args = list(argv)
        self._proc = ctx.Process(target=_forked_main, name=title,
                                 daemon=True,  # SIGTERM if the launcher exits first
                                 args=(entry, self.args, str(out), str(err),
                                       str(cwd or os.getcwd()), dict(env), title))
        self._proc.start()
        self.pid: int = self._proc.pid

    @property
    def returncode(self) -> int | None:
        return self._proc.exitcode

    def poll(self) -> int | None:
        """The exit code, or None while it runs."""
        return self._proc.exitcode

    def wait(self, timeout: float | None = None) -> int:
        """Wait for it to end; :class:`subprocess.TimeoutExpired` after ``timeout`` s."""
        self._proc.join(timeout)
        if self._proc.exitcode is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self._proc.exitcode

    def send_signal(self, signum: int) -> None:
        if self._proc.exitcode is None:
            try:
                os.kill(self.pid, signum)
            except ProcessLookupError:  # ended between the check and the signal
                pass

    def kill(self) -> None:
        import signal

        self.send_signal(signal.SIGKILL)

    def terminate(self) -> None:
        import signal

        self.send_signal(signal.SIGTERM)


class ForkedNode(ForkedProcess):
    """``python -m smms.live ARGV`` (node ``name``) forked from the server, stdout and stderr
    in ``log``, named ``smms-NAME``."""

    def __init__(self, argv: Sequence[str], log: Path, env: Mapping[str, str],
                 name: str = "node") -> None:
        super().__init__("smms.live", argv, log, log, env, f"smms-{name}")


def start_node(argv: Sequence[str], log: Path, env: Mapping[str, str], how: str,
               name: str = "node"):
    """Start ``python -m smms.live ARGV`` (node ``name``) with its output (stdout and stderr)
    in ``log``: a :class:`ForkedNode` (``how="fork"``) or a :class:`subprocess.Popen`
    (``"exec"``)."""
    if how == "fork":
        log.write_bytes(b"")
        return ForkedNode(argv, log, env, name)
    with open(log, "wb") as out:
        return subprocess.Popen([sys.executable, "-m", "smms.live", *argv], stdout=out,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=dict(env))

"""The exit codes of every ``smms`` command (``smms run``, ``certify``, ``sweep``, ``live``,
``node``, ``merge``, ``console``): 0 ok, 1 error or a ``failed`` run, 2 usage or bad input,
3 diverged, 4 a ``degraded`` run, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM);
README "Exit codes", docs/live.md "Faults and safety".

Also the one exit that cannot be a plain return: :func:`exit_if_interrupted_while_starting`.
"""

from __future__ import annotations

import os
import sys
import threading

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_DIVERGED, EXIT_DEGRADED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143
EXIT_FAILED, EXIT_BAD_INPUT = EXIT_ERROR, EXIT_USAGE  # smms.cli's names for 1 and 2
#: a run's (or a node's) status → its exit code
STATUS_EXIT = {"ok": EXIT_OK, "degraded": EXIT_DEGRADED, "failed": EXIT_ERROR,
               "diverged": EXIT_DIVERGED, "interrupted": EXIT_INTERRUPTED}

#: set when a Ctrl-C ended a command while it was still starting (importing, parsing, loading)
STARTUP_INTERRUPTED = threading.Event()


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is a KeyboardInterrupt or was raised because of one (its ``__cause__`` /
    ``__context__`` chain): Python wraps an interrupt that lands in a class body's
    ``__set_name__`` (a dataclass being defined while a module imports) in a RuntimeError."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


#: set by :func:`watch_startup_interrupts`'s handlers when a Ctrl-C arrives while a command
#: starts, even when the KeyboardInterrupt it raised was then lost
STARTUP_SIGINT = threading.Event()


def watch_startup_interrupts() -> None:
    """Remember every Ctrl-C from now until the command takes SIGINT over.

    Python's own SIGINT handling raises KeyboardInterrupt wherever the main thread is. Inside a
    ctypes callback — llvmlite's object-cache notification, called while Numba compiles as a
    node starts — the interrupt is printed as "Exception ignored on calling ctypes callback
    function" with a traceback, and lost: the node then ran on and waited for its whole
    ``--timeout`` (a SIGINT 0.8 s into `smms node` in a fresh clone's CI run). Here SIGINT
    sets :data:`STARTUP_SIGINT` before raising, and a KeyboardInterrupt that Python can only
    report as unraisable is kept silent; the command checks :data:`STARTUP_SIGINT` when it
    installs its own handler. Main thread only; a no-op where SIGINT is ignored."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, _on_startup_sigint):
        return  # ignored, or watched already (python -m smms.live, then `node`)
    signal.signal(signal.SIGINT, _on_startup_sigint)
    default_hook = sys.unraisablehook

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            STARTUP_SIGINT.set()  # already set by the handler; reported by the command
            return
        default_hook(unraisable)

    sys.unraisablehook = hook


def _on_startup_sigint(signum, frame) -> None:
    STARTUP_SIGINT.set()
    raise KeyboardInterrupt


def exit_if_interrupted_while_starting() -> None:
    """End the process now with exit 130 (after flushing stdout and stderr) if a Ctrl-C ended
    its command while it was starting (:data:`STARTUP_INTERRUPTED`); else return.

    Why not a plain return of 130: a KeyboardInterrupt raised inside a string ``eval``
    (``collections.namedtuple`` builds each ``__new__`` with one, and a node imports dozens
    while it starts) leaves CPython's "unhandled KeyboardInterrupt" mark set although the
    interrupt was caught, and the interpreter then ends by killing itself with SIGINT — exit
    −2 instead of 130 (the exit path of bpo-1054041; 3 of 8 SIGINTs 0.35–0.45 s into
    `smms node` did it here). A command interrupted while starting has written nothing but
    its one line, so nothing is lost by skipping the interpreter's shutdown."""
    if STARTUP_INTERRUPTED.is_set():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_INTERRUPTED)


__all__ = ["EXIT_BAD_INPUT", "EXIT_DEGRADED", "EXIT_DIVERGED", "EXIT_ERROR", "EXIT_FAILED",
           "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_TERMINATED", "EXIT_USAGE", "STARTUP_INTERRUPTED",
           "STARTUP_SIGINT", "STATUS_EXIT", "caused_by_interrupt",
           "exit_if_interrupted_while_starting", "watch_startup_interrupts"]

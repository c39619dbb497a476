"""``python -m smms.live live SCENARIO …`` / ``python -m smms.live node ROLE …``.

A Ctrl-C that arrives while the command is still starting (importing, parsing its arguments:
a node process gets the terminal's SIGINT with its whole process group) exits 130 with one
line, no traceback (:func:`smms.live.cli.guarded_main`); once running, each command handles
SIGINT itself."""

import sys

from smms.exitcodes import watch_startup_interrupts

watch_startup_interrupts()  # a Ctrl-C lost inside a ctypes callback is still seen
try:
    from smms.live.cli import guarded_main

    code = guarded_main()
except BaseException as exc:  # during the import itself
    from smms.exitcodes import (
        STARTUP_INTERRUPTED,
        caused_by_interrupt,
        exit_if_interrupted_while_starting,
    )

    if not caused_by_interrupt(exc):
        raise
    sys.stderr.write("smms: interrupted while starting\n")
    STARTUP_INTERRUPTED.set()
    exit_if_interrupted_while_starting()  # os._exit(130): why, in its docstring
sys.exit(code)

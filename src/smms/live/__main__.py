"""``python -m smms.live live SCENARIO …`` / ``python -m smms.live node ROLE …``.

A Ctrl-C that arrives while the command is still starting (importing, parsing its arguments:
a node process gets the terminal's SIGINT with its whole process group) exits 130 with one
line, no traceback; once running, each command handles SIGINT itself."""

import sys

try:
    from smms.live.cli import main

    code = main()
except KeyboardInterrupt:
    sys.stderr.write("smms: interrupted while starting\n")
    code = 130
sys.exit(code)

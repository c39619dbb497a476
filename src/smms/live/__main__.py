"""``python -m smms.live live SCENARIO …`` / ``python -m smms.live node ROLE …``.

A Ctrl-C while the command is still importing (a node process gets the terminal's SIGINT
with its whole process group) exits 130 without a traceback."""

import sys

try:
    from smms.live.cli import main
except KeyboardInterrupt:
    sys.stderr.write("smms: interrupted while starting\n")
    sys.exit(130)

sys.exit(main())

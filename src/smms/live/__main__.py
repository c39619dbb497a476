"""``python -m smms.live live SCENARIO …`` / ``python -m smms.live node ROLE …``."""

import sys

from smms.live.cli import main

sys.exit(main())

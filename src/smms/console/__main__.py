"""``python -m smms.console RESULT_DIR``: the replay console (``smms view``)."""

import sys

from smms.console.cli import main

sys.exit(main())

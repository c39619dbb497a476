"""E9 — 7-DOF teleoperation: a Franka Panda master and three payload-heterogeneous slaves.

Both schemes (Algorithm 1 and 2) under TOD and Round-Robin, with the certificate of the same
gains (the LMIs do not depend on n).

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e9_panda_team.py --out e9-out            # full level
    python examples/e9_panda_team.py --quick --out e9-out    # CI level (short runs)
    python examples/e9_panda_team.py --tiny --out /tmp/e9    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e9`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E9 alone and print the report path."""
    example_main("E9", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

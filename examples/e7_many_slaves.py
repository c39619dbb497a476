"""E7 — number of slaves: certified max h and error against N, TOD vs RR.

Shows the certified maximum h of Theorems 1 and 2 against N = 2 … 50 and the arm and
virtual-system errors against N at h = 20 ms for TOD and Round-Robin.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e7_many_slaves.py --out e7-out            # full level
    python examples/e7_many_slaves.py --quick --out e7-out    # CI level (short runs)
    python examples/e7_many_slaves.py --tiny --out /tmp/e7    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e7`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E7 alone and print the report path."""
    example_main("E7", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

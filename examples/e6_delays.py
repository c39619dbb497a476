"""E6 — delays: where the certificate holds against where the simulation synchronizes.

Shows a map over the delay bound d and rate bound p (random delays, both channels), both
schemes, two gain sets, with the certified cells and the certified max-delay curve.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e6_delays.py --out e6-out            # full level
    python examples/e6_delays.py --quick --out e6-out    # CI level (short runs)
    python examples/e6_delays.py --tiny --out /tmp/e6    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e6`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E6 alone and print the report path."""
    example_main("E6", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

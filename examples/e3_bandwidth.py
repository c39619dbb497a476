"""E3 — bandwidth: transmissions and controller updates against the periodic baseline.

Shows counts, rates and percent saved per channel and per controller at the same h, the
inter-event statistics (min / mean / percentiles) and a Zeno / chattering check per agent,
and the windowed minimum inter-event time of Algorithm 1 (Remark on the minimum IET).

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e3_bandwidth.py --out e3-out            # full level
    python examples/e3_bandwidth.py --quick --out e3-out    # CI level (short runs)
    python examples/e3_bandwidth.py --tiny --out /tmp/e3    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e3`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E3 alone and print the report path."""
    example_main("E3", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

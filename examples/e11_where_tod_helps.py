"""E11 — where TOD helps: slaves that are not alike, and more slaves than the channel serves.

Shows TOD, Round-Robin and random at equal bandwidth on a disturbed slave, a slave in contact,
a payload-heterogeneous team and N = 10–20 slaves at h = 0.1–0.25 s, over seeds (spreads shown):
the arms' sync error (max over slaves and the worst slave) beside the network-induced error
|x̂_i − x_si| that TOD minimizes.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e11_where_tod_helps.py --out e11-out            # full level
    python examples/e11_where_tod_helps.py --quick --out e11-out    # CI level (short runs)
    python examples/e11_where_tod_helps.py --tiny --out /tmp/e11    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e11`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E11 alone and print the report path."""
    example_main("E11", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""E10 — events versus accuracy: the trigger families and the hold of Algorithm 1.

Shows, for both schemes and on planar2 and the 7-DOF Panda, controller updates and
transmissions per second (transient and at rest) against sync-error RMS and settling time, as
Pareto fronts over each family's parameter, and the guaranteed minimum inter-event time τ_min of
``regularized`` beside the observed ones.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e10_trigger_families.py --out e10-out            # full level
    python examples/e10_trigger_families.py --quick --out e10-out    # CI level (short runs)
    python examples/e10_trigger_families.py --tiny --out /tmp/e10    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e10`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E10 alone and print the report path."""
    example_main("E10", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

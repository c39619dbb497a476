"""E1 — free motion: synchronization and formation keeping, both schemes, N = 3.

Shows the arms' and the virtual systems' synchronization errors |q_m − (q_si − γ_i)| decaying
by orders of magnitude under Algorithm 1 (etc) and Algorithm 2 (etcom), the observer errors
|q − x|, the parameter estimates θ̂ against θ, and the joint-space formation.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e1_free_motion.py --out e1-out            # full level
    python examples/e1_free_motion.py --quick --out e1-out    # CI level (short runs)
    python examples/e1_free_motion.py --tiny --out /tmp/e1    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e1`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E1 alone and print the report path."""
    example_main("E1", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

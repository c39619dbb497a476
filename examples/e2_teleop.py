"""E2 — teleoperation task: operator-driven master, stiff wall on slave 1, disturbance.

Shows boundedness of every signal, the tracking error while the operator moves the master,
the contact with the wall (penetration, force) and the recovery after contact and after the
operator lets go (Theorems 1-2 claim (2), the disturbance remark).

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e2_teleop.py --out e2-out            # full level
    python examples/e2_teleop.py --quick --out e2-out    # CI level (short runs)
    python examples/e2_teleop.py --tiny --out /tmp/e2    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e2`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E2 alone and print the report path."""
    example_main("E2", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""E14 — robustness to what the model leaves out: friction, sensors, effort limits.

Each unmodelled plant term (Coulomb friction, encoder quantization, sensor noise, per-joint
effort limits) added to the plant only and swept, on planar2 and on the Panda team, for
Algorithm 1 with both holds (``trigger.hold = "torque" | "model"``) and Algorithm 2: sync error
late and during the operator's motion, controller updates, transmissions, saturated steps.
Packet loss is not swept (the simulator has no loss model; ``network.faults`` is the live
runtime's).

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e14_robustness.py --out e14-out            # full level
    python examples/e14_robustness.py --quick --out e14-out    # CI level
    python examples/e14_robustness.py --tiny --out /tmp/e14    # smoke run

The experiment logic lives in :mod:`smms.experiments.e14`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E14 alone and print the report path."""
    example_main("E14", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

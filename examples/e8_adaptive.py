"""E8 — unknown parameters: adaptive control against exact parameters.

Shows adaptive control (θ̂(0) = 0, Γ > 0) against the same controller with exact parameters
(θ̂ ≡ θ, Γ = 0) and without any model (θ̂ ≡ 0), in free motion and in the E2 task.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e8_adaptive.py --out e8-out            # full level
    python examples/e8_adaptive.py --quick --out e8-out    # CI level (short runs)
    python examples/e8_adaptive.py --tiny --out /tmp/e8    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e8`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E8 alone and print the report path."""
    example_main("E8", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

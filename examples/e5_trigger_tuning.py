"""E5 — trigger tuning: σ (etc), c (etcom) and the interval h.

Shows events saved against error for sweeps of σ, c and h, the certificate status of every
point and the certified maxima (max_c, max_h of Theorem 2 / Theorem 1).

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e5_trigger_tuning.py --out e5-out            # full level
    python examples/e5_trigger_tuning.py --quick --out e5-out    # CI level (short runs)
    python examples/e5_trigger_tuning.py --tiny --out /tmp/e5    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e5`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E5 alone and print the report path."""
    example_main("E5", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""E4 — protocols: TOD vs Round-Robin vs random vs unconstrained at equal h.

Shows error (RMS, final, settling) against slave-to-master messages, mean ± std over seeds
(the seed changes the random protocol and the random backward delay).

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e4_protocols.py --out e4-out            # full level
    python examples/e4_protocols.py --quick --out e4-out    # CI level (short runs)
    python examples/e4_protocols.py --tiny --out /tmp/e4    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e4`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E4 alone and print the report path."""
    example_main("E4", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

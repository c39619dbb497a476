"""E15 — the paper's adaptive controller against the P+d baseline at equal bandwidth.

The paper's Algorithm 1 (both holds), the same controller updated every step, and the P+d of
SMMS teleoperation under RR/TOD scheduling (``controller.kind = "pd"``), all sending one
n-vector per channel every h: errors, settling, updates and transmissions in free motion (TOD,
RR), under longer delays, and with slave payloads the P+d's gravity model does not know.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e15_paper_vs_pd.py --out e15-out            # full level
    python examples/e15_paper_vs_pd.py --quick --out e15-out    # CI level
    python examples/e15_paper_vs_pd.py --tiny --out /tmp/e15    # smoke run

The experiment logic lives in :mod:`smms.experiments.e15`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E15 alone and print the report path."""
    example_main("E15", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""E12 — certificates at any N: certified max h against N from 2 to 10⁵ with the growth law.

Shows the largest h that Theorem 1 (paper-etc gains) and Theorem 2 (paper-etcom gains) certify
for N identical slaves, from N = 2 to 10⁵, the fitted laws a·N^b and a·g(N)^b (b ≈ −1 for
N ≥ 100, i.e. h ~ N^(−3/2)) and the search times.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e12_certificates_any_n.py --out e12-out            # full level
    python examples/e12_certificates_any_n.py --quick --out e12-out    # CI level (short runs)
    python examples/e12_certificates_any_n.py --tiny --out /tmp/e12    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e12`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E12 alone and print the report path."""
    example_main("E12", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""E13 — the same controllers on MuJoCo arms and on the smms model (needs the mujoco extra).

ur5-etc (Algorithm 1) and panda-etcom (Algorithm 2) with plant.engine = "model" and "mujoco":
events, transmissions, synchronization of the arms and the largest distance between the two
runs' joint trajectories.

Usage (headless; writes report.html, figures/ and the raw numbers into --out)::

    python examples/e13_mujoco_plants.py --out e13-out            # full level
    python examples/e13_mujoco_plants.py --quick --out e13-out    # CI level (short runs)
    python examples/e13_mujoco_plants.py --tiny --out /tmp/e13    # seconds-long smoke run

The experiment logic lives in :mod:`smms.experiments.e13`; this script only calls it.
"""

from __future__ import annotations

import sys

from smms.experiments import example_main


def main(argv: list[str] | None = None) -> int:
    """Run experiment E13 alone and print the report path."""
    example_main("E13", __doc__, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())

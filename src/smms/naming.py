"""Names the outputs use for agents and event kinds (results, plots, recordings, the console).

Index 0 is the master in every array with a leading agent axis, slaves are 1..N (DESIGN §1).
"""

from __future__ import annotations

#: event kinds of the event log, in the order of their codes (``smms.sim.books.EV_*``)
EVENT_KINDS = ("control", "forward", "backward")


def agent_name(k: int) -> str:
    """``0 → 'm'``, ``i → 's{i}'``."""
    return "m" if k == 0 else f"s{k}"

"""Many runs at once: scenarios that share a shape run in one compiled call over the cores.

:func:`run_many` is the entry point the sweep engine uses: it takes validated scenarios and
returns their summaries in order.
"""

from __future__ import annotations

from collections.abc import Sequence

from smms.scenario import Scenario


def run_many(scenarios: Sequence[Scenario], certify: bool = False) -> list[dict]:
    """Simulate every scenario and return its summary dict, in input order.

    Parameters
    ----------
    scenarios : sequence of Scenario
    certify : bool
        Add the ``certified`` block (:func:`smms.certificates.certified_status`).
    """
    from smms.simulate import simulate

    out = []
    for sc in scenarios:
        s = simulate(sc, progress=False).summary
        if certify:
            from smms.certificates import certified_status

            s["certified"] = certified_status(sc)
        out.append(s)
    return out

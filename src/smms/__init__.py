"""smms — single-master multi-slave teleoperation with event-triggered control and communication.

Implements Li, Li, Liu, Dong & Johansson, "Event-triggered control and communication for
single-master multi-slave teleoperation systems with Try-Once-Discard protocol" (IEEE T-Cyb):
virtual observers, adaptive controllers, the TOD protocol on the slave-to-master channel,
time-varying delays, event-triggered control (Algorithm 1) and event-triggered communication
(Algorithm 2), and the LMI certificates of Lemma 1 and Theorems 1-2.

The public API is imported lazily so that ``import smms`` stays cheap.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["Scenario", "load_scenario", "simulate", "Result", "certify", "__version__"]


def __getattr__(name: str):
    if name in ("Scenario", "load_scenario"):
        from smms import scenario

        return getattr(scenario, name)
    if name == "simulate":
        from smms.simulate import simulate

        return simulate
    if name == "Result":
        from smms.result import Result

        return Result
    if name == "certify":
        from smms.stability import certify

        return certify
    raise AttributeError(f"module 'smms' has no attribute {name!r}")

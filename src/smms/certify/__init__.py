"""The certificates: the LMIs of Lemma 1 and Theorems 1–2, solved and searched.

``lmis`` (the matrices), ``conic`` (their cvxpy forms), ``stability`` (:func:`certify`, the
solver discipline, :class:`Certificate`), ``search`` (largest certified h, d, c; scaling in N),
``certificates`` (scenario ↔ certificate). ``smms.certify.certify``, ``Design`` and
``Certificate`` are importable from here (lazily: cvxpy loads on first use).
"""

from __future__ import annotations

from typing import Any

__all__ = ["certify", "Design", "Certificate"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from smms.certify import stability

        return getattr(stability, name)
    raise AttributeError(f"module 'smms.certify' has no attribute {name!r}")

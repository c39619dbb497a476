"""Numba's inlining of ``inline="always"`` functions in linear time (compile time only).

The planar2 lane kernels (:mod:`smms.sim.lanes`) inline a tree of small functions
(``_lane`` → 4 × ``_rhs`` → the paper's laws and the closed-form dynamics), so that LLVM sees
one straight-line body per lane and vectorizes the lane loop. Numba inlines a callee by
deep-copying its IR (``InlineWorker.inline_ir``, twice per call site), and it copies the
blocks one at a time, each with a fresh ``copy.deepcopy`` memo. Every variable refers to the
function's scope, which holds every variable, so each block's copy copies the whole scope
again: the cost is blocks × variables per copy, and the blocks and variables grow together as
the inlined tree does. In a fresh cache this was ~70 % of the planar2 engine's cold compile
(cProfile: 531 of 702 s in ``deepcopy``, 62 M calls; Numba 0.68). Known upstream:
numba/numba#8989, numba/numba#9204; NVIDIA/numba-cuda#688.

:func:`install` makes those per-block copies of one ``inline_ir`` call share one memo per
source scope. That is the copy ``copy.deepcopy(blocks)`` of all blocks at once would make: the
same objects, shared as in the source IR, each copied once. The compiled code is the same
(``tests/test_numba_inline.py`` compares the LLVM IR of an inline tree compiled with and
without it); cached kernels are unaffected (Numba's cache keys do not see it).

It is a patch of a Numba internal: it installs only where that internal is as described
(``numba.core.inline_closurecall`` uses the ``copy`` module and ``InlineWorker.inline_ir``
exists), else does nothing; ``SMMS_NUMBA_LINEAR_INLINE=0`` turns it off.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import os
import threading
import types
from collections.abc import Iterator

_STATE = threading.local()
_INSTALLED = {"done": False, "active": False}


def _memos() -> list[dict[int, dict]]:
    stack = getattr(_STATE, "stack", None)
    if stack is None:
        stack = _STATE.stack = []
    return stack


class _CopyModule(types.ModuleType):
    """The ``copy`` module as ``inline_closurecall`` sees it: ``deepcopy`` of an IR block
    inside an ``inline_ir`` call uses that call's memo for the block's scope; everything else
    is the ``copy`` module's."""

    def __init__(self, block_type: type) -> None:
        super().__init__("copy")
        self._block_type = block_type

    def deepcopy(self, x, memo=None, _nil=None):  # noqa: D102 - copy.deepcopy's signature
        stack = _memos()
        if memo is None and stack and isinstance(x, self._block_type) and _INSTALLED["active"]:
            memo = stack[-1].setdefault(id(x.scope), {})
        return copy.deepcopy(x, memo)

    def __getattr__(self, name: str):
        return getattr(copy, name)


def install() -> bool:
    """Install the linear-time block copy into Numba's inliner (idempotent). Returns whether
    it is active."""
    if _INSTALLED["done"]:
        return _INSTALLED["active"]
    _INSTALLED["done"] = True
    if os.environ.get("SMMS_NUMBA_LINEAR_INLINE", "1") == "0":
        return False
    try:
        from numba.core import inline_closurecall as icc
        from numba.core import ir
    except ImportError:  # pragma: no cover - a Numba without these modules
        return False
    worker = getattr(icc, "InlineWorker", None)
    if getattr(icc, "copy", None) is not copy or worker is None or \
            not hasattr(worker, "inline_ir") or not hasattr(ir, "Block"):
        return False
    original = worker.inline_ir

    @functools.wraps(original)
    def inline_ir(self, *args, **kwargs):
        stack = _memos()
        stack.append({})  # one memo per source scope, for this call's copies only
        try:
            return original(self, *args, **kwargs)
        finally:
            stack.pop()

    worker.inline_ir = inline_ir
    icc.copy = _CopyModule(ir.Block)
    _INSTALLED["active"] = True
    return True


@contextlib.contextmanager
def per_block_copies() -> Iterator[None]:
    """Numba's own per-block copies while the block is open (the reference the tests compare
    the installed copy against)."""
    was = _INSTALLED["active"]
    _INSTALLED["active"] = False
    try:
        yield
    finally:
        _INSTALLED["active"] = was

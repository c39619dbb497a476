"""The linear-time inliner copy (:mod:`smms.numba_inline`): the same compiled code as Numba's
own per-block copies, with far fewer object copies.

An inline tree like the lane kernels' (nested ``inline="always"`` functions with branches) is
compiled twice from fresh dispatchers, once with the installed copy and once with Numba's own
(:func:`smms.numba_inline.per_block_copies`); the LLVM IR must be the same text (up to the
dispatchers' unique ids in the symbol names) and the results the same bits. The planar2
kernels themselves are compared bit for bit against the reference runs and the NumPy
reference elsewhere (tests/test_engine.py, tests/test_reference.py)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from numba import njit
from numba.core import ir

from smms import numba_inline


@njit(inline="always")
def _leaf(x, y):
    return min(x, y) if x > 0.0 else max(x, -y)


@njit(inline="always")
def _mid(x, y):
    a = _leaf(x, y)
    b = _leaf(y, x)
    if a > b:
        return a - b
    return b - a + (0.5 if x > y else 0.25)


@njit(inline="always")
def _top(x, y):
    return _mid(x, y) + _mid(y, x) * _mid(x + 1.0, y) - _mid(x, 2.0 * y)


def _kernel(v):
    s = 0.0
    for i in range(v.size - 1):
        s += _top(v[i], v[i + 1])
    return s


def _normalized_llvm(dispatcher) -> str:
    text = dispatcher.inspect_llvm(dispatcher.signatures[0])
    # symbol names carry the dispatcher's unique id and the module's name
    text = re.sub(r"_kernel\w*", "_kernel", text)
    text = re.sub(r"\[\d+ x i8\]", "[L x i8]", text)  # the names' string constants
    # block labels and inlined variables' versions come from process-wide counters
    text = re.sub(r"\bB\d+", "B", text)
    text = re.sub(r"_v\d+", "_v", text)
    text = re.sub(r"\s*;.*$", "", text, flags=re.MULTILINE)  # comments (block predecessors)
    return re.sub(r"\d{5,}", "N", text)


def _compile_counting(monkeypatch) -> tuple[object, int]:
    copies = {"n": 0}
    original = ir.Var.__deepcopy__

    def counting(self, memo):
        copies["n"] += 1
        return original(self, memo)

    monkeypatch.setattr(ir.Var, "__deepcopy__", counting)
    f = njit(cache=False)(_kernel)
    f.compile("float64(float64[::1])")
    monkeypatch.setattr(ir.Var, "__deepcopy__", original)
    return f, copies["n"]


def test_installed_copy_compiles_the_same_code_with_fewer_copies(monkeypatch):
    if not numba_inline.install():
        pytest.skip("smms.numba_inline is not installed (SMMS_NUMBA_LINEAR_INLINE=0, or this "
                    "Numba's inliner differs from the one it patches): compiles are slower, "
                    "results unaffected")
    fast, n_fast = _compile_counting(monkeypatch)
    with numba_inline.per_block_copies():
        plain, n_plain = _compile_counting(monkeypatch)
    assert _normalized_llvm(fast) == _normalized_llvm(plain)
    v = np.random.default_rng(7).normal(size=257)
    assert fast(v) == plain(v)
    assert fast(v) == _kernel(v)  # and as the Python function (no fast-math anywhere)
    # the per-block copies copy every variable of the scope once per block
    print(f"Var copies: {n_fast} (one memo per scope) vs {n_plain} (per block)")
    assert n_fast * 2 < n_plain, (n_fast, n_plain)


def test_deepcopy_outside_inlining_is_the_copy_modules():
    """The shim forwards everything else: a block copied outside ``inline_ir`` gets a fresh
    memo, and ``copy.copy`` is the copy module's."""
    import copy

    from numba.core import inline_closurecall as icc

    if not numba_inline.install():
        pytest.skip("smms.numba_inline is not installed")
    assert icc.copy.copy is copy.copy
    scope = ir.Scope(None, ir.Loc("f", 1))
    block = ir.Block(scope, ir.Loc("f", 1))
    a, b = icc.copy.deepcopy(block), icc.copy.deepcopy(block)
    assert a is not b and a.scope is not b.scope

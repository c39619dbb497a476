"""The engine's polynomial sin/cos against the C library (numpy)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from smms.numerics import sincos


@njit
def _many(x, s, c):
    for i in range(x.size):
        s[i], c[i] = sincos(x[i])


def test_sincos_matches_libm_over_the_allowed_range():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-2**20, 2**20, 200_000), rng.uniform(-10, 10, 200_000),
                        np.arange(-64, 65) * np.pi / 4, [0.0, -0.0, 1e-300, 5e-324]])
    s = np.empty_like(x)
    c = np.empty_like(x)
    _many(x, s, c)
    assert np.max(np.abs(s - np.sin(x))) <= 4.5e-16
    assert np.max(np.abs(c - np.cos(x))) <= 4.5e-16


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e5, 1e5, allow_nan=False))
def test_sincos_python_and_compiled_agree(x):
    sp, cp = sincos.py_func(x)
    s = np.empty(1)
    c = np.empty(1)
    _many(np.array([x]), s, c)
    assert sp == s[0] and cp == c[0]
    assert abs(sp * sp + cp * cp - 1.0) < 1e-15


def test_non_finite_input_gives_non_finite_output():
    s = np.empty(3)
    c = np.empty(3)
    _many(np.array([np.inf, -np.inf, np.nan]), s, c)
    assert not np.any(np.isfinite(s) & np.isfinite(c))

"""Numerical kernels shared by the compiled loop: a vectorizable, branch-free sin/cos.

``math.sin``/``math.cos`` compile to calls into the C library, which stop LLVM from
vectorizing a loop over agents. :func:`sincos` computes both from one Cody–Waite reduction
modulo π/2 (three-part constant, exact for |x| < 2²⁰) and the fdlibm minimax kernels on
[−π/4, π/4] (errors below 1 ulp there), selecting the quadrant without branches. For
|x| < 2²⁰ rad it agrees with the C library to within an ulp or so (``tests/test_numerics.py``);
beyond that the reduction loses accuracy, which is why ``limits.divergence`` is capped at 1e6.
Non-finite input gives non-finite output (the engine's divergence check catches the state).

References
----------
fdlibm ``k_sin.c``, ``k_cos.c`` and ``e_rem_pio2.c`` (Sun Microsystems, 1993).
"""

from __future__ import annotations

import math

from numba import njit
from numba.core.cpu import CPUTargetOptions

from smms.numba_inline import install as _linear_inline

_linear_inline()  # before any kernel compiles: Numba's inliner in linear time (compile only)

#: Compile options of kernels that never allocate: no reference counting (``_nrt``, a Numba
#: option without a public name; a release without it still compiles them, only slower).
#: Without it every read of an array out of a named tuple (the engines' Network, Books, the
#: chain kernels' Work) is an atomic incref/decref pair, which doubled the planar2 loop's
#: cost per step and stops LLVM from vectorizing the lane loops.
#: ``nogil``: the engines' entry points release the GIL, so that :mod:`smms.batch` runs many
#: runs on threads through the very kernels (and cache files) of a single run.
NO_REFCOUNT = {"cache": True, "nogil": True,
               **({"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") else {})}

_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of π/2
_PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
_PIO2_3 = 2.02226624879595063154e-21  # π/2 − PIO2_1 − PIO2_2
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(cache=True, inline="always")
def sincos(x):
    """(sin x, cos x), branch-free and vectorizable (see module docstring)."""
    q = float(math.floor(x * _TWO_OVER_PI + 0.5))
    r = ((x - q * _PIO2_1) - q * _PIO2_2) - q * _PIO2_3
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (
        _C5 + z * _C6))))))
    n = q - 4.0 * float(math.floor(q * 0.25))  # quadrant 0..3
    swap = (n == 1.0) | (n == 3.0)
    sn = c if swap else s
    cn = s if swap else c
    sn = -sn if n >= 2.0 else sn
    cn = -cn if (n == 1.0) | (n == 2.0) else cn
    return sn, cn

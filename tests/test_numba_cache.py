"""smms.numba_cache: Numba's cache files an smms kernel by its place in the package, so a new
clone (another absolute path) of the same kernels loads them instead of compiling them again;
anything outside the package keeps Numba's own locators."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys

import numba
import pytest

from smms.laws import network
from smms.numba_cache import PackageRelativeLocator


def _first_cached_kernel():
    for obj in vars(network).values():
        if isinstance(obj, numba.core.registry.CPUDispatcher) and obj._cache.__class__.__name__ \
                == "FunctionCache":
            return obj
    pytest.fail("smms.laws.network has no cached kernel")


def test_smms_kernels_are_filed_by_their_place_in_the_package():
    assert numba.config.CACHE_LOCATOR_CLASSES.split(",")[0] == \
        "smms.numba_cache.PackageRelativeLocator"
    kernel = _first_cached_kernel()
    loc = kernel._cache._impl.locator
    assert isinstance(loc, PackageRelativeLocator)
    # the path holds nothing of where the package sits on the disk
    assert loc.get_cache_path() == os.path.join(numba.config.CACHE_DIR, "smms", "laws")


def test_a_function_outside_the_package_gets_numbas_locators():
    def outside(x):
        return x + 1

    assert PackageRelativeLocator.from_function(outside, inspect.getfile(outside)) is None


def test_path_keyed_cache_on_request():
    """SMMS_NUMBA_PATH_CACHE=1 leaves Numba's locators (and a NUMBA_CACHE_LOCATOR_CLASSES of
    the user's own is never replaced)."""
    code = "import smms, numba; print(numba.config.CACHE_LOCATOR_CLASSES or '-')"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_LOCATOR_CLASSES"}
    out = subprocess.run([sys.executable, "-c", code], env={**env, "SMMS_NUMBA_PATH_CACHE": "1"},
                         capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "-", out.stderr
    out = subprocess.run([sys.executable, "-c", code],
                         env={**env, "NUMBA_CACHE_LOCATOR_CLASSES": "InTreeCacheLocator"},
                         capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "InTreeCacheLocator", out.stderr

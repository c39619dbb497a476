"""Numba's on-disk cache, located by where a kernel sits *in the package*, not on the disk.

Numba (0.68) files a cached kernel under ``NUMBA_CACHE_DIR/<dir>_<sha1 of the source file's
absolute directory>`` and checks it against a SHA-256 of the source file's content. The content
check is all a cache needs; the absolute path only makes every new clone, worktree or
re-install of the same source compile every kernel again (~80 s of CPU on 2 cores here: a
fresh clone's ``make test`` compiled as long with a filled cache as with an empty one).

:class:`PackageRelativeLocator` files a kernel of the ``smms`` package under
``NUMBA_CACHE_DIR/smms/<its directory relative to the package>`` instead. That is safe because
smms already keys the cache directory itself by a hash of every kernel source file and the
version (``smms._configure_numba_cache``): two trees share a cache directory only when their
kernels are the same text. A kernel outside the package gets Numba's own locators.
``smms/__init__`` installs it first in Numba's ``NUMBA_CACHE_LOCATOR_CLASSES`` setting (Numba's
own locators after it), unless that is set already; ``SMMS_NUMBA_PATH_CACHE=1`` keeps Numba's
path-keyed locators.
"""

from __future__ import annotations

import os

from numba.core import config
from numba.core.caching import UserProvidedCacheLocator

_PACKAGE = os.path.dirname(os.path.abspath(__file__))


class PackageRelativeLocator(UserProvidedCacheLocator):
    """Numba's user-provided-directory locator, with the subdirectory taken from the kernel's
    place in the ``smms`` package (``smms/sim``, ``smms/laws`` …) rather than from a hash of
    its absolute path; the content stamp and everything else are Numba's."""

    def __init__(self, py_func, py_file) -> None:
        super().__init__(py_func, py_file)
        rel = os.path.relpath(os.path.dirname(os.path.abspath(py_file)), _PACKAGE)
        self._cache_path = os.path.join(config.CACHE_DIR, "smms", rel)

    @classmethod
    def from_function(cls, py_func, py_file):
        """This locator for a kernel inside the package (with a cache directory set), else
        None (Numba tries its next locator)."""
        path = os.path.abspath(py_file)
        if not config.CACHE_DIR or os.path.commonpath([path, _PACKAGE]) != _PACKAGE:
            return None
        return super().from_function(py_func, py_file)

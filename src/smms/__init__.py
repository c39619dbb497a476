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


def _configure_numba_cache() -> None:
    """Point Numba's on-disk cache at a directory keyed by a hash of the compiled kernels.

    Numba invalidates a cached function only when its *own* source file changes, not when a
    kernel it calls (in another module) does; a stale cache then runs old code against new
    array layouts. Keying the cache directory by the kernels' source makes any change start a
    fresh cache. Base directory: ``$SMMS_CACHE_DIR``, else ``$NUMBA_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/smms`` (``~/.cache/smms``).
    """
    import hashlib
    import os
    import sys
    from pathlib import Path

    here = Path(__file__).parent
    digest = hashlib.sha256()
    for path in sorted(here.rglob("*.py")):
        text = path.read_bytes()
        if b"njit" in text:
            digest.update(str(path.relative_to(here)).encode() + b"\0" + text)
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    inherited = os.environ.get("SMMS_NUMBA_CACHE")
    if numba_dir and inherited and os.path.normpath(numba_dir) == os.path.normpath(inherited):
        # set by a parent smms process (a child inherits both): the base is its parent, so
        # the child shares the parent's cache instead of nesting a fresh, empty one inside it
        numba_dir = os.path.dirname(os.path.normpath(numba_dir))
    base = (os.environ.get("SMMS_CACHE_DIR") or numba_dir
            or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
                            "smms"))
    cache = os.path.join(base, f"numba-{__version__}-{digest.hexdigest()[:16]}")
    os.environ["SMMS_NUMBA_CACHE"] = cache
    os.environ["NUMBA_CACHE_DIR"] = cache
    # kernels filed by their place in the package, not on the disk (smms.numba_cache): a new
    # clone of the same kernels loads them instead of compiling them again
    locators = None
    if os.environ.get("SMMS_NUMBA_PATH_CACHE") != "1" and \
            not os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES"):
        locators = ",".join(["smms.numba_cache.PackageRelativeLocator",
                             "UserProvidedCacheLocator", "InTreeCacheLocator",
                             "UserWideCacheLocator", "IPythonCacheLocator", "ZipCacheLocator"])
        os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = locators
    if "numba" in sys.modules:  # numba read its configuration already
        import numba

        numba.config.CACHE_DIR = cache
        if locators is not None:
            numba.config.CACHE_LOCATOR_CLASSES = locators


_configure_numba_cache()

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
    if name == "certify":  # the package: smms.certify.certify, smms.certify.Design, ...
        import smms.certify

        return smms.certify
    raise AttributeError(f"module 'smms' has no attribute {name!r}")

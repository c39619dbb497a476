"""What the node fork server loads before its first fork (:mod:`smms.live.launch`).

Importing this module imports every module a node runs (the node roles, the slave groups, the
recorders, the command-line entry point) and sets Numba's CPU target up — the typing and target
registries that Numba otherwise builds when a process's first compiled kernel loads (~0.6 s,
with SciPy's BLAS bindings). It opens no session: Zenoh is first imported in the forked node.

A launcher that starts the server for one run (:func:`smms.live.launch.ensure_server`) names
that run in ``SMMS_FORKSERVER_WARM``; the server then loads the run's per-agent kernels too
(:func:`warm_run`: from Numba's cache, or compiled into it on a first run), once, before its
first fork, instead of the launcher loading them and every node loading them again. Without
that variable (a server started earlier, for another run) it loads no kernel: the launcher
warms the cache and each node loads what it runs. A failure here only costs speed: the node
then loads what it needs itself.
"""

from __future__ import annotations


def _preload() -> None:
    from numba.core.registry import cpu_target

    import smms.cli  # noqa: F401 - a console-script launcher's main module, re-run by each fork
    import smms.live.cli  # noqa: F401
    import smms.live.medium_nodes  # noqa: F401
    import smms.live.nodes  # noqa: F401
    import smms.live.recording  # noqa: F401
    import smms.live.robot_nodes  # noqa: F401
    import smms.live.slave_group  # noqa: F401
    import smms.scenario  # noqa: F401

    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()


def warm_run() -> None:
    """Load (or compile) the kernels of the run named in ``SMMS_FORKSERVER_WARM`` (JSON:
    ``scenario``, ``overrides``, ``groups``; :func:`smms.live.run.warm_kernels`), and remove
    the variable."""
    import json
    import os

    from smms.live.launch import WARM_ENV

    spec = os.environ.pop(WARM_ENV, None)
    if not spec:
        return
    from smms.live.run import warm_kernels
    from smms.scenario import load_scenario

    run = json.loads(spec)
    warm_kernels(load_scenario(run["scenario"], run["overrides"]), run["groups"])


try:
    _preload()
    warm_run()
except Exception:  # noqa: BLE001 - a node imports (and loads) what is missing itself
    pass

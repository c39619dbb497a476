"""What the node fork server loads before its first fork (:mod:`smms.live.launch`).

Importing this module imports every module a node runs (the node roles, the slave groups, the
recorders, the command-line entry point) and sets Numba's CPU target up — the typing and target
registries that Numba otherwise builds when a process's first compiled kernel loads (~0.6 s,
with SciPy's BLAS bindings). It compiles nothing and opens no session: no kernel is compiled here
(the launcher compiled the run's kernels into Numba's cache; a node loads them), and Zenoh is
first imported in the forked node. A failure here only costs speed: the node then loads what it
needs itself.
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


try:
    _preload()
except Exception:  # noqa: BLE001 - a node imports what is missing itself
    pass

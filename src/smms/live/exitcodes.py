"""The exit codes of the live commands (``smms live``, ``smms node``, ``smms merge``), the same
as ``smms run``'s: 0 ok, 1 error or a ``failed`` run, 2 usage, 3 diverged, 4 a ``degraded``
run, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM); docs/live.md, "Faults and safety"."""

from __future__ import annotations

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_DIVERGED, EXIT_DEGRADED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143
#: a run's (or a node's) status → its exit code
STATUS_EXIT = {"ok": EXIT_OK, "degraded": EXIT_DEGRADED, "failed": EXIT_ERROR,
               "diverged": EXIT_DIVERGED, "interrupted": EXIT_INTERRUPTED}

__all__ = ["EXIT_DEGRADED", "EXIT_DIVERGED", "EXIT_ERROR", "EXIT_INTERRUPTED", "EXIT_OK",
           "EXIT_TERMINATED", "EXIT_USAGE", "STATUS_EXIT"]

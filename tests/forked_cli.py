"""`python -m smms.cli ARGS` for the tests that check what the command line says and exits
with, forked from the preloaded server of smms.live.launch instead of a fresh interpreter
(~0.5 s less per call: the imports and Numba's set-up are done once per test process).

The fork runs ``smms.cli:main`` — the console script's entry point — in a process of its own:
its own stdout and stderr (file descriptors, so a traceback or a C-level message is caught as
from a subprocess), exit code, signal handlers, working directory and environment. Where the
platform has no forkserver it is a plain subprocess. The tests of the interpreter's own start
(`python -m smms.cli` in tests/test_cli.py, the Ctrl-C and FIFO cases) keep real subprocesses.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from smms.live.launch import ForkedProcess, default_node_start


def run_cli(args: Sequence[str], *, env: Mapping[str, str] | None = None,
            timeout: float = 120, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """As ``subprocess.run([python, -m, smms.cli, *args], capture_output=True, text=True,
    env=env, timeout=timeout, cwd=cwd)``: on a timeout the process is killed and
    :class:`subprocess.TimeoutExpired` raised."""
    env = dict(os.environ if env is None else env)
    if default_node_start() != "fork":
        return subprocess.run([sys.executable, "-m", "smms.cli", *args], capture_output=True,
                              text=True, env=env, timeout=timeout, cwd=cwd)
    with tempfile.TemporaryDirectory(prefix="smms-cli-") as d:
        out, err = Path(d) / "stdout", Path(d) / "stderr"
        p = ForkedProcess("smms.cli:main", list(args), out, err, env, "smms-cli", cwd)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)
            raise
        return subprocess.CompletedProcess(["smms", *args], p.returncode,
                                           out.read_text(errors="replace"),
                                           err.read_text(errors="replace"))

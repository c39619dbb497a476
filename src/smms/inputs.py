"""Input paths: regular files only (issue 22). A FIFO would block ``open`` forever, a device
such as ``/dev/zero`` would be read without end; both are refused before they are opened, by
every reader of a user-given path (the scenario TOML, ``plant.urdf``, a delay trace, a key
file: :mod:`smms.live.keyfile`)."""

from __future__ import annotations

import os
import stat


def special_file(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be read as a file — ``"is a FIFO, not a regular file"`` (also a
    device or a socket) — or None for a regular file, a directory or a missing path (the
    callers name those themselves). Never opens the path."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or
            stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode) else "a special file")
    return f"is {kind}, not a regular file"

r"""Reading a session key file safely (docs/live.md, "Keys"): what :func:`smms.live.messages
.load_key` reads before it parses the hex.

A key file must be a regular file (no FIFO, device, directory: opened non-blocking and checked
on the open descriptor, so ``/dev/zero`` or a FIFO cannot hang or flood the reader), at most
:data:`MAX_KEY_FILE` bytes, UTF-8/ASCII text holding exactly one key, and readable by its
owner only (mode 0600 or stricter). A group- or world-readable file is refused unless the
caller allows it (``--insecure-key``), and then a warning names the file and its mode.
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

MAX_KEY_FILE = 512  # bytes: a 32-byte key is 65 bytes of hex and a newline


def read_key_text(path: str | Path, *, insecure: bool = False) -> str:
    """The single hex token of the key file ``path``.

    Parameters
    ----------
    path : path-like
    insecure : bool
        Accept a group/world-readable file (with a warning on stderr) instead of refusing it.

    Raises
    ------
    ValueError
        Naming the file and the reason: cannot open, not a regular file, larger than
        :data:`MAX_KEY_FILE` bytes, not text, no key or more than one, readable by others.
        The message never contains the file's content.
    """
    where = f"key file {path}"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ValueError(f"{where}: cannot read: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{where}: not a regular file")
        if st.st_size > MAX_KEY_FILE:
            raise ValueError(f"{where}: {st.st_size} bytes, a key file holds at most "
                             f"{MAX_KEY_FILE} (one hex key)")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            msg = (f"{where}: mode {mode:04o} lets other users read the session key "
                   f"(chmod 600 {path})")
            if not insecure:
                raise ValueError(msg + "; --insecure-key accepts it")
            sys.stderr.write(f"smms: warning: {msg}\n")
        raw = os.read(fd, MAX_KEY_FILE + 1)
    except OSError as exc:
        raise ValueError(f"{where}: cannot read: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(raw) > MAX_KEY_FILE:
        raise ValueError(f"{where}: more than {MAX_KEY_FILE} bytes (one hex key)")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not a text file (binary data; a key file holds one "
                         "hex key, as `smms key new` writes)") from None
    tokens = text.split()
    if len(tokens) != 1:
        raise ValueError(f"{where}: holds {len(tokens)} keys, need exactly one hex key")
    return tokens[0]

r"""Session keys (docs/live.md, "Keys"): the HMAC key object (:class:`SessionKey`), a fresh
key, writing a key file (mode 0600) and reading one safely (:func:`load_key`).

A key file must be a regular file (no FIFO, device, directory: opened non-blocking and checked
on the open descriptor, so ``/dev/zero`` or a FIFO cannot hang or flood the reader), at most
:data:`MAX_KEY_FILE` bytes, UTF-8/ASCII text holding exactly one key, and readable by its
owner only (mode 0600 or stricter). A group- or world-readable file is refused unless the
caller allows it (``--insecure-key``), and then a warning names the file and its mode.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import sys
from pathlib import Path

KEY_ENV = "SMMS_KEY"
MIN_KEY_BYTES = 16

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


class SessionKey:
    """An HMAC session key whose bytes are never shown by ``repr``/``str``.

    Parameters
    ----------
    raw : bytes
        At least :data:`MIN_KEY_BYTES` bytes.
    """

    __slots__ = ("_raw", "_mac")

    def __init__(self, raw: bytes) -> None:
        if not isinstance(raw, bytes | bytearray) or len(raw) < MIN_KEY_BYTES:
            raise ValueError(f"session key: need at least {MIN_KEY_BYTES} bytes")
        self._raw = bytes(raw)
        self._mac = hmac.new(self._raw, digestmod=hashlib.sha256)

    @property
    def raw(self) -> bytes:
        """The key bytes (write them only to a 0600 file or a child's environment)."""
        return self._raw

    def hex(self) -> str:
        """The key as hex (the ``SMMS_KEY`` format)."""
        return self._raw.hex()

    def fingerprint(self) -> str:
        """8 hex digits that identify the key without revealing it (safe to log)."""
        return hashlib.sha256(b"smms-key-fingerprint" + self._raw).hexdigest()[:8]

    def mac(self, data: bytes | memoryview) -> bytes:
        """HMAC-SHA256 of ``data``."""
        m = self._mac.copy()
        m.update(data)
        return m.digest()

    def __repr__(self) -> str:
        return f"SessionKey(<{len(self._raw)} bytes>, fingerprint={self.fingerprint()})"

    __str__ = __repr__


def generate_key() -> SessionKey:
    """A fresh random 32-byte session key (``smms live`` makes one per run)."""
    return SessionKey(secrets.token_bytes(32))


def write_key(path: str | Path, key: SessionKey, *, exclusive: bool = False) -> Path:
    """Write ``key`` as hex to ``path`` with mode 0600 (created or truncated; ``exclusive``:
    refuse an existing path, FileExistsError). Never follows a symlink at ``path``."""
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | \
        (os.O_EXCL if exclusive else os.O_TRUNC)
    fd = os.open(path, flags, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex() + "\n")
    os.chmod(path, 0o600)
    return path


def _parse_hex(text: str, where: str) -> SessionKey:
    try:
        raw = bytes.fromhex(text.strip())
    except ValueError:
        raise ValueError(f"{where}: not a hex string") from None
    if len(raw) < MIN_KEY_BYTES:
        raise ValueError(f"{where}: key too short ({len(raw)} bytes, need ≥ {MIN_KEY_BYTES})")
    return SessionKey(raw)


def load_key(path: str | Path | None = None, *, env: str = KEY_ENV,
             insecure: bool = False) -> SessionKey:
    """The session key from ``path`` (hex text) if given, else from ``$SMMS_KEY`` (hex).

    The file is checked first (:func:`smms.live.keyfile.read_key_text`: a regular file of at
    most 512 bytes holding exactly one key, mode 0600 unless ``insecure``).

    Raises
    ------
    ValueError
        Naming the file or the variable and the reason (missing, not a regular file, too
        large, readable by others, not hex, too short); the message never contains the key.
    """
    if path is not None:
        return _parse_hex(read_key_text(path, insecure=insecure), f"key file {path}")
    text = os.environ.get(env)
    if not text:
        raise ValueError(f"session key: give a key file or set ${env} (hex)")
    return _parse_hex(text, f"${env}")

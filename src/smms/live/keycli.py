r"""``smms key new FILE``: a fresh session key file for a multi-machine live run (docs/live.md,
"Keys"): 32 random bytes as hex, mode 0600, never through a symlink; an existing FILE is
refused unless ``--force``. Prints the key's fingerprint (never the key)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_key_command(subparsers) -> None:
    """Register ``smms key new`` on the main parser's subparsers."""
    k = subparsers.add_parser("key", help="session key files for smms node (docs/live.md)")
    ks = k.add_subparsers(dest="key_cmd", required=True)
    new = ks.add_parser("new", help="write a new random session key file (mode 0600)")
    new.add_argument("file", metavar="FILE")
    new.add_argument("--force", action="store_true", help="replace an existing FILE")
    new.set_defaults(func=cmd_key_new)


def cmd_key_new(args: argparse.Namespace) -> int:
    """Write the key; exit 0, or 2 naming FILE and the reason."""
    from smms.live.messages import generate_key, write_key

    path = Path(args.file)
    if path.is_symlink():
        sys.stderr.write(f"smms: error: key file {path}: is a symlink (not written through "
                         "it)\n")
        return 2
    if path.exists() and not path.is_file():
        sys.stderr.write(f"smms: error: key file {path}: exists and is not a regular file\n")
        return 2
    key = generate_key()
    try:
        if args.force and path.exists():
            path.unlink()
        write_key(path, key, exclusive=True)
    except FileExistsError:
        sys.stderr.write(f"smms: error: key file {path}: exists (--force replaces it)\n")
        return 2
    except OSError as exc:
        sys.stderr.write(f"smms: error: key file {path}: cannot write: {exc.strerror}\n")
        return 2
    print(f"wrote {path} (mode 0600), key fingerprint {key.fingerprint()}")
    return 0

"""Output directories that are complete or absent: checked first, written aside, renamed last.

Every command that writes a directory (``smms run --out``, ``smms reproduce --out``) goes
through :class:`AtomicDir`:

1. :meth:`AtomicDir.check` — before any work: the path is not empty, not a file, not inside a
   file; an existing non-empty directory is refused unless ``force`` (and even then only when
   it holds nothing but files that smms writes); the parent is writable (proved by creating the
   temporary sibling ``.NAME.smms-tmp-XXXX`` now) and has room for the estimated size;
2. the command writes into :attr:`AtomicDir.tmp`;
3. :meth:`AtomicDir.commit` renames the temporary directory to the final name (with
   ``force``, the earlier directory is moved aside first and deleted after the rename); Ctrl-C
   is held off during the renames;
4. on any error or Ctrl-C, :meth:`AtomicDir.discard` deletes the temporary directory and any
   parent directory it created: an earlier results directory is left byte-identical, and
   nothing half-written is left behind.

A single output file (``smms run --mcap FILE``) goes through :class:`AtomicFile` the same
way: checked before any work (not a symlink, not a directory or device, an existing file only
with ``force``, the directory writable — proved by creating the temporary sibling), written
aside, and renamed over the final name (``os.replace``) only when complete.

Errors are :class:`OutputError`, one line naming the flag, the path and the reason.

Public API: :class:`OutputError`, :class:`AtomicDir`, :class:`AtomicFile`, :func:`check_target`,
:func:`make_dirs`, :func:`remove_created`, :func:`human_bytes`, :data:`RUN_FILES`,
:data:`REPORT_FILES`.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

TMP_SUFFIX = ".smms-tmp"
OLD_SUFFIX = ".smms-old"
#: what ``smms run --out`` writes (a directory holding only these may be replaced with --force)
RUN_FILES = re.compile(r"^(summary\.json|result\.npz|scenario\.toml|files"
                       r"|[\w.-]+\.(png|pdf|svg|mcap))$")
#: what ``smms reproduce --out`` writes (top-level entries)
REPORT_FILES = re.compile(r"^(report\.html|summary\.json|figures|E\d+)$")


class OutputError(ValueError):
    """An output path that cannot be used: names the flag, the path and the reason."""

    def __init__(self, flag: str, path: str | Path, reason: str):
        self.flag = flag
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{flag} {str(path)!r}: {reason}")


def human_bytes(n: float) -> str:
    """``1536 → '1.5 KB'`` (powers of 1024)."""
    n = float(n)
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1024 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PB"  # pragma: no cover


def _why(exc: OSError) -> str:
    """The reason of an OS error in words (``permission denied``, ``no space left…``)."""
    if exc.errno is not None:
        return os.strerror(exc.errno).lower()
    return str(exc) or type(exc).__name__  # pragma: no cover


def check_target(path: str | Path | None, flag: str = "--out") -> Path:
    """Reject an output path that can never be a directory, before any work.

    Returns the absolute path. Raises :class:`OutputError` for an empty path, an existing
    file, a path inside a file (a parent that is not a directory) or a path that names no
    directory of its own (``.``, ``..``, ``/``).
    """
    if path is None or str(path).strip() == "":
        raise OutputError(flag, "" if path is None else path,
                          "an empty path (give a directory name)")
    p = Path(os.path.abspath(os.path.expanduser(str(path))))
    if p.parent == p or Path(str(path)).name in ("", ".", ".."):
        raise OutputError(flag, path, "names no directory of its own (give a new directory "
                          "name, e.g. --out results/run1)")
    if p.exists() and not p.is_dir():
        raise OutputError(flag, path, "exists and is a file, not a directory")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(flag, path, f"{parent} is a file, not a directory")
            break
    return p


def make_dirs(p: Path, flag: str = "--out") -> list[Path]:
    """``mkdir -p p``; returns the directories it created (deepest last), for cleanup.

    Raises :class:`OutputError` naming the flag and the reason when a directory cannot be
    created (permission denied, read-only file system, a file in the way…).
    """
    missing = []
    q = p
    while not q.exists():
        missing.append(q)
        if q.parent == q:  # pragma: no cover
            break
        q = q.parent
    created: list[Path] = []
    try:
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
    except FileExistsError:  # another process made it meanwhile
        pass
    except OSError as exc:
        remove_created(created)
        raise OutputError(flag, p, f"cannot create directory {exc.filename or p}: "
                          f"{_why(exc)}") from None
    return created


def remove_created(created: list[Path]) -> None:
    """Remove directories :func:`make_dirs` created, deepest first, if they are empty."""
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            break


@contextmanager
def no_interrupt() -> Iterator[None]:
    """Hold off SIGINT (Ctrl-C) for a short critical section; a Ctrl-C pressed meanwhile is
    delivered at the end. A no-op outside the main thread or without ``pthread_sigmask``."""
    usable = (hasattr(signal, "pthread_sigmask")
              and threading.current_thread() is threading.main_thread())
    if usable:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if usable:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


class AtomicDir:
    """A results directory written under a temporary sibling name and renamed at the end.

    Parameters
    ----------
    path : str or Path
        The final directory.
    flag : str
        The option that named it (for messages), e.g. ``"--out"``.
    force : bool
        Replace an existing non-empty directory, if every entry in it matches ``owned``.
    owned : re.Pattern, optional
        Names of the entries smms writes there (:data:`RUN_FILES`, :data:`REPORT_FILES`).
        Without it, ``force`` replaces any directory.
    need_bytes : float
        Estimated size of the outputs; refused when the file system has less room.

    Examples
    --------
    >>> out = AtomicDir("results/run1").check()      # doctest: +SKIP
    >>> write_everything(out.tmp); out.commit()       # doctest: +SKIP
    """

    def __init__(self, path: str | Path | None, flag: str = "--out", *, force: bool = False,
                 owned: re.Pattern | None = None, need_bytes: float = 0.0):
        self.flag = flag
        self.given = path
        self.final = check_target(path, flag)
        self.force = force
        self.owned = owned
        self.need_bytes = float(need_bytes)
        self.tmp: Path | None = None
        self.created: list[Path] = []
        self.committed = False

    # ---------------------------------------------------------------- before the work
    def check(self) -> AtomicDir:
        """Refuse an unusable target now, and create the temporary sibling (which proves the
        parent writable). Returns ``self``."""
        final = self.final
        if final.is_dir() and any(final.iterdir()):
            if not self.force:
                raise OutputError(self.flag, self.given, "is an existing non-empty directory; "
                                  "nothing was changed in it. Use --force to replace it, or "
                                  "give a new directory")
            foreign = sorted(e.name for e in final.iterdir()
                             if self.owned is not None and not self.owned.match(e.name))
            if foreign:
                raise OutputError(self.flag, self.given, f"holds files smms did not write "
                                  f"({', '.join(foreign[:3])}{' …' if len(foreign) > 3 else ''})"
                                  "; refusing to replace it even with --force")
        self.created = make_dirs(final.parent, self.flag)
        try:
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=TMP_SUFFIX,
                                             dir=final.parent))
        except OSError as exc:
            remove_created(self.created)
            raise OutputError(self.flag, self.given, f"cannot write in {final.parent}: "
                              f"{_why(exc)}") from None
        if self.need_bytes > 0:
            free = shutil.disk_usage(final.parent).free
            if free < self.need_bytes:
                self.discard()
                raise OutputError(self.flag, self.given, f"the outputs need about "
                                  f"{human_bytes(self.need_bytes)}, but only "
                                  f"{human_bytes(free)} are free on its file system")
        return self

    # ---------------------------------------------------------------- after the work
    def write(self, fn: Callable[[Path], object]) -> Path:
        """Call ``fn(tmp)`` to write the outputs, then :meth:`commit`; on any error or Ctrl-C
        :meth:`discard` and re-raise (an :class:`OSError` as :class:`OutputError`)."""
        if self.tmp is None:
            self.check()
        try:
            fn(self.tmp)
        except OSError as exc:
            self.discard()
            where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
            raise OutputError(self.flag, self.given, f"writing the results failed{where}: "
                              f"{_why(exc)}; nothing was kept") from None
        except BaseException:
            self.discard()
            raise
        return self.commit()

    def commit(self) -> Path:
        """Rename the temporary directory to the final name (atomic on one file system)."""
        assert self.tmp is not None, "check() first"
        final = self.final
        with no_interrupt():
            old = None
            if final.exists():
                if not self.force and any(final.iterdir()):  # appeared meanwhile
                    self.discard()
                    raise OutputError(self.flag, self.given, "appeared while running and is "
                                      "not empty; nothing was changed in it")
                old = final.parent / f".{final.name}.{os.getpid()}{OLD_SUFFIX}"
                final.rename(old)
            try:
                self.tmp.rename(final)
            except OSError as exc:
                if old is not None:
                    old.rename(final)
                self.discard()
                raise OutputError(self.flag, self.given, f"could not move the results into "
                                  f"place: {_why(exc)}; nothing was changed") from None
            self.committed = True
            self.tmp = None
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        return final

    def discard(self) -> None:
        """Delete the temporary directory and the parents this object created."""
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
        if not self.committed:
            remove_created(self.created)
            self.created = []



class AtomicFile:
    """One output file written under a temporary sibling name and renamed at the end.

    Parameters
    ----------
    path : str or Path
        The final file.
    flag : str
        The option that named it (``"--mcap"``).
    force : bool
        Replace an existing regular file.
    within : AtomicDir, optional
        The run's results directory: a file named directly inside it (``--out R --mcap
        R/run.mcap``) is written into its temporary directory and moves with it.

    Raises
    ------
    OutputError
        From :meth:`check`: a symlink, a directory, a device or FIFO (``/dev/full``), an
        existing file without ``force``, a missing or unwritable directory.
    """

    def __init__(self, path: str | Path, flag: str = "--mcap", *, force: bool = False,
                 within: AtomicDir | None = None) -> None:
        if path is None or str(path).strip() == "":
            raise OutputError(flag, "" if path is None else path, "an empty path")
        self.flag, self.given, self.force = flag, path, force
        self.final = Path(os.path.abspath(os.path.expanduser(str(path))))
        self.within = within
        self.tmp: Path | None = None

    def check(self) -> AtomicFile:
        """Refuse an unusable path now and create the temporary sibling; returns ``self``."""
        f, flag, given = self.final, self.flag, self.given
        if self.within is not None and f.parent == self.within.final:
            if self.within.tmp is None:
                self.within.check()
            self.final = self.within.tmp / f.name  # renamed with the directory
            return self
        if self.within is not None and self.within.final in f.parents:
            raise OutputError(flag, given, f"inside --out {self.within.given} but not directly "
                              "in it (give FILE in the results directory itself, or outside)")
        if f.is_symlink():
            raise OutputError(flag, given, "is a symlink (smms does not write through one)")
        if f.exists():
            if not f.is_file():
                raise OutputError(flag, given, "exists and is not a regular file")
            if not self.force:
                raise OutputError(flag, given, "exists; nothing was changed in it. Use --force "
                                  "to replace it, or give a new file name")
        if not f.parent.is_dir():
            raise OutputError(flag, given, f"its directory {f.parent} does not exist")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{f.name}.", suffix=TMP_SUFFIX, dir=f.parent)
            os.close(fd)
        except OSError as exc:
            raise OutputError(flag, given, f"cannot write in {f.parent}: {_why(exc)}") from None
        self.tmp = Path(tmp)
        return self

    def write(self, fn: Callable[[Path], object]) -> Path:
        """Call ``fn(tmp)``, then rename onto the final path; on any error or Ctrl-C delete
        the temporary file and re-raise (an :class:`OSError` as :class:`OutputError`)."""
        if self.tmp is None and (self.within is None or self.final.parent != self.within.tmp):
            self.check()
        target = self.tmp if self.tmp is not None else self.final
        try:
            fn(target)
            if self.tmp is not None:
                with no_interrupt():
                    os.replace(self.tmp, self.final)
                    self.tmp = None
        except OSError as exc:
            self.discard()
            raise OutputError(self.flag, self.given, f"writing failed: {_why(exc)}; nothing "
                              "was kept") from None
        except BaseException:
            self.discard()
            raise
        return self.final

    def discard(self) -> None:
        """Delete the temporary file (idempotent)."""
        if self.tmp is not None:
            with contextlib.suppress(OSError):
                self.tmp.unlink()
            self.tmp = None

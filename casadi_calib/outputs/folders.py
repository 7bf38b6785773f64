"""Result folders replaced whole or not at all: a folder is assembled under a temporary name
and swapped in by one atomic exchange (``renameat2(RENAME_EXCHANGE)``) where Linux has it, else
by two renames; a writer killed between them leaves the previous folder aside, and
:func:`recover_folder` (run before every write and at the start of every batch) moves it back
and removes stray ``.tmp``/``.old`` siblings no live writer holds (``flock``). POSIX only."""

from __future__ import annotations

import contextlib
import ctypes
import errno as _errno
import fcntl
import functools
import glob
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from casadi_calib.errors import InputError


def output_folder(path: str | os.PathLike[str]) -> Path:
    """The folder ``path``, created with its parents if missing; :class:`InputError` naming it
    when it, or one of its parents, is an existing file (or cannot be created)."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError as err:
        raise InputError(f"cannot write into {folder}: it is a file, not a folder; give a "
                         "folder's name") from err
    except NotADirectoryError as err:
        raise InputError(f"cannot write into {folder}: a parent of it is a file, not a "
                         "folder") from err
    except OSError as err:
        raise InputError(f"cannot create the folder {folder}: {err.strerror or err}") from err
    return folder


def write_folder(folder: Path, fill: Callable[[Path], None],
                 ours: Callable[[Path], bool] | None = None) -> Path:
    """Build ``folder`` with ``fill(tmp)`` in a temporary sibling, then swap it in; on any error
    the existing folder stays as it was.

    The swap is one atomic exchange of the two folders where the system has it (Linux
    ``renameat2(RENAME_EXCHANGE)``); elsewhere two renames, the old folder first moved to a
    hidden ``.<name>.*.old`` sibling. A process killed between those renames leaves no folder:
    the next call for it (or :func:`recover_folder`) moves the old one back. Each temporary
    folder is locked (``flock``) while its writer lives, so leftovers of killed writers,
    ``.<name>.*.tmp`` and ``.<name>.*.old``, are told from a concurrent writer's and removed.
    A file or symbolic link at ``folder``, or a folder ``ours(folder)`` refuses, is never
    replaced: :class:`InputError`."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    recover_folder(folder)
    _refuse_foreign(folder, ours)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=folder.parent))
    with _locked(tmp):
        try:
            fill(tmp)
            umask = process_umask()
            # mkdtemp and the atomic writers' temporary files are private (0700, 0600).
            os.chmod(tmp, 0o777 & ~umask)
            for child in tmp.iterdir():
                os.chmod(child, 0o666 & ~umask)
            _refuse_foreign(folder, ours)  # again: it may have appeared while filling
            if not folder.exists():
                os.replace(tmp, folder)
            elif _exchange(tmp, folder):
                shutil.rmtree(tmp, ignore_errors=True)  # the old folder, now at tmp's path
            else:
                old = Path(
                    tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent)
                )
                with _locked(old):
                    os.replace(folder, old / folder.name)
                    os.replace(tmp, folder)
                    shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return folder


def process_umask() -> int:
    """The process's file-mode creation mask, read without setting it (``os.umask`` can only
    be read by setting it, and another thread creating a file meanwhile would get the
    temporary mask): Linux's ``/proc/self/status`` ``Umask:`` line (kernel >= 4.7), elsewhere
    ``0o777 & ~mode`` of a file created with mode 0o777 in a private temporary folder."""
    with contextlib.suppress(OSError, ValueError), open("/proc/self/status", "rb") as fh:
        for line in fh:
            if line.startswith(b"Umask:"):
                return int(line.split()[1], 8)
    with tempfile.TemporaryDirectory(prefix="casadi_calib-umask-") as folder:
        probe = os.path.join(folder, "probe")
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o777))
        return 0o777 & ~os.stat(probe).st_mode


def _refuse_foreign(folder: Path, ours: Callable[[Path], bool] | None) -> None:
    """:class:`InputError` when something that is not a folder to replace is at ``folder``: a
    file or a symbolic link (never a result folder), or a folder ``ours`` does not accept."""
    if not os.path.lexists(folder):
        return
    if folder.is_symlink() or not folder.is_dir():
        what = "a symbolic link" if folder.is_symlink() else "a file"
    elif ours is not None and not ours(folder):
        what = "a folder that is not a casadi_calib result folder"
    else:
        return
    raise InputError(f"{folder} is {what}: not replaced (move it, or write elsewhere)")


def recover_folder(folder: Path) -> None:
    """Undo what a writer of ``folder`` killed mid-way left: the previous folder moved back
    when the killed writer had moved it aside (:func:`write_folder`), then its unlocked
    temporary siblings removed. Live writers' folders are left alone."""
    if not folder.parent.is_dir():
        return
    stray = sorted(
        (p for p in folder.parent.glob(f".{glob.escape(folder.name)}.*")
         if p.suffix in (".tmp", ".old") and p.is_dir() and not p.is_symlink()),
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    for path in stray:
        fd = _try_lock(path)
        if fd is None:
            continue  # a live writer's
        try:
            moved = path / folder.name
            if path.suffix == ".old" and moved.is_dir() and not folder.exists():
                with contextlib.suppress(OSError):
                    os.replace(moved, folder)
            shutil.rmtree(path, ignore_errors=True)
        finally:
            os.close(fd)


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive ``flock`` on the folder ``path`` for the ``with`` block (released by the
    system if the process dies)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _try_lock(path: Path) -> int | None:
    """A descriptor of ``path`` holding its exclusive lock, or None if another process holds
    it (or it vanished)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap the paths ``a`` and ``b`` atomically; False where the system cannot (not Linux,
    an old kernel or C library, a file system without it)."""
    renameat2 = getattr(_libc(), "renameat2", None) if sys.platform == "linux" else None
    if renameat2 is None:
        return False
    done = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if done == 0:
        return True
    errno = ctypes.get_errno()
    if errno in (_errno.EINVAL, _errno.ENOSYS, _errno.ENOTSUP, _errno.EXDEV):
        return False
    raise OSError(errno, os.strerror(errno), str(b))


@functools.cache
def _libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None

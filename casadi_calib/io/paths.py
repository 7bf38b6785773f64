"""Paths given by the user (problem files, bags, ``[uses]`` files, URDFs), checked before
anything opens them: a symbolic-link loop or a name the file system refuses is an ``OSError``
with its reason (``Path.resolve`` raises ``RuntimeError`` for a loop before Python 3.13), and
anything but a regular file or a folder (a FIFO, a socket, a device) is refused, since opening
a FIFO blocks until something writes to it. A name holding a NUL character (TOML's ``\\u0000``)
is refused the same way, not with Python's ``ValueError``."""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

NUL = "the name holds a NUL character"
"""Why a name with a NUL cannot be a path (Python refuses it before any system call)."""


def resolved(path: Path) -> Path:
    """``path`` absolute, its symbolic links resolved; ``OSError`` (``ELOOP``,
    ``ENAMETOOLONG``, ...) when the system cannot."""
    try:
        return Path(str(path.resolve()))
    except RuntimeError as err:  # Python < 3.13's symlink loop
        raise OSError(errno.ELOOP, os.strerror(errno.ELOOP), str(path)) from err
    except ValueError as err:  # a NUL in the name, which no system call takes
        raise OSError(errno.EINVAL, NUL, str(path)) from err


def unreadable(path: Path, directory: bool = True) -> str | None:
    """Why ``path`` cannot be read as an input, in a few words, or None if it can: missing, a
    loop, a name too long, a folder where a file is expected (``directory=False``), or not a
    regular file. Checked with ``stat``: nothing is opened."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        return "no such file" if err.errno == errno.ENOENT else (err.strerror or str(err))
    except ValueError:  # a NUL in the name
        return NUL
    if stat.S_ISDIR(mode):
        return None if directory else "is a directory, expected a file"
    if not stat.S_ISREG(mode):
        kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "a device")
        return f"is {kind}, not a regular file"
    return None

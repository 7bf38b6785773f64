"""io/paths: why a path given by the user cannot be read, found by ``stat`` before anything
opens it (each kind of file the system has: a regular file, a folder, a FIFO, a socket, a
device; a missing one, a symbolic-link loop, a name too long), and ``resolved`` turning a loop
into an ``OSError`` with ``ELOOP``. tests/problem_file/test_spec.py checks the lines the
problem files' errors make of these."""

from __future__ import annotations

import errno
import os
import socket
from pathlib import Path

import pytest

from casadi_calib.io.paths import NUL, resolved, unreadable


def test_a_regular_file_and_a_folder_are_readable(tmp_path: Path) -> None:
    (tmp_path / "rec.bag").write_bytes(b"x")
    assert unreadable(tmp_path / "rec.bag") is None
    assert unreadable(tmp_path / "rec.bag", directory=False) is None
    assert unreadable(tmp_path) is None
    assert unreadable(tmp_path, directory=False) == "is a directory, expected a file"


def test_what_is_not_a_regular_file_is_named(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "fifo")
    assert unreadable(tmp_path / "fifo") == "is a FIFO, not a regular file"
    with socket.socket(socket.AF_UNIX) as server:
        server.bind(str(tmp_path / "sock"))
        assert unreadable(tmp_path / "sock") == "is a socket, not a regular file"
    assert unreadable(Path(os.devnull)) == "is a device, not a regular file"


def test_a_missing_file_a_loop_and_a_long_name_say_why(tmp_path: Path) -> None:
    assert unreadable(tmp_path / "missing.bag") == "no such file"
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    assert unreadable(tmp_path / "loop") == os.strerror(errno.ELOOP)
    assert unreadable(tmp_path / ("x" * 300)) == os.strerror(errno.ENAMETOOLONG)


def test_resolved_is_absolute_and_a_loop_is_an_oserror(tmp_path: Path, monkeypatch:
                                                       pytest.MonkeyPatch) -> None:
    (tmp_path / "real.toml").write_text("")
    (tmp_path / "link.toml").symlink_to("real.toml")
    monkeypatch.chdir(tmp_path)
    assert resolved(Path("link.toml")) == tmp_path.resolve() / "real.toml"
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    with pytest.raises(OSError) as caught:  # RuntimeError before Python 3.13, OSError since
        resolved(tmp_path / "loop")
    assert caught.value.errno == errno.ELOOP
    assert caught.value.strerror == os.strerror(errno.ELOOP)
    assert caught.value.filename == str(tmp_path / "loop")


def test_a_nul_in_the_name_is_refused_without_a_value_error(tmp_path: Path) -> None:
    """Python refuses a path holding a NUL (``ValueError: embedded null byte``) before any
    system call: unreadable says so, resolved raises the OSError of a name refused."""
    assert unreadable(tmp_path / "a\0b.bag") == NUL == "the name holds a NUL character"
    with pytest.raises(OSError) as caught:
        resolved(tmp_path / "a\0b.bag")
    assert (caught.value.errno, caught.value.strerror) == (errno.EINVAL, NUL)
    assert caught.value.filename == str(tmp_path / "a\0b.bag")

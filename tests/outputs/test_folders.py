"""outputs/folders.py in a temporary folder: result folders made, replaced whole or left as
they were, refused when something else is there; a killed writer's leftovers recovered or
removed, a live writer's (its flock held here) left alone; the umask read without setting it
(against /proc/self/status read here)."""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path
from unittest import mock

import pytest

from casadi_calib.errors import InputError
from casadi_calib.outputs import folders
from casadi_calib.outputs.folders import output_folder, process_umask, recover_folder, write_folder


def _fill(files: dict[str, str]) -> object:
    def fill(tmp: Path) -> None:
        for name, text in files.items():
            (tmp / name).write_text(text)
    return fill


def _siblings(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name != folder.name)


def test_an_output_folder_is_made_or_named_in_one_line(tmp_path: Path) -> None:
    deep = tmp_path / "a" / "b"
    assert output_folder(deep) == deep and deep.is_dir()
    assert output_folder(str(deep)) == deep
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError) as err:
        output_folder(tmp_path / "file")
    assert str(err.value) == (f"cannot write into {tmp_path / 'file'}: it is a file, not a "
                              "folder; give a folder's name")
    with pytest.raises(InputError) as err:
        output_folder(tmp_path / "file" / "sub")
    assert str(err.value) == (f"cannot write into {tmp_path / 'file' / 'sub'}: a parent of it "
                              "is a file, not a folder")
    denied = PermissionError(13, "Permission denied")
    with mock.patch.object(Path, "mkdir", side_effect=denied), pytest.raises(InputError) as err:
        output_folder(tmp_path / "ro")
    assert str(err.value) == f"cannot create the folder {tmp_path / 'ro'}: Permission denied"
    with mock.patch.object(Path, "mkdir", side_effect=OSError("no strerror")), \
            pytest.raises(InputError, match=r": no strerror$"):
        output_folder(tmp_path / "ro")


@pytest.mark.parametrize("exchange", [True, False])
def test_a_folder_is_replaced_whole(tmp_path: Path, exchange: bool) -> None:
    """A new folder, then a replacement: the old files gone, the new ones there with the
    umask's modes (0o750 and 0o640 for a umask of 0o027), no sibling left; by the atomic
    exchange or (where the system has none) two renames."""
    folder = tmp_path / "result"
    with mock.patch.object(folders, "process_umask", return_value=0o027):
        write_folder(folder, _fill({"a.txt": "1", "old.txt": "x"}))  # type: ignore[arg-type]
        with mock.patch.object(folders, "_exchange", wraps=folders._exchange) as swap:
            if not exchange:
                swap.side_effect = lambda a, b: False
            assert write_folder(folder, _fill({"a.txt": "2"})) == folder  # type: ignore[arg-type]
    assert swap.called
    assert sorted(p.name for p in folder.iterdir()) == ["a.txt"]
    assert (folder / "a.txt").read_text() == "2"
    assert os.stat(folder).st_mode & 0o777 == 0o750
    assert os.stat(folder / "a.txt").st_mode & 0o777 == 0o640
    assert _siblings(folder) == []


def test_a_failed_fill_leaves_the_old_folder(tmp_path: Path) -> None:
    folder = tmp_path / "result"
    write_folder(folder, _fill({"a.txt": "1"}))  # type: ignore[arg-type]

    def broken(tmp: Path) -> None:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_folder(folder, broken)
    assert sorted(p.name for p in folder.iterdir()) == ["a.txt"] and _siblings(folder) == []


def test_what_is_not_a_result_folder_is_never_replaced(tmp_path: Path) -> None:
    file = tmp_path / "result"
    file.write_text("mine")
    with pytest.raises(InputError) as err:
        write_folder(file, _fill({}))  # type: ignore[arg-type]
    assert str(err.value) == f"{file} is a file: not replaced (move it, or write elsewhere)"
    (tmp_path / "elsewhere").mkdir()
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "elsewhere")
    with pytest.raises(InputError, match=r"link is a symbolic link: not replaced"):
        write_folder(link, _fill({}))  # type: ignore[arg-type]
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "cat.jpg").write_text("meow")
    with pytest.raises(InputError) as err:
        write_folder(foreign, _fill({}), ours=lambda p: (p / "result.json").exists())  # type: ignore[arg-type]
    assert str(err.value) == (f"{foreign} is a folder that is not a casadi_calib result "
                              "folder: not replaced (move it, or write elsewhere)")
    assert (foreign / "cat.jpg").read_text() == "meow" and file.read_text() == "mine"
    assert sorted(_siblings(foreign)) == ["elsewhere", "link", "result"]
    ok = write_folder(foreign, _fill({"r.txt": "1"}), ours=lambda p: True)  # type: ignore[arg-type]
    assert sorted(q.name for q in ok.iterdir()) == ["r.txt"]


def test_a_killed_writer_s_leftovers_are_recovered(tmp_path: Path) -> None:
    """``.result.X.old/result`` (a writer killed between its renames, no folder left): moved
    back; unlocked ``.tmp``/``.old`` siblings removed; a locked one (a live writer) kept; other
    names and files untouched."""
    folder = tmp_path / "result"
    old = tmp_path / ".result.k1.old"
    (old / "result").mkdir(parents=True)
    (old / "result" / "a.txt").write_text("previous")
    (tmp_path / ".result.k2.tmp").mkdir()
    live = tmp_path / ".result.k3.tmp"
    live.mkdir()
    (tmp_path / ".result.k4.bak").mkdir()
    (tmp_path / ".result.k5.tmp.txt").write_text("a file")
    (tmp_path / ".other.k6.tmp").mkdir()
    fd = os.open(live, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        recover_folder(folder)
    finally:
        os.close(fd)
    assert (folder / "a.txt").read_text() == "previous"
    assert _siblings(folder) == [".other.k6.tmp", ".result.k3.tmp", ".result.k4.bak",
                                 ".result.k5.tmp.txt"]
    recover_folder(folder)  # the writer gone: its folder too
    assert ".result.k3.tmp" not in _siblings(folder)
    # an .old beside an existing folder is removed, not moved back
    (tmp_path / ".result.k7.old" / "result").mkdir(parents=True)
    recover_folder(folder)
    assert (folder / "a.txt").read_text() == "previous"
    assert ".result.k7.old" not in _siblings(folder)
    # a .tmp holds a writer's new files, never a folder moved aside: removed, not moved back
    (tmp_path / ".fresh.k8.tmp" / "fresh").mkdir(parents=True)
    recover_folder(tmp_path / "fresh")
    assert not (tmp_path / "fresh").exists() and not (tmp_path / ".fresh.k8.tmp").exists()
    recover_folder(tmp_path / "no" / "such")  # no parent: nothing to do


def test_a_writer_fills_a_tmp_sibling_with_the_umask_s_modes(tmp_path: Path) -> None:
    """The folder is filled as ``.result.<random>.tmp`` beside it (the name
    :func:`recover_folder` removes when its writer was killed); its files get ``0o666 &
    ~umask`` (0o664 for 0o002) and the folder ``0o777 & ~umask`` (0o775)."""
    folder, seen = tmp_path / "result", []

    def fill(tmp: Path) -> None:
        seen.append(tmp)
        (tmp / "a.txt").write_text("1")
    with mock.patch.object(folders, "process_umask", return_value=0o002):
        write_folder(folder, fill)  # type: ignore[arg-type]
    (tmp,) = seen
    assert tmp.parent == tmp_path and tmp.name.startswith(".result.") and tmp.suffix == ".tmp"
    assert os.stat(folder / "a.txt").st_mode & 0o777 == 0o664
    assert os.stat(folder).st_mode & 0o777 == 0o775


def test_the_newest_old_folder_is_the_one_moved_back(tmp_path: Path) -> None:
    folder = tmp_path / "result"
    for name, mtime in ((".result.a.old", 100), (".result.b.old", 200)):
        (tmp_path / name / "result").mkdir(parents=True)
        (tmp_path / name / "result" / "which").write_text(name)
        os.utime(tmp_path / name, (mtime, mtime))
    recover_folder(folder)
    assert (folder / "which").read_text() == ".result.b.old" and _siblings(folder) == []


def test_the_umask_is_read_without_setting_it(tmp_path: Path) -> None:
    with open("/proc/self/status") as fh:
        want = next(int(line.split()[1], 8) for line in fh if line.startswith("Umask:"))
    assert process_umask() == want
    real_open = open

    def no_proc(path: object, *args: object, **kwargs: object) -> object:
        if path == "/proc/self/status":
            raise OSError("no /proc")
        return real_open(path, *args, **kwargs)  # type: ignore[call-overload]

    with mock.patch("builtins.open", no_proc):
        assert process_umask() == want


def test_an_exchange_swaps_both_paths_or_says_it_cannot(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "in_a").write_text("")
    if folders._exchange(a, b):
        assert (b / "in_a").exists() and not (a / "in_a").exists()
    else:
        assert (a / "in_a").exists()
    with pytest.raises(FileNotFoundError) as err:  # the system's own error, its path b
        folders._exchange(tmp_path / "missing", b)
    assert err.value.errno == errno.ENOENT and err.value.filename == str(b)
    with mock.patch.object(folders.sys, "platform", "darwin"):
        assert folders._exchange(a, b) is False
    assert folders._try_lock(tmp_path / "gone") is None

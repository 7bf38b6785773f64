"""kinds/docs' command: ``python -m casadi_calib.kinds.docs [FILE]`` rewrites the generated
parts of a stale copy of docs/problem-files.md back to the committed text (which
tests/kinds/test_registry.py holds equal to the declarations), prints the file's path, exits 0,
and refuses a file without the markers."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from casadi_calib.kinds.docs import SECTIONS, main, render

DOC = Path(__file__).resolve().parents[2] / "docs" / "problem-files.md"


def _stale(text: str) -> str:
    for name in SECTIONS:
        text = re.sub(rf"(<!-- generated: {name} -->\n).*?(<!-- end: {name} -->)",
                      r"\1| stale |\n\2", text, flags=re.S)
    return text


@pytest.mark.parametrize("given", [True, False])
def test_the_command_rewrites_the_generated_parts(tmp_path: Path, given: bool,
                                                  monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """With a file named, that file; without, docs/problem-files.md of the working folder."""
    committed = DOC.read_text(encoding="utf-8")
    (tmp_path / "docs").mkdir()
    target = tmp_path / "docs" / "problem-files.md"
    target.write_text(_stale(committed), encoding="utf-8")
    assert target.read_text(encoding="utf-8") != committed
    monkeypatch.chdir(tmp_path)
    assert main([str(target)] if given else []) == 0
    assert target.read_text(encoding="utf-8") == committed
    assert capsys.readouterr().out == (f"{target}\n" if given else "docs/problem-files.md\n")


def test_a_file_without_the_markers_is_refused() -> None:
    text = "<!-- generated: kinds -->\n<!-- end: kinds -->\n"
    with pytest.raises(ValueError, match=re.escape(
            "no <!-- generated: keys --> ... <!-- end: keys --> part")):
        render(text)

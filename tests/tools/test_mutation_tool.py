"""tools/mutation.py: its module list names every module of the package, with test files that
exist."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_every_package_module_has_mutation_tests() -> None:
    spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    package = ROOT / "casadi_calib"
    modules = {p.relative_to(package).with_suffix("").as_posix() for p in package.rglob("*.py")}
    assert set(tool.MODULES) == modules
    for module, tests in tool.MODULES.items():
        assert tests and all((ROOT / t).is_file() for t in tests), module

"""The package's import graph, computed from the code: no module imports one that imports it
back (directly or through others), and no import runs from a lower layer to a higher one, the
layers being CONTRIBUTING.md's table "What may import what" (read by :func:`layers`).

An edge is every ``import`` / ``from ... import`` of a casadi_calib module, at module top and
inside functions (both run); imports under ``if TYPE_CHECKING:`` are left out (they never run).
``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``'s
``__init__``.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "casadi_calib"
CONTRIBUTING = ROOT / "CONTRIBUTING.md"
TABLE_HEADING = "What may import what"

# one worker runs this module (--dist loadgroup): the package's files are parsed and its
# import graph computed once (:func:`_parsed`, :func:`edges`), not once per test and worker
pytestmark = pytest.mark.xdist_group("test_layers")


@dataclass(frozen=True)
class Edge:
    """``source`` imports ``target`` at ``path:line`` (``path`` relative to the package's
    folder's parent); ``inside``: in a function's body."""

    source: str
    target: str
    path: Path
    line: int
    inside: bool

    def where(self) -> str:
        return f"{self.path}:{self.line}: {self.source} -> {self.target}"


def modules(package: Path = PACKAGE) -> dict[str, Path]:
    """Every module of ``package`` by dotted name (a package is its ``__init__``)."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        parts = path.relative_to(package.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _type_checking_only(tree: ast.Module) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return skip


def _in_functions(tree: ast.Module) -> set[int]:
    """The ids of the nodes inside a function or lambda (one walk of the tree)."""
    inside: set[int] = set()

    def visit(node: ast.AST, within: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if within:
                inside.add(id(child))
            visit(child, within or isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(tree, False)
    return inside


@cache
def _parsed(path: Path) -> tuple[str, ast.Module, set[int]]:
    """A module's text, its tree and :func:`_in_functions` of it, read once per test process
    (the files do not change while the tests run; the trees are only read)."""
    text = path.read_text(encoding="utf-8")
    tree = ast.parse(text)
    return text, tree, _in_functions(tree)


@cache
def edges(package: Path = PACKAGE) -> tuple[Edge, ...]:
    """Every run-time import of one module of ``package`` by another (module top and
    functions), computed once per package and test process."""
    known = modules(package)
    top = package.name
    out: list[Edge] = []
    seen: set[Edge] = set()
    for name, path in known.items():
        _, tree, inside = _parsed(path)
        skip = _type_checking_only(tree)
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                    base = ".".join([*up, *([node.module] if node.module else [])])
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                           for a in node.names]
            for target in targets:
                if target.partition(".")[0] != top:
                    continue
                while target not in known:  # `import casadi_calib.x.name`: the module x
                    target = target.rpartition(".")[0]
                edge = Edge(name, target, path.relative_to(package.parent), node.lineno,
                            id(node) in inside)
                if target != name and edge not in seen:
                    seen.add(edge)
                    out.append(edge)
    return tuple(out)


def layers() -> list[list[tuple[str, ...]]]:
    """CONTRIBUTING.md's table, lowest layer first: per row its groups (``;`` in the Modules
    cell), per group its entries (``engine/`` a package and all below it, ``cli`` one module,
    ``__init__`` the package's face)."""
    text = CONTRIBUTING.read_text(encoding="utf-8")
    section = text.split(f"### {TABLE_HEADING}", 1)[1].split("\n#", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|")]
    out = []
    for row in rows[2:]:  # the header and its |---| line
        cell = row.split("|")[2]
        out.append([tuple(re.findall(r"`([^`]+)`", group)) for group in cell.split(";")])
    return out


def _entry_matches(entry: str, module: str) -> bool:
    if entry == "__init__":
        return module == "casadi_calib"
    name = "casadi_calib." + entry.rstrip("/")
    return module == name or (entry.endswith("/") and module.startswith(name + "."))


def placement(module: str) -> list[tuple[int, int]]:
    """(layer, group) of every table entry that holds ``module``."""
    return [(i, j) for i, row in enumerate(layers()) for j, group in enumerate(row)
            if any(_entry_matches(entry, module) for entry in group)]


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_table_is_read_and_every_module_is_in_exactly_one_layer() -> None:
    table = layers()
    assert len(table) >= 8 and all(all(group for group in row) for row in table), table
    misplaced = {m: placement(m) for m in modules() if len(placement(m)) != 1}
    assert misplaced == {}, (
        f"each module belongs to one entry of {CONTRIBUTING.name}'s table {TABLE_HEADING!r} "
        f"(module: the (layer, group) entries that hold it): {misplaced}")


def test_cycles_finds_a_circle_through_three_modules() -> None:
    """The cycle search itself, on a hand-made graph: a -> b -> c -> a is one circle, d -> a
    and the self-contained e are not."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_imports_one_that_imports_it_back() -> None:
    found = edges()
    graph: dict[str, set[str]] = {}
    for e in found:
        graph.setdefault(e.source, set()).add(e.target)
    circles = cycles(graph)
    where = [e.where() for e in found for c in circles if e.source in c and e.target in c]
    assert circles == [], "import cycles:\n" + "\n".join(where)


def test_no_import_runs_up_a_layer_or_across_to_a_sibling_group() -> None:
    """A module imports its own group and the layers below it (above it in the table)."""
    wrong = []
    for e in edges():
        ((layer, group),) = placement(e.source)
        ((to_layer, to_group),) = placement(e.target)
        if to_layer > layer or (to_layer == layer and to_group != group):
            wrong.append(e.where())
    assert wrong == [], f"imports against {CONTRIBUTING.name}'s layers:\n" + "\n".join(wrong)


def test_the_graph_reader_on_a_package_written_for_it(tmp_path: Path) -> None:
    """Every form of import the reader must understand, on a small package whose edges are
    written down by hand: ``from pkg import submodule`` and a name of ``pkg/__init__.py``,
    ``import a.b.c`` (the module a.b.c), a relative import, an import in a function (flagged
    ``inside``), one under ``if TYPE_CHECKING:`` and third-party imports (left out)."""
    files = {
        "__init__.py": "",
        "a.py": "from toy import b\nimport numpy\n",
        "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from toy import a\n",
        "pkg/__init__.py": "X = 1\n",
        "pkg/m.py": "from . import n\nfrom .n import Y\n",
        "pkg/n.py": "Y = 2\n",
        "c.py": "from toy.pkg import X, m\n\ndef f():\n    import toy.pkg.n.Y  # why\n",
    }
    for name, text in files.items():
        (tmp_path / "toy" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "toy" / name).write_text(text)
    found = {(e.source, e.target, e.line, e.inside) for e in edges(tmp_path / "toy")}
    assert found == {
        ("toy.a", "toy.b", 1, False),
        ("toy.pkg.m", "toy.pkg.n", 1, False),
        ("toy.pkg.m", "toy.pkg.n", 2, False),
        ("toy.c", "toy.pkg", 1, False),
        ("toy.c", "toy.pkg.m", 1, False),
        ("toy.c", "toy.pkg.n", 4, True),
    }
    assert [e.where() for e in edges(tmp_path / "toy") if e.inside] == [
        "toy/c.py:4: toy.c -> toy.pkg.n"]


def test_an_import_inside_a_function_says_why_on_its_line() -> None:
    """Imports are written at module top; one kept in a function (an optional dependency, a
    measured start-up cost) says why in a comment on its line. None of the package's own,
    except the command line's: each command's handler imports the modules it runs, so that
    ``casadi-calib verify`` does not import the simulator and the planner (cli.py's note)."""
    unexplained = []
    for path in modules().values():
        text, tree, inside = _parsed(path)
        lines = text.splitlines()
        for node in ast.walk(tree):
            if (isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) in inside
                    and "#" not in lines[node.lineno - 1]):
                unexplained.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert unexplained == [], "imports in functions without a comment saying why"
    assert [e.where() for e in edges() if e.inside and e.source != "casadi_calib.cli"] == []


def test_the_documented_tree_is_the_tree() -> None:
    """CONTRIBUTING.md's "The tree" names every module of the package and no module that is
    not there (each ``name.py`` it names exists)."""
    text = CONTRIBUTING.read_text(encoding="utf-8")
    block = text.split("### The tree", 1)[1].split("```", 2)[1]
    stems = {path.name for path in PACKAGE.rglob("*.py")}
    missing = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
                     if p.name != "__init__.py" and not re.search(rf"\b{re.escape(p.name)}",
                                                                  block))
    packages = sorted(p.parent.name for p in PACKAGE.rglob("__init__.py") if p.parent != PACKAGE)
    missing += [f"{name}/" for name in packages if f"{name}/" not in block]
    named = set(re.findall(r"\b(\w+\.py)\b", block))
    assert missing == [] and named - stems == set(), (missing, named - stems)

"""The key tables of ``docs/problem-files.md``, generated from the kinds' declarations.

    python -m casadi_calib.kinds.docs docs/problem-files.md    # rewrite the generated parts

The generated parts sit between ``<!-- generated: NAME -->`` and ``<!-- end: NAME -->``
markers (``kinds``: what each kind estimates, reads, uses and writes; ``keys``: every key of
every table, with the kinds that take it, its type, default, unit and meaning); a test fails
when the file and the declarations disagree.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from casadi_calib.kinds import KINDS
from casadi_calib.kinds.kind import Kind
from casadi_calib.problem_file.declarations import REQUIRED, Key
from casadi_calib.problem_file.spec import LOSS_KEYS, OUTPUT_FILES, ROOT_KEYS, STAMP, STATIC_KEYS


def _code(names: Iterable[str]) -> str:
    return ", ".join(f"`{n}`" for n in names)


def _default(key: Key) -> str:
    if key.doc_default is not None:
        return key.doc_default
    value = key.default
    if value is REQUIRED:
        return "required"
    if value is None:
        return "none"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, (tuple, list)):
        return "`[" + ", ".join(f"{v:g}" for v in value) + "]`"
    return f"`{value:g}`"


def _rows(keys: Sequence[tuple[Key, Sequence[str]]], with_kinds: bool) -> list[str]:
    head = ["key", "kinds", "type", "default", "unit", "meaning"]
    if not with_kinds:
        head.remove("kinds")
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for key, kinds in keys:
        cells = [f"`{key.name}`", _code(kinds), key.type.text, _default(key), key.unit or "-",
                 key.meaning]
        if not with_kinds:
            cells.pop(1)
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _by_declaration(table: str, kinds: Iterable[Kind]) -> list[tuple[Key, list[str]]]:
    """Each distinct declaration of ``table``'s keys, with the kinds that make it."""
    out: list[tuple[Key, list[str]]] = []
    for kind in kinds:
        declared = kind.bags + kind.table_keys(table) if table == "data" else kind.table_keys(
            table)
        for key in declared:
            for seen, names in out:
                if seen == key:
                    names.append(kind.name)
                    break
            else:
                out.append((key, [kind.name]))
    return out


def kinds_table() -> str:
    lines = ["| `kind` | what it estimates (note section) | recordings | uses | output files |",
             "|---|---|---|---|---|"]
    for kind in KINDS.values():
        uses = "; ".join(f"`{u.role}`: {_code(u.kinds)}{u.note}, {u.meaning}" for u in kind.uses)
        bags = _code(k.name for k in kind.bags) or "none (no `[data]`)"
        outputs = kind.outputs_note or _code(kind.outputs)
        lines.append(f"| `{kind.name}` | {kind.summary} | {bags} | {uses or '-'} | {outputs} |")
    return "\n".join(lines)


def keys_section() -> str:
    kinds = list(KINDS.values())
    everyone = [k.name for k in kinds]
    with_data = [k.name for k in kinds if k.bags]
    parts: list[Any] = ["Top level:", "", *_rows([(k, everyone) for k in ROOT_KEYS], False), ""]
    parts += ["`[data]` (kinds with recordings):", "",
              *_rows([*_by_declaration("data", kinds), (STAMP, with_data)], True), ""]
    parts += ["`[data.static]`: static-window detection (`casadi_calib.io.windows."
              "StaticConfig`); an absent key takes its default there. The speed thresholds "
              "find a conservative core of each still stretch; its edges then move to where the "
              "joints leave their noise (5 sigma, mocap and force only cut), and its first "
              "0.5 s is left out only where it differs from the rest (`settle_s` given: always "
              "that much):", "",
              *_rows([(k, with_data) for k in STATIC_KEYS], False), ""]
    for table in ("robot", "options", "plan"):
        rows = _by_declaration(table, kinds)
        if rows:
            parts += [f"`[{table}]`:", "", *_rows(rows, True), ""]
    parts += ["`[noise]`:", "",
              *_rows([*_by_declaration("noise", kinds), *((k, everyone) for k in LOSS_KEYS)],
                     True), ""]
    parts += ["`[outputs]`:", "",
              *_rows([(OUTPUT_FILES, everyone), *_by_declaration("outputs", kinds)], True)]
    return "\n".join(parts)


SECTIONS = {"kinds": kinds_table, "keys": keys_section}


def _filled(body: str) -> Callable[[re.Match[str]], str]:
    return lambda m: m.group(1) + body + "\n" + m.group(2)


def render(text: str) -> str:
    """``text`` with every generated part replaced by what the declarations say now."""
    for name, make in SECTIONS.items():
        pattern = re.compile(rf"(<!-- generated: {name} -->\n).*?(<!-- end: {name} -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"no <!-- generated: {name} --> ... <!-- end: {name} --> part")
        text = pattern.sub(_filled(make()), text)
    return text


def main(argv: Sequence[str]) -> int:
    path = Path(argv[0]) if argv else Path("docs/problem-files.md")
    path.write_text(render(path.read_text(encoding="utf-8")), encoding="utf-8")
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""The largest relative change of any number in the result.json files of two ``solve`` folders
(the part ``tests/bundled_reference.py`` checks): what a commit renewing the reference reports.

    python -m casadi_calib.cli solve problems/*.toml --out /tmp/before    # on the old version
    python -m casadi_calib.cli solve problems/*.toml --out /tmp/after     # on the new one
    python tools/compare_results.py /tmp/before /tmp/after [--show 10]

Prints how many numbers differ and the largest changes, ``|a - b| / max(|a|, |b|)``, with their
place (``<problem>.<key>[index]...``); anything but numbers (texts, keys, lengths) must be equal.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

RESULT_KEYS = ("kind", "samples", "estimates", "outputs", "warnings")

Change = tuple[float, float, str, float, float]


def changes(a: Any, b: Any, where: str, out: list[Change]) -> None:
    """Append ``(relative, absolute, where, a, b)`` for every number that differs."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            raise SystemExit(f"{where}: keys differ: {sorted(set(a) ^ set(b))}")
        for key in a:
            changes(a[key], b[key], f"{where}.{key}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            raise SystemExit(f"{where}: {len(a)} items against {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            changes(x, y, f"{where}[{i}]", out)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if a != b:
            out.append((abs(a - b) / max(abs(a), abs(b)), abs(a - b), where, a, b))
    elif a != b:
        raise SystemExit(f"{where}: {a!r} against {b!r}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--show", type=int, default=10, help="largest changes printed")
    args = parser.parse_args()
    out: list[Change] = []
    files = sorted(args.before.rglob("result.json"))
    for path in files:
        other = args.after / path.relative_to(args.before)
        old, new = (json.loads(p.read_text(encoding="utf-8")) for p in (path, other))
        changes({k: old.get(k) for k in RESULT_KEYS}, {k: new.get(k) for k in RESULT_KEYS},
                path.parent.relative_to(args.before).as_posix(), out)
    out.sort(reverse=True)
    print(f"{len(files)} result.json files, {len(out)} numbers differ")
    for rel, ab, where, a, b in out[: args.show]:
        print(f"  {rel:.3g} relative ({ab:.3g} absolute)  {where}: {a!r} -> {b!r}")


if __name__ == "__main__":
    main()

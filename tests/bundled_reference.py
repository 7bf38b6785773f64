"""The numbers of what ``casadi-calib solve problems/*.toml`` writes, as a change detector that
holds on every CPU: each output file's text with its numbers taken out must be the same, and
each number must agree with the checked-in reference within

    |got - ref| <= RTOL * max(|got|, |ref|) + ATOL        (RTOL = 1e-9, ATOL = 1e-12)

Why these tolerances: the same solve under OpenBLAS's Haswell, SkylakeX, Zen and Sandybridge
kernels differs by at most 2.1e-13 relative and 8.9e-16 absolute (measured on every number of
the 21 files, 2026-12-24), the last bits of summations done in another order. RTOL and ATOL are
three orders above that, and far below any change a user sees (1e-9 of a number; 1e-12 m is a
picometre, 1e-12 rad a nanodegree's fiftieth). A change of the mathematics moves numbers by
far more and fails the check, naming each number that moved and by how much; renew the
reference on purpose and say why in the commit::

    python -m casadi_calib.cli solve problems/*.toml --out /tmp/bundled --no-report
    python tests/bundled_reference.py /tmp/bundled   # rewrites tests/data/bundled_outputs.json

Independent checks of the same files' values (against Pinocchio, the simulator's truth and
hand derivations) are in the outputs' and the CLI's tests; this one only says what moved.
"""

from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REFERENCE = Path(__file__).resolve().parent / "data" / "bundled_outputs.json"
RESULT_KEYS = ("kind", "samples", "estimates", "outputs", "warnings")
"""What of result.json is compared: times, dates, versions and hashes are not the solve's."""
UNCHECKED = ("report.html", "index.html")
"""Pages that carry the time they were made (outputs/report.py): checked by parsing them."""
RTOL = 1e-9
ATOL = 1e-12
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@dataclass(frozen=True)
class Numbers:
    """One file: its text with each number replaced by ``{}``, and the numbers with where each
    stands (``line N`` in a text file, the key path in result.json)."""

    template: str
    where: list[str]
    values: list[float]

    def to_json(self) -> dict[str, Any]:
        return {"template": self.template, "where": self.where, "values": self.values}


def _text(text: str, prefix: str = "") -> Numbers:
    where: list[str] = []
    values: list[float] = []
    for match in NUMBER.finditer(text):
        where.append(f"{prefix}line {text.count(chr(10), 0, match.start()) + 1}")
        values.append(float(match.group()))
    return Numbers(NUMBER.sub("{}", text), where, values)


def _json(doc: Any) -> Numbers:
    """Leaves of result.json's compared keys in order: numbers as values, strings as text."""
    parts: list[str] = []
    where: list[str] = []
    values: list[float] = []

    def walk(node: Any, path: str) -> None:
        if isinstance(node, dict):
            for key in sorted(node):
                parts.append(f"{key}:")
                walk(node[key], f"{path}.{key}" if path else key)
        elif isinstance(node, list):
            parts.append(f"[{len(node)}]")
            for i, item in enumerate(node):
                walk(item, f"{path}[{i}]")
        elif isinstance(node, bool) or node is None:
            parts.append(json.dumps(node))
        elif isinstance(node, (int, float)):
            parts.append("{}")
            where.append(path)
            values.append(float(node))
        else:
            found = _text(str(node))
            parts.append(json.dumps(found.template))
            where.extend(f"{path} (text)" for _ in found.values)
            values.extend(found.values)

    walk(doc, "")
    return Numbers("\n".join(parts), where, values)


def read(results: Path) -> dict[str, Numbers]:
    """Every output file under ``results`` (``<problem>/<file>``) as its numbers."""
    out: dict[str, Numbers] = {}
    for path in sorted(p for p in results.rglob("*") if p.is_file() and p.name not in UNCHECKED):
        name = path.relative_to(results).as_posix()
        if path.name == "result.json":
            doc = json.loads(path.read_text(encoding="utf-8"))
            out[name] = _json({k: doc.get(k) for k in RESULT_KEYS})
        else:
            out[name] = _text(path.read_text(encoding="utf-8"))
    return out


def load() -> dict[str, Numbers]:
    doc = json.loads(REFERENCE.read_text(encoding="utf-8"))
    return {name: Numbers(d["template"], d["where"], d["values"]) for name, d in doc.items()}


def _close(got: float, ref: float) -> bool:
    if math.isnan(got) or math.isnan(ref):
        return math.isnan(got) and math.isnan(ref)
    if math.isinf(got) or math.isinf(ref):
        return got == ref
    return abs(got - ref) <= RTOL * max(abs(got), abs(ref)) + ATOL


def differences(expected: dict[str, Numbers], got: dict[str, Numbers]) -> list[str]:
    """One line per difference: a file missing or extra, its text changed, or a number moved
    beyond the tolerance (where, reference, got, difference)."""
    lines = [f"{name}: missing" for name in sorted(expected.keys() - got.keys())]
    lines += [f"{name}: not in the reference" for name in sorted(got.keys() - expected.keys())]
    for name in sorted(expected.keys() & got.keys()):
        ref, now = expected[name], got[name]
        if ref.template != now.template:
            old, new = ref.template.splitlines(), now.template.splitlines()
            at = next((i for i, (a, b) in enumerate(zip(old, new, strict=False)) if a != b),
                      min(len(old), len(new)))
            shown = (old[at] if at < len(old) else "<end>", new[at] if at < len(new) else "<end>")
            lines.append(f"{name}: text changed at line {at + 1}: {shown[0]!r} -> {shown[1]!r}")
            continue
        for where, a, b in zip(ref.where, ref.values, now.values, strict=True):
            if not _close(b, a):
                lines.append(f"{name} {where}: {a!r} -> {b!r} (moved by {b - a:.3g})")
    return lines


if __name__ == "__main__":
    numbers = read(Path(sys.argv[1]))
    REFERENCE.write_text(json.dumps({k: v.to_json() for k, v in numbers.items()}, indent=0,
                                    sort_keys=True) + "\n", encoding="utf-8")
    print(REFERENCE)

"""Digests of what ``casadi-calib solve problems/*.toml`` writes: every output file byte for
byte, and the numbers of each ``result.json`` (its estimates, samples, outputs and warnings;
times excluded). A change of layout must not change them; a change of the mathematics does, on
purpose, and then the digest is written anew and the commit says why::

    python -m casadi_calib.cli solve problems/*.toml --out /tmp/bundled
    python tests/bundled_digest.py /tmp/bundled      # rewrites tests/data/bundled_outputs.json
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

DIGEST = Path(__file__).resolve().parent / "data" / "bundled_outputs.json"
RESULT_KEYS = ("kind", "samples", "estimates", "outputs", "warnings")
UNDIGESTED = ("report.html", "index.html")
"""Pages that carry the time they were made (casadi_calib.report): checked by parsing them."""


def digest(results: Path) -> dict[str, str]:
    """sha256 per output file (``<problem>/<file>``) and per result.json's numbers."""
    out: dict[str, str] = {}
    for path in sorted(p for p in results.rglob("*") if p.is_file()
                       and p.name not in UNDIGESTED):
        name = path.relative_to(results).as_posix()
        if path.name == "result.json":
            doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
            text = json.dumps({k: doc.get(k) for k in RESULT_KEYS}, sort_keys=True)
            out[name] = hashlib.sha256(text.encode()).hexdigest()
        else:
            out[name] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


if __name__ == "__main__":
    DIGEST.write_text(json.dumps(digest(Path(sys.argv[1])), indent=1, sort_keys=True) + "\n")
    print(DIGEST)

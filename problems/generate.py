"""Regenerate the bundled examples: ``python problems/generate.py`` (from the repository root).

Deletes this folder's problem files, truth files and recordings, then simulates them again with
seed 0 (deterministic: the same bytes every time) through
:func:`casadi_calib.simulate.scenarios.write_examples`.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from casadi_calib.simulate.scenarios import EXAMPLES, write_examples

HERE = Path(__file__).resolve().parent


def main() -> None:
    for path in [*HERE.glob("*.toml"), *HERE.glob("*.truth.json")]:
        path.unlink()
    shutil.rmtree(HERE / "recordings", ignore_errors=True)
    for path in write_examples(EXAMPLES, HERE):  # urdf "bundled:mobile_ur10": copies work
        print(path.relative_to(HERE.parent))


if __name__ == "__main__":
    main()

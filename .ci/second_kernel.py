"""The OpenBLAS kernel CI runs the suite under a second time: one this CPU can run that differs
from the kernel in force, so that an expectation written against one kernel's last bits fails
in CI (tests/bundled_reference.py says how far kernels differ). Prints nothing on a CPU or
numpy without such a choice (then CI runs the suite once).

Candidates, best first, with the CPU flags each needs (OpenBLAS's DYNAMIC_ARCH names):
SkylakeX (AVX-512), Haswell (AVX2, FMA), Sandybridge (AVX).
"""

from __future__ import annotations

from pathlib import Path

import numpy  # noqa: F401  (loads OpenBLAS so threadpoolctl sees it)
from threadpoolctl import threadpool_info

CANDIDATES = (
    ("SkylakeX", {"avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512cd"}),
    ("Haswell", {"avx2", "fma"}),
    ("Sandybridge", {"avx"}),
)


def main() -> None:
    in_force = {str(i.get("architecture", "")).lower() for i in threadpool_info()
                if i.get("internal_api") == "openblas"}
    if not in_force:
        return
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text()
    except OSError:
        return
    flags: set[str] = set()
    for line in cpuinfo.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            break
    for name, needs in CANDIDATES:
        if needs <= flags and name.lower() not in in_force:
            print(name)
            return


if __name__ == "__main__":
    main()

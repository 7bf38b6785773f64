"""One BLAS thread for the small dense algebra of a solve.

The matrices after the passes over the samples are small (n x n for n free components, tens
at most); OpenBLAS still shares some of their products and decompositions (``eigh`` from
about 30 x 30) between its threads, which spin-wait for each other. With another process on
the core a thread needs, a 54 x 54 ``eigh`` took 30-150 ms instead of 0.35 ms (on the shared
2-core machine of benchmarks/README.md). The passes themselves do not call BLAS (CasADi's
compiled functions, on the engine's own threads), so nothing parallel is lost.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_CONTROLLER: list[Any] = []
_depth = threading.local()  # blocks open in this thread


def _controller() -> Any:
    # Created on first use, not at import: it inspects the loaded shared libraries (~1 ms).
    if not _CONTROLLER:
        from threadpoolctl import ThreadpoolController  # on first use: see above

        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


@contextmanager
def one_thread() -> Iterator[None]:
    """Within the block, the BLAS libraries loaded in the process use one thread each. A block
    nested in another of the same thread costs nothing (setting the limit costs about 0.1 ms,
    and a solve opens several); each thread's outermost block sets and restores it (OpenBLAS's
    count is restored only from the thread that set it)."""
    depth = getattr(_depth, "n", 0)
    _depth.n = depth + 1
    try:
        if depth:
            yield
        else:
            with _controller().limit(limits=1, user_api="blas"):
                yield
    finally:
        _depth.n = depth

"""The engine's native path: its mapped functions as generated C, compiled, loaded and called.

``codegen`` (C of CasADi functions, the compiler, the cache, ``casadi.external``, export),
``maploop`` (a mapped function's C as one loop, and a ``_chunks`` entry for a thread's chunks
of a pass), ``simd`` (the one-sample code rewritten for two samples a register), ``entry``
(that ``_chunks`` entry called through ``ctypes``) and ``switch`` (the one switch that turns all
of it off for CasADi's own ``Function.map`` and evaluation: ``Problem(backend=...)``,
``CASADI_CALIB_NATIVE``). Nothing else in the engine generates, compiles, loads or calls C
itself; its other modules use this package through ``switch``, ``codegen`` and ``entry``.
"""

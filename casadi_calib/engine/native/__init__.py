"""The engine's native path: its mapped functions as generated C, compiled and loaded.

``codegen`` (C of CasADi functions, the compiler, the cache, ``casadi.external``, export),
``maploop`` (a mapped function's C as one loop, and one call for a thread's chunks of a pass),
``simd`` (the one-sample code rewritten for two samples a register) and ``switch`` (the one
switch that turns all of it off for CasADi's own ``Function.map`` and evaluation:
``Problem(backend=...)``, ``CASADI_CALIB_NATIVE``). Nothing else in the engine generates,
compiles or loads C; the engine's other modules use it only through ``switch`` and
``codegen``.
"""

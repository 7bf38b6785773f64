"""engine/blas.one_thread really limits numpy's BLAS (threadpoolctl before 3.5 does not find the
OpenBLAS numpy 2 ships, scipy_openblas, and the limit silently did nothing: the floor is 3.5)."""

from __future__ import annotations

import numpy as np
import pytest
import threadpoolctl

from casadi_calib.engine.blas import one_thread


def test_one_thread_limits_the_blas_numpy_uses() -> None:
    np.linalg.eigh(np.eye(40))  # numpy's BLAS loaded
    blas = [i for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
    name = str(np.__config__.CONFIG.get("Build Dependencies", {}).get("blas", {}).get("name"))
    if "openblas" not in name:
        pytest.skip(f"numpy links {name}, not OpenBLAS")
    assert blas, f"threadpoolctl {threadpoolctl.__version__} does not see numpy's {name}"
    with one_thread():
        inside = [i["num_threads"] for i in threadpoolctl.threadpool_info()
                  if i["user_api"] == "blas"]
    assert inside and all(n == 1 for n in inside)
    after = [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
    assert after == [i["num_threads"] for i in blas]   # restored


def test_a_nested_block_keeps_the_outer_limit_and_the_outer_restores_it() -> None:
    np.linalg.eigh(np.eye(40))
    import casadi_calib.engine.blas as blas_module

    def threads() -> list[int]:
        return [i["num_threads"] for i in threadpoolctl.threadpool_info()
                if i["user_api"] == "blas"]

    before = threads()
    calls = []
    controller = blas_module._controller()
    limit = controller.limit

    def counted(**kwargs: object) -> object:
        calls.append(kwargs)
        return limit(**kwargs)

    controller.limit = counted
    try:
        with one_thread():
            with one_thread():
                assert all(n == 1 for n in threads())
            assert all(n == 1 for n in threads())  # the outer block still holds it
    finally:
        del controller.limit
    assert threads() == before and len(calls) == 1

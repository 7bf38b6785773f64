"""engine/simd: the one-sample code rewritten for lanes of samples gives the scalar code's
numbers (to the bit without fused multiply-adds), and is used only where it is known to pay."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.native import codegen, simd
from casadi_calib.engine.native.codegen import LAST_BUILD, compile_functions

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


def _arithmetic(calls: int = 2) -> ca.Function:
    """V (shared), d (per sample), mask -> (summed cost, summed vector, per-sample vector):
    several hundred lines of products and sums, comparisons, a select, logic, ``calls``
    library calls (sqrt, atan2, sin...), every rule of the rewrite."""
    V, d, m = ca.SX.sym("V", 4), ca.SX.sym("d", 8), ca.SX.sym("mask")
    terms = []
    for a in range(8):
        for b in range(8):
            terms.append((a + 1.5) * d[a] * d[b] - V[(a + b) % 4] / (b + 2.0) + 3.0)
    acc = ca.SX(0)
    for k, t in enumerate(terms):
        acc = acc + t * t - (k % 3) * t
    select = ca.if_else(d[0] < d[1], d[2] * V[0], 0.0)
    logic = ca.logic_and(d[3] <= d[4], ca.logic_not(d[5] == 0)) + ca.logic_or(d[6] > 0, d[7] != 1)
    called = [ca.sqrt(d[0] * d[0] + 1.0), ca.atan2(d[1], d[2] + 2.0)]
    called += [ca.sin(d[k % 8] + k) for k in range(max(0, calls - 2))]
    out = ca.vertcat(acc, select, logic, *called[:calls], -d[3], d[4] / (1.0 + d[5] * d[5]))
    return ca.Function("lanes_probe", [V, d, m], [m * ca.sumsqr(out), m * out, out],
                       ["V", "d", "mask"], ["cost", "sums", "each"])


def _inputs(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    d = rng.normal(size=(8, n))
    d[:, ::5] = 0.0  # the branches' other sides
    d[7, ::7] = 1.0
    return [rng.normal(size=(4, 1)), d, (rng.uniform(size=(1, n)) < 0.8).astype(float)]


def test_the_rewrite_covers_the_probe_and_refuses_what_it_does_not_know() -> None:
    one = _arithmetic()
    gen = ca.CodeGenerator("x.c")
    gen.add(one)
    code = gen.dump()
    vector = simd.vector_source(code, 3, 3)
    assert vector is not None and "static int casadi_f0_v4" in vector
    for macro in ("LD(", "ST(", "B2D(", "SEL(", "F1(sqrt", "F2(atan2", "V4("):
        assert macro in vector, macro
    assert simd.refusal(code, 3, 3) is None
    doctored = code.replace("a00=", "w[0]=a00; a00=", 1)
    assert simd.vector_source(doctored, 3, 3) is None
    line = next(text.strip() for text in doctored.split("\n") if "w[0]=a00;" in text)
    why = simd.refusal(doctored, 3, 3)
    assert why is not None and why.startswith("line ") and why.endswith(
        f" of casadi_f0 is of no known shape: {line!r}"), why
    declared = code.replace("casadi_real a0", "casadi_real w0, a0", 1)
    assert simd.vector_source(declared, 3, 3) is None
    assert "declares other than locals: 'casadi_real w0, a0" in str(simd.refusal(declared, 3, 3))
    assert simd.vector_source("no such function", 3, 3) is None
    assert simd.refusal("no such function", 3, 3) == (
        "no casadi_f0 of the expected signature and body (its first line: None)")
    renamed = code.replace("casadi_real* w, int mem) {", "casadi_real* w, int mem, int x) {", 1)
    assert "(its first line: 'static int casadi_f0(const casadi_real** arg" in str(
        simd.refusal(renamed, 3, 3))
    many = ca.CodeGenerator("y.c")
    many.add(_arithmetic(calls=12))  # 12 calls in some 700 lines: above MAX_CALL_SHARE
    assert simd.vector_source(many.dump(), 3, 3) is None
    assert "12 calls in " in str(simd.refusal(many.dump(), 3, 3))


@pytest.mark.parametrize("n", [37, 64])
def test_lanes_give_the_scalar_numbers(tmp_path: Path, n: int) -> None:
    """Mapped over n samples (37: a last, odd sample left to the scalar loop), compiled
    without fused multiply-adds: CasADi's own map's numbers to the bit; with the default
    flags (-mfma where the CPU has it), to the rounding."""
    one = _arithmetic()
    spec = codegen.MapSpec(one, f"lanes_probe_{n}", n, (0,), (0, 1))
    assert "CASADI_CALIB_SIMD" in spec.source()
    (plain,) = compile_functions([spec], directory=tmp_path, flags=codegen.DEFAULT_FLAGS)
    assert LAST_BUILD.compiled == [spec.name]
    (fused,) = compile_functions([spec], directory=tmp_path)
    built = spec.build()
    rng = np.random.default_rng(n)
    for _ in range(3):
        args = _inputs(rng, n)
        for got, fast, want in zip(plain(*args), fused(*args), built(*args), strict=True):
            assert np.array_equal(np.asarray(got), np.asarray(want))
            np.testing.assert_allclose(np.asarray(fast), np.asarray(want), rtol=1e-13, atol=1e-12)
    nan = _inputs(rng, n)
    nan[1][0, 3] = np.nan  # NaN through the comparisons, the select and the logic
    for got, want in zip(plain(*nan), built(*nan), strict=True):
        assert np.array_equal(np.asarray(got), np.asarray(want), equal_nan=True)

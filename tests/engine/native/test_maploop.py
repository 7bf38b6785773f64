"""The compiled loop of a mapped function (engine/maploop.py): the numbers of CasADi's own map to
the bit, with work that does not grow with the samples, for SX and MX functions."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casadi_calib.engine.native import codegen, entry, maploop, simd
from casadi_calib.engine.native.codegen import LAST_BUILD, compile_functions
from casadi_calib.errors import FitQualityWarning

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


def _sx_function() -> ca.Function:
    """Inputs: V (same), d (per sample), W (same or not), mask; outputs: a scalar, a vector, an
    upper triangle (sparse) and a per-sample vector; sums with rounding that depends on order."""
    V, d, W, m = ca.SX.sym("V", 3), ca.SX.sym("d", 4), ca.SX.sym("W", 2), ca.SX.sym("mask")
    r = ca.vertcat(ca.sin(V[0] * d[0]) + d[1] / W[0], ca.atan2(d[2], W[1]) * V[1] + d[3] * V[2])
    J = ca.jacobian(r, V)
    return ca.Function(
        "probe_one",
        [V, d, W, m],
        [m * ca.dot(r, r), m * ca.mtimes(J.T, r), ca.triu(m * ca.mtimes(J.T, J)), r],
        ["V", "d", "W", "mask"],
        ["cost", "gradient", "JtJ", "r"],
    )


def _mx_function() -> ca.Function:
    """An MX function calling an SX one: its code uses arg/res slots beyond its inputs."""
    inner = _sx_function()
    args = [ca.MX.sym(inner.name_in(i), inner.sparsity_in(i)) for i in range(inner.n_in())]
    c, g, H, r = inner(*args)
    return ca.Function("probe_mx", args, [c, g, ca.mtimes(H.T, H), 2 * r],
                       inner.name_in(), ["cost", "gradient", "HtH", "r2"])


def _inputs(built: ca.Function, rng: np.random.Generator) -> list[np.ndarray]:
    args = [rng.normal(size=built.size_in(i)) for i in range(built.n_in())]
    args[-1] = (rng.uniform(size=built.size_in(3)) < 0.8).astype(float)  # masks of 0 and 1
    return args


@pytest.mark.parametrize("make", [_sx_function, _mx_function])
@pytest.mark.parametrize(("n", "same"), [(1, (0, 2)), (37, (0, 2)), (64, (0,))])
def test_loop_computes_the_maps_numbers_to_the_bit(
    tmp_path: Path, make: object, n: int, same: tuple[int, ...]
) -> None:
    one = make()  # type: ignore[operator]
    spec = codegen.MapSpec(one, f"{one.name()}_{n}_{len(same)}", n, same, (0, 1, 2))
    built = spec.build()
    source = spec.source()
    assert "casadi_calib.engine.native.maploop" in source
    assert "\nstatic casadi_real casadi_sq(casadi_real x)" in source  # inlined at -O1
    # Without the ISA flags: fused multiply-adds round differently from CasADi's VM.
    (loaded,) = compile_functions([spec], directory=tmp_path, flags=codegen.DEFAULT_FLAGS)
    assert LAST_BUILD.compiled == [spec.name]
    assert codegen._signature(loaded) == codegen._signature(built)
    assert [loaded.name_in(i) for i in range(4)] == [built.name_in(i) for i in range(4)]
    (fused,) = compile_functions([spec], directory=tmp_path)  # the default flags
    rng = np.random.default_rng(n)
    for _ in range(3):
        args = _inputs(built, rng)
        for out_l, out_b, out_f in zip(loaded(*args), built(*args), fused(*args), strict=True):
            assert np.array_equal(np.asarray(out_l), np.asarray(out_b))
            np.testing.assert_allclose(np.asarray(out_f), np.asarray(out_b), rtol=1e-13,
                                       atol=1e-13)


def test_loop_work_does_not_grow_with_the_samples(tmp_path: Path) -> None:
    """CasADi's map holds a copy of each shared input and every sample's summed outputs
    (its work grows with n); the loop holds one sample's and the sums."""
    one = _sx_function()
    loops = compile_functions(
        [codegen.MapSpec(one, f"probe_work_{n}", n, (0, 2), (0, 1, 2)) for n in (8, 512)],
        directory=tmp_path,
    )
    assert loops[0].sz_w() == loops[1].sz_w()
    assert loops[1].sz_w() < codegen.MapSpec(one, "m", 512, (0, 2), (0, 1, 2)).build().sz_w() / 50


def test_unexpected_code_falls_back_to_the_map() -> None:
    """Without the shape the loop relies on (the exported call forwarding to casadi_f0, its
    work sizes) the map's own code is compiled."""
    one = _sx_function()
    gen = ca.CodeGenerator("x.c")
    gen.add(one)
    code = gen.dump()
    signature = codegen._signature(codegen.MapSpec(one, "m", 4, (0,), (0,)))
    assert maploop.loop_source(code, one, "m", 4, (0,), (0,), signature) is not None
    broken = code.replace("return casadi_f0(arg, res, iw, w, mem);", "return 1;")
    assert maploop.loop_source(broken, one, "m", 4, (0,), (0,), signature) is None
    assert maploop.loop_source(code, one, one.name(), 4, (0,), (0,), signature) is None
    same_name = codegen.MapSpec(one, one.name(), 4, (0,), (0,))
    assert "casadi_calib.engine.native.maploop" not in same_name.source()
    assert "repmat" in same_name.source()


def test_each_expectation_the_loop_misses_is_named_with_the_line_found() -> None:
    """:func:`maploop.refusals` names every shape of CasADi's code the loop relies on that a
    changed CasADi might no longer write: the forwarding call and the work sizes (without
    them, no loop), and casadi_sq's definition (without it, an external call per square)."""
    one = _sx_function()
    gen = ca.CodeGenerator("x.c")
    gen.add(one)
    code = gen.dump()
    assert maploop.refusals(code, one.name()) == []
    assert "casadi_sq(" in code  # the probe's squares, so the third expectation is tested
    signature = codegen._signature(codegen.MapSpec(one, "m", 4, (0,), (0,)))
    forward = code.replace("return casadi_f0(arg, res, iw, w, mem);", "return casadi_f1(arg);")
    (why,) = maploop.refusals(forward, one.name())
    assert why.startswith("the exported call probe_one(...) forwarding to casadi_f0 (found: ")
    assert "int probe_one(const casadi_real** arg" in why
    work = code.replace("  if (sz_w) *sz_w = ", "  if (sz_w) *sz_w = 1 + ", 1)
    assert maploop.loop_source(work, one, "m", 4, (0,), (0,), signature) is None
    (why,) = maploop.refusals(work, one.name())
    assert why.startswith("probe_one_work declaring four work sizes (found: ")
    square = code.replace("casadi_real casadi_sq(casadi_real x) { return x*x;}",
                          "static inline casadi_real casadi_sq(casadi_real x) { return x*x; }")
    assert maploop.loop_source(square, one, "m", 4, (0,), (0,), signature) is not None
    (why,) = maploop.refusals(square, one.name())
    assert why == ("casadi_sq defined as 'casadi_real casadi_sq(casadi_real x) { return x*x;}' "
                   "(found: 'static inline casadi_real casadi_sq(casadi_real x) { return x*x; "
                   "}')")


def _arm_maps(monkeypatch: pytest.MonkeyPatch) -> list[codegen.MapSpec]:
    """The maps the arm's calibration would compile (``Problem.mapped_functions`` asks
    ``compile_functions`` for them), captured there and built as CasADi's maps instead: the
    default solve (diagonal whitening shared by the samples) and one with the base's
    covariance (a full whitening matrix per sample, as the arm kind solves), 30 samples each."""
    from casadi_calib.calibrations.arm import ArmCalibrator
    from casadi_calib.calibrations.chain import planar_base
    from casadi_calib.engine import problem as problem_module
    from casadi_calib.robot.model import bundled_urdf, load_urdf
    from tests.calibrations.test_arm import SP, SR, simulate

    captured: list[codegen.MapSpec] = []

    def capture(specs: list[codegen.MapSpec], **_: object) -> list[ca.Function]:
        captured.extend(specs)
        return [spec.build() for spec in specs]

    monkeypatch.setattr(problem_module, "compile_functions", capture)
    cal = ArmCalibrator(load_urdf(bundled_urdf("mobile_ur10")), backend="compiled")
    q, q_b, T_wt = simulate(np.random.default_rng(2), cal, n=30)
    cal.solve(q, T_wt, q_b=q_b)
    cov_wb = np.diag([SP] * 3 + [SR] * 3) ** 2
    with pytest.warns(FitQualityWarning, match="below"):  # the simulated base is exact
        cal.solve(q, T_wt, T_wb=planar_base(q_b), cov_T_wb=cov_wb)
    return captured


def test_the_arms_maps_are_our_loop_two_samples_a_register(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The C the arm's calibration compiles, generated from its own one-sample functions: every
    map is our loop (not CasADi's map's code, with its copies) with casadi_sq inlined, and each
    Gauss-Newton function is rewritten two samples a register; the prepare function stays
    scalar for its calls' share and for no other reason. A CasADi whose generated code changed
    shape fails here, naming its version and what was not recognised, instead of leaving the
    arm's passes 40 % slower without a word (engine/native/simd.py)."""
    specs = _arm_maps(monkeypatch)
    names = [spec.name for spec in specs]
    assert any("gauss_newton" in n and "_diag" in n for n in names), names
    assert any("gauss_newton" in n and "_diag" not in n for n in names), names
    assert any("prepare" in n for n in names), names
    version = ca.CasadiMeta.version()
    for spec in specs:
        gen = ca.CodeGenerator(f"{spec.name}.c")
        gen.add(spec.function)
        code = gen.dump()
        fname = spec.function.name()
        missing = maploop.refusals(code, fname)
        assert missing == [], f"CasADi {version}: the loop of {spec.name} misses {missing}"
        source = spec.source()
        assert f"{fname} over {spec.n} samples (casadi_calib.engine.native.maploop)" in source
        why = simd.refusal(code, spec.function.n_in(), spec.function.n_out())
        if "prepare" in spec.name:
            assert why is not None and "above MAX_CALL_SHARE" in why, (
                f"CasADi {version}: {spec.name}: {why}")
            assert "CASADI_CALIB_SIMD" not in source
        else:
            assert why is None, f"CasADi {version}: {spec.name} is not rewritten: {why}"
            assert "CASADI_CALIB_SIMD" in source and "casadi_f0_v4(argv, resv)" in source


def test_a_pass_runs_its_chunks_in_one_native_call_with_the_same_numbers(tmp_path: Path) -> None:
    """A map compiled here has a ``_chunks`` entry: Chunked runs each thread's chunks in one
    call; the outputs are those of the chunk-by-chunk loop through FunctionBuffers, to the bit,
    kept or not, with one thread or two, and two calls at once each get their own work."""
    import threading

    from casadi_calib.engine.evaluation import Chunked

    one = _sx_function()
    spec = codegen.MapSpec(one, "native_probe_16", 16, (0, 2), (0, 1, 2))
    (loaded,) = compile_functions([spec], directory=tmp_path)
    assert entry.chunks_entry(loaded) is not None
    assert entry.chunks_entry(spec.build()) is None  # not compiled here: the loop
    rng = np.random.default_rng(5)
    n = 16 * 37
    args = [rng.normal(size=loaded.nnz_in(0)), rng.normal(size=(n, loaded.nnz_in(1) // 16)),
            rng.normal(size=loaded.nnz_in(2)), (rng.uniform(size=(n, 1)) < 0.8).astype(float)]
    per_sample, reduced = [False, True, False, True], [True] * 3 + [False] * (loaded.n_out() - 3)
    plain = Chunked(loaded, 16, per_sample, reduced, threads=1)
    plain._native = None
    plain._buffers = [plain._work()]
    expected = plain(*args)
    for threads in (1, 2):
        native = Chunked(loaded, 16, per_sample, reduced, threads=threads)
        assert native._native is not None
        for got, want in zip(native(*args), expected, strict=True):
            assert np.array_equal(got, want)
        sums = native(*args, sums_only=True)
        assert all(np.array_equal(a, b) for a, b in zip(sums[:3], expected[:3], strict=True))
        assert all(x is None for x in sums[3:])
    results: list[list[np.ndarray]] = []
    native = Chunked(loaded, 16, per_sample, reduced, threads=2)
    workers = [threading.Thread(target=lambda: results.append(native(*args))) for _ in range(4)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert len(results) == 4
    for result in results:
        assert all(np.array_equal(a, b) for a, b in zip(result, expected, strict=True))

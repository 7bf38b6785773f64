"""How the engine evaluates its sums: in place on numpy arrays, chunk by chunk, one pass per
point, prepared samples, diagonal whitening."""

from __future__ import annotations

import dataclasses
from typing import Any

import casadi as ca
import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.engine.evaluation import Chunked, Evaluator
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Loss, Observations
from casadi_calib.errors import CalibError
from tests.engine.pose_fit import SIGMA
from tests.engine.test_solve import chain_problem, random_pose


def capture_evaluators(monkeypatch: pytest.MonkeyPatch) -> list[Evaluator]:
    made: list[Evaluator] = []
    original = Problem.evaluator

    def spy(self: Problem, sampled: Any) -> Evaluator:
        made.append(original(self, sampled))
        return made[-1]

    monkeypatch.setattr(Problem, "evaluator", spy)
    return made


@pytest.mark.parametrize("backend", ["vm", "compiled"])
def test_one_pass_over_the_samples_per_point(
    monkeypatch: pytest.MonkeyPatch, backend: str
) -> None:
    """IPOPT asks for cost, gradient and Hessian separately; they share one pass, and the
    covariance at the estimate reuses the last: the start plus one pass per iteration."""
    rng = np.random.default_rng(30)
    problem, data, truth = chain_problem(60, rng)
    problem = Problem(problem.layout.blocks, problem.residuals, backend=backend)
    made = capture_evaluators(monkeypatch)
    start = {k: v @ lie.se3_exp(0.05 * np.ones(6)) for k, v in truth.items()}
    result = problem.solve(data, initial=start)
    (evaluator,) = made
    assert result.iterations >= 2
    assert evaluator.passes == result.iterations + 1


def test_many_chunks_compiled_and_vm_agree() -> None:
    """1300 samples: three chunks of 512, the last padded with masked copies."""
    rng = np.random.default_rng(31)
    n = 1300
    problem, data, truth = chain_problem(n, rng)
    results = {
        backend: Problem(problem.layout.blocks, problem.residuals, backend=backend).solve(data)
        for backend in ("vm", "compiled")
    }
    for name in truth:
        np.testing.assert_allclose(
            results["compiled"][name].value, results["vm"][name].value, atol=1e-10
        )
        err = lie.pose_error(results["vm"][name].value, truth[name])
        assert np.all(np.abs(err) < 4 * results["vm"][name].std)
    raw = results["compiled"].residuals["tool"].raw_after
    assert raw.shape == (n, 6)
    np.testing.assert_allclose(raw, results["vm"].residuals["tool"].raw_after, atol=1e-12)
    # padding is not counted: chi-square of 6 n residuals
    assert results["vm"].degrees_of_freedom == 6 * n - 12


def test_chunked_refuses_rows_that_are_not_whole_chunks() -> None:
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.sum1(x)]).map("f4", "serial", 4, [], [0])
    run = Chunked(f, 4, [True], [True])
    np.testing.assert_allclose(run(np.arange(16.0).reshape(8, 2))[0], [120.0])
    with pytest.raises(ValueError, match="rows"):
        run(np.ones((6, 2)))
    with pytest.raises(ValueError, match="input 0"):
        run(np.ones((8, 3)))


def test_prepared_samples_give_the_same_solve() -> None:
    """Residual.prepare moves data-only work (here A = T_wb^-1 T_wt) out of the iterations;
    the estimates, covariances and residuals are those of the unprepared residual."""
    rng = np.random.default_rng(32)
    problem, data, _ = chain_problem(50, rng)
    term = problem.residuals[0]

    def prepare(d: Any) -> Any:
        wb, ae, wt = (ca.reshape(d[16 * k : 16 * (k + 1)], 4, 4) for k in range(3))
        return ca.vertcat(ca.vec(ca.mtimes(lie.se3_inverse(wb), wt)), ca.vec(ae))

    def residual(v: dict, d: Any) -> Any:
        A, ae = ca.reshape(d[0:16], 4, 4), ca.reshape(d[16:32], 4, 4)
        return lie.pose_error(ca.mtimes([v["T_ba"], ae, v["T_et"]]), A)

    prepared = Problem(
        problem.layout.blocks,
        [dataclasses.replace(term, function=residual, prepare=prepare)],
    )
    assert prepared._terms["tool"].data_size == 32
    a, b = problem.solve(data), prepared.solve(data)
    for name in ("T_ba", "T_et"):
        np.testing.assert_allclose(b[name].value, a[name].value, atol=1e-10)
        np.testing.assert_allclose(b[name].covariance, a[name].covariance, rtol=1e-8)
    np.testing.assert_allclose(
        b.residuals["tool"].raw_after, a.residuals["tool"].raw_after, atol=1e-10
    )
    # the exact-Hessian path reads the same prepared samples
    exact = prepared.solve(data, exact_hessian=True)
    np.testing.assert_allclose(exact["T_ba"].value, a["T_ba"].value, atol=1e-8)


def test_diagonal_whitening_equals_the_full_matrix() -> None:
    """A diagonal W goes to the functions as its m diagonal entries; the results are those of
    the full matrix. A covariance with correlations keeps the full path."""
    rng = np.random.default_rng(33)
    problem, data, _ = chain_problem(20, rng)
    n, n_pad = 20, 64  # 20 samples padded to one step (chunks.padded_count)
    shape_full = ((n_pad, True, False),)
    shape_diag = ((n_pad, True, True),)
    full = problem.mapped_functions(shape_full, compiled=False)["tool"].gauss_newton
    diag = problem.mapped_functions(shape_diag, compiled=False)["tool"].gauss_newton
    one_full, one_diag = problem._term("tool", False), problem._term("tool", True)
    assert one_diag.gauss_newton.n_instructions() < one_full.gauss_newton.n_instructions()
    V = np.concatenate([random_pose(rng).ravel(order="F") for _ in range(2)])
    D = np.vstack([data["tool"], np.repeat(data["tool"][:1], n_pad - n, axis=0)]).T
    mask = np.r_[np.ones(n), np.zeros(n_pad - n)]
    for out_f, out_d in zip(
        full(V, D, np.diag(1 / SIGMA), mask), diag(V, D, 1 / SIGMA, mask), strict=True
    ):
        a, b = np.asarray(out_f), np.asarray(out_d)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * np.abs(a).max())
    assert problem.sample(data).shape == shape_diag
    cov = np.diag(SIGMA**2)
    cov[0, 1] = cov[1, 0] = 0.5 * SIGMA[0] * SIGMA[1]
    correlated = Observations(data["tool"], covariance=np.broadcast_to(cov, (n, 6, 6)))
    assert problem.sample({"tool": correlated}).shape == ((n_pad, False, False),)
    per_sample = Observations(data["tool"], sigma=np.tile(SIGMA, (n, 1)))
    assert problem.sample({"tool": per_sample}).shape == ((n_pad, False, True),)
    # the three describe the same noise: the same estimate
    cov[0, 1] = cov[1, 0] = 0.0
    same = Observations(data["tool"], covariance=np.broadcast_to(cov, (n, 6, 6)))
    a = problem.solve(data)
    for obs in (same, per_sample):
        b = problem.solve({"tool": obs})
        np.testing.assert_allclose(b["T_ba"].value, a["T_ba"].value, atol=1e-10)
    # and a correlated covariance goes through the full matrix
    assert problem.solve({"tool": correlated})["T_ba"].std.shape == (6,)


def test_threads_do_not_change_the_numbers() -> None:
    """Chunks evaluated on several threads are summed in chunk order: the same bits (2600
    samples: six chunks, two a thread)."""
    rng = np.random.default_rng(35)
    problem, data, _ = chain_problem(2600, rng)
    one, three = (
        Problem(problem.layout.blocks, problem.residuals, threads=t).solve(data) for t in (1, 3)
    )
    for name in ("T_ba", "T_et"):
        assert np.array_equal(one[name].value, three[name].value)
        assert np.array_equal(one[name].covariance, three[name].covariance)
    assert np.array_equal(
        one.residuals["tool"].whitened_after, three.residuals["tool"].whitened_after
    )
    with pytest.raises(CalibError, match="threads"):
        Problem(problem.layout.blocks, problem.residuals, threads=0)


def test_prepare_reads_whole_chunks_in_place_with_the_numbers_of_a_padded_copy() -> None:
    """1300 samples, chunks of 512: two whole chunks read in place, the last from a copy padded
    with the first sample, as the padded copy of all samples gives them (bit for bit)."""
    from casadi_calib.engine.chunks import pad_rows, padded_count
    from casadi_calib.engine.problem import _prepared

    x = ca.SX.sym("x", 3)
    one = ca.Function("prep", [x], [ca.vertcat(ca.sin(x), ca.dot(x, x))])
    rng = np.random.default_rng(33)
    for n in (1300, 1024, 300, 1):
        n_pad = padded_count(n)
        k = min(512, n_pad)
        run = Chunked(one.map("prep_k", "serial", k, [], []), k, [True], [False], threads=2)
        raw = rng.normal(size=(n, 3))
        expected = run(pad_rows(raw, n_pad - n))[0]
        got, sums = _prepared(run, raw, n_pad)
        assert got.shape == (n_pad, 4) and sums is None
        assert np.array_equal(got, expected)


def test_prepare_with_a_summary_sums_the_real_samples_only() -> None:
    """A prepare of (sample, weight) -> (d, weight * summary), summed over the chunks: the
    prepared rows are those without the summary, the sums those of the n samples (the padding,
    copies of the first sample, weighs 0), to the rounding of another order of summation."""
    from casadi_calib.engine.chunks import pad_rows, padded_count
    from casadi_calib.engine.problem import _prepared

    x, w = ca.SX.sym("x", 3), ca.SX.sym("w")
    d = ca.vertcat(ca.sin(x), ca.dot(x, x))
    plain = ca.Function("prep", [x], [d])
    summed = ca.Function("prep_s", [x, w], [d, w * ca.vertcat(x[0] * d[3], 1.0)])
    rng = np.random.default_rng(34)
    for n in (1300, 1024, 300, 1):
        n_pad = padded_count(n)
        k = min(512, n_pad)
        run = Chunked(plain.map("p_k", "serial", k, [], []), k, [True], [False], threads=2)
        run_s = Chunked(summed.map("s_k", "serial", k, [], [1]), k, [True, True], [False, True],
                        threads=2)
        raw = rng.normal(size=(n, 3))
        got, sums = _prepared(run_s, raw, n_pad)
        assert np.array_equal(got, run(pad_rows(raw, n_pad - n))[0])
        assert sums is not None and sums[1] == n  # a count: exact
        expected = float(np.sum(raw[:, 0] * np.sum(raw**2, axis=1)))
        assert sums[0] == pytest.approx(expected, rel=1e-12, abs=1e-12 * n)


def test_a_summary_needs_prepare() -> None:
    from casadi_calib.engine.residuals import Noise, Residual
    from casadi_calib.errors import InputError

    with pytest.raises(InputError, match="residual r: a summary needs prepare"):
        Residual("r", (), 1, 1, lambda v, d: d, Noise(sigma=[1.0]), summary=lambda d, p: d)


def test_chunked_out_must_fit() -> None:
    x = ca.SX.sym("x", 2)
    f = ca.Function("g", [x], [2 * x]).map("g4", "serial", 4, [], [])
    run = Chunked(f, 4, [True], [False])
    out = np.empty((8, 2))
    (written,) = run(np.arange(16.0).reshape(8, 2), out=[out])
    assert written is out and np.array_equal(out, 2 * np.arange(16.0).reshape(8, 2))
    with pytest.raises(ValueError, match="out must be"):
        run(np.ones((8, 2)), out=[np.empty((8, 3))])
    with pytest.raises(ValueError, match="out must be"):
        run(np.ones((8, 2)), out=[np.empty((2, 8)).T])
    # a summed output's place is None
    y = ca.SX.sym("y", 2)
    both = Chunked(ca.Function("h", [y], [2 * y, ca.sum1(y)]).map("h4", "serial", 4, [], [1]), 4,
                   [True], [False, True])
    written, total = both(np.arange(16.0).reshape(8, 2), out=[out, None])
    assert written is out and total[0] == np.arange(16.0).sum()
    with pytest.raises(ValueError, match="None for the summed outputs"):
        both(np.ones((8, 2)), out=[out, np.empty((8, 1))])


@pytest.mark.parametrize("backend", ["vm", "compiled"])
def test_gauss_newton_matrix_from_its_upper_triangle(backend: str) -> None:
    """The mapped functions sum J^T J's upper triangle only; the evaluator's matrix is the
    symmetric J^T J of the per-sample Jacobians (computed here one sample at a time)."""
    rng = np.random.default_rng(36)
    n = 700  # two chunks, the second padded
    base, data, truth = chain_problem(n, rng)
    problem = Problem(base.layout.blocks, base.residuals, backend=backend)
    (fns,) = problem.mapped_functions(problem.sample(data).shape).values()
    assert fns.gauss_newton.sparsity_out(2).is_triu()
    assert fns.gauss_newton.nnz_out(2) == 12 * 13 // 2
    nominal = problem.layout.nominal_vector(truth)
    x = 0.01 * rng.normal(size=problem.layout.nx)
    evaluator = problem.evaluator(problem.sample(data))
    _, _, H, _ = evaluator.gauss_newton(x, nominal)
    V, M = evaluator._values(x, nominal)
    H_delta = evaluator._sums(V, M.shape[0], ideal=False)[2]  # in the tangent perturbations
    assert np.array_equal(H_delta, H_delta.T)
    jacobian = {f.name(): f for f, _ in problem.sample_functions()}["tool_jacobian"]
    W = np.diag(1 / SIGMA)
    J = np.stack([np.asarray(jacobian(x, nominal, d, W)) for d in data["tool"]])
    expected = np.einsum("nij,nik->jk", J, J)
    np.testing.assert_allclose(H, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


def test_one_chunk_sums_are_the_same_to_the_bit_at_any_padded_size() -> None:
    """Up to one chunk, the sums run sample by sample and padding adds masked zeros at the end
    (chunks.padded_count): 300 samples mapped over 320 and over 512 give the same bits."""
    from casadi_calib.engine.chunks import pad_rows, padded_count

    assert [padded_count(n) for n in (1, 3, 64, 65, 300, 512, 513)] == [
        64, 64, 64, 128, 320, 512, 1024]
    d, m = ca.SX.sym("d", 3), ca.SX.sym("m")
    term = ca.Function("t", [d, m], [m * ca.sin(d) * ca.exp(d[0]), m * ca.mtimes(d, d.T)])
    rng = np.random.default_rng(41)
    raw = rng.normal(size=(300, 3))
    sums = []
    for k in (320, 512):
        run = Chunked(term.map(f"t{k}", "serial", k, [], [0, 1]), k, [True, True], [True, True])
        mask = np.concatenate([np.ones(300), np.zeros(k - 300)])[:, None]
        sums.append(run(pad_rows(raw, k - 300), mask))
    for a, b in zip(*sums, strict=True):
        assert np.array_equal(a, b)


def test_buffers_are_kept_across_solves_and_a_concurrent_call_gets_its_own() -> None:
    rng = np.random.default_rng(42)
    problem, data, _ = chain_problem(40, rng)
    one = problem.evaluator(problem.sample(data))
    two = problem.evaluator(problem.sample(data))
    assert one is not two
    fns = [f for f, _ in one.terms.values()]
    assert all(a.gauss_newton is b.gauss_newton for a, (b, _) in
               zip(fns, two.terms.values(), strict=True))
    assert one.tangent_map is two.tangent_map
    x, nominal = np.zeros(problem.layout.nx), problem.layout.nominal_vector()
    expected = one.gauss_newton(x, nominal)
    gn = fns[0].gauss_newton
    with gn._busy, one.tangent_map._busy:  # as while another thread evaluates them
        busy = two.gauss_newton(x, nominal)
    for a, b in zip(expected, busy, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("backend", ["vm", "compiled"])
def test_the_passes_report_the_residuals_of_the_evaluate_function_to_the_bit(
    monkeypatch: pytest.MonkeyPatch, backend: str
) -> None:
    """The Gauss-Newton pass gives each sample's (r, e, weight) at its point: the reports of
    the start and of the estimate are the term's one-sample ``evaluate`` (mapped, on the
    virtual machine) at the first and the last pass's values, to the bit, with no pass of
    their own; a report at a new point makes one pass, which gauss_newton there reuses (a
    robust loss, 700 samples: two chunks, the second padded)."""
    rng = np.random.default_rng(43)
    n = 700
    base, data, truth = chain_problem(n, rng)
    term = dataclasses.replace(base.residuals[0], loss=Loss("huber", 1.0))
    problem = Problem(base.layout.blocks, [term], backend=backend)
    made = capture_evaluators(monkeypatch)
    values: list[np.ndarray] = []
    sums = Evaluator._sums

    def spy(self: Evaluator, V: np.ndarray, nt: int, ideal: bool) -> Any:
        values.append(V.copy())
        return sums(self, V, nt, ideal)

    monkeypatch.setattr(Evaluator, "_sums", spy)
    start = {k: v @ lie.se3_exp(0.02 * np.ones(6)) for k, v in truth.items()}
    result = problem.solve(data, initial=start)
    (evaluator,) = made
    # one pass per point IPOPT asks for: each iteration's, and a trial step it rejects (how
    # many depends on the last bits, so on the OpenBLAS kernel); the reports add none, so no
    # point is evaluated twice
    passes = evaluator.passes
    assert passes == len(values) >= result.iterations + 1
    assert len({v.tobytes() for v in values}) == passes
    one = problem._term("tool", True).evaluate.map(n)  # the virtual machine's, sample by sample

    def evaluated(V: np.ndarray) -> list[np.ndarray]:
        r, e, w = (np.asarray(a).T for a in one(V, data["tool"].T, 1 / SIGMA))
        return [r, e, w[:, 0]]

    estimate = problem.layout.nominal_vector({k: result[k].value for k in truth})
    assert np.array_equal(values[-1], estimate)
    got = result.residuals["tool"]
    for have, want in zip(
        (got.raw_before, got.whitened_before, got.raw_after, got.whitened_after, got.weights),
        evaluated(values[0])[:2] + evaluated(values[-1]),
        strict=True,
    ):
        assert np.array_equal(have, want)
    assert np.any(got.weights < 1)  # the loss's weights, not all ones
    x, nominal = 0.01 * rng.normal(size=problem.layout.nx), problem.layout.nominal_vector()
    report = evaluator.report(x, nominal)["tool"]
    assert evaluator.passes == passes + 1
    for have, want in zip(report, evaluated(evaluator._values(x, nominal)[0]), strict=True):
        assert np.array_equal(have, want)
    evaluator.gauss_newton(x, nominal)
    evaluator.report(x, nominal)
    assert evaluator.passes == passes + 1


def test_chunked_sums_only_keeps_the_sums() -> None:
    """``sums_only``: the per-sample outputs go to a scratch chunk, the sums are the same."""
    x = ca.SX.sym("x", 2)
    f = ca.Function("h", [x], [ca.sum1(x), 3 * x]).map("h4", "serial", 4, [], [0])
    run = Chunked(f, 4, [True], [True, False], threads=2)
    rows = np.arange(32.0).reshape(16, 2)
    total, each = run(rows)
    assert np.array_equal(each, 3 * rows) and total[0] == rows.sum()
    total_only, kept = run(rows, sums_only=True)
    assert np.array_equal(total_only, total) and kept is None


def test_a_stalled_thread_leaves_its_chunks_to_the_others() -> None:
    """Chunks are claimed one at a time: when the pool's thread is held up (here: it waits
    before its first claim), the calling thread evaluates the rest, every chunk exactly once,
    and the sums are the bits of a one-thread run."""
    import threading

    from casadi_calib.engine import evaluation

    x = ca.SX.sym("x", 3)
    one = ca.Function("sq", [x], [ca.dot(x, x), x])
    mapped = one.map("sq_8", "serial", 8, [], [0])
    rng = np.random.default_rng(7)
    data = rng.normal(size=(8 * 40, 3))
    single = Chunked(mapped, 8, [True], [True, False], threads=1)(data)
    release = threading.Event()
    claimed: dict[str, list[int]] = {}
    original = evaluation._claimed

    def claiming(counter: Any, chunks: int) -> Any:
        def gen() -> Any:
            name = threading.current_thread().name
            if name.startswith("casadi_calib"):
                release.wait(5.0)
            for c in original(counter, chunks):
                claimed.setdefault(name, []).append(c)
                yield c
            release.set()
        return gen()

    evaluation._claimed = claiming  # type: ignore[assignment]
    try:
        both = Chunked(mapped, 8, [True], [True, False], threads=2)(data)
    finally:
        evaluation._claimed = original  # type: ignore[assignment]
    chunks = sorted(c for cs in claimed.values() for c in cs)
    assert chunks == list(range(40))
    main = [cs for name, cs in claimed.items() if not name.startswith("casadi_calib")]
    assert len(main) == 1 and len(main[0]) == 40  # the stalled thread found nothing left
    assert np.array_equal(both[0], single[0]) and np.array_equal(both[1], single[1])

"""The base-parameter reduction (:mod:`casadi_calib.calibrations.identifiable`) against
independent linear algebra on random matrices: scipy's QR for the relative pivots, projections
onto the taken columns' span for the greedy choice, an SVD for the rank and the null space the
held columns and their combinations must lie in. Cheap (numpy only): the mutation runs use it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from casadi_calib.calibrations.identifiable import (
    COEFFICIENT,
    POOR_TOLERANCE,
    STRUCTURAL_TOLERANCE,
    above_limits,
    pivoted_qr,
    reduce,
    square_root,
    undetermined,
)


def _unit(J: np.ndarray) -> np.ndarray:
    return J / np.linalg.norm(J, axis=0)


def _distance_to_span(A: np.ndarray, taken: list[int], c: int) -> float:
    """|a_c - P a_c|, P the orthogonal projection onto the span of the columns ``taken``."""
    if not taken:
        return float(np.linalg.norm(A[:, c]))
    x, *_ = np.linalg.lstsq(A[:, taken], A[:, c], rcond=None)
    return float(np.linalg.norm(A[:, c] - A[:, taken] @ x))


def _dependent(rng: np.random.Generator, m: int, r: int, n: int) -> np.ndarray:
    """m x n of rank r with columns of very different norms (scaled on purpose)."""
    B = rng.normal(size=(m, r))
    J = B @ rng.normal(size=(r, n))
    return J * rng.uniform(0.01, 100.0, n)


@pytest.mark.parametrize("seed", range(6))
def test_pivots_are_the_qr_diagonal_and_the_greedy_distances(seed: int) -> None:
    """Full-rank random J: every column taken; the relative pivots equal |R_kk| of scipy's QR
    of the unit-norm columns in the taken order, and each pick is the remaining column farthest
    from the span of those taken before it (the largest pivot, ties within 1e-6 aside)."""
    rng = np.random.default_rng(seed)
    m, n = 9 + seed, 7
    J = rng.normal(size=(m, n)) * rng.uniform(0.01, 100.0, n)
    taken, pivots = pivoted_qr(J)
    assert sorted(taken) == list(range(n))
    A = _unit(J)
    R = scipy.linalg.qr(A[:, taken], mode="r")[0]
    np.testing.assert_allclose(pivots, np.abs(np.diag(R)), rtol=1e-10, atol=1e-12)
    for k in range(n):
        d = [_distance_to_span(A, taken[:k], j) for j in taken[k:]]
        assert d[0] == pytest.approx(pivots[k], rel=1e-9)
        assert d[0] >= max(d) * (1 - 1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_a_wide_matrix_takes_one_column_per_row(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    J = rng.normal(size=(4, 7))
    taken, pivots = pivoted_qr(J)
    assert len(taken) == 4 == len(pivots)
    A = _unit(J)
    # The first pick is the lowest index (all unit columns tie); later ones the farthest.
    assert taken[0] == 0
    for k, c in enumerate(taken):
        rest = [j for j in range(7) if j not in taken[:k]]
        d = {j: _distance_to_span(A, taken[:k], j) for j in rest}
        assert d[c] >= max(d.values()) * (1 - 1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_the_held_set_is_the_null_space_of_an_svd(seed: int) -> None:
    """Rank-r J: r columns retained (the SVD's rank), each held column in their span, and the
    combinations c_ih give null vectors of J (theta_h = 1, theta_i = -c_ih)."""
    rng = np.random.default_rng(20 + seed)
    m, r, n = 30, 5, 9
    J = _dependent(rng, m, r, n)
    s = np.linalg.svd(J, compute_uv=False)
    rank = int(np.sum(s > s[0] * 1e-10))
    assert rank == r
    labels = [f"p{i}" for i in range(n)]
    red = reduce(J, labels, first=[])
    assert len(red.retained) == r and len(red.held) == n - r
    assert set(red.retained) | set(red.held) == set(labels)
    assert list(red.retained) == sorted(red.retained, key=labels.index)
    kept = [labels.index(c) for c in red.retained]
    assert np.linalg.matrix_rank(J[:, kept]) == r
    null = scipy.linalg.null_space(J)  # n x (n - r)
    for h in red.held:
        v = np.zeros(n)
        v[labels.index(h)] = 1.0
        for i, combo in red.combinations.items():
            v[labels.index(i)] = -combo.get(h, 0.0)
        # v lies in the null space: its component outside is rounding (and the omitted
        # coefficients below COEFFICIENT)
        outside = v - null @ (null.T @ v)
        assert np.linalg.norm(outside) < 1e-8 * np.linalg.norm(v)
        # and its coefficients are the least-squares ones, computed here independently
        x, *_ = np.linalg.lstsq(J[:, kept], J[:, labels.index(h)], rcond=None)
        for a, i in enumerate(red.retained):
            got = red.combinations.get(i, {}).get(h, 0.0)
            assert got == (pytest.approx(x[a], abs=1e-9) if abs(x[a]) > COEFFICIENT else 0.0)


def test_first_columns_are_all_taken_even_when_dependent() -> None:
    """``first`` columns come first (in pivot order among themselves) and are kept even when
    one is a combination of the others; the rest follow by relative pivot."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(12, 4))
    J = np.column_stack([A, A[:, 0] - A[:, 1]])  # column 4 = 0 - 1
    taken, pivots = pivoted_qr(J, first=[4, 0, 1])
    assert sorted(taken[:3]) == [0, 1, 4]
    assert pivots[2] < 1e-12  # the third of them is in the span of the first two
    assert sorted(taken[3:]) == [2, 3]
    red = reduce(J, list("abcde"), first=["e", "a", "b"])
    assert red.retained == ("a", "b", "c", "d", "e") and red.held == ()
    # without 'first', the dependent one is held and its combination is exact
    red = reduce(J, list("abcde"), first=[])
    assert len(red.held) == 1
    h = red.held[0]
    coef = {i: red.combinations[i][h] for i in red.combinations if h in red.combinations[i]}
    x = np.zeros(5)
    x[list("abcde").index(h)] = 1.0
    for i, c in coef.items():
        x[list("abcde").index(i)] = -c
    assert np.linalg.norm(J @ x) < 1e-10


def test_ties_go_to_the_lower_rank_then_the_lower_index() -> None:
    """Two copies of one column (an exact tie): the lower rank is taken, whatever its index;
    at equal rank, the lower index. Below the tolerance the copy is held."""
    rng = np.random.default_rng(6)
    a, b = rng.normal(size=(10, 2)).T
    J = np.column_stack([a, b, 3 * b])
    assert reduce(J, ["a", "b", "c"], first=["a"]).held == ("c",)
    assert reduce(J, ["a", "b", "c"], first=["a"], rank={"c": 0, "b": 1}).held == ("b",)
    red = reduce(J, ["a", "b", "c"], first=["a"], rank={"b": 0, "c": 0})
    assert red.held == ("c",)
    assert red.combinations == {"b": pytest.approx({"c": 3.0})}


def test_the_tolerance_separates_weak_from_dependent_columns() -> None:
    """A column at relative pivot 1e-4 from the span of the others is retained at the structural
    tolerance (1e-6) and held at 1e-3; a near-tie inside TIE is still a tie."""
    rng = np.random.default_rng(7)
    Q, _ = np.linalg.qr(rng.normal(size=(10, 3)))
    a, b, w = Q.T
    eps = 1e-4
    c = (a + eps * w) / np.linalg.norm(a + eps * w)  # relative pivot eps against a (and b)
    J = np.column_stack([a, b, c])
    taken, pivots = pivoted_qr(J, first=[0, 1])
    assert taken == [0, 1, 2] and pivots[2] == pytest.approx(eps / np.sqrt(1 + eps**2), rel=1e-6)
    assert reduce(J, list("abc"), first=["a", "b"]).held == ()
    assert reduce(J, list("abc"), first=["a", "b"], tolerance=1e-3).held == ("c",)
    assert pivoted_qr(J, first=[0, 1], tolerance=1.01 * eps)[0] == [0, 1]
    assert pivoted_qr(J, first=[0, 1], tolerance=0.99 * eps)[0] == [0, 1, 2]
    assert STRUCTURAL_TOLERANCE < eps < POOR_TOLERANCE


def test_a_prior_row_keeps_a_dependent_column() -> None:
    """A column with a prior (its whitened row 1/sigma appended) is kept even when the data
    alone make it a copy of another; without the prior it is held."""
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(10, 2)).T
    J = np.column_stack([a, b, a + b])
    assert reduce(J, list("abc"), first=[]).held == ("c",)
    red = reduce(J, list("abc"), first=[], prior_rows={"c": 1e-6})
    assert red.held == () and red.retained == ("a", "b", "c")
    # only the column with the prior is kept: taken after 'c' and 'b', 'a' (= c - b on the
    # data rows, 1e-9 off on c's prior row) is held
    red = reduce(J, list("abc"), first=["c", "b"], prior_rows={"c": 1e-9})
    assert red.retained == ("b", "c") and red.held == ("a",)
    assert red.combinations == {"b": pytest.approx({"a": -1.0}), "c": pytest.approx({"a": 1.0})}


def test_small_combination_coefficients_are_left_out() -> None:
    rng = np.random.default_rng(9)
    a, b = rng.normal(size=(10, 2)).T
    J = np.column_stack([a, b, a + 0.5 * COEFFICIENT * b, b + 2 * COEFFICIENT * a])
    red = reduce(J, list("abcd"), first=["a", "b"])
    assert red.held == ("c", "d")
    assert red.combinations["a"] == {"c": pytest.approx(1.0), "d": pytest.approx(2 * COEFFICIENT)}
    assert red.combinations["b"] == {"d": pytest.approx(1.0)}  # c's 0.5e-6 left out
    # a retained column no held one depends on has no entry
    J = np.column_stack([a, b, 2 * a])
    assert reduce(J, list("abc"), first=["a", "b"]).combinations == {
        "a": pytest.approx({"c": 2.0})}


@pytest.mark.parametrize("seed", range(3))
def test_square_root_reproduces_the_information_and_its_qr(seed: int) -> None:
    """B^T B = H for a rank-deficient H = J^T J (tiny negative eigenvalues clipped, no NaN), and
    the relative pivots of B equal those of J."""
    rng = np.random.default_rng(30 + seed)
    J = _dependent(rng, 40, 4, 6)
    H = J.T @ J
    B = square_root(H)
    assert np.all(np.isfinite(B))
    np.testing.assert_allclose(B.T @ B, H, rtol=0, atol=1e-9 * np.abs(H).max())
    tJ, pJ = pivoted_qr(J, tolerance=0.0)
    tB, pB = pivoted_qr(B, tolerance=0.0)
    assert tJ[:4] == tB[:4]
    np.testing.assert_allclose(pJ[:4], pB[:4], rtol=1e-6)
    # a slightly asymmetric input is symmetrised, not taken as is
    E = rng.normal(size=H.shape) * 1e-3 * np.abs(H).max()
    Bs = square_root(H + E - E.T)
    np.testing.assert_allclose(Bs.T @ Bs, H, rtol=0, atol=1e-9 * np.abs(H).max())


def test_undetermined_names_columns_below_the_tolerance() -> None:
    """Relative pivots 1e-2 and 1e-4 against the first columns: only the second is named; a
    prior row rescues it; a column the QR never reaches (more columns than rows) is named."""
    rng = np.random.default_rng(11)
    Q, _ = np.linalg.qr(rng.normal(size=(8, 4)))
    a, b, w1, w2 = Q.T
    good = a + 1e-2 * w1
    poor = b + 1e-4 * w2
    J = np.column_stack([a, b, good, poor])
    labels = ["f1", "f2", "good", "poor"]
    assert undetermined(J, labels, ["f1", "f2"]) == ("poor",)
    assert undetermined(J, labels, ["f1", "f2"], tolerance=1e-5) == ()
    assert undetermined(J, labels, ["f1", "f2"], tolerance=2e-2) == ("good", "poor")
    # the prior 1/sigma on 'poor' (whitened: 1 against its data norm 1) determines it
    assert undetermined(J, labels, ["f1", "f2"], prior_rows={"poor": 1.0}) == ()
    # 'first' columns are pivoted too: a first column that copies another is named
    J2 = np.column_stack([a, b, a])
    assert undetermined(J2, ["x", "y", "z"], ["x", "z"]) == ("z",)
    wide = rng.normal(size=(2, 3))
    assert len(undetermined(wide, ["x", "y", "z"], [])) == 1


def test_a_zero_column_is_held_and_named_not_nan() -> None:
    """A parameter the data do not see at all (a zero column: its norm is not divided by)."""
    rng = np.random.default_rng(12)
    a, b = rng.normal(size=(6, 2)).T
    J = np.column_stack([a, np.zeros(6), b])
    taken, pivots = pivoted_qr(J)
    assert sorted(taken) == [0, 2] and np.all(np.isfinite(pivots))
    red = reduce(J, list("abc"), first=[])
    assert red.held == ("b",) and red.combinations == {}
    assert undetermined(J, list("abc"), ["a"]) == ("b",)


def test_a_label_without_rank_ranks_zero() -> None:
    """``rank`` gives some labels a priority; the others rank 0 (first on a tie)."""
    rng = np.random.default_rng(13)
    a, b = rng.normal(size=(10, 2)).T
    J = np.column_stack([a, b, -b])
    assert reduce(J, list("abc"), first=["a"], rank={"b": 1}).held == ("b",)
    assert reduce(J, list("abc"), first=["a"], rank={"c": 1}).held == ("c",)
    assert reduce(J, list("abc"), first=["a"], rank={"b": -1}).held == ("c",)


@pytest.mark.parametrize("seed", range(3))
def test_a_column_along_the_first_row_keeps_full_accuracy(seed: int) -> None:
    """The reflection's sign (``alpha = -sign(x0) |x|``) avoids the cancellation in
    ``v0 = x0 - alpha`` when a column is nearly along e1 (angle 1e-8 here): the pivots then
    keep the accuracy of scipy's (LAPACK) QR, 1e-12 relative for these well-conditioned
    matrices (the opposite sign loses ~1e-9)."""
    rng = np.random.default_rng(40 + seed)
    J = rng.normal(size=(8, 5))
    J[:, 0] = np.r_[1.0, 1e-8 * rng.normal(size=7)]
    taken, pivots = pivoted_qr(J, first=[0])
    R = scipy.linalg.qr(_unit(J)[:, taken], mode="r")[0]
    np.testing.assert_allclose(pivots, np.abs(np.diag(R)), rtol=1e-12)


def _greedy_by_inversion(H: np.ndarray, labels: list[str], limits: dict[str, float]
                         ) -> dict[str, float]:
    """The greedy hold computed the long way: each round the covariance of the components
    left is the inverse of their own block of the information ``H`` (numpy's inv), the one
    furthest above its limit is held."""
    left = list(range(len(labels)))
    held: dict[str, float] = {}
    while left:
        sigma = np.sqrt(np.diag(np.linalg.inv(H[np.ix_(left, left)])))
        ratio = [sigma[k] / limits[labels[i]] if labels[i] in limits else 0.0
                 for k, i in enumerate(left)]
        k = int(np.argmax(ratio))
        if ratio[k] <= 1.0:
            break
        held[labels[left[k]]] = float(sigma[k])
        left.pop(k)
    return held


@pytest.mark.parametrize("seed", range(5))
def test_above_limits_holds_as_inverting_the_information_without_them(seed: int) -> None:
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(40, 8))
    J[:, 3] = J[:, 2] + 1e-3 * rng.normal(size=40)  # 2 and 3: only their sum is well known
    J[:, 5] = J[:, 4] + J[:, 6] + 1e-2 * rng.normal(size=40)
    H = J.T @ J
    labels = [f"p.{k}" for k in range(8)]
    limits = {c: 0.5 for c in labels[1:]}  # p.0 is a frame: never held
    expected = _greedy_by_inversion(H, labels, limits)
    found = above_limits(np.linalg.inv(H), labels, limits)
    assert list(found) == list(expected)
    np.testing.assert_allclose(list(found.values()), list(expected.values()), rtol=1e-8)
    # of the pair only one is held (the other is then determined), and something of 4, 5, 6
    assert len({"p.2", "p.3"} & set(found)) == 1, found
    assert {"p.4", "p.5", "p.6"} & set(found), found
    left = [k for k, c in enumerate(labels) if c not in found]
    sigma = np.sqrt(np.diag(np.linalg.inv(H[np.ix_(left, left)])))
    assert all(s <= limits.get(labels[k], np.inf) for s, k in zip(sigma, left, strict=True))


def test_above_limits_takes_undetermined_components_first_and_skips_unlimited() -> None:
    P = np.diag([4.0, np.inf, 0.01, 9.0])
    P[0, 1] = P[1, 0] = P[2, 1] = P[1, 2] = np.nan  # as the engine marks an undetermined row
    found = above_limits(P, ["T.x", "a", "b", "c"], {"a": 1.0, "b": 1.0, "c": 2.0})
    assert list(found) == ["a", "c"] and found["a"] == np.inf and found["c"] == 3.0
    assert above_limits(np.diag([0.25, 0.5]), ["a", "b"], {"a": 1.0, "b": 1.0}) == {}

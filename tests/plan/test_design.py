"""plan/design.py on small hand-built information (random Jacobians, no solve): the
criteria's gains against brute force (numpy inverses and log-determinants), the greedy and
exchange steps against exhaustive one-step searches, the batched Cholesky and solve against
numpy, the path order against every permutation; and the engine's Jacobians of the pose fit
(``r = W log(T^-1 T_i)``) against Pinocchio's ``log6`` by central differences."""

from __future__ import annotations

import itertools
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from casadi_calib import lie
from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.parameters import Prior, SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual
from casadi_calib.errors import DataError
from casadi_calib.plan import design
from casadi_calib.plan.design import (
    Information,
    Selector,
    candidate_jacobians,
    equality_jacobian,
    path_length,
    path_order,
    prior_information,
    select,
    separation,
)

SIGMA = np.array([1e-3, 2e-3, 1e-3, 5e-3, 4e-3, 5e-3])


def _info(seed: int = 0, n: int = 12, m: int = 2, nx: int = 3, G: Any = None,
          H_prior: Any = None) -> Information:
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(n, m, nx)) * np.array([1.0, 10.0, 0.1])[:nx]
    return Information(tuple(f"b.{c}" for c in "xyzuvw"[:nx]), J,
                       np.zeros((nx, nx)) if H_prior is None else H_prior,
                       np.zeros((0, nx)) if G is None else G)


def test_the_batched_cholesky_and_forward_solve_are_numpy_s() -> None:
    rng = np.random.default_rng(1)
    X = rng.normal(size=(7, 4, 6))
    M = np.einsum("nij,nkj->nik", X, X) + 0.1 * np.eye(4)  # (7, 4, 4) positive definite
    L = design._cholesky(np.ascontiguousarray(M.transpose(1, 2, 0)))
    np.testing.assert_allclose(L.transpose(2, 0, 1), np.linalg.cholesky(M), rtol=1e-12,
                               atol=1e-12)
    F = rng.normal(size=(7, 4, 3))
    got = design._forward(L, np.ascontiguousarray(F.transpose(1, 2, 0))).transpose(2, 0, 1)
    np.testing.assert_allclose(got, np.linalg.solve(np.linalg.cholesky(M), F), rtol=1e-10,
                               atol=1e-12)


def test_the_null_space_of_the_equality_constraints() -> None:
    np.testing.assert_array_equal(design._null_space(np.zeros((0, 3)), 3), np.eye(3))
    G = np.array([[1.0, 2.0, 0.0, 0.0], [2.0, 4.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    Z = design._null_space(G, 4)  # rank 2: two directions left
    assert Z.shape == (4, 2)
    np.testing.assert_allclose(G @ Z, 0.0, atol=1e-14)
    np.testing.assert_allclose(Z.T @ Z, np.eye(2), atol=1e-14)


def test_the_covariance_of_the_chosen_candidates() -> None:
    """Without priors or constraints, ``(sum_S J^T J)^-1``; a direction they do not determine
    infinite (its std inf)."""
    info = _info()
    chosen = [0, 3, 5]
    Js = info.J[chosen]
    want = np.linalg.inv(np.einsum("kmi,kmj->ij", Js, Js))
    np.testing.assert_allclose(info.covariance(chosen), want, rtol=1e-9)
    np.testing.assert_allclose(info.std(chosen), np.sqrt(np.diag(want)), rtol=1e-9)
    assert not np.all(np.isfinite(info.std([0])))  # 2 rows for 3 unknowns


def test_the_criteria_s_gains_are_their_drops() -> None:
    """``gains(H)[i] = value(H) - value(H + A_i^T A_i)`` for A and D (numpy's inverse and
    slogdet), on a set that already determines everything and on an empty one (the ridge)."""
    info = _info()
    for criterion in ("A", "D"):
        s = Selector(info, criterion)  # type: ignore[arg-type]
        for chosen in ([], [1, 4]):
            H = s.information(chosen)
            want = [s.value(H) - s.value(H + s.A[i].T @ s.A[i]) for i in range(len(info.J))]
            np.testing.assert_allclose(s.gains(H), want, rtol=1e-6, atol=1e-9 * abs(s.value(H)))
    s = Selector(info, "D")
    H = s.information([1, 4, 7])
    assert s.value(H) == pytest.approx(-np.linalg.slogdet(H)[1], rel=1e-12)
    with pytest.raises(ValueError, match="criterion must be 'A' or 'D', got 'E'"):
        Selector(info, "E")  # type: ignore[arg-type]


def test_the_a_criterion_weighs_each_component_by_all_candidates_variance() -> None:
    """A-optimal: ``sum_j Sigma_jj(S) / (N Sigma_jj(all))``: for S = all candidates it is
    the number of free components (3), whatever their units."""
    info = _info()
    s = Selector(info, "A")
    every = list(range(len(info.J)))
    assert s.value(s.information(every)) == pytest.approx(3.0 / len(every), rel=1e-6)
    S = info.covariance([0, 2, 6, 9])
    full = info.covariance(every) * len(every)
    assert s.value(s.information([0, 2, 6, 9])) == pytest.approx(
        float(np.sum(np.diag(S) / np.diag(full))), rel=1e-5)


def test_greedy_adds_the_best_candidate_and_exchange_ends_at_a_local_optimum() -> None:
    info = _info(seed=4, n=10)
    for criterion in ("A", "D"):
        s = Selector(info, criterion)  # type: ignore[arg-type]
        allowed = separation(np.zeros((10, 1)), 0.0)
        chosen = s.greedy(4, allowed)
        # each step the best addition by brute force
        for size in range(1, 5):
            before = chosen[:size - 1]
            H = s.information(before)
            values = [np.inf if i in before else s.value(H + s.A[i].T @ s.A[i])
                      for i in range(10)]
            assert chosen[size - 1] == int(np.argmin(values))
        assert s.greedy(4, allowed, chosen[:2]) == chosen
        swapped = s.exchange(chosen, allowed)
        best = s.value(s.information(swapped))
        assert best <= s.value(s.information(chosen)) + 1e-12
        for pos, other in itertools.product(range(4), range(10)):
            if other in swapped:
                continue
            trial = swapped[:pos] + [other] + swapped[pos + 1:]
            assert s.value(s.information(trial)) >= best - 1e-9 * abs(best)
        # nothing allowed: greedy stops
        assert s.greedy(3, lambda c: np.zeros(10, dtype=bool)) == []


def test_exchange_finds_the_swap_greedy_misses() -> None:
    """Five candidates in 2-D, A-optimal pairs: greedy takes the strongest (0) first and pairs
    it with 4; exhaustive search says (3, 4) is better, and exchange swaps 0 for 3."""
    J = np.array([[[3.0, 3.0]], [[1.0, 0.0]], [[0.0, 1.0]], [[2.9, 3.1]], [[1.0, -1.0]]])
    info = Information(("b.x", "b.y"), J, np.zeros((2, 2)), np.zeros((0, 2)))
    s = Selector(info, "A")
    allowed = separation(np.zeros((5, 1)), 0.0)
    pairs = {p: s.value(s.information(list(p))) for p in itertools.combinations(range(5), 2)}
    best = min(pairs, key=lambda p: pairs[p])
    greedy = s.greedy(2, allowed)
    assert greedy == [0, 4] and best == (3, 4) and pairs[(0, 4)] > pairs[best]
    assert sorted(s.exchange(greedy, allowed)) == [3, 4]


def test_separation_keeps_chosen_and_near_candidates_out() -> None:
    """Exactly ``min_distance`` away may join (3-4-5: a distance of exactly 5)."""
    q = np.array([[0.0, 0.0], [3.0, 4.0], [10.0, 0.0], [0.0, 4.9], [20.0, 20.0]])
    allowed = separation(q, 5.0)
    np.testing.assert_array_equal(allowed([]), [True] * 5)
    np.testing.assert_array_equal(allowed([0]), [False, True, True, False, True])
    np.testing.assert_array_equal(allowed([0, 2]), [False, True, False, False, True])
    np.testing.assert_array_equal(allowed([0, 1]), [False, False, True, False, True])
    np.testing.assert_array_equal(separation(q, 0.0)([0]), [False, True, True, True, True])


def test_select_gives_every_size_up_to_the_curve_s_end() -> None:
    """Sizes 1..k exchanged, k+1..up_to the k poses plus the next best; each size's set the
    brute-force best of that size for D on 6 candidates (sizes <= k)."""
    info = _info(seed=2, n=6, m=1, nx=2)
    q = np.arange(6.0)[:, None]
    got = select(info, 3, q, criterion="D", up_to=5).by_count
    assert sorted(got) == [1, 2, 3, 4, 5]
    assert all(len(got[k]) == k for k in got)
    assert got[4][:3] == got[3] and got[5][:4] == got[4]
    s = Selector(info, "D")
    for size in (2, 3):
        best = min(s.value(s.information(list(c))) for c in itertools.combinations(range(6),
                                                                                  size))
        assert s.value(s.information(got[size])) == pytest.approx(best, rel=1e-9)
    # candidates spaced 1 apart with min_distance 2.5: at most 2 can be chosen together
    spaced = select(info, 3, q, criterion="A", min_distance=2.5).by_count
    assert sorted(spaced) == [1, 2]
    assert abs(spaced[2][0] - spaced[2][1]) >= 2.5
    assert sorted(select(info, 2, q).by_count) == [1, 2]


def test_candidates_that_cannot_determine_the_parameters_are_refused() -> None:
    J = np.zeros((4, 1, 2))
    J[:, 0, 0] = 1.0  # nothing sees the second component
    info = Information(("b.x", "b.y"), J, np.zeros((2, 2)), np.zeros((0, 2)))
    with pytest.raises(DataError, match=r"^the candidates cannot determine "):
        Selector(info)


def test_the_path_order_is_short_and_its_length_the_slowest_joint_s() -> None:
    home = np.zeros(2)
    q = np.array([[3.0, 0.0], [1.0, 0.5], [2.0, -0.5], [4.0, 1.0], [0.5, 2.0]])
    assert path_length(q, home) == pytest.approx(3.0 + 2.0 + 1.0 + 2.0 + 3.5)
    order = path_order(q, home)
    assert sorted(order) == list(range(5))
    # nearest neighbour by hand: (1, 0.5) 1, (2, -0.5) 1, (3, 0) 1, (4, 1) 1, (0.5, 2) 3.5
    assert path_length(q[[1, 2, 0, 3, 4]], home) == pytest.approx(7.5)
    length = path_length(q[order], home)
    assert length <= 7.5 + 1e-12
    # 2-opt's end: no reversal of a stretch of the path shortens it
    for i, j in itertools.combinations(range(5), 2):
        trial = order[:i] + order[i:j + 1][::-1] + order[j + 1:]
        assert path_length(q[trial], home) >= length - 1e-12, (i, j)
    line = np.array([[5.0], [1.0], [3.0], [2.0], [4.0]])
    assert path_order(line, np.zeros(1)) == [1, 3, 2, 4, 0]


def _problem(prior: Prior | None = None, constraints: tuple[Constraint, ...] = ()) -> Problem:
    fit = Residual("pose", ("T",), 16, 6,
                   lambda v, d: lie.pose_error(v["T"], ca.reshape(d, 4, 4)),
                   Noise(sigma=SIGMA), components=("x", "y", "z", "rx", "ry", "rz"),
                   units=("m",) * 3 + ("rad",) * 3)
    T0 = np.asarray(pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([0.5, 0.1, -0.2]))
                    .homogeneous)
    return Problem([SE3Block("T", T0, prior=prior)], [fit], constraints, backend="vm")


def test_the_candidates_jacobians_are_the_whitened_residual_s() -> None:
    """Each sample's J (6 x 6) against central differences of ``W log6((T0 exp6(x))^-1 T_i)``
    (Pinocchio), for 3 samples (padded to the chunk of 256 inside)."""
    problem = _problem()
    T0 = problem.layout.blocks[0].nominal
    rng = np.random.default_rng(5)
    samples = np.stack([T0 @ pin.exp6(pin.Motion(0.2 * rng.normal(size=6))).homogeneous
                        for _ in range(3)])
    data = samples.transpose(0, 2, 1).reshape(3, 16)  # column-major, as ca.reshape reads
    J = candidate_jacobians(problem, "pose", data)
    assert J.shape == (3, 6, 6)

    def residual(x: np.ndarray, T_i: np.ndarray) -> np.ndarray:
        T = T0 @ pin.exp6(pin.Motion(x)).homogeneous
        M = np.linalg.inv(T) @ T_i
        return np.asarray(pin.log6(pin.SE3(M[:3, :3], M[:3, 3])).vector) / SIGMA

    h = 1e-6
    for T_i, J_i in zip(samples, J, strict=True):
        fd = np.stack([(residual(h * e, T_i) - residual(-h * e, T_i)) / (2 * h)
                       for e in np.eye(6)], axis=1)
        np.testing.assert_allclose(J_i, fd, rtol=1e-5, atol=1e-3)
    # at another nominal vector: the residual of T = I
    identity = candidate_jacobians(problem, "pose", data, np.eye(4).T.ravel())
    assert not np.allclose(identity, J)


def test_the_prior_s_information_and_the_equality_constraints_jacobian() -> None:
    """A prior of sigma s per component at the nominal: ``J_p = diag(1/s)``, information
    ``diag(1/s^2)``; none: zeros. An equality constraint on T's z (a named one) is the row
    ``e_z`` of the tangent's translation at x = 0 (``z(T0 exp(x))``, Pinocchio), an
    inequality no row."""
    sigma = np.array([1e-2, 2e-2, 1e-2, 0.1, 0.2, 0.1])
    H = prior_information(_problem(Prior(sigma=sigma)))
    np.testing.assert_allclose(H, np.diag(1 / sigma**2), rtol=1e-9, atol=1e-8)  # of 1e4
    np.testing.assert_array_equal(prior_information(_problem()), np.zeros((6, 6)))
    assert equality_jacobian(_problem()).shape == (0, 6)
    problem = _problem(constraints=(Constraint.named("T.z", equals=-0.2),
                                    Constraint.named("T.x", lower=0.0)))
    G = equality_jacobian(problem)
    T0 = problem.layout.blocks[0].nominal
    h = 1e-6
    want = [(T0 @ pin.exp6(pin.Motion(h * e)).homogeneous)[2, 3]
            - (T0 @ pin.exp6(pin.Motion(-h * e)).homogeneous)[2, 3] for e in np.eye(6)]
    np.testing.assert_allclose(G, [np.array(want) / (2 * h)], rtol=1e-6, atol=1e-9)


def test_a_numerically_dependent_constraint_row_is_not_a_constraint() -> None:
    """Singular values 1e6 and 1e-5: the second is below 1e-10 of the largest, so the rank is
    1 and the null space keeps the second direction."""
    Z = design._null_space(np.array([[1e6, 0.0], [0.0, 1e-5]]), 2)
    assert Z.shape == (2, 1)
    np.testing.assert_allclose(np.abs(Z[:, 0]), [0.0, 1.0], atol=1e-15)


def test_constraints_and_priors_where_no_candidate_looks() -> None:
    """A component no candidate sees but a prior determines, and one held by an equality
    constraint: the selector's scales and weights stay finite, no numpy warning (a division by
    a zero variance), finite gains, and the design picks the informative candidates."""
    import warnings

    rng = np.random.default_rng(8)
    J = np.zeros((8, 2, 3))
    J[:, :, :2] = rng.normal(size=(8, 2, 2))
    J[5, :, :2] *= 10.0  # the one to take first
    prior = np.diag([0.0, 0.0, 1.0])  # the third component: its prior only
    info = Information(("b.x", "b.y", "b.z"), J, prior, np.zeros((0, 3)))
    held = Information(("b.x", "b.y", "b.z"), J, np.zeros((3, 3)), np.array([[0.0, 0.0, 1.0]]))
    for one in (info, held):
        for criterion in ("A", "D"):
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                s = Selector(one, criterion)  # type: ignore[arg-type]
                gains = s.gains(s.information([]))
            assert np.all(np.isfinite(s.A)) and np.all(np.isfinite(s.R))
            assert np.all(np.isfinite(gains)) and int(np.argmax(gains)) == 5


def test_separation_below_one_unit() -> None:
    q = np.array([[0.0], [0.3], [0.6], [2.0]])
    np.testing.assert_array_equal(separation(q, 0.5)([0]), [False, False, True, True])


def test_the_curve_beyond_k_grows_from_the_exchanged_set() -> None:
    """The five candidates of the exchange test with k = 2: the best pair (3, 4), not
    greedy's (0, 4), and the size-3 set of the curve is that pair plus one."""
    J = np.array([[[3.0, 3.0]], [[1.0, 0.0]], [[0.0, 1.0]], [[2.9, 3.1]], [[1.0, -1.0]]])
    info = Information(("b.x", "b.y"), J, np.zeros((2, 2)), np.zeros((0, 2)))
    got = select(info, 2, np.zeros((5, 1)), criterion="A", up_to=3).by_count
    assert sorted(got[2]) == [3, 4] and got[3][:2] == got[2] and len(set(got[3])) == 3


def test_two_opt_removes_what_the_nearest_neighbour_leaves() -> None:
    """Nearest neighbour from home by hand (Chebyshev steps): q0 (1), q2 (2), q1 (3), q3 (6) =
    12; 2-opt reverses the first three: q1 (3), q2 (3), q0 (2), q3 (3) = 11."""
    q = np.array([[-1.0, 0.0], [0.0, 3.0], [-3.0, 1.0], [1.0, -3.0]])
    assert path_length(q[[0, 2, 1, 3]], np.zeros(2)) == 12.0
    assert path_order(q, np.zeros(2)) == [1, 2, 0, 3]
    assert path_length(q[[1, 2, 0, 3]], np.zeros(2)) == 11.0


def test_exchange_keeps_a_pose_whose_only_swap_is_an_equal_twin() -> None:
    """Candidates 0 and 1 are the same row (e_x), 2 and 3 see y and z: swapping the chosen 1
    for its twin 0 leaves the criterion the same (to rounding), and swapping 2 or 3 for 0
    loses a direction, so the set [1, 2, 3] has no better swap and exchange keeps it (a swap
    must lower the criterion by more than 1e-9 of it), for A and D."""
    J = np.array([[[1.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [[0.0, 2.0, 0.0]], [[0.0, 0.0, 0.5]]])
    info = Information(("b.x", "b.y", "b.z"), J, np.zeros((3, 3)), np.zeros((0, 3)))
    allowed = separation(np.zeros((4, 1)), 0.0)
    for criterion in ("A", "D"):
        s = Selector(info, criterion)  # type: ignore[arg-type]
        twin = s.value(s.information([0, 2, 3]))
        assert twin == pytest.approx(s.value(s.information([1, 2, 3])), rel=1e-12)
        assert s.exchange([1, 2, 3], allowed) == [1, 2, 3]

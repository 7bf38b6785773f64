"""engine/result.py on a Result built by hand (no solve): the summary's every line and the
displayed 1-sigma (mm, degrees, urad/(N m)) written out by hand, result.json's numbers
(infinite ones as null), the residuals' RMS, and the covariance updates (a response ``K S
K^T``, variance factors ``D P D``, a systematic error's ``(P H E) S (P H E)^T``) against numpy,
in the blocks' covariances too."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from casadi_calib.engine.correlation import SampleCorrelation
from casadi_calib.engine.result import (
    BlockEstimate,
    Result,
    TermResiduals,
    WorstSample,
    describe_range,
)
from casadi_calib.engine.uncertainty import Identifiability, NullDirection
from tests.engine.pose_fit import twist

SE3 = ("x", "y", "z", "rx", "ry", "rz")
LABELS = ("T.x", "T.y", "T.rx", "T.ry", "T.rz", "k.c")
STD = np.array([1e-3, 2e-3, 0.01, 0.02, np.inf, 2e-6])


def free_covariance() -> np.ndarray:
    """diag STD^2 (rz undetermined: inf) with x and y correlated (0.5)."""
    P = np.diag(STD**2)
    P[0, 1] = P[1, 0] = 0.5 * STD[0] * STD[1]
    return P


def block_T(P: np.ndarray) -> BlockEstimate:
    T = np.eye(4)
    T[:3, :3] = [[np.cos(0.3), -np.sin(0.3), 0], [np.sin(0.3), np.cos(0.3), 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.3]
    cov = np.zeros((6, 6))
    free = [0, 1, 3, 4, 5]  # z fixed
    cov[np.ix_(free, free)] = P[:5, :5]
    return BlockEstimate("T", "se3", T, np.eye(4), SE3, ("m",) * 3 + ("rad",) * 3, ("z",), cov,
                         {"xyz": [0.1, -0.2, 0.3], "rpy": [0.0, 0.0, 0.3],
                          "quat_xyzw": [0.0, 0.0, np.sin(0.15), np.cos(0.15)]})


def result(**fields: object) -> Result:
    P = free_covariance()
    blocks = {
        "T": block_T(P),
        "k": BlockEstimate("k", "rn", np.array([1.5e-5]), np.array([0.0]), ("c",),
                           ("rad/(N m)",), (), P[5:, 5:].copy(), {"value": {"c": 1.5e-5}}),
        "C": BlockEstimate("C", "so3", np.eye(3), np.eye(3), ("rx", "ry", "rz"),
                           ("rad",) * 3, ("rx", "ry", "rz"), np.zeros((3, 3)),
                           {"rpy": [0.1, 0.0, 0.0]}),
    }
    null = (NullDirection((("T.rz", 1.0),), 1e-9, False),
            NullDirection((("T.x", 0.7), ("T.y", -0.7)), 2e-9, True))
    ident = Identifiability(LABELS, np.array([3.0, 1.0]), np.array([1.0, 1 / 3]), 5, 6, 1e-8,
                            null)
    residuals = {"pose": TermResiduals(
        ("x", "rx"), np.array([[1.0, 2.0], [3.0, 4.0], [100.0, 100.0]]),
        np.array([[0.3, 0.0], [0.4, 1.0], [50.0, 50.0]]),
        np.zeros((3, 2)), np.array([[3.0, 0.0], [0.0, 4.0], [60.0, 80.0]]), np.ones(3),
        np.array([True, True, False]))}
    base = Result(blocks, LABELS, P, residuals, 123.456789, 4.5, 10, 7, 0.1234,
                  "Solve_Succeeded", ident, chi2=9.0, chi2_range=(2.3, 29.588),
                  status="suspect", messages=("the fit is suspect",
                                              ident.null_directions[1].describe()),
                  gate_noise_dof=12.5, gate_correlation=1.5)
    return replace(base, **fields)  # type: ignore[arg-type]


def test_the_summary_line_by_line() -> None:
    assert result().summary().splitlines() == [
        "status suspect (Solve_Succeeded), 7 iterations, 0.123 s, cost 123.457 -> 4.5",
        "chi2 9 for 10 dof (chi2/dof 0.900, 99.9 % range [2.3, 29.59] (range for the noise "
        "estimated with 12.5 degrees of freedom and serially correlated samples (kappa 1.5)))",
        "T: xyz [+0.10000, -0.20000, +0.30000] m, rpy [+0.0000, +0.0000, +17.1887] deg",
        "    1-sigma: x 1 mm, y 2 mm, rx 0.573 deg, ry 1.15 deg, rz inf deg",
        "k: c=+1.5e-05",
        "    1-sigma: c 2 urad/(N m)",
        "C: rpy [+5.7296, +0.0000, +0.0000] deg",
        "    1-sigma: all fixed",
        "warning: the fit is suspect",
        "warning: T.x (+0.70) and T.y (-0.70) move together and are determined by the prior "
        "only (relative singular value 2.0e-09)",
        # the other direction is in no warning: a note
        "note: T.rz (+1.00) is not determined by the data (relative singular value 1.0e-09)",
    ]
    unchecked = result(chi2_range=None).summary().splitlines()[1]
    assert unchecked == "chi2 9 for 10 dof (chi2/dof 0.900, not checked)"


@pytest.mark.parametrize(("dof", "kappa", "text"), [
    (np.inf, 1.0, ""),
    (7.0, 1.0, " (range for the noise estimated with 7 degrees of freedom)"),
    (np.inf, 2.25, " (range for serially correlated samples (kappa 2.25))"),
])
def test_describe_range(dof: float, kappa: float, text: str) -> None:
    assert describe_range(dof, kappa) == text


def test_std_display_in_mm_degrees_and_scaled_small_units() -> None:
    k = BlockEstimate("k", "rn", np.zeros(3), np.zeros(3), ("a", "b", "c"),
                      ("rad/(N m)", "m/N", "N"), (), np.diag([4e-12, 9e-12, 0.25]), {})
    assert k.std_display() == [("a", pytest.approx(2.0), "urad/(N m)"),
                               ("b", pytest.approx(3.0), "um/N"), ("c", 0.5, "N")]
    shown = block_T(free_covariance()).std_display()
    assert [(n, u) for n, _, u in shown] == [("x", "mm"), ("y", "mm"), ("z", "mm"),
                                             ("rx", "deg"), ("ry", "deg"), ("rz", "deg")]
    np.testing.assert_allclose([v for _, v, _ in shown],
                               [1.0, 2.0, 0.0, np.degrees(0.01), np.degrees(0.02), np.inf])


def test_a_blocks_json_has_null_for_infinite_numbers() -> None:
    d = block_T(free_covariance()).as_dict()
    assert d["kind"] == "se3" and d["xyz"] == [0.1, -0.2, 0.3]
    assert d["components"] == list(SE3) and d["fixed"] == ["z"]
    assert d["std"] == {"x": pytest.approx(1e-3), "y": pytest.approx(2e-3), "z": 0.0,
                        "rx": pytest.approx(0.01), "ry": pytest.approx(0.02), "rz": None}
    assert d["std_display"]["rz"] == {"value": None, "unit": "deg"}
    assert d["std_display"]["x"] == {"value": pytest.approx(1.0), "unit": "mm"}
    assert d["covariance"][5][5] is None and d["covariance"][0][1] == pytest.approx(1e-6)
    assert len(d["covariance"]) == 6 and len(d["covariance"][0]) == 6


def test_the_perturbation_is_that_of_the_nominal() -> None:
    xi = np.array([0.01, -0.02, 0.03, 0.1, -0.05, 0.2])
    T0 = block_T(free_covariance()).value
    b = replace(block_T(free_covariance()), initial=T0, value=T0 @ expm(twist(xi)))
    np.testing.assert_allclose(b.perturbation(), xi, atol=1e-12)
    k = result()["k"]
    with pytest.raises(ValueError, match=r"^k is not an SE\(3\) block$"):
        k.perturbation()


def test_residual_rms_over_the_included_samples() -> None:
    r = result().residuals["pose"]
    np.testing.assert_allclose(r.rms("raw_before"), [np.sqrt(5.0), np.sqrt(10.0)])
    np.testing.assert_allclose(r.rms(), [np.sqrt(0.125), np.sqrt(0.5)])
    assert r.as_dict() == {
        "components": ["x", "rx"], "samples": 3, "included": 2,
        "rms_before": {"x": pytest.approx(np.sqrt(5.0)), "rx": pytest.approx(np.sqrt(10.0))},
        "rms_after": {"x": pytest.approx(np.sqrt(0.125)), "rx": pytest.approx(np.sqrt(0.5))},
        "whitened_rms_after": {"x": pytest.approx(np.sqrt(4.5)), "rx": pytest.approx(np.sqrt(8))},
        "max_whitened_norm_after": 4.0,
    }
    none = replace(r, mask=np.zeros(3, bool))
    assert np.isnan(none.rms()).all() and none.rms().shape == (2,)
    assert none.as_dict()["max_whitened_norm_after"] == 0.0


def test_a_worst_sample_in_its_units() -> None:
    w = WorstSample("pose", 3, 4.25, (("x", 1.5e-3), ("rx", 0.01), ("f", -2.0), ("g", 0.5)),
                    ("m", "rad", "N", ""))
    assert w.describe() == "pose sample 3 (4.2 sigma: x +1.5 mm, rx +0.573 deg, f -2 N, g +0.5)"
    assert w.as_dict() == {"term": "pose", "index": 3, "whitened_norm": 4.25,
                           "residual": {"x": 1.5e-3, "rx": 0.01, "f": -2.0, "g": 0.5},
                           "units": ["m", "rad", "N", ""]}


def test_the_results_json() -> None:
    r = result(worst_samples=(WorstSample("pose", 1, 4.0, (("x", 0.1),), ("m",)),), outliers=2,
               weak=("T.x",), prior_only=("T.y",))
    d = r.as_dict()
    assert {k: d[k] for k in ("status", "solver_status", "chi2", "chi2_range",
                              "chi2_range_noise_dof", "chi2_range_correlation", "outliers",
                              "weak", "prior_only", "messages", "iterations", "solve_time_s",
                              "cost_initial", "cost", "degrees_of_freedom", "labels")} == {
        "status": "suspect", "solver_status": "Solve_Succeeded", "chi2": 9.0,
        "chi2_range": [2.3, 29.588], "chi2_range_noise_dof": 12.5,
        "chi2_range_correlation": 1.5, "outliers": 2, "weak": ["T.x"], "prior_only": ["T.y"],
        "messages": list(r.messages), "iterations": 7, "solve_time_s": 0.1234,
        "cost_initial": 123.456789, "cost": 4.5, "degrees_of_freedom": 10,
        "labels": list(LABELS)}
    assert d["chi2_per_dof"] == pytest.approx(0.9)
    assert d["variance_factor"] == pytest.approx(0.9)  # 2 cost / dof
    assert d["worst_samples"] == [r.worst_samples[0].as_dict()]
    # std * sqrt(chi2 / dof), infinite ones null
    assert d["scaled_std"]["T"]["x"] == pytest.approx(1e-3 * np.sqrt(0.9))
    assert d["scaled_std"]["T"]["rz"] is None
    assert d["scaled_std"]["k"] == {"c": pytest.approx(2e-6 * np.sqrt(0.9))}
    assert d["blocks"]["k"] == r["k"].as_dict() and list(d["blocks"]) == ["T", "k", "C"]
    assert d["residuals"] == {"pose": r.residuals["pose"].as_dict()}
    assert d["identifiability"] == r.identifiability.as_dict()
    assert "model_error" not in d and "correlation" not in d
    # a term's residual autocorrelation, by its name (rho 0.5, 0.25: g = 1 + 2 (0.75) = 2.5)
    rho = np.array([1.0, 0.5, 0.25])
    correlated = replace(r, correlation={"pose": SampleCorrelation(rho, 0.02, 99)}).as_dict()
    assert correlated["correlation"]["pose"] == SampleCorrelation(rho, 0.02, 99).summary()
    assert correlated["correlation"]["pose"]["inefficiency_g"] == pytest.approx(2.5)
    unknown = result(chi2=np.inf, chi2_range=None, gate_noise_dof=np.inf,
                     degrees_of_freedom=0).as_dict()
    assert (unknown["chi2"], unknown["chi2_range"], unknown["chi2_range_noise_dof"],
            unknown["chi2_per_dof"], unknown["variance_factor"]) == (None, None, None, None, None)


def _block_rows(r: Result) -> np.ndarray:
    """The free components' covariance as the blocks hold it (T without z, k; a block holds
    no covariance with another: see _own)."""
    T, k = r["T"].covariance, r["k"].covariance
    free = [0, 1, 3, 4, 5]
    out = np.zeros((6, 6))
    out[:5, :5] = T[np.ix_(free, free)]
    out[5, 5] = k[0, 0]
    return out


def _own(P: np.ndarray) -> np.ndarray:
    """P with the entries between two blocks (T's and k's) zeroed."""
    out = P.copy()
    out[:5, 5] = out[5, :5] = 0.0
    return out


def test_a_response_adds_K_S_K_T_to_the_finite_variances_and_the_blocks() -> None:
    r = result()
    K = np.array([[1e-3], [2e-3], [0.0], [1e-2], [5.0], [1e-6]])
    S = np.array([[4.0]])
    out = r.with_response(K, S)
    P = free_covariance()
    expected = P + np.where(np.isfinite(P), 4.0 * K @ K.T, 0.0)
    np.testing.assert_allclose(out.covariance, expected, rtol=1e-14)
    np.testing.assert_allclose(_block_rows(out), _own(expected), rtol=1e-14)
    assert out["T"].covariance[2].tolist() == [0.0] * 6  # z fixed: no row in the labels
    assert out["C"].covariance.tolist() == r["C"].covariance.tolist()
    assert r.covariance[0, 0] == pytest.approx(1e-6)  # the result itself is unchanged


def test_variance_factors_scale_the_rows_and_columns_and_accumulate() -> None:
    r = result()
    f, g = np.array([1.0, 4.0, 1.0, 1.0, 3.0, 9.0]), np.array([2.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    once = r.with_variance_factors(f)
    P = free_covariance()
    D = np.sqrt(f)
    expected = np.where(np.isfinite(P), D[:, None] * np.where(np.isfinite(P), P, 0) * D, P)
    np.testing.assert_allclose(once.covariance, expected, rtol=1e-14)
    assert once.covariance[0, 1] == pytest.approx(2.0 * P[0, 1])  # sqrt(1 * 4)
    np.testing.assert_allclose(_block_rows(once), _own(expected), rtol=1e-14)
    assert once.variance_factors is not None and once.variance_factors.tolist() == f.tolist()
    np.testing.assert_allclose(once.fit_covariance, P, rtol=1e-14)
    twice = once.with_variance_factors(g)
    assert twice.variance_factors is not None
    assert twice.variance_factors.tolist() == (f * g).tolist()
    np.testing.assert_allclose(twice.fit_covariance, P, rtol=1e-14)
    assert twice.covariance[0, 0] == pytest.approx(2.0 * P[0, 0])
    assert r.fit_covariance is r.covariance or np.array_equal(r.fit_covariance, r.covariance)


def test_a_systematic_error_through_the_least_squares_gain() -> None:
    """``P + (P H E) S (P H E)^T`` with P the fit's covariance (variance factors taken out);
    an undetermined component (rz) has no gain: its row and column stay."""
    rng = np.random.default_rng(2)
    A = rng.normal(size=(6, 6))
    H = A @ A.T
    E = rng.normal(size=(6, 2))
    S = np.array([[2.0, 0.3], [0.3, 1.0]])
    r = result(information=H)
    P = free_covariance()
    finite = [0, 1, 2, 3, 5]
    K = np.zeros((6, 2))
    K[finite] = P[np.ix_(finite, finite)] @ H[finite] @ E
    expected = P + np.where(np.isfinite(P), K @ S @ K.T, 0.0)
    np.testing.assert_allclose(r.with_systematic(E, S).covariance, expected, rtol=1e-12)
    assert r.with_systematic(E, S).covariance[4].tolist() == P[4].tolist()
    widened = r.with_variance_factors(np.full(6, 4.0))
    out = widened.with_systematic(E, S)
    # the gain is the fit's own: the widened covariance plus the same K S K^T
    np.testing.assert_allclose(out.covariance,
                               widened.covariance + np.where(np.isfinite(P), K @ S @ K.T, 0.0),
                               rtol=1e-12)
    with pytest.raises(ValueError, match=r"^this result keeps no information matrix$"):
        result().with_systematic(E, S)


def test_a_systematic_error_after_a_response_uses_the_fits_own_gain() -> None:
    """An error added first (a clock offset's response, or a zero pose's) widens the
    covariance, not the least squares' gain: a later systematic error's ``K = P H E`` is the
    fit's own ``P`` (by hand, as in the test above), so the two errors add
    ``K_1 S_1 K_1^T + K S K^T`` whatever their order; ``systematic_gain`` is that ``K``."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    H = A @ A.T
    E = rng.normal(size=(6, 2))
    S = np.array([[2.0, 0.3], [0.3, 1.0]])
    K1 = rng.normal(size=(6, 1)) * 1e-3
    S1 = np.array([[3.0]])
    r = result(information=H)
    P = free_covariance()
    finite = [0, 1, 2, 3, 5]
    K = np.zeros((6, 2))
    K[finite] = P[np.ix_(finite, finite)] @ H[finite] @ E
    first = r.with_response(K1, S1)
    np.testing.assert_allclose(first.fit_covariance, P, rtol=1e-14)
    np.testing.assert_allclose(first.systematic_gain(E), K, rtol=1e-12)
    both = first.with_systematic(E, S)
    added = np.where(np.isfinite(P), K1 @ S1 @ K1.T + K @ S @ K.T, 0.0)
    np.testing.assert_allclose(both.covariance, P + added, rtol=1e-12)
    other_order = r.with_systematic(E, S).with_response(K1, S1)
    np.testing.assert_allclose(other_order.covariance, both.covariance, rtol=1e-12)


def test_the_results_small_accessors() -> None:
    r = result(weak=("T.x above 1 mm",), prior_only=("T.y (+1.00)",))
    assert r.weakness == ("T.x above 1 mm", "only a prior determines T.y (+1.00)")
    assert r["T"] is r.blocks["T"] and list(r.values) == ["T", "k", "C"]
    assert r.dof == 10 and r.variance_factor == pytest.approx(0.9)
    assert r.chi2_per_dof == pytest.approx(0.9)
    assert r.scaled_std["k"][0] == pytest.approx(2e-6 * np.sqrt(0.9))

"""README.md's Python API section, run as written and held to what its text claims.

The code blocks under "## Python API" are executed verbatim (the first needs only its
measurements ``T_meas``); the claims beside them are checked on the result: the constraint holds,
the 1-sigma is the Cramer-Rao value sigma / sqrt(N), the samples are read in place rather than
being NLP parameters (the NLP's parameter count does not depend on N, and a second data set is
solved without building another solver), and the forward kinematics is Pinocchio's.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.errors import CalibWarning

README = Path(__file__).resolve().parents[1] / "README.md"
SIGMA = np.array([5e-4] * 3 + [1e-3] * 3)  # the README's Noise(sigma=...)


def _python_blocks() -> list[str]:
    text = README.read_text()
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 2, "README's Python API section should hold two python blocks"
    return blocks


def _huber_std_factor(c: float, k: int, n: int) -> tuple[float, float]:
    """sqrt(b) / a for Huber's rho on |e|^2, e ~ N(0, I_k): a = E[rho'] + 2 E[rho'' s] / k,
    b = E[rho'^2 s] / k; and 3.5 standard errors of the relative std estimated from n samples
    (half the relative errors of b-hat plus those of a-hat, twice)."""
    from scipy import integrate, stats

    def weight(s: float) -> float:
        return 1.0 if s <= c * c else c / np.sqrt(s)

    def curvature(s: float) -> float:
        return 0.0 if s <= c * c else -c / (2 * s**1.5)

    law = stats.chi2(k).pdf

    def mean(g: Any) -> float:
        parts = [(0.0, c * c), (c * c, np.inf)]
        return sum(integrate.quad(lambda s: g(s) * law(s), lo, hi)[0] for lo, hi in parts)

    def a_of(s: float) -> float:
        return weight(s) + 2 * curvature(s) * s / k

    def b_of(s: float) -> float:
        return weight(s) ** 2 * s / k

    a, b = mean(a_of), mean(b_of)
    cv_a = np.sqrt(mean(lambda s: a_of(s) ** 2) - a**2) / a
    cv_b = np.sqrt(mean(lambda s: b_of(s) ** 2) - b**2) / b
    return float(np.sqrt(b) / a), float(3.5 * (0.5 * cv_b + cv_a) / np.sqrt(n))


def _measurements(rng: np.random.Generator, n: int, T_true: np.ndarray) -> np.ndarray:
    xi = rng.normal(size=(n, 6)) * SIGMA
    return np.stack([T_true @ np.asarray(lie.se3_exp(x)) for x in xi])


@pytest.fixture
def T_true() -> np.ndarray:
    return np.asarray(lie.transform(lie.rpy_to_rotation(np.array([0.1, -0.2, 0.3])),
                                    np.array([0.4, -0.1, 0.72])))


def _run_estimate(T_meas: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> tuple[dict[str, Any],
                                                                             list[int]]:
    sizes: list[int] = []
    real = ca.nlpsol

    def counting(name: str, plugin: str, nlp: Any, *rest: Any) -> Any:
        sizes.append(int(nlp["p"].numel()))
        return real(name, plugin, nlp, *rest)

    monkeypatch.setattr(ca, "nlpsol", counting)
    # a nominal 3 cm / 0.05 rad off the truth: inside the README's prior (0.1 m / 0.1 rad)
    offset = np.array([0.03, -0.02, 0.0, 0.05, 0.0, -0.04])
    T_nominal = T_meas[0] @ np.asarray(lie.se3_exp(offset))
    namespace: dict[str, Any] = {"T_meas": T_meas, "T_nominal": T_nominal,
                                 "print": lambda *a, **k: None}
    with warnings.catch_warnings():  # the README's example must not warn on clean data
        warnings.simplefilter("error", CalibWarning)
        exec(compile(_python_blocks()[0], f"{README}:Python API", "exec"), namespace)
    return namespace, sizes


def test_readme_estimate_is_the_cramer_rao_solution(
        T_true: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    n = 400
    ns, _ = _run_estimate(_measurements(rng, n, T_true), monkeypatch)
    result = ns["result"]
    T, std = result["T"].value, np.asarray(result["T"].std)
    assert T[2, 3] == pytest.approx(0.72, abs=1e-9)          # Constraint.named("T.z", ...)
    # the constraint fixes the height in the parent frame, z_parent = r_z + C[2, :] v to first
    # order in the body-frame perturbation v: no variance left along c = C[2, :], and with
    # isotropic translation noise Cov(v) = sigma^2 / N (I - c c^T)
    c = T[2, :3]
    P_v = result["T"].covariance[:3, :3]
    assert c @ P_v @ c < 1e-6 * SIGMA[0] ** 2 / n
    # Cramer-Rao: the prior (0.1) adds 1/0.1^2 to N/sigma^2 (1e-6 relative); the README's
    # Huber loss costs efficiency on a 6-vector: its sandwich covariance is (b / a^2) times the
    # Cramer-Rao one, a and b from the chi2(6) law of |e|^2 (computed independently here)
    factor, tolerance = _huber_std_factor(1.345, 6, n)
    expected = factor * SIGMA / np.sqrt(n) * np.sqrt(np.r_[1 - c**2, np.ones(3)])
    assert std == pytest.approx(expected, rel=tolerance)
    free = [0, 1, 3, 4, 5]
    error = np.ravel(lie.se3_log(lie.se3_inverse(T_true) @ T))
    # within 4.5 sigma (each of the six: p > 0.99999); z_parent pinned at its true value
    assert np.all(np.abs(error[free]) < 4.5 * expected[free])
    assert isinstance(result.summary(), str) and "T" in result.summary()
    assert result.identifiability.null_directions == ()


def test_readme_samples_are_read_in_place_not_nlp_parameters(
        T_true: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:
    """The text: "Samples are numpy arrays the compiled functions read in place (not NLP
    parameters): the same problem is solved again on new data without rebuilding"."""
    rng = np.random.default_rng(8)
    ns, sizes = _run_estimate(_measurements(rng, 50, T_true), monkeypatch)
    built = len(sizes)
    assert built >= 1
    problem, fit_name = ns["problem"], "pose"
    for n in (50, 3000):
        T_meas = _measurements(rng, n, T_true)
        again = problem.solve({fit_name: T_meas.transpose(0, 2, 1).reshape(-1, 16)})
        assert again["T"].value[2, 3] == pytest.approx(0.72, abs=1e-9)
        factor, tolerance = _huber_std_factor(1.345, 6, n)
        assert np.asarray(again["T"].std)[3] == pytest.approx(factor * SIGMA[3] / np.sqrt(n),
                                                              rel=tolerance)
    assert len(sizes) == built, "a new data set built another solver"
    # the solver's parameters are the nominal values and scales: none per sample
    assert max(sizes) < 50


def test_readme_forward_kinematics_is_pinocchios() -> None:
    from casadi_calib.robot.kinematics import pinocchio_pose
    from casadi_calib.robot.model import random_q

    namespace: dict[str, Any] = {}
    exec(compile(_python_blocks()[1], f"{README}:Python API", "exec"), namespace)
    fk, model, evaluate_pose = namespace["fk"], namespace["model"], namespace["evaluate_pose"]
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = random_q(model, rng)
        assert np.allclose(evaluate_pose(fk, q), pinocchio_pose(model, "tool", q, base="arm_base"),
                           atol=1e-12)

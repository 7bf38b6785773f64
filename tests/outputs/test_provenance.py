"""provenance.py's fit-quality record: the test text says what was tested, the range, and
which side failed."""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.outputs.provenance import fit_quality
from tests.engine.pose_fit import SIGMA, flat, noisy
from tests.engine.pose_fit import pose_fit_problem as problem


@pytest.mark.parametrize(("scale", "side", "status"),
                         [(1.0, "inside", "ok"), (10.0, "above", "suspect"),
                          (0.1, "below", "ok"), (0.0, "below", "ok")])
def test_the_test_text_says_which_side(scale: float, side: str, status: str) -> None:
    """Issue 28: the text read "inside" for suspect results and for a noise-free recording
    (chi2 2e-15); now it gives chi2, the range and the side."""
    rng = np.random.default_rng(3)
    T = lie.se3_exp(np.r_[0.3, -0.2, 0.5, 0.4, -1.0, 2.0])
    samples = np.stack([T @ lie.se3_exp(scale * SIGMA * rng.normal(size=6)) for _ in range(30)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = problem().solve({"pose": flat(samples)})
    q = fit_quality(result)
    lo, hi = result.chi2_range
    assert q.status == status == result.status
    assert q.test == (f"chi2 {result.chi2:.4g} for {result.dof} dof tested against the "
                         f"two-sided 99.9 % range [{lo:.4g}, {hi:.4g}] of chi-square(dof): {side}")


def test_no_range_is_not_tested() -> None:
    result = problem().solve({"pose": flat(noisy(np.random.default_rng(1), np.eye(4), 20))},
                             gate="off")
    assert fit_quality(result).test.endswith("not tested (the gate is off, or no dof left)")


def _placement(pitch: float) -> tuple[Any, np.ndarray]:
    """A joint placement estimate: a URDF origin of the given pitch (rad), perturbed on the
    right by a known xi (Pinocchio's exp6), its rz held, each component its own sigma."""
    import pinocchio as pin

    from casadi_calib.engine.result import BlockEstimate

    origin = np.asarray(pin.SE3(pin.rpy.rpyToMatrix(np.array([0.3, pitch, -0.7])),
                                np.array([0.0825, -0.316, 0.0])).homogeneous)
    xi = np.array([4e-4, -1.3e-3, 2.5e-3, 1e-3, -3e-3, 0.0])
    value = origin @ pin.exp6(pin.Motion(xi)).homogeneous
    std = np.array([1e-4, 2e-4, 3e-4, 1e-4, 4e-4, 0.0])
    names = ("x", "y", "z", "rx", "ry", "rz")
    block = BlockEstimate("P_panda_joint4", "se3", value, origin, names,
                          ("m",) * 3 + ("rad",) * 3, ("rz",), np.diag(std**2), {
                              "rpy": pin.rpy.matrixToRpy(value[:3, :3]).tolist()})
    return block, xi


def test_a_placement_prints_its_perturbation_with_its_own_sigma() -> None:
    """Issue 34: the perturbation's components (not the origin's parent-frame xyz/rpy) with
    the sigma of each, in mm and deg by hand; a held one says so; the origin after them."""
    import re

    from casadi_calib.outputs.summary import placement_line

    block, xi = _placement(0.2)
    line = placement_line("arm", block)
    found = dict(re.findall(r"\b(x|y|z|rx|ry|rz) ([+-][0-9.]+ ± [0-9.]+) (?:mm|deg)", line))
    scale = [1e3] * 3 + [float(np.degrees(1.0))] * 3
    for k, c in enumerate(("x", "y", "z", "rx", "ry")):
        value, sigma = (float(v) for v in found[c].split(" ± "))
        assert abs(value - scale[k] * xi[k]) <= 5e-5 and abs(
            sigma - scale[k] * np.sqrt(block.covariance[k, k])) <= 5e-5, (c, line)
    assert "rz held" in line and "rz " not in found
    xyz = ", ".join(f"{1e3 * v:+.3f}" for v in block.value[:3, 3])
    assert f"origin xyz [{xyz}] mm" in line and "ill-conditioned" not in line


@pytest.mark.parametrize(("pitch_deg", "flagged"), [(88.0, True), (-86.0, True),
                                                     (84.0, False), (0.0, False)])
def test_a_pitch_near_90_degrees_is_flagged(pitch_deg: float, flagged: bool) -> None:
    from casadi_calib.outputs.summary import _block_line, placement_line

    block, _ = _placement(np.radians(pitch_deg))
    for line in (placement_line("arm", block),
                 _block_line("arm", dataclasses.replace(block, name="T_ba"))):
        assert ("within 5 deg of +-90 deg" in line) is flagged, line

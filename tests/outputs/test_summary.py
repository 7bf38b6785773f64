"""outputs/summary.py: the summary table's lines of hand-built block estimates (values and
sigmas in mm and deg worked out by hand), the chi2 cell and the validation's warnings of
stand-in solves (no solve)."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pinocchio as pin

from casadi_calib.engine.result import BlockEstimate
from casadi_calib.outputs.provenance import FitQuality
from casadi_calib.outputs.summary import (
    _block_line,
    _chi2_cell,
    gimbal_note,
    outcome_details,
    placement_line,
    validation_warnings,
)

SE3 = ("x", "y", "z", "rx", "ry", "rz")
UNITS = ("m",) * 3 + ("rad",) * 3


def _se3(name: str, rpy: list[float], xyz: list[float], std: list[float],
         components: tuple[str, ...] = SE3, fixed: tuple[str, ...] = (),
         initial: np.ndarray | None = None) -> BlockEstimate:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = pin.rpy.rpyToMatrix(np.array(rpy)), xyz
    units = tuple("m" if c in SE3[:3] else "rad" for c in components)
    return BlockEstimate(name, "se3", T, T if initial is None else initial, components, units,
                         fixed, np.diag(np.square(std)), {"rpy": list(rpy)})


def test_a_transform_line_in_mm_and_deg() -> None:
    """xyz in mm with a sign and 3 decimals, sigmas without a sign; rpy in deg with 4; a
    fixed component "fixed", an undetermined one "inf"."""
    b = _se3("T_ba", [0.1, -0.2, math.pi / 6], [0.1, -0.02, 0.3],
             [1e-4, 0.0, math.inf, math.radians(0.01), 0.0, math.radians(0.5)],
             fixed=("y", "ry"))
    assert _block_line("arm", b) == (
        "arm.T_ba: xyz [+100.000, -20.000, +300.000] ± [0.100, fixed, inf] mm; "
        "rpy [+5.7296, -11.4592, +30.0000] ± [0.0100, fixed, 0.5000] deg")


def test_a_planar_block_s_absent_components_are_dashes() -> None:
    b = _se3("T_vb", [0.0, 0.0, 0.25], [0.5, 0.25, 0.0], [2e-3, 1e-3, math.radians(0.2)],
             components=("x", "y", "rz"))
    assert _block_line("base", b) == (
        "base.T_vb: xyz [+500.000, +250.000, +0.000] ± [2.000, 1.000, -] mm; "
        "rpy [+0.0000, +0.0000, +14.3239] ± [-, -, 0.2000] deg")


def test_a_rotation_line_has_no_xyz() -> None:
    b = BlockEstimate("C_vb", "so3", np.eye(3), np.eye(3), SE3[3:], ("rad",) * 3, (),
                      np.diag([1e-6] * 3), {"rpy": [0.0, 0.01, -0.02]})
    assert _block_line("base", b) == (
        "base.C_vb: rpy [+0.0000, +0.5730, -1.1459] ± [0.0573, 0.0573, 0.0573] deg")


def test_a_vector_s_components_in_their_units() -> None:
    """m as mm, rad as deg, a compliance in urad/(N m) (1e6), another unit as it is; a fixed
    component "(fixed)" without a sigma."""
    b = BlockEstimate("k", "vector", np.array([0.012, -0.5, 2e-5, 3.0]), np.zeros(4),
                      ("a", "b", "c", "d"), ("m", "rad", "rad/(N m)", "1"), ("d",),
                      np.diag([1e-8, 1e-4, 1e-12, 0.0]), {})
    assert _block_line("arm", b) == (
        "arm.k: a +12.0000 ± 0.1000 mm, b -28.6479 ± 0.5730 deg, "
        "c +20.0000 ± 1.0000 urad/(N m), d +3.0000 1 (fixed)")


def test_a_placement_all_held_and_one_undetermined() -> None:
    held = _se3("P_j2", [0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0] * 6, fixed=SE3)
    assert _block_line("arm", held) == (
        "arm.P_j2: held at the URDF's origin (the other parameters absorb it)")
    partly = _se3("P_j3", [0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0] * 6, fixed=SE3[:5])
    assert _block_line("arm", partly).startswith("arm.P_j3: perturbation (joint frame)")
    # a translation of 0.5 mm along x in the joint frame, its sigma infinite; ry 0.1 deg
    origin = np.eye(4)
    origin[:3, 3] = [0.0, 0.0, 0.1]
    xi = np.array([5e-4, 0.0, 0.0, 0.0, math.radians(0.1), 0.0])
    value = origin @ pin.exp6(pin.Motion(xi)).homogeneous
    b = BlockEstimate("P_j4", "se3", value, origin, SE3, UNITS, ("y", "z", "rx", "rz"),
                      np.diag([math.inf, 0.0, 0.0, 0.0, math.radians(0.02) ** 2, 0.0]),
                      {"rpy": pin.rpy.matrixToRpy(value[:3, :3]).tolist()})
    line = placement_line("arm", b)
    assert line.startswith("arm.P_j4: perturbation (joint frame) x +0.5000 ± inf mm, y held, "
                           "z held, rx held, ry +0.1000 ± 0.0200 deg, rz held; origin xyz [")
    assert line == _block_line("arm", b)


def test_a_pitch_within_5_degrees_of_90_is_flagged_at_its_edge() -> None:
    def pitched(deg: float) -> BlockEstimate:
        return _se3("T_et", [0.0, math.radians(deg), 0.0], [0.0, 0.0, 0.0], [0.0] * 6)
    assert gimbal_note(pitched(85.0 + 1e-9)) == (
        " (pitch +85.00 deg is within 5 deg of +-90 deg: roll and yaw are ill-conditioned "
        "there, read the quaternion)")
    assert gimbal_note(pitched(85.0 - 1e-9)) == "" and gimbal_note(pitched(-95.0 + 1e-9)) != ""


def _quality(chi2_per_dof: float | None, dof: int, rng: tuple[float, float] | None
             ) -> FitQuality:
    return FitQuality(1.0, dof, chi2_per_dof, rng, None, 1.0, "chi-square(dof)", "ok", "")


def test_the_chi2_cell() -> None:
    assert _chi2_cell(_quality(None, 0, None)) == "-"
    assert _chi2_cell(_quality(1.23456, 10, None)) == "1.23"
    assert _chi2_cell(_quality(1.23456, 10, (3.0, 29.6))) == "1.23 [0.30-2.96]"


def test_the_validation_s_warnings_by_solve() -> None:
    separate = SimpleNamespace(warnings=["held-out 3 sigma"])
    solved: Any = SimpleNamespace(validation={
        "arm": SimpleNamespace(warnings=["fold 2 moved", "fold 4 moved"],
                               separate_recording=separate),
        "base": SimpleNamespace(warnings=[], separate_recording=None)})
    assert validation_warnings(solved) == [
        "arm: fold 2 moved", "arm: fold 4 moved", "arm (separate recording): held-out 3 sigma"]


def test_the_outcome_details_of_two_solves() -> None:
    """chi2 cells joined by ", ", each solve's blocks' lines and its unmodelled errors', the
    engine's summaries by solve."""
    block = _se3("T_ba", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1e-4] * 6)

    def result(name: str, chi2: float, errors: dict[str, Any]) -> Any:
        return SimpleNamespace(dof=10, chi2=chi2, chi2_range=None, status="ok",
                               model_error=errors, blocks={"T_ba": block},
                               summary=lambda: f"{name} converged")
    error = SimpleNamespace(describe=lambda: "0.2 mm per sample", test=lambda: None)
    solved: Any = SimpleNamespace(results={"arm": result("arm", 12.0, {"pose": error}),
                                           "fold": result("fold", 8.0, {})})
    chi2, lines, summary = outcome_details(solved)
    assert chi2 == "1.2, 0.8"
    assert lines == [_block_line("arm", block), _block_line("fold", block),
                     "arm.pose: 0.2 mm per sample"]
    assert summary == "[arm] arm converged\n[fold] fold converged"

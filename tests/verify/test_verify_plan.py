"""verify/plan.py on a hand-made sigma curve (no plan solve): the detectable change
``3 sqrt(s_old^2 + s_new(k)^2)`` per component, the fewest poses, the limiting component, an
old result's sigmas, and the printed table's numbers in mm and deg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from casadi_calib.problem_file.verify_keys import Tolerance
from casadi_calib.verify.plan import describe, fewest_poses, old_sigmas

LABELS = ("T_ba.x", "T_ba.rz", "T_et.y", "dq.j1")
UNITS = ("m", "rad", "m", "rad")
TOL = Tolerance(0.5, 0.1)  # 5e-4 m, 1.745e-3 rad
CURVE = {2: np.array([2e-4, 1e-4, 1e-4, 1.0]), 1: np.array([1e-3, 3e-4, 2e-4, 1.0]),
         3: np.array([1e-4, 4.1e-4, 1e-4, 1.0])}


def test_the_fewest_poses_whose_3_sigma_change_is_within_the_tolerance() -> None:
    """k = 1: x 3 sqrt(2) 1 mm = 4.24 mm (limiting); k = 2: x 0.849 mm > 0.5 mm; k = 3: x
    0.424 mm, rz 3 sqrt(2) 0.41 mrad = 1.74 mrad < 1.745 mrad, y 0.42 mm: the fewest is 3;
    the curve's k in order whatever the mapping's; dq (not T_ba, T_et) left out."""
    v = fewest_poses(LABELS, UNITS, CURVE, TOL)
    assert v.labels == ("T_ba.x", "T_ba.rz", "T_et.y") and v.units == ("m", "rad", "m")
    assert list(v.detectable) == [1, 2, 3] and v.poses == 3 and v.tolerance is TOL
    np.testing.assert_allclose(v.detectable[3], 3 * math.sqrt(2) * np.array([1e-4, 4.1e-4,
                                                                              1e-4]))
    assert v.limiting == {1: "T_ba.x", 2: "T_ba.x", 3: "T_ba.rz"}
    # the rotation's tolerance just above: 3 sqrt(2) 0.4115 mrad = 1.7459 mrad > 1.7453
    tight = {**CURVE, 3: np.array([1e-4, 4.115e-4, 1e-4, 1.0])}
    assert fewest_poses(LABELS, UNITS, tight, TOL).poses is None


def test_an_old_result_s_sigmas_and_undetermined_ones() -> None:
    """With the old result's sigmas: ``3 hypot(s_old, s_new)``; a component the old result
    leaves undetermined (None, inf) or lacks is never detected (its ratio infinite, the
    limiting one)."""
    old = {"T_ba.x": 1e-4, "T_ba.rz": 0.0, "T_et.y": 5e-5}
    v = fewest_poses(LABELS, UNITS, CURVE, TOL, old)
    np.testing.assert_allclose(v.detectable[2], 3 * np.hypot([1e-4, 0.0, 5e-5],
                                                             [2e-4, 1e-4, 1e-4]))
    # k = 2: x 3 hypot(0.1, 0.2) mm = 0.671 mm, over; k = 3: x 0.424 mm, rz 1.23 mrad, y
    # 3 hypot(0.05, 0.1) mm = 0.335 mm, all within
    assert v.poses == 3 and v.limiting[2] == "T_ba.x"
    for bad in (None, math.inf):
        w = fewest_poses(LABELS, UNITS, CURVE, TOL, {**old, "T_et.y": bad})
        assert w.poses is None and set(w.limiting.values()) == {"T_et.y"}
        assert np.all(np.isinf([d[2] for d in w.detectable.values()]))
    missing = fewest_poses(LABELS, UNITS, CURVE, TOL, {"T_ba.x": 1e-4, "T_ba.rz": 0.0})
    assert missing.poses is None and missing.limiting[3] == "T_et.y"


def test_the_old_sigmas_of_a_result_json() -> None:
    document = {"estimates": {"T_ba": {"std": {"x": 1e-4, "rz": None}},
                              "T_et": {"std": 0.1}, "theta": {"std": {"value": 1.0}}}}
    assert old_sigmas(document) == {"T_ba.x": 1e-4, "T_ba.rz": None}
    assert old_sigmas({}) == {} and old_sigmas({"estimates": []}) == {}
    assert old_sigmas({"estimates": {"T_ba": []}}) == {}


def test_a_used_problem_s_recorded_error_is_added_or_cancelled() -> None:
    """result.json's ``uses_variances`` (base: ``c``): a verification that uses a base solved
    from other files carries a new zero-pose error, taken as large as the old one's
    (``s_old^2 + c``, by hand); one that shares the old base's files cancels it (``s_old^2 -
    c``, floored at 0); a role the verification does not use, or an undetermined sigma,
    changes nothing."""
    document = {"estimates": {"T_ba": {"std": {"x": 3e-4, "rz": 2e-4, "ry": None}},
                              "T_et": {"std": {"y": 1e-4}}},
                "uses_variances": {"base": {"T_ba.x": 8e-8, "T_ba.rz": 9e-8,
                                            "T_ba.ry": 1e-8, "T_et.y": 0.0}}}
    assert old_sigmas(document) == old_sigmas(document, ["other"]) == {
        "T_ba.x": 3e-4, "T_ba.rz": 2e-4, "T_ba.ry": None, "T_et.y": 1e-4}
    apart = old_sigmas(document, ["base"])
    assert apart["T_ba.x"] == pytest.approx(math.sqrt(9e-8 + 8e-8), rel=1e-12)
    assert apart["T_ba.rz"] == pytest.approx(math.sqrt(4e-8 + 9e-8), rel=1e-12)
    assert (apart["T_ba.ry"], apart["T_et.y"]) == (None, 1e-4)
    shared = old_sigmas(document, ["base"], ["base"])
    assert shared["T_ba.x"] == pytest.approx(math.sqrt(9e-8 - 8e-8), rel=1e-12)
    assert shared["T_ba.rz"] == 0.0 and shared["T_et.y"] == 1e-4
    # s_new(k) = 0.36 mm / sqrt(k) in x: shared, 9 (1e-8 + 0.36^2 / k 1e-6) <= 0.5^2 1e-6
    # from k = 8 (2.62e-8 <= 2.78e-8; k = 7: 2.85e-8); apart, 1.7e-7 alone is over it
    curve = {k: np.array([3.6e-4 / math.sqrt(k), 1e-4, 1e-4 / math.sqrt(k)])
             for k in range(1, 30)}
    labels, units = ("T_ba.x", "T_ba.rz", "T_et.y"), ("m", "rad", "m")
    fewest = [fewest_poses(labels, units, curve, TOL, o).poses for o in (shared, apart)]
    assert fewest == [8, None]


def test_the_table_in_mm_and_deg_marks_the_fewest() -> None:
    v = fewest_poses(LABELS, UNITS, CURVE, TOL)
    lines = describe(v).split("\n")
    assert lines[0] == ("poses  3-sigma detectable: translation (mm)  rotation (deg)  "
                        "limiting (tolerance 0.5 mm, 0.1 deg)")
    assert len(lines) == 4
    for line, k in zip(lines[1:], (1, 2, 3), strict=True):
        fields = line.split()
        d = v.detectable[k]
        assert int(fields[0]) == k
        assert float(fields[1]) == pytest.approx(1e3 * max(d[0], d[2]), rel=1e-3)
        assert float(fields[2]) == pytest.approx(math.degrees(d[1]), rel=1e-3)
        assert fields[3] == v.limiting[k]
        assert line.endswith(" <- fewest that detect the tolerance") == (k == 3)
    x, rz = 3e3 * math.sqrt(2) * 1e-3, math.degrees(3 * math.sqrt(2) * 3e-4)
    assert lines[1] == f"{1:5d}  {x:37.4g}  {rz:14.4g}  T_ba.x"

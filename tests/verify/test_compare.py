"""verify/compare.py on hand-built result.json estimates (no solve): a transform's change is
Pinocchio's ``log6(T_old^-1 T_new)``, the thresholds, sigmas and norms are worked out by hand
from the module docstring's formulas."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.problem_file.verify_keys import Tolerance
from casadi_calib.verify.compare import (
    Change,
    _sigma,
    _transform,
    compare,
    components,
    is_transform,
    is_vector,
)

TOL = Tolerance(0.5, 0.1)  # 5e-4 m, 1.7453e-3 rad
SE3 = ("x", "y", "z", "rx", "ry", "rz")


def _pose(xyz: list[float], rotvec: list[float], std: Any, zero_pose: bool = False
          ) -> dict[str, Any]:
    quat = Rotation.from_rotvec(rotvec).as_quat().tolist()  # x, y, z, w
    sigmas = std if isinstance(std, dict) else dict.fromkeys(SE3, std)
    if zero_pose:
        return {"position": xyz, "orientation_xyzw": quat, "std": sigmas}
    return {"xyz": xyz, "quat_xyzw": quat, "std": sigmas}


def _change(**given: Any) -> Change:
    fields = {"estimate": "T_et", "component": "x", "unit": "m", "old": None, "new": None,
              "change": 1e-3, "sigma_old": 1e-4, "sigma_new": 2e-4, "sigma": 3e-4,
              "n_sigma": 2.0, "tolerance": 5e-4, "threshold": 9e-4, "moved": True,
              "detectable": 9e-4, "too_weak": False}
    return Change(**{**fields, **given})


def test_a_change_is_shown_in_the_report_s_units() -> None:
    mm = _change()
    assert mm.label == "T_et.x"
    assert mm.shown(1.23456e-3) == "1.235 mm"
    assert mm.shown(None) == "-" and mm.shown(math.inf) == "-" and mm.shown(math.nan) == "-"
    assert _change(unit="rad").shown(math.radians(0.25)) == "0.25 deg"
    assert _change(unit="1").shown(0.5) == "0.5 1"  # an estimate's own unit, unscaled
    out = mm.as_dict()
    assert out["shown_unit"] == "mm" and out["change"] == 1e-3
    assert out["shown"] == pytest.approx({"change": 1.0, "sigma": 0.3, "tolerance": 0.5,
                                          "threshold": 0.9, "detectable": 0.9}, rel=1e-12)
    held = _change(unit="rad", sigma=None, threshold=None, detectable=None).as_dict()
    assert held["shown_unit"] == "deg"
    assert held["shown"]["sigma"] is None and held["shown"]["threshold"] is None
    assert held["shown"]["change"] == pytest.approx(math.degrees(1e-3), rel=1e-12)


def test_result_json_transforms_and_vectors_are_recognised() -> None:
    T = _pose([0.1, -0.2, 0.3], [0.2, -0.1, 0.4], 1e-4)
    Z = _pose([0.1, -0.2, 0.3], [0.2, -0.1, 0.4], 1e-4, zero_pose=True)
    want = np.eye(4)
    want[:3, :3] = Rotation.from_rotvec([0.2, -0.1, 0.4]).as_matrix()
    want[:3, 3] = [0.1, -0.2, 0.3]
    np.testing.assert_allclose(_transform(T), want, atol=1e-15)
    np.testing.assert_allclose(_transform(Z), want, atol=1e-15)
    assert is_transform(T) and is_transform(Z)
    assert not is_transform({**T, "std": 1e-4})  # the std of each component, by name
    assert not is_transform({"xyz": T["xyz"], "std": T["std"]})
    assert not is_transform({"position": T["xyz"], "quat_xyzw": T["quat_xyzw"], "std": {}})
    assert not is_transform([T])
    assert is_vector({"value": 1.0, "std": 0.1}) and not is_vector({"value": 1.0})
    assert not is_vector({"std": 0.1}) and not is_vector([1.0, 0.1])


def test_a_transform_s_components_are_the_tangent_of_its_change() -> None:
    """d = log6(T_old^-1 T_new) by Pinocchio, (v, w) in m and rad, each component's two
    sigmas (None where one result lacks it); a zero pose compares with a transform."""
    old = _pose([0.1, -0.2, 0.3], [0.2, -0.1, 0.4], 1e-4)
    new_std = {**dict.fromkeys(SE3, 2e-4), "rz": 3e-4}
    del new_std["ry"]
    new = _pose([0.103, -0.198, 0.301], [0.21, -0.1, 0.38], new_std, zero_pose=True)
    got = components("T_ba", old, new)
    M = np.linalg.inv(_transform(old)) @ _transform(new)
    d = pin.log6(pin.SE3(M[:3, :3], M[:3, 3])).vector
    assert [g[0] for g in got] == list(SE3)
    assert [g[1] for g in got] == ["m"] * 3 + ["rad"] * 3
    assert all(g[2] is None and g[3] is None for g in got)
    np.testing.assert_allclose([g[4] for g in got], d, rtol=0, atol=1e-14)
    assert [g[5] for g in got] == [1e-4] * 6
    assert [g[6] for g in got] == [2e-4] * 4 + [None, 3e-4]


def test_vectors_and_scalars_compare_their_common_components() -> None:
    old = {"value": {"x": 1.0, "y": 2.0, "z": 3.0}, "std": {"x": 0.1, "y": 0.2}, "unit": "m"}
    new = {"value": {"z": 3.5, "x": 0.5}, "std": 0.3}
    assert components("r", old, new) == [("x", "m", 1.0, 0.5, -0.5, 0.1, None),
                                         ("z", "m", 3.0, 3.5, 0.5, None, None)]
    scalar = components("theta", {"value": 2, "std": 0.1}, {"value": 2.5, "std": 0.2})
    assert scalar == [("value", "", 2.0, 2.5, 0.5, 0.1, 0.2)]
    assert all(isinstance(v, float) for v in scalar[0][2:5])
    assert components("mixed", old, {"value": 1.0, "std": 0.1}) == []
    assert components("mixed", {"value": 1.0, "std": 0.1}, old) == []
    assert components("mixed", {"value": [1.0], "std": 0.1}, {"value": [2.0], "std": 0.1}) == []
    transform = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 1e-4)
    assert components("mixed", transform, old) == []
    assert components("mixed", old, transform) == []


def test_result_json_sigmas() -> None:
    assert _sigma(None) is None and _sigma(True) is None and _sigma(False) is None
    assert _sigma("0.1") is None and _sigma(math.nan) is None and _sigma(math.inf) is None
    assert _sigma(-1e-9) is None
    assert _sigma(0) == 0.0 and isinstance(_sigma(0), float) and _sigma(2.5e-4) == 2.5e-4


def test_each_component_s_threshold_is_three_sigma_or_the_tolerance() -> None:
    """x: 0.8 mm, s = hypot(0.1, 0.2) mm = 0.2236 mm: threshold max(0.671, 0.5) mm, moved,
    3.58 sigma, too weak (3 s > 0.5 mm); y: 0.6 mm of s = 0.05 mm: the tolerance 0.5 mm, moved;
    z: 0.4 mm: not moved; rx undetermined in the new result; ry held in both (s = 0) with no
    change, rz held with a change; the vector's u (its unit "1": no tolerance) held with a
    change: threshold 0, never moved; and w with a 1-sigma of 0.3 against a change of 1.0."""
    old_std = {"x": 1e-4, "y": 3e-5, "z": 1e-4, "rx": 1e-4, "ry": 0.0, "rz": 0.0}
    new_std = {"x": 2e-4, "y": 4e-5, "z": 1e-4, "rx": None, "ry": 0.0, "rz": 0.0}
    old = {"T": _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], old_std),
           "v": {"value": {"u": 1.0, "w": 2.0}, "std": {"u": 0.0, "w": 0.3}, "unit": "1"},
           "only_old": {"value": 1.0, "std": 0.1}}
    new = {"T": _pose([8e-4, 6e-4, 4e-4], [0.0, 0.0, 0.0], new_std),
           "v": {"value": {"u": 1.5, "w": 1.0}, "std": {"u": 0.0, "w": 0.4}, "unit": "1"},
           "only_new": {"value": 1.0, "std": 0.1}}
    # rz: a rotation about z of 1e-3 rad moves a pose at the origin by a pure rotation
    new["T"]["quat_xyzw"] = Rotation.from_rotvec([0.0, 0.0, 1e-3]).as_quat().tolist()
    got = {c.label: c for c in compare(["T", "v", "only_old", "only_new", "absent"], old, new,
                                       TOL)}
    assert not {"only_old.value", "only_new.value"} & set(got)
    x = got["T.x"]
    s = math.hypot(1e-4, 2e-4)
    assert (x.sigma_old, x.sigma_new) == (1e-4, 2e-4) and x.sigma == pytest.approx(s)
    assert x.threshold == pytest.approx(3 * s) and x.detectable == pytest.approx(3 * s)
    assert x.n_sigma == pytest.approx(abs(x.change) / s) and x.moved and x.too_weak
    assert x.tolerance == pytest.approx(5e-4) and x.unit == "m"
    y = got["T.y"]
    assert y.threshold == pytest.approx(5e-4) and y.moved and not y.too_weak
    assert y.detectable == pytest.approx(3 * math.hypot(3e-5, 4e-5))
    assert not got["T.z"].moved and got["T.z"].threshold == pytest.approx(5e-4)
    rx = got["T.rx"]
    assert (rx.sigma_old, rx.sigma_new, rx.sigma, rx.n_sigma) == (1e-4, None, None, None)
    assert rx.threshold is None and rx.detectable is None and not rx.moved and rx.too_weak
    assert rx.tolerance == pytest.approx(math.radians(0.1)) and rx.unit == "rad"
    ry = got["T.ry"]
    assert ry.sigma == 0.0 and ry.n_sigma == 0.0 and not ry.moved and not ry.too_weak
    assert ry.threshold == pytest.approx(math.radians(0.1))
    rz = got["T.rz"]
    assert rz.n_sigma == math.inf and not rz.moved  # 1e-3 rad < 0.1 deg, the tolerance
    u = got["v.u"]
    assert u.change == 0.5 and u.threshold == 0.0 and u.n_sigma == math.inf
    assert not u.moved and not u.too_weak and u.tolerance == 0.0
    assert (u.old, u.new) == (1.0, 1.5)
    w = got["v.w"]
    assert w.sigma == pytest.approx(0.5) and w.n_sigma == pytest.approx(2.0)
    assert w.threshold == pytest.approx(1.5) and not w.moved and not w.too_weak
    # a rotation beyond the tolerance with no sigma is moved
    new["T"]["quat_xyzw"] = Rotation.from_rotvec([0.0, 0.0, 3e-3]).as_quat().tolist()
    assert next(c for c in compare(["T"], old, new, TOL) if c.label == "T.rz").moved


def test_a_transform_s_translation_and_rotation_are_its_norms() -> None:
    """The translation row: |d| of x, y, z, the 1-sigma along u = d / |d|; the rotation row
    of rx, ry (rz undetermined: left out); the vector's rows (unit "1") none."""
    old = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                {"x": 1e-4, "y": 2e-4, "z": 0.0, "rx": 1e-4, "ry": 1e-4, "rz": None})
    new = _pose([3e-4, 4e-4, 0.0], [2e-3, 0.0, 0.0],
                {"x": 1e-4, "y": 2e-4, "z": 0.0, "rx": 3e-4, "ry": 1e-4, "rz": 1e-4})
    got = {c.label: c for c in compare(["T"], {"T": old}, {"T": new}, TOL)}
    d = np.array([got[f"T.{c}"].change for c in ("x", "y", "z")])
    t = got["T.translation"]
    size = float(np.linalg.norm(d))
    u = d / size
    so = math.sqrt(u[0] ** 2 * 1e-8 + u[1] ** 2 * 4e-8)
    assert t.change == pytest.approx(size, rel=1e-12) and t.unit == "m"
    assert (t.old, t.new) == (None, None)
    assert t.sigma_old == pytest.approx(so, rel=1e-12)
    assert t.sigma_new == pytest.approx(so, rel=1e-12)
    assert t.sigma == pytest.approx(math.sqrt(2) * so, rel=1e-12)
    assert t.n_sigma == pytest.approx(size / (math.sqrt(2) * so), rel=1e-12)
    # 3 s_u = 0.725 mm: above the tolerance, the threshold; the 0.5 mm change not moved
    assert t.threshold == pytest.approx(3 * math.sqrt(2) * so, rel=1e-12) and not t.moved
    assert t.detectable == pytest.approx(3 * math.sqrt(2) * so) and t.too_weak
    assert t.tolerance == pytest.approx(5e-4)
    r = got["T.rotation"]
    dr = np.array([got["T.rx"].change, got["T.ry"].change])
    ur = dr / np.linalg.norm(dr)
    sr = math.hypot(math.sqrt(ur @ (ur * [1e-8, 1e-8])), math.sqrt(ur**2 @ [9e-8, 1e-8]))
    assert r.change == pytest.approx(2e-3, rel=1e-9) and r.unit == "rad"
    assert r.sigma == pytest.approx(sr, rel=1e-9) and r.moved  # 2e-3 rad > 0.1 deg
    assert r.tolerance == pytest.approx(math.radians(0.1))
    assert list(got)[-2:] == ["T.translation", "T.rotation"]
    # no change: the 1-sigma along every direction alike, u = (1, 1, 1) / sqrt(3)
    same = {c.label: c for c in compare(["T"], {"T": old}, {"T": old}, TOL)}
    still = same["T.translation"]
    assert still.change == 0.0 and not still.moved
    assert still.sigma_old == pytest.approx(math.sqrt((1e-8 + 4e-8) / 3), rel=1e-12)
    # all held (sigma 0): a change of 0 is 0 sigma, any other infinitely many
    held = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0)
    moved = _pose([1e-3, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0)
    rows = {c.label: c for c in compare(["T"], {"T": held}, {"T": moved}, TOL)}
    assert rows["T.translation"].n_sigma == math.inf and rows["T.translation"].moved
    assert rows["T.rotation"].n_sigma == 0.0 and not rows["T.rotation"].moved
    # too weak: 3 s_u = 4.2 mm above the tolerance (the rotation's 0.024 deg within)
    weak = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], {**dict.fromkeys(SE3[:3], 1e-3),
                                                    **dict.fromkeys(SE3[3:], 1e-4)})
    rows = {c.label: c for c in compare(["T"], {"T": weak}, {"T": weak}, TOL)}
    assert rows["T.translation"].too_weak and rows["T.rotation"].too_weak is False
    # one determined translation component: no translation row
    one = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                {"x": 1e-4, "y": None, "z": None, "rx": 1e-4, "ry": 1e-4, "rz": 1e-4})
    labels = {c.label for c in compare(["T"], {"T": one}, {"T": one}, TOL)}
    assert "T.translation" not in labels and "T.rotation" in labels  # the rotation's still


def test_an_error_both_results_carry_is_left_out_of_the_combined_sigma() -> None:
    """``common`` (per label, the variance both results carry, e.g. one base zero pose's in
    T_ba, the same in both here): ``s = sqrt(max(s_old^2 - c, 0) + max(s_new^2 - c, 0))``
    per component (by hand), a ``c`` above a result's own variance floored at 0 for that
    result; a component without ``c`` as before; the translation row's ``s_u`` from the
    components' new ``s`` and its ``common`` ``sum_k u_k^2 c_k``."""
    old = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                {"x": 2e-4, "y": 2e-4, "z": 1e-4, "rx": 1e-4, "ry": 1e-4, "rz": 3e-4})
    new = _pose([3e-4, 4e-4, 0.0], [0.0, 0.0, 1e-4],
                {"x": 2e-4, "y": 1e-4, "z": 1e-4, "rx": 1e-4, "ry": 1e-4, "rz": 4e-4})
    common = {"T.x": (3e-8, 3e-8), "T.y": (2e-8, 2e-8), "T.rz": (5e-8, 5e-8)}
    got = {c.label: c for c in compare(["T"], {"T": old}, {"T": new}, TOL, common)}
    assert got["T.x"].sigma == pytest.approx(math.sqrt(2 * (4e-8 - 3e-8)), rel=1e-12)
    assert got["T.y"].sigma == pytest.approx(math.sqrt((4e-8 - 2e-8) + 0.0), rel=1e-12)
    assert got["T.z"].sigma == pytest.approx(math.hypot(1e-4, 1e-4), rel=1e-12)
    assert got["T.rz"].sigma == pytest.approx(math.sqrt(9e-8 - 5e-8 + 16e-8 - 5e-8), rel=1e-12)
    assert (got["T.x"].sigma_old, got["T.x"].sigma_new) == (2e-4, 2e-4)  # as the results say
    assert (got["T.x"].common, got["T.z"].common) == (3e-8, 0.0)
    assert got["T.x"].n_sigma == pytest.approx(
        abs(got["T.x"].change) / math.sqrt(2e-8), rel=1e-12)
    t = got["T.translation"]
    d = np.array([got[f"T.{c}"].change for c in ("x", "y", "z")])
    u = d / np.linalg.norm(d)
    var = np.array([2e-8, 2e-8, 2e-8])  # the three components' s^2 above
    assert t.sigma == pytest.approx(math.sqrt(u**2 @ var), rel=1e-9)
    assert t.common == pytest.approx(u[0] ** 2 * 3e-8 + u[1] ** 2 * 2e-8, rel=1e-9)
    plain = {c.label: c for c in compare(["T"], {"T": old}, {"T": new}, TOL)}
    assert plain["T.x"].sigma == pytest.approx(math.hypot(2e-4, 2e-4), rel=1e-12)


def test_an_error_seen_through_two_gains_cancels_up_to_their_covariance() -> None:
    """The old result carries ``a e`` and the new one ``b e`` of one error ``e`` (variance 1),
    each with an independent part of variance ``u_old``, ``u_new``: their difference's
    variance is ``u_old + u_new + (a - b)^2`` (by hand), which ``compare`` gets from the
    results' variances ``u + a^2``, ``u + b^2`` and the shared ``(a^2, b^2)``; its
    ``common`` is the covariance ``a b``."""
    a, b, u_old, u_new = 1.5e-4, 1.2e-4, 1e-8, 4e-8
    old = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], {c: 1e-4 for c in SE3})
    new = _pose([1e-4, 0.0, 0.0], [0.0, 0.0, 0.0], {c: 1e-4 for c in SE3})
    old["std"]["x"], new["std"]["x"] = math.sqrt(u_old + a * a), math.sqrt(u_new + b * b)
    got = {c.label: c for c in compare(["T"], {"T": old}, {"T": new}, TOL,
                                       {"T.x": (a * a, b * b)})}
    assert got["T.x"].sigma == pytest.approx(math.sqrt(u_old + u_new + (a - b) ** 2),
                                             rel=1e-12)
    assert got["T.x"].common == pytest.approx(a * b, rel=1e-12)
    assert got["T.y"].sigma == pytest.approx(math.hypot(1e-4, 1e-4), rel=1e-12)


def test_missing_estimates_and_undetermined_components_keep_what_is_known() -> None:
    """An estimate missing from either result is skipped, not the ones after it; an
    undetermined component keeps its values and the sigma that is known; a unit of its own
    is shown unscaled."""
    old = {"v": {"value": {"a": 1.0, "b": 2.0}, "std": {"a": None, "b": 0.1}, "unit": "m"}}
    new = {"v": {"value": {"a": 1.5, "b": 2.5}, "std": {"a": 0.2, "b": None}, "unit": "m"}}
    got = {c.label: c for c in compare(["absent", "v"], old, new, TOL)}
    a, b = got["v.a"], got["v.b"]
    assert (a.old, a.new, a.sigma_old, a.sigma_new, a.sigma) == (1.0, 1.5, None, 0.2, None)
    assert (b.old, b.new, b.sigma_old, b.sigma_new, b.sigma) == (2.0, 2.5, 0.1, None, None)
    assert a.change == 0.5 and a.moved is False and a.too_weak  # verify.json's false
    # a vector whose std is one number, not per component: no component's sigma is known
    whole = {"v": {"value": {"a": 1.0}, "std": 0.1, "unit": "m"}}
    (c,) = compare(["v"], whole, new, TOL)
    assert (c.sigma_old, c.sigma_new, c.sigma) == (None, 0.2, None)
    own = _change(unit="1", change=0.25, sigma=0.5, tolerance=0.0, threshold=1.5,
                  detectable=1.5).as_dict()
    assert own["shown_unit"] == "1"
    assert own["shown"] == {"change": 0.25, "sigma": 0.5, "tolerance": 0.0, "threshold": 1.5,
                            "detectable": 1.5}

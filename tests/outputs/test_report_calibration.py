"""outputs/report_calibration.py on hand-built records: the opening table's numbers (mm and
deg from metres and radians, roll-pitch-yaw by scipy), each 1-sigma beside its value, the
placements and the xyz vectors in the transform table, the other estimates in their units, the
"(no sigma)" note only where a value was given without one, the status's reason and where
each file goes. The page's own tests (test_report.py) read the sections after this one."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape as html_escape
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from casadi_calib.outputs.report_calibration import (
    DESTINATIONS,
    OTHER_HEADER,
    TRANSFORM_HEADER,
    calibration_section,
    status_reason,
)
from casadi_calib.records.estimates import (
    Estimates,
    NumberEstimate,
    PlacementsEstimate,
    QuaternionEstimate,
    ScalarEstimate,
    TransformEstimate,
    VectorEstimate,
    ZeroPoseEstimate,
)
from casadi_calib.records.frames import FramePair, ZeroPoseFrame
from casadi_calib.records.solved import Solved

DEG = 180.0 / math.pi


@dataclass(frozen=True)
class _Estimates(Estimates):
    T_ba: TransformEstimate | None = None
    zero_pose: ZeroPoseEstimate | None = None
    placements: PlacementsEstimate | None = None
    r_v_bv: VectorEstimate | None = None
    offsets: VectorEstimate | None = None
    mass: ScalarEstimate | None = None
    C_fs: QuaternionEstimate | None = None
    count: NumberEstimate | None = None


def _T(xyz: Sequence[float], roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` (scipy's intrinsic ZYX), radians."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    T[:3, 3] = xyz
    return T


def _solved(estimates: Estimates, constraints: Sequence[Any] = (), **kw: Any) -> Solved:
    spec: Any = SimpleNamespace(constraints=list(constraints))
    return Solved(spec=spec, estimates=estimates, **kw)


class _Tables:
    """Stands in for the report's table drawer: records each call, draws a marker."""

    def __init__(self) -> None:
        self.calls: list[tuple[tuple[str, ...], list[list[str]], int]] = []

    def __call__(self, header: Sequence[str], rows: Sequence[Sequence[str]], left: int) -> str:
        self.calls.append((tuple(header), [list(r) for r in rows], left))
        return f"[table {len(self.calls)}]"


def _number(text: str) -> tuple[float, float | None]:
    """``value ± sigma`` (or ``value (why)``) of a cell, as numbers."""
    found = re.fullmatch(r"(-?[\d.]+)(?: ± ([\d.]+)| \(.*\))", text)
    assert found, text
    return float(found.group(1)), None if found.group(2) is None else float(found.group(2))


def _groups(pattern: str, text: str) -> tuple[str, ...]:
    found = re.fullmatch(pattern, text)
    assert found, text
    return found.groups()


def _near(text: str, value: float, sigma: float | None) -> None:
    """The cell's value within its printed digits (half its last place) of ``value``, its
    sigma likewise of ``sigma``."""
    got, got_sigma = _number(text)
    digits = len(text.split(" ")[0].partition(".")[2])
    assert abs(got - value) <= 0.5 * 10.0**-digits + 1e-9, (text, value)
    if sigma is None:
        assert got_sigma is None, text
    else:
        assert got_sigma is not None, text
        assert abs(got_sigma - sigma) <= 0.5 * 10.0**-digits + 1e-9, (text, sigma)


def test_a_transform_s_row_is_mm_and_deg_with_each_sigma_beside_it() -> None:
    """T_ba: x, y, z in mm and roll, pitch, yaw in deg (the URDF's convention, by scipy),
    each 1-sigma from m and rad; its frames "child in parent"; the note without "(no
    sigma)"; the table drawn with the transform header and two left-aligned columns."""
    roll, pitch, yaw = 0.031, -0.052, 1.2
    std = (9.996e-5, 2.5e-4, 3.1e-4, 4e-4, 5e-4, 6e-4)
    T = _T([0.4123, -0.0571, 0.7345], roll, pitch, yaw)
    solved = _solved(_Estimates(T_ba=TransformEstimate(T, std)),
                     frames={"T_ba": FramePair("base_link", "arm_base")})
    tables = _Tables()
    html = calibration_section(solved, [], tables)
    ((header, rows, left),) = tables.calls
    assert (header, left) == (TRANSFORM_HEADER, 2)
    ((label, frames, *cells),) = rows
    assert (label, frames) == ("T_ba", "arm_base in base_link")
    want = [412.3, -57.1, 734.5, roll * DEG, pitch * DEG, yaw * DEG]
    scale = [1e3] * 3 + [DEG] * 3
    for text, value, s, k in zip(cells, want, std, scale, strict=True):
        _near(text, value, s * k)
    # two significant digits of the sigma: 0.09996 mm is 0.100, the value to 3 decimals
    assert cells[0] == "412.300 ± 0.100"
    assert html.startswith('[table 1]<p class="note">Each transform is the child frame in the '
                           "parent; roll, pitch, yaw as URDF (R = Rz(yaw) Ry(pitch) Rx(roll));")
    assert "(no sigma)" not in html and html.endswith("to the digits it justifies.</p>")


def test_a_constrained_component_and_a_given_zero_pose_say_so() -> None:
    """An equality constraint on T_ba.z: ``value (constraint)``; a zero pose given without
    sigmas (position m, quaternion x, y, z, w): each value "(no sigma)", its vicon_bridge
    subject and segment, the note's sentence on "(no sigma)" and its zero_pose.yaml line."""
    T = _T([0.3, 0.0, 0.554], 0.0, 0.0, 0.5)
    height: Any = SimpleNamespace(target="T_ba.z", lower=0.554, upper=0.554)
    slack: Any = SimpleNamespace(target="T_ba.x", lower=0.2, upper=0.4)
    quat = Rotation.from_euler("ZYX", [0.25, 0.0, 0.0]).as_quat()  # x, y, z, w
    zero = ZeroPoseEstimate((1.0, -2.0, 0.05), tuple(quat), (None,) * 6)
    solved = _solved(_Estimates(T_ba=TransformEstimate(T, (1e-4,) * 6), zero_pose=zero),
                     [height, slack],
                     frames={"zero_pose": ZeroPoseFrame("the base's zero", "base", "base")})
    tables = _Tables()
    html = calibration_section(solved, [], tables)
    ((_, rows, _),) = tables.calls
    (_, _, *ba), (label, frames, *zp) = rows
    assert ba[2] == "554.000 (constraint)" and _number(ba[0])[1] is not None
    assert (label, frames) == ("zero_pose", "vicon_bridge base/base")
    assert all(c.endswith(" (no sigma)") for c in zp)
    for text, value in zip(zp, [1000.0, -2000.0, 50.0, 0.0, 0.0, 0.25 * DEG], strict=True):
        _near(text, value, None)
    assert ' "(no sigma)": the value was given without an uncertainty.</p>' in html
    assert ("<p>zero_pose as zero_pose.yaml writes it under base/base/zero_pose: position "
            "[1.000000, -2.000000, 0.050000] m, orientation (x, y, z, w) "
            f"[{quat[0]:.6f}, {quat[1]:.6f}, {quat[2]:.6f}, {quat[3]:.6f}].</p>") in html


def test_placements_and_xyz_vectors_are_rows_of_the_transform_table() -> None:
    """Each joint's calibrated origin a row "placements.<joint>", "origin of joint <joint>";
    a vector of x, y, z in metres a row with its three positions in mm and "-" for the
    angles; the other estimates none of the transform table's."""
    origin = _T([0.0, 0.1, 0.2], 0.01, 0.0, 0.0)
    placements = PlacementsEstimate({"elbow": TransformEstimate(origin, (2e-4,) * 6)})
    centre = VectorEstimate(("x", "z"), (0.0123, -0.25), (1e-4, None), "m")
    tables = _Tables()
    calibration_section(_solved(_Estimates(placements=placements, r_v_bv=centre)), [], tables)
    ((header, rows, _),) = tables.calls
    assert header == TRANSFORM_HEADER
    (label, frames, *cells), (c_label, c_frames, *c_cells) = rows
    assert (label, frames) == ("placements.elbow", "origin of joint elbow")
    for text, value, s in zip(cells, [0.0, 100.0, 200.0, 0.01 * DEG, 0.0, 0.0],
                              [0.2] * 3 + [2e-4 * DEG] * 3, strict=True):
        _near(text, value, s)
    assert (c_label, c_frames) == ("r_v_bv", "-")
    _near(c_cells[0], 12.3, 0.1)
    assert c_cells[1] == "-" and c_cells[2] == "-250.000 (sigma not determined)"
    assert c_cells[3:] == ["-", "-", "-"]


def test_the_other_estimates_in_their_units() -> None:
    """A vector of angles in deg, a mass in its unit, a number to 4 digits and a quaternion as
    roll, pitch, yaw (deg) and its four numbers: the other table (three columns left)."""
    offsets = VectorEstimate(("j1", "j2"), (0.01, -0.02), (1e-3, 2e-3), "rad")
    quat = Rotation.from_euler("ZYX", [0.3, -0.1, 0.2]).as_quat()
    estimates = _Estimates(offsets=offsets, mass=ScalarEstimate(1.2345, 0.0012, "kg"),
                           C_fs=QuaternionEstimate(tuple(quat)), count=NumberEstimate(2.0 / 3))
    tables = _Tables()
    calibration_section(_solved(estimates), [], tables)
    ((header, rows, left),) = tables.calls
    assert (header, left) == (OTHER_HEADER, 3)
    by = {r[0]: r[2] for r in rows}
    j1, j2 = _groups(r"j1 (.*) deg, j2 (.*) deg", by["offsets"])
    _near(j1, 0.01 * DEG, 1e-3 * DEG)
    _near(j2, -0.02 * DEG, 2e-3 * DEG)
    (mass,) = _groups(r"(.*) kg", by["mass"])
    _near(mass, 1.2345, 0.0012)
    assert by["count"] == "0.6667"
    assert by["C_fs"] == (
        f"roll, pitch, yaw {0.2 * DEG:.3f}, {-0.1 * DEG:.3f}, {0.3 * DEG:.3f} deg (quat_xyzw "
        + ", ".join(f"{v:.6f}" for v in quat) + "); 1-sigma: see the Estimates section")


def test_where_each_file_goes() -> None:
    """A table of each output file and its destination ("-" for one without), under its
    heading."""
    tables = _Tables()
    html = calibration_section(_solved(_Estimates()), ["calibration.yaml", "notes.txt"], tables)
    ((header, rows, left),) = tables.calls
    assert (header, left) == (("file", "where it goes"), 2)
    where = html_escape(DESTINATIONS["calibration.yaml"])
    assert rows == [["<code>calibration.yaml</code>", where], ["<code>notes.txt</code>", "-"]]
    assert html == "<h3>Where the files go</h3>[table 1]"


def _result(status: str, chi2_range: tuple[float, float] | None) -> Any:
    return SimpleNamespace(dof=10, chi2=9.0, chi2_range=chi2_range, model_error={},
                           status=status)


def test_the_status_s_reason() -> None:
    """ok: every test passed, naming the solves whose chi2 was not tested; weak: the weak
    components; suspect: the failed solve's test; nothing solved: from given values."""
    solved = _solved(_Estimates(), results={"yaw": _result("ok", None),
                                            "centre": _result("ok", (3.0, 29.0)),
                                            "arm": _result("ok", None)})
    assert status_reason(solved, "ok", []) == (
        "every solve's chi2 inside its two-sided 99.9 % range, every component determined "
        "(chi2 not tested: yaw, arm)")
    tested = _solved(_Estimates(), results={"arm": _result("ok", (3.0, 29.0))})
    assert status_reason(tested, "ok", []) == (
        "every solve's chi2 inside its two-sided 99.9 % range, every component determined")
    assert status_reason(tested, "weak", ["arm: T_ba.z", "arm: dq.j1"]) == (
        "arm: T_ba.z; arm: dq.j1")
    bad = _solved(_Estimates(), results={"arm": _result("suspect", (3.0, 5.0))})
    assert status_reason(bad, "suspect", []) == (
        "arm: chi2 9 for 10 dof tested against the two-sided 99.9 % range [3, 5] of "
        "chi-square(dof): above")
    assert status_reason(_solved(_Estimates()), "ok", []) == (
        "nothing solved here: computed from the given values or a used problem's")
    used = _solved(_Estimates(), uses_suspect=True)
    assert status_reason(used, "suspect", []) == "a problem it uses is suspect"


@pytest.mark.parametrize("unit", ["m", "rad"])
def test_a_scalar_in_si_units_is_shown_in_mm_or_deg(unit: str) -> None:
    tables = _Tables()
    calibration_section(_solved(_Estimates(mass=ScalarEstimate(0.5, 0.01, unit))), [], tables)
    ((_, rows, _),) = tables.calls
    scale, name = (1e3, "mm") if unit == "m" else (DEG, "deg")
    text, got_unit = rows[0][2].rsplit(" ", 1)
    assert got_unit == name
    _near(text, 0.5 * scale, 0.01 * scale)

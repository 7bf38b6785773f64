"""``casadi-calib plan FILE --verify``: the fewest poses of a verification recording.

A planned set of ``k`` poses predicts each free component's 1-sigma ``s_new(k)``
(:func:`~casadi_calib.plan.arm.plan_arm`, its ``curve`` for ``k = 1 .. 2K``). verify then
detects a change of a component at 3 combined sigma, ``3 sqrt(s_old^2 + s_new(k)^2)``
(:mod:`~casadi_calib.verify.compare`); the verification recording needs the fewest ``k`` for
which that is within the tolerance (``[verify] tolerance``) for every component of ``T_ba`` and
``T_et``. ``s_old`` is the old result's 1-sigma (``--against DIR``), or, without one, taken
equal to ``s_new(k)`` (an old calibration no better than the verification).

The planned ``s_new(k)`` is the arm's own: it leaves out the error of the problems it uses
(the base's zero pose in T_ba), which the old result recorded per role and component
(result.json's ``uses_variances``, ``c``). Against such a result, per component
``s^2 = s_old^2 + s_new(k)^2 + c`` for a role the verification solves from other files (its
new error taken as large as the old one's) and ``s^2 = s_old^2 - c + s_new(k)^2`` for one it
shares with the old result (the same files by sha256: the same error in both, which cancels;
floored at ``s_new(k)^2``), as verify's comparison then finds (:mod:`~casadi_calib.verify.
compare`): :func:`old_sigmas` folds ``c`` into the old side.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from casadi_calib.problem_file.verify_keys import Tolerance
from casadi_calib.verify.compare import SIGMAS
from casadi_calib.verify.run import recorded_uses_variances

BLOCKS = ("T_ba", "T_et")


@dataclass(frozen=True)
class VerificationPlan:
    """Per number of poses ``k`` the smallest change detectable at 3 sigma per component
    (``labels``, ``units``: m or rad), and ``poses``, the fewest ``k`` that detect the
    tolerance (None: no set of the curve does); ``limiting`` per ``k`` the component farthest
    over its tolerance (relative)."""

    labels: tuple[str, ...]
    units: tuple[str, ...]
    detectable: dict[int, np.ndarray]
    limiting: dict[int, str]
    poses: int | None
    tolerance: Tolerance


def fewest_poses(labels: tuple[str, ...], units: tuple[str, ...], curve: Mapping[int, np.ndarray],
                 tolerance: Tolerance, old_std: Mapping[str, float | None] | None = None
                 ) -> VerificationPlan:
    """The verification plan (module doc) from a plan's ``labels``, ``units`` and ``curve``."""
    keep = [i for i, label in enumerate(labels) if label.split(".")[0] in BLOCKS]
    tol = np.array([tolerance.position_m if units[i] == "m" else tolerance.rotation_rad
                    for i in keep])
    names = tuple(labels[i] for i in keep)
    detectable, limiting = {}, {}
    found = None
    for k in sorted(curve):
        s_new = np.asarray(curve[k], dtype=float)[keep]
        if old_std is None:
            s_old = s_new
        else:
            s_old = np.array([_finite(old_std.get(label)) for label in names])
        d = SIGMAS * np.hypot(s_old, s_new)
        detectable[k] = d
        ratio = np.where(np.isfinite(d), d / tol, np.inf)
        limiting[k] = names[int(np.argmax(ratio))]
        if found is None and np.all(ratio <= 1.0):
            found = k
    return VerificationPlan(names, tuple(units[i] for i in keep), detectable, limiting, found,
                            tolerance)


def _finite(value: float | None) -> float:
    return math.inf if value is None or not math.isfinite(value) else float(value)


def old_sigmas(document: Mapping[str, Any], used: Collection[str] = (),
               shared: Collection[str] = ()) -> dict[str, float | None]:
    """``T_ba.x`` ... ``T_et.rz`` 1-sigma of an old result.json's estimates, with the error of
    each role of the verification's ``used`` problems folded in (module doc): its recorded
    variance (``uses_variances``) added, or taken off for a role in ``shared`` (solved from
    the old result's files)."""
    estimates = document.get("estimates", {})
    recorded = recorded_uses_variances(document)
    out: dict[str, float | None] = {}
    if isinstance(estimates, Mapping):
        for block in BLOCKS:
            entry = estimates.get(block)
            if isinstance(entry, Mapping) and isinstance(entry.get("std"), Mapping):
                for c, s in entry["std"].items():
                    out[f"{block}.{c}"] = s
    for role in used:
        sign = -1.0 if role in shared else 1.0
        for label, c in recorded.get(role, {}).items():
            s = out.get(label)
            if isinstance(s, (int, float)) and math.isfinite(s):
                out[label] = math.sqrt(max(s * s + sign * c, 0.0))
    return out


def describe(v: VerificationPlan) -> str:
    """Per number of poses the largest detectable change of a translation and a rotation
    component of T_ba, T_et (mm, deg), and the decision."""
    pos = [i for i, u in enumerate(v.units) if u == "m"]
    rot = [i for i, u in enumerate(v.units) if u == "rad"]
    lines = [f"poses  3-sigma detectable: translation (mm)  rotation (deg)  limiting "
             f"(tolerance {v.tolerance.position_mm:g} mm, {v.tolerance.rotation_deg:g} deg)"]
    for k, d in v.detectable.items():
        mark = " <- fewest that detect the tolerance" if k == v.poses else ""
        lines.append(f"{k:5d}  {1e3 * np.max(d[pos]):37.4g}  "
                     f"{math.degrees(float(np.max(d[rot]))):14.4g}  {v.limiting[k]}{mark}")
    return "\n".join(lines)

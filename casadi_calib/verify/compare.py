"""Each persisting component of an old and a new estimate compared against their uncertainty.

For a transform (``T_ba``, ``T_et``, a zero pose) the change is the right perturbation of the
old value that gives the new one, ``d = log(T_old^-1 T_new) = [v; w]`` (m, rad), the tangent
in which both results state their 1-sigma; for a scalar or a vector (``theta_vb``,
``r_v_bv``, ``tilt``) it is ``new - old``. Per component:

- combined 1-sigma ``s = sqrt(s_old^2 + s_new^2)`` (independent recordings); when both
  results carry one error ``e`` (both used one solve of the same recordings, e.g. the base's
  zero pose in T_ba: ``common``), seen as ``g_old e`` in the old and ``g_new e`` in the new
  result (variances ``c_old = g_old S g_old^T`` and ``c_new``, each result's own, from
  result.json's ``uses_variances``), it cancels in their difference up to their covariance
  ``g_old S g_new^T``, at most ``sqrt(c_old c_new)`` (Cauchy-Schwarz) and equal to it when the
  two gains are parallel, as the zero pose's ``Ad(T_ba^-1 Z)`` of two T_ba a few mm apart are
  to first order: ``s^2 = max(s_old^2 - c_old, 0) + max(s_new^2 - c_new, 0) + (sqrt(c_old) -
  sqrt(c_new))^2``, which is ``s_old^2 + s_new^2 - 2 sqrt(c_old c_new)`` where neither
  ``max`` binds (a ``c`` above its result's variance, which a first-order gain can give, is
  floored there),
- ``n_sigma = |d| / s``,
- threshold ``max(3 s, tol)`` with ``tol`` the practical tolerance of the component's unit
  (``[verify] tolerance``: ``position_mm`` for m, ``rotation_deg`` for rad; none otherwise),
- moved when ``|d|`` exceeds the threshold; the smallest change the two recordings detect at
  3 sigma is ``3 s``, and the recordings are too weak to detect the tolerance when ``3 s > tol``.

A component with no 1-sigma (undetermined) is not compared; one held in both (1-sigma 0) is
compared with its tolerance alone.

The tolerance is a distance and an angle, so each estimate with several translation (or
rotation) components also gets a ``translation`` (``rotation``) row: the norm ``|d|`` of those
components' change, with the 1-sigma along its direction ``u = d / |d|``,
``s_u = sqrt(sum_k u_k^2 s_k^2)`` (the components' combined variances, ``s_k`` as above;
result.json's estimates carry no correlations), and the same threshold ``max(3 s_u, tol)``.
A 1 mm tool remount along a diagonal moves each component by 0.58 mm but the translation by
1 mm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.problem_file.verify_keys import Tolerance

SIGMAS = 3.0
"""A change beyond this many combined sigma is significant."""
SE3_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
SCALE = {"m": (1e3, "mm"), "rad": (math.degrees(1.0), "deg")}
"""How reports show a unit."""


@dataclass(frozen=True)
class Change:
    """One component's change (SI units: ``unit`` is "m", "rad" or the estimate's own)."""

    estimate: str
    component: str
    unit: str
    old: float | None
    """The old value (vectors; None for a transform's tangent component)."""
    new: float | None
    change: float
    sigma_old: float | None
    sigma_new: float | None
    sigma: float | None
    """Combined 1-sigma; None: undetermined (not compared)."""
    n_sigma: float | None
    tolerance: float
    threshold: float | None
    moved: bool
    detectable: float | None
    """The smallest change detectable at 3 sigma, ``3 s``."""
    too_weak: bool
    """``3 s`` exceeds the tolerance: a change of the tolerance could go unseen."""
    common: float = 0.0
    """The covariance of the error both results carry, ``sqrt(c_old c_new)``: twice it is
    left out of ``sigma`` (module doc)."""

    @property
    def label(self) -> str:
        return f"{self.estimate}.{self.component}"

    def shown(self, value: float | None) -> str:
        """``value`` in the report's unit (mm, deg)."""
        if value is None or not math.isfinite(value):
            return "-"
        factor, unit = SCALE.get(self.unit, (1.0, self.unit))
        return f"{factor * value:.4g} {unit}"

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        factor, unit = SCALE.get(self.unit, (1.0, self.unit))
        out["shown_unit"] = unit
        out["shown"] = {k: None if out[k] is None else factor * out[k]
                        for k in ("change", "sigma", "tolerance", "threshold", "detectable")}
        return out


def _transform(entry: Mapping[str, Any]) -> np.ndarray:
    """A result.json transform (``xyz`` + ``quat_xyzw``, or a zero pose's ``position`` +
    ``orientation_xyzw``) as a 4x4."""
    xyz = entry.get("xyz", entry.get("position"))
    quat = entry.get("quat_xyzw", entry.get("orientation_xyzw"))
    C = lie.quat_xyzw_to_rotation(np.asarray(quat, dtype=float))
    return np.asarray(lie.transform(C, np.asarray(xyz, dtype=float)), dtype=float)


def is_transform(entry: Any) -> bool:
    return (isinstance(entry, Mapping) and isinstance(entry.get("std"), Mapping)
            and (("xyz" in entry and "quat_xyzw" in entry)
                 or ("position" in entry and "orientation_xyzw" in entry)))


def is_vector(entry: Any) -> bool:
    return isinstance(entry, Mapping) and "value" in entry and "std" in entry


def components(name: str, old: Mapping[str, Any], new: Mapping[str, Any]
               ) -> list[tuple[str, str, float | None, float | None, float, Any, Any]]:
    """Per component of estimate ``name``: ``(component, unit, old, new, change, s_old,
    s_new)`` (module doc), or ``[]`` when the two entries are not comparable estimates."""
    if is_transform(old) and is_transform(new):
        d = np.asarray(lie.se3_log(lie.se3_inverse(_transform(old)) @ _transform(new)),
                       dtype=float).ravel()
        return [(c, "m" if k < 3 else "rad", None, None, float(d[k]), old["std"].get(c),
                 new["std"].get(c)) for k, c in enumerate(SE3_COMPONENTS)]
    if is_vector(old) and is_vector(new):
        unit = str(old.get("unit", ""))
        if isinstance(old["value"], Mapping) and isinstance(new["value"], Mapping):
            names = [c for c in old["value"] if c in new["value"]]
            so = old["std"] if isinstance(old["std"], Mapping) else {}
            sn = new["std"] if isinstance(new["std"], Mapping) else {}
            return [(c, unit, float(old["value"][c]), float(new["value"][c]),
                     float(new["value"][c]) - float(old["value"][c]), so.get(c), sn.get(c))
                    for c in names]
        if isinstance(old["value"], (int, float)) and isinstance(new["value"], (int, float)):
            return [("value", unit, float(old["value"]), float(new["value"]),
                     float(new["value"]) - float(old["value"]), old["std"], new["std"])]
    return []


def _sigma(value: Any) -> float | None:
    """A result.json 1-sigma: None (JSON's undetermined) and non-finite values as None."""
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) and value >= 0 else None


def compare(names: Sequence[str], old: Mapping[str, Any], new: Mapping[str, Any],
            tolerance: Tolerance, common: Mapping[str, tuple[float, float]] | None = None
            ) -> list[Change]:
    """The changes of the estimates ``names`` found in both ``old`` and ``new`` (result.json's
    ``estimates``), component by component (module doc); ``common``: per component label
    (``"T_ba.x"``) the variances ``(c_old, c_new)`` of an error both results carry (module
    doc; none: the two are independent)."""
    tol = {"m": tolerance.position_m, "rad": tolerance.rotation_rad}
    shared = dict(common or {})
    out = []
    for name in names:
        if name not in old or name not in new:
            continue
        for c, unit, vo, vn, d, so_raw, sn_raw in components(name, old[name], new[name]):
            so, sn = _sigma(so_raw), _sigma(sn_raw)
            t = tol.get(unit, 0.0)
            if so is None or sn is None:
                out.append(Change(name, c, unit, vo, vn, d, so, sn, None, None, t, None, False,
                                  None, True))
                continue
            c_old, c_new = (max(v, 0.0) for v in shared.get(f"{name}.{c}", (0.0, 0.0)))
            s = math.sqrt(max(so * so - c_old, 0.0) + max(sn * sn - c_new, 0.0)
                          + (math.sqrt(c_old) - math.sqrt(c_new)) ** 2)
            v = math.sqrt(c_old * c_new)
            threshold = max(SIGMAS * s, t)
            n_sigma = abs(d) / s if s > 0 else (0.0 if d == 0 else math.inf)
            moved = abs(d) > threshold if threshold > 0 else False
            out.append(Change(name, c, unit, vo, vn, d, so, sn, s, n_sigma, t, threshold, moved,
                              SIGMAS * s, t > 0 and SIGMAS * s > t, v))
        out += _norms(name, [c for c in out if c.estimate == name], tol)
    return out


def _norms(name: str, changes: list[Change], tol: Mapping[str, float]) -> list[Change]:
    """The ``translation`` and ``rotation`` rows of one estimate (module doc)."""
    out = []
    for unit, label in (("m", "translation"), ("rad", "rotation")):
        group = [c for c in changes if c.unit == unit and c.sigma is not None]
        if len(group) < 2:
            continue
        d = np.array([c.change for c in group])
        var_old = np.array([c.sigma_old or 0.0 for c in group]) ** 2
        var_new = np.array([c.sigma_new or 0.0 for c in group]) ** 2
        var = np.array([c.sigma or 0.0 for c in group]) ** 2  # of the difference
        common = np.array([c.common for c in group])
        size = float(np.linalg.norm(d))
        u = d / size if size > 0 else np.full(len(d), 1.0 / math.sqrt(len(d)))
        so, sn = float(np.sqrt(u**2 @ var_old)), float(np.sqrt(u**2 @ var_new))
        s = float(np.sqrt(u**2 @ var))
        t = tol[unit]
        threshold = max(SIGMAS * s, t)
        n_sigma = size / s if s > 0 else (0.0 if size == 0 else math.inf)
        out.append(Change(name, label, unit, None, None, size, so, sn, s, n_sigma, t, threshold,
                          size > threshold, SIGMAS * s, SIGMAS * s > t, float(u**2 @ common)))
    return out

"""The summary table's text of a solved problem: its chi2 cell, one line per estimated block
(value and 1-sigma per component; "fixed" for held ones; a joint placement as its
perturbation in the joint frame; a pitch near +-90 deg flagged) and the held-out validation's
warnings, as ``casadi-calib solve`` prints them and ``--json`` carries them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from casadi_calib.engine.result import SMALL_UNITS, BlockEstimate
from casadi_calib.outputs.calibration_files import GIMBAL_MARGIN
from casadi_calib.outputs.provenance import FitQuality, fit_quality
from casadi_calib.records.estimates import FloatArray
from casadi_calib.records.solved import Solved


def validation_warnings(solved: Solved) -> list[str]:
    """The held-out validation's warnings, by solve (the summary table prints them)."""
    out = []
    for solve, v in solved.validation.items():
        out += [f"{solve}: {w}" for w in v.warnings]
        if v.separate_recording is not None:
            out += [f"{solve} (separate recording): {w}"
                    for w in v.separate_recording.warnings]
    return out


def _block_line(solve: str, b: BlockEstimate) -> str:
    """One block's value and 1-sigma; fixed components (given, or held by the base-parameter
    reduction at the URDF's value) show "fixed" for their sigma."""
    held = set(b.fixed)
    if held and len(held) == len(b.components) and b.name.startswith("P_"):
        return f"{solve}.{b.name}: held at the URDF's origin (the other parameters absorb it)"
    if b.name.startswith("P_") and b.kind == "se3":
        return placement_line(solve, b)
    std: dict[str, str | float] = {c: ("fixed" if c in held else float(s))
                                   for c, s in zip(b.components, b.std, strict=True)}

    def join(values: Sequence[str | float] | FloatArray, scale: float, digits: int,
             sign: str = "+") -> str:
        # a component absent from the block (not estimated) has no sigma: "-"; a fixed one
        # "fixed"; an undetermined one "inf"
        return ", ".join(v if isinstance(v, str) else "-" if np.isnan(v)
                         else f"{scale * float(v):{sign}.{digits}f}" for v in values)

    if b.kind in ("se3", "so3"):
        parts = []
        if b.kind == "se3":
            sp = [std.get(c, np.nan) for c in ("x", "y", "z")]
            parts.append(f"xyz [{join(b.xyz, 1e3, 3)}] ± [{join(sp, 1e3, 3, '')}] mm")
        sr = [std.get(c, np.nan) for c in ("rx", "ry", "rz")]
        deg = float(np.degrees(1.0))
        parts.append(f"rpy [{join(b.rpy, deg, 4)}] ± [{join(sr, deg, 4, '')}] deg")
        return f"{solve}.{b.name}: " + "; ".join(parts) + gimbal_note(b)
    items = []
    for (c, s, unit), v in zip(b.std_display(), np.asarray(b.value, float).ravel(), strict=True):
        scale = (1e3 if unit == "mm" else float(np.degrees(1.0)) if unit == "deg"
                 else next((k for k, u in SMALL_UNITS.values() if u == unit), 1.0))
        items.append(f"{c} {scale * v:+.4f} {unit} (fixed)" if c in held
                     else f"{c} {scale * v:+.4f} ± {s:.4f} {unit}")
    return f"{solve}.{b.name}: " + ", ".join(items)


def gimbal_note(b: BlockEstimate) -> str:
    """``" (pitch ... ill-conditioned ...)"`` when an SE(3) or SO(3) estimate's pitch is within
    :data:`~casadi_calib.outputs.calibration_files.GIMBAL_MARGIN` of +-90 deg, else ``""``."""
    pitch = float(np.asarray(b.rpy)[1])
    if abs(abs(pitch) - np.pi / 2) >= GIMBAL_MARGIN:
        return ""
    return (f" (pitch {np.degrees(pitch):+.2f} deg is within {np.degrees(GIMBAL_MARGIN):.0f} "
            "deg of +-90 deg: roll and yaw are ill-conditioned there, read the quaternion)")


def placement_line(solve: str, b: BlockEstimate) -> str:
    """A joint placement ``P_<joint>``: the estimated right perturbation of its URDF origin,
    ``P = P_urdf exp(xi)`` (:meth:`~casadi_calib.engine.result.BlockEstimate.perturbation`),
    component by component with its own 1-sigma, in the frame it is estimated in (the joint's,
    after the origin); held components say so. Then the calibrated origin as the URDF writes it
    (parent frame xyz, rpy), which has no sigma of its own here."""
    xi = b.perturbation()
    deg = float(np.degrees(1.0))
    items = []
    for c, v, s, unit in zip(b.components, xi, b.std, b.units, strict=True):
        scale, shown = (1e3, "mm") if unit == "m" else (deg, "deg")
        if c in b.fixed:
            items.append(f"{c} held")
        elif not np.isfinite(s):
            items.append(f"{c} {scale * v:+.4f} ± inf {shown}")
        else:
            items.append(f"{c} {scale * v:+.4f} ± {scale * s:.4f} {shown}")
    xyz = ", ".join(f"{1e3 * v:+.3f}" for v in b.xyz)
    rpy = ", ".join(f"{deg * v:+.4f}" for v in b.rpy)
    return (f"{solve}.{b.name}: perturbation (joint frame) {', '.join(items)}; "
            f"origin xyz [{xyz}] mm, rpy [{rpy}] deg" + gimbal_note(b))


def _chi2_cell(q: FitQuality) -> str:
    """``chi2/dof [lo/dof-hi/dof]``, or ``-`` without degrees of freedom."""
    if q.chi2_per_dof is None:
        return "-"
    if q.range is None:
        return f"{q.chi2_per_dof:.3g}"
    lo, hi = (v / q.dof for v in q.range)
    return f"{q.chi2_per_dof:.3g} [{lo:.2f}-{hi:.2f}]"


def outcome_details(solved: Solved) -> tuple[str, list[str], str]:
    """For the summary table: chi2/dof per solve with the gate's range as used (over dof),
    one line per estimated block (value and 1-sigma, rotations in deg) and the engine's
    summaries (``--verbose``)."""
    qualities = {n: fit_quality(r) for n, r in solved.results.items()}
    chi2 = ", ".join(_chi2_cell(q) for q in qualities.values())
    lines = [_block_line(n, b) for n, r in solved.results.items() for b in r.blocks.values()]
    lines += [f"{n}.{term}: {m.describe()}" for n, r in solved.results.items()
              for term, m in r.model_error.items()]
    summary = "\n".join(f"[{n}] {r.summary()}" for n, r in solved.results.items())
    return chi2, lines, summary

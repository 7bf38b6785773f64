"""``results/<problem>/report.html``: one self-contained page per solved problem, and
``results/index.html`` linking a batch's reports with their status.

Built from the :class:`~casadi_calib.records.solved.Solved` and its ``result.json`` document, never
from the recordings: first what a user pastes (:mod:`.report_calibration`: the transforms, the
status with its reason, where each file goes), then the engine's estimates with 1-sigma and
what determined them (nuisance parameters collapsed), the chi2 test with its range, the
kind's picture of its frames (:meth:`~casadi_calib.records.estimates.Estimates.picture`),
residuals per sample before and after against the noise model, the whitened residuals per
axis against N(0, 1) (a Q-Q plot of a few, a histogram of many), the held-out errors against
their prediction, the free parameters' correlation matrix, identifiability and every warning
and, for a simulated recording (a ``<problem>.truth.json`` beside the problem file), the error
against the truth. Figures are inline SVG (:mod:`casadi_calib.outputs.svg`); the page
references nothing outside itself.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from html import escape
from pathlib import Path
from typing import Protocol

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.base_yaw import NUISANCE_BLOCKS
from casadi_calib.calibrations.validation import HeldOut
from casadi_calib.engine.result import SMALL_UNITS, BlockEstimate, Result, TermResiduals
from casadi_calib.outputs import svg
from casadi_calib.outputs.calibration_files import atomic_write
from casadi_calib.outputs.folders import process_umask
from casadi_calib.outputs.numbers import with_sigma
from casadi_calib.outputs.provenance import correlation, fit_quality
from casadi_calib.outputs.report_calibration import calibration_section, status_reason
from casadi_calib.outputs.summary import gimbal_note
from casadi_calib.records.estimates import (
    FloatArray,
    ReductionEstimate,
    ScalarEstimate,
    TransformEstimate,
    VectorEstimate,
    ZeroPoseEstimate,
)
from casadi_calib.records.solved import Solved

STYLE = """
body{font-family:sans-serif;max-width:1180px;margin:1em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;margin-top:1.6em}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 8px;
text-align:right;font-size:.9em}th{background:#f4f4f4}td.l,th.l{text-align:left}
.ok{color:#1a7f37;font-weight:bold}.weak{color:#9a6700;font-weight:bold}.suspect,.failed,.warn{color:#b42318;font-weight:bold}
figure{display:inline-block;margin:.4em}.note{color:#555;font-size:.9em}
"""


def _unit(component: str) -> tuple[float, str]:
    """Display scale and unit of a residual component (SI inside)."""
    if component in ("rx", "ry", "rz", "roll", "pitch", "yaw", "theta_vb"):
        return float(np.degrees(1.0)), "deg"
    if component in ("fx", "fy", "fz"):
        return 1.0, "N"
    return 1e3, "mm"


def _num(v: float | np.floating | None, digits: int = 4) -> str:
    if v is None:
        return "-"
    f = float(v)
    if not math.isfinite(f):
        return "inf" if f > 0 else ("-inf" if f < 0 else "nan")
    return f"{f:.{digits}g}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1) -> str:
    th = "".join(f'<th class="{"l" if k < left else ""}">{escape(str(h))}</th>'
                 for k, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(f'<td class="{"l" if k < left else ""}">{c}</td>'
                         for k, c in enumerate(r)) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{th}</tr>{body}</table>"


def _figure(svg_text: str, caption: str) -> str:
    return f"<figure>{svg_text}<figcaption class=\"note\">{escape(caption)}</figcaption></figure>"


def _determined_by(solved: Solved, block: BlockEstimate, term_counts: Mapping[str, int]) -> str:
    spec = solved.spec
    parts = [f"{n} samples ({t})" for t, n in term_counts.items()]
    p = spec.parameters.get(block.name)
    if p is not None and p.prior_sigma:
        parts.append("prior on " + ", ".join(sorted(p.prior_sigma)))
    constraints = [c.target for c in spec.constraints if c.target.startswith(f"{block.name}.")]
    if constraints:
        parts.append("constraint " + ", ".join(constraints))
    if block.fixed:
        parts.append("fixed " + ", ".join(block.fixed))
    return escape("; ".join(parts))


NUISANCE = frozenset(NUISANCE_BLOCKS)
"""Engine blocks that are nuisance parameters (per-line yaw offsets, per-run headings), shown
in their own collapsed section, not among the results."""


def _estimates(solved: Solved) -> str:
    """The engine's blocks with their 1-sigma and what determined them; the nuisance blocks
    in a collapsed ``<details>`` after them."""
    results = _block_rows(solved, nuisance=False)
    nuisance = _block_rows(solved, nuisance=True)
    header = ["solve", "block", "estimate ± 1 sigma (sigma of the right perturbation)",
              "determined by"]
    html = _table(header, results, left=4)
    if nuisance:
        html += (f"<details><summary>Nuisance parameters ({len(nuisance)} blocks: estimated "
                 "to fit the recording, not results)</summary>"
                 + _table(header, nuisance, left=4) + "</details>")
    return html


def _block_rows(solved: Solved, nuisance: bool) -> list[list[str]]:
    rows = []
    for solve, result in solved.results.items():
        counts = {name: int(r.mask.sum()) for name, r in result.residuals.items()}
        for block in result.blocks.values():
            if (block.name in NUISANCE) != nuisance:
                continue
            std = dict(zip(block.components, block.std, strict=True))
            if block.kind == "se3" and block.name.startswith("P_"):
                rows.append([escape(solve), escape(block.name), _placement(block),
                             _determined_by(solved, block, counts)])
                continue
            if block.kind == "se3":
                values = [*(block.xyz), *(block.rpy)]
                names = ["x", "y", "z", "roll", "pitch", "yaw"]
                stds = [std.get(c, np.nan) for c in ("x", "y", "z", "rx", "ry", "rz")]
                units = [(1e3, "mm")] * 3 + [(float(np.degrees(1.0)), "deg")] * 3
            elif block.kind == "so3":
                values, names = list(block.rpy), ["roll", "pitch", "yaw"]
                stds = [std.get(c, np.nan) for c in ("rx", "ry", "rz")]
                units = [(float(np.degrees(1.0)), "deg")] * 3
            else:
                values = list(np.asarray(block.value, float).ravel())
                names = list(block.components)
                stds = list(block.std)
                units = [(1e3, "mm") if u == "m" else (float(np.degrees(1.0)), "deg")
                         if u == "rad" else SMALL_UNITS.get(u, (1.0, u or "1"))
                         for u in block.units]
            held = set(block.fixed)
            fixed = [c in held for c in (("x", "y", "z", "rx", "ry", "rz") if block.kind == "se3"
                                         else ("rx", "ry", "rz") if block.kind == "so3"
                                         else block.components)]
            text = ", ".join(f"{n} {with_sigma(v * s, sd * s, u, fixed=f)}"
                             for n, v, sd, (s, u), f in zip(names, values, stds, units, fixed,
                                                            strict=True))
            if block.kind in ("se3", "so3"):
                text += gimbal_note(block)
            rows.append([escape(solve), escape(block.name), text,
                         _determined_by(solved, block, counts)])
    return rows


def _placement(block: BlockEstimate) -> str:
    """A joint placement's cell: the estimated right perturbation of its URDF origin, each
    component with its own 1-sigma, in the joint frame it is estimated in (held components
    say so), then the calibrated origin in its parent's frame as the URDF writes it."""
    xi = block.perturbation()
    deg = float(np.degrees(1.0))
    items = []
    for c, v, sd, unit in zip(block.components, xi, block.std, block.units, strict=True):
        scale, shown = (1e3, "mm") if unit == "m" else (deg, "deg")
        items.append(f"{c} held" if c in block.fixed
                     else f"{c} {_num(v * scale, 4)} ± {_num(sd * scale, 3)} {shown}")
    origin = ", ".join([*(f"{n} {_num(v * 1e3, 6)} mm" for n, v in zip("xyz", block.xyz,
                                                                        strict=True)),
                        *(f"{n} {_num(v * deg, 6)} deg" for n, v in
                          zip(("roll", "pitch", "yaw"), block.rpy, strict=True))])
    return escape(f"perturbation (joint frame): {', '.join(items)}; URDF origin: {origin}"
                  + gimbal_note(block))


def _sigmas(r: TermResiduals) -> FloatArray:
    """Per sample and component the noise model's sigma, from raw / whitened residuals."""
    with np.errstate(invalid="ignore", divide="ignore"):
        after = np.abs(r.raw_after / r.whitened_after)
        before = np.abs(r.raw_before / r.whitened_before)
    s = np.where(np.isfinite(after), after, before)
    return np.asarray(s)


def _residual_figures(solved: Solved) -> list[str]:
    figures = []
    for solve, result in solved.results.items():
        for term, r in result.residuals.items():
            groups: dict[str, list[int]] = {}
            for k, c in enumerate(r.components):
                groups.setdefault(_unit(c)[1], []).append(k)
            sig = _sigmas(r)
            x = np.arange(len(r.raw_after), dtype=float)
            for unit, idx in groups.items():
                scale = _unit(r.components[idx[0]])[0]
                before = scale * np.linalg.norm(r.raw_before[:, idx], axis=1)
                after = scale * np.linalg.norm(r.raw_after[:, idx], axis=1)
                band = scale * np.sqrt(np.nansum(sig[:, idx] ** 2, axis=1))
                names = "".join(r.components[k] for k in idx) if len(idx) > 1 else r.components[
                    idx[0]]
                figures.append(_figure(svg.scatter(
                    [("before", x, before), ("after", x, after)],
                    f"{solve}/{term}: |residual| ({names}) per sample", "sample",
                    unit, band=(x, np.zeros_like(band), band, "noise model RMS")),
                    f"Residual norm per sample before and after the solve; the band is the "
                    f"noise model's RMS of the norm ({unit})."))
    return figures


QQ_BELOW = 50
"""Fewer whitened residuals than this per component are drawn as a normal Q-Q plot (a
histogram of a few says little), more as a histogram against N(0, 1)."""


def _histograms(solved: Solved) -> list[str]:
    """Per solve, term and component the whitened residuals after the solve against N(0, 1):
    a normal Q-Q plot below :data:`QQ_BELOW` residuals, a histogram with the density above."""
    figures = []

    def normal(x: np.ndarray) -> np.ndarray:
        return np.asarray(np.exp(-0.5 * x**2) / np.sqrt(2 * np.pi))

    for solve, result in solved.results.items():
        for term, r in result.residuals.items():
            w = r.whitened_after[r.mask]
            for k, c in enumerate(r.components):
                title = f"{solve}/{term}: whitened residual {c}"
                if len(w) < QQ_BELOW:
                    figures.append(_figure(svg.qq(w[:, k], title, "residual / sigma"),
                                           f"{c}: sorted whitened residuals after the solve "
                                           "against the normal quantiles; on the line y = x "
                                           "they follow N(0, 1)."))
                else:
                    figures.append(_figure(svg.histogram(
                        w[:, k], title, "residual / sigma", normal, "N(0, 1)"),
                        f"{c}: whitened residuals after the solve."))
    return figures


def _validation(solved: Solved) -> tuple[str, list[str]]:
    rows: list[list[str]] = []
    figures = []
    for solve, v in solved.validation.items():
        if v.method == "none":
            rows.append([escape(solve), escape(v.method), escape(v.reason or "-"), "-", "-",
                         "-", "-"])
            continue
        for doc, label in ((v, v.method), (v.separate_recording, "separate recording"),
                           (v.frames_only, f"{v.method}, frames only")):
            if not isinstance(doc, HeldOut) or doc.per_sample is None:
                continue
            per_sample = doc.per_sample
            for k, g in enumerate(doc.groups):
                warn = g.ratio is not None and g.ratio > 2.0
                rows.append([escape(solve), escape(label), f"{escape(g.name)} ({g.unit})",
                             _num(g.rms), _num(g.predicted_rms), f'{_num(g.ratio, 3)}'
                             + (' <span class="warn">(> 2)</span>' if warn else ""),
                             _num(g.predicted_rms_fitted_noise)])
                x = np.array([float(p.sample) for p in per_sample])
                y = np.array([np.nan if (n := p.norms[k]) is None else n for p in per_sample])
                pred = g.predicted_rms
                figures.append(_figure(svg.scatter(
                    [("held-out |error|", x, y)], f"{solve}: held-out {g.name} error ({label})",
                    "sample (left out)", g.unit,
                    hline=(float(pred) if pred is not None else 0.0, "noise model RMS")),
                    f"Each sample's error when predicted by the calibration of the others "
                    f"({label}), against the RMS the noise model predicts."))
    table = _table(["solve", "method", "quantity", "held-out RMS", "predicted RMS",
                    "ratio", "predicted, noise rescaled by chi2/dof"], rows, left=3)
    table += ('<p class="note">Each sample (static window; for the yaw, each drive) is left '
              "out in turn (10 interleaved folds above 30 samples), the calibration is solved "
              "again on the others and predicts it. The prediction's RMS is that of the noise "
              "model plus the held-in estimate's uncertainty; a ratio above 2 is a warning. "
              "When chi2/dof is far below 1 the noise sigmas are pessimistic (e.g. per-message "
              "sigmas for window means) and the last column is the fairer comparison. With the "
              "arm's geometry calibrated (kinematics), the rows \"frames only\" solve the same "
              "folds with T_ba and T_et alone: what the extra parameters bought.</p>")
    return table, figures


RPY_COMPONENT = {"roll": "rx", "pitch": "ry", "yaw": "rz"}
"""A constraint's roll-pitch-yaw target's component of the perturbation it holds."""


def _free(solved: Solved, result: Result) -> list[int]:
    """The indices of ``result.labels`` the data estimate: not fixed (std 0), not
    undetermined (std infinite) and not set by an equality constraint."""
    held = set()
    for c in solved.spec.constraints:
        if c.lower == c.upper:
            block, _, part = c.target.partition(".")
            held.add(f"{block}.{RPY_COMPONENT.get(part, part)}")
    std = np.sqrt(np.abs(np.diag(np.asarray(result.covariance, dtype=float))))
    return [k for k, label in enumerate(result.labels)
            if label not in held and np.isfinite(std[k]) and std[k] > 0.0]


def _correlations(solved: Solved) -> list[str]:
    """Per solve the correlation of its free components (:func:`_free`), labelled, with its
    colour scale."""
    out = []
    for solve, result in solved.results.items():
        labels, R = correlation(result)
        keep = _free(solved, result)
        labels, R = [labels[k] for k in keep], R[np.ix_(keep, keep)]
        if len(labels) > 1:
            out.append(_figure(svg.heatmap(labels, R, f"{solve}: parameter correlation"),
                               "Correlation of the free components at the solution (fixed "
                               "and equality-constrained ones left out): red positive, blue "
                               "negative."))
    return out


def _identifiability(solved: Solved, document: Mapping[str, object]) -> str:
    rows = []
    for solve, result in solved.results.items():
        ident = result.identifiability
        rel = ", ".join(_num(v, 3) for v in ident.relative_singular_values)
        null = "; ".join(escape(m) for m in ident.messages()) or "none"
        rows.append([escape(solve), f"{ident.rank} of {ident.free_directions}", rel, null])
    warnings = list(solved.warnings)
    for solve, v in solved.validation.items():
        warnings += [f"{solve}: {w}" for w in v.warnings]
        if v.separate_recording is not None:
            warnings += [f"{solve} (separate recording): {w}"
                         for w in v.separate_recording.warnings]
    for solve, result in solved.results.items():
        q = fit_quality(result)
        if q.status == "suspect":
            warnings.append(f"{solve}: chi2/dof = {_num(q.chi2_per_dof, 3)} fails the test "
                            f"{q.test}: the noise model does not describe the residuals")
    for name, why in _table_of(document, "outputs_not_written").items():
        warnings.append(f"{name} not written: {why}")
    items = "".join(f'<li class="warn">{escape(w)}</li>' for w in warnings) or "<li>none</li>"
    ranks = _table(["solve", "rank", "relative singular values", "undetermined directions"],
                   rows, left=1) if rows else ""
    return ranks + _reduction(solved) + f"<h3>Warnings</h3><ul>{items}</ul>"


def _reduction(solved: Solved) -> str:
    """The base-parameter reduction of a kinematic calibration: what was estimated, what was
    held at the URDF's values because the others absorb it, and what each estimate stands for."""
    reduction = _reduction_of(solved)
    if reduction is None:
        return ""
    rows = []
    for label in reduction.retained:
        combo = reduction.combinations.get(label, {})
        rows.append([escape(label), "estimated" + (" (the data leave it undetermined)"
                                                    if label in reduction.undetermined_by_data
                                                    else ""),
                     escape(" + ".join([label] + [f"{c:+.3g} {h}" for h, c in combo.items()]))])
    uncertain = reduction.held_uncertain

    def why(label: str) -> str:
        if label in uncertain:
            metres = (_dq_unit(solved, label) == "m" if label.startswith("dq.")
                      else label.split(".", 1)[1] in ("x", "y", "z"))
            scale, unit = (1e3, "mm") if metres else (float(np.degrees(1.0)), "deg")
            return (f" (its 1-sigma {_num(scale * uncertain[label], 3)} {unit} exceeded its "
                    "limit)")
        if label in reduction.held_by_data:
            return " (the recording cannot determine it)"
        return ""

    rows += [[escape(label), escape("held at nominal" + why(label)), "-"]
             for label in reduction.held]
    return ("<h3>Kinematic parameters (base-parameter reduction)</h3>"
            + _table(["parameter", "", "stands for"], rows, left=3)
            + f'<p class="note">{len(reduction.retained)} parameters estimated, '
            f'{len(reduction.held)} held: a pivoted QR of the whitened Jacobian at random '
            "configurations finds what the frames and the other parameters absorb exactly, "
            "the same at the recorded ones what the recording cannot determine, and a "
            "parameter whose 1-sigma exceeds its limit ([options] hold_sigma_*) is held and "
            "the problem solved again; "
            "each estimate then stands for itself plus the held ones it absorbs.</p>")


def _reduction_of(solved: Solved) -> ReductionEstimate | None:
    """The solve's base-parameter reduction (a kinematic calibration's), or None."""
    return next((e for _, e in solved.estimates.entries()
                 if isinstance(e, ReductionEstimate)), None)


def _held_line(solved: Solved) -> str:
    """A line below the status naming the kinematic parameters held because their 1-sigma
    exceeded their limit (``estimates.reduction.held_uncertain``), or ``""``."""
    reduction = _reduction_of(solved)
    held = {} if reduction is None else reduction.held_uncertain
    if not held:
        return ""
    names = ", ".join(escape(label) for label in held)
    return (f'<p class="warn">Held at the URDF\'s values (1-sigma above the limits '
            f"<code>hold_sigma_*</code>: the recording determines them too poorly): {names}; "
            "see the kinematic parameters below.</p>")


def _dq_unit(solved: Solved, label: str) -> str:
    """The unit ("m" or "rad") of a joint offset's label, from the solve's ``dq`` block."""
    for result in solved.results.values():
        dq = result.blocks.get("dq")
        if dq is not None and label[3:] in dq.components:
            return str(dq.units[list(dq.components).index(label[3:])])
    return "rad"


def _chi2(solved: Solved) -> str:
    """Per solve chi2, its dof, chi2/dof, the two-sided 99.9 % range it is tested against,
    where chi2 fell (inside, or the side it failed on and what that side means) and the
    status."""
    rows = []
    for solve, result in solved.results.items():
        q = fit_quality(result)
        if q.range is None:
            interval, side = "not tested", "-"
        else:
            lo, hi = q.range
            interval = f"[{_num(lo)}, {_num(hi)}]"
            side = ("above: the residuals exceed the noise model (sigmas too small, an "
                    "outlier or an unmodelled error)" if q.chi2 > hi else
                    "below: the noise model's sigmas are larger than the residuals"
                    if q.chi2 < lo else "inside")
        rows.append([escape(solve), _num(q.chi2), str(q.dof), _num(q.chi2_per_dof, 3),
                     interval, escape(side), f'<span class="{q.status}">{q.status}</span>',
                     escape(q.test)])
    return _table(["solve", "chi2", "dof", "chi2/dof", "99.9 % range (two-sided)", "chi2 is",
                   "status", "test"], rows, left=1)


def _pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    e = np.asarray(lie.se3_log(lie.se3_inverse(T_true) @ T_est)).ravel()
    return 1e3 * float(np.linalg.norm(T_true[:3, 3] - T_est[:3, 3])), float(
        np.degrees(np.linalg.norm(e[3:])))


def _truth(solved: Solved) -> str:
    path = Path(solved.spec.path).with_suffix(".truth.json")
    if not path.is_file():
        return '<p class="note">No truth file (a simulated recording has one beside the ' \
               "problem file).</p>"
    try:
        expected = json.loads(path.read_text(encoding="utf-8"))["expected"]
    except (OSError, ValueError, KeyError):
        return f'<p class="warn">{escape(path.name)} cannot be read.</p>'
    rows = []
    for key, est in solved.estimates.entries():
        if key not in expected:
            continue
        truth = expected[key]
        if isinstance(est, TransformEstimate):
            T_est, T_true = est.T, np.asarray(truth, dtype=float)
            dp, dr = _pose_error(T_est, T_true)
            xi = np.asarray(lie.se3_log(lie.se3_inverse(T_est) @ T_true)).ravel()
            z = [abs(e) / s for e, s in zip(xi, est.std, strict=True) if s]
            rows.append([escape(key), f"{_num(dp, 3)} mm, {_num(dr, 3)} deg",
                         f"largest component {_num(max(z), 3)}" if z else "-"])
        elif isinstance(est, ZeroPoseEstimate):
            T = np.asarray(lie.transform(
                lie.quat_xyzw_to_rotation(np.asarray(est.orientation_xyzw)),
                np.asarray(est.position)))
            dp, dr = _pose_error(T, np.asarray(truth, dtype=float))
            rows.append([escape(key), f"{_num(dp, 3)} mm, {_num(dr, 3)} deg", "-"])
        elif isinstance(est, VectorEstimate):
            diff = [v - float(t) for v, t in zip(est.value, truth, strict=False)]
            sig = [d / s if s else None for d, s in zip(diff, est.std, strict=False)]
            rows.append([escape(key), ", ".join(f"{n} {_num(1e3 * d, 3)} mm"
                                                for n, d in zip(est.names, diff, strict=False)),
                         ", ".join(_num(s, 3) for s in sig)])
        elif isinstance(est, ScalarEstimate):
            d = est.value - float(truth)
            scale = float(np.degrees(1.0)) if est.unit == "rad" else 1.0
            unit = "deg" if est.unit == "rad" else est.unit
            rows.append([escape(key), f"{_num(scale * d, 3)} {unit}",
                         _num(d / est.std, 3) if est.std else "-"])
    if not rows:
        return '<p class="note">The truth file names none of the estimates.</p>'
    return (f'<p class="note">Against {escape(path.name)} (the simulator\'s truth).</p>'
            + _table(["estimate", "error (estimate - truth)", "error / sigma"], rows, left=1))


def _table_of(document: Mapping[str, object], key: str) -> Mapping[str, object]:
    """The table ``key`` of a result.json document (none: empty)."""
    value = document.get(key)
    return value if isinstance(value, Mapping) else {}


def _names_of(document: Mapping[str, object], key: str, default: Sequence[str]) -> list[str]:
    """The list of strings ``key`` of a result.json document (none: ``default``)."""
    value = document.get(key)
    return [str(v) for v in value] if isinstance(value, list) else list(default)


def _pictures(solved: Solved) -> list[str]:
    """The calibration drawn (the kind's :meth:`~casadi_calib.records.estimates.Estimates.
    picture`): a top (x-y) and a side (x-z) view of its frames and recorded positions."""
    picture = solved.estimates.picture(solved.arrays)
    if picture is None:
        return []
    names = {"xy": "top view", "xz": "side view", "yz": "side view (y-z)"}
    return ["<h2>Frames</h2>", *(_figure(svg.frames_view(
        list(picture.frames), f"{solved.spec.name}: frames in {picture.frame}, {names[plane]}",
        plane, points=list(picture.points), circles=list(picture.circles)), picture.caption)
        for plane in picture.views)]


def _solve_sections(solved: Solved) -> list[str]:
    """The engine's estimates, the chi2 test and the residuals' figures; for a problem that
    solves nothing (a zero pose from a given ``T_vr``) one paragraph saying so."""
    if not solved.results:
        return ["<h2>Solve</h2>", "<p>Nothing is solved in this problem: its result follows "
                "from the values given in the problem file or by the problem it uses, so it "
                "has no residuals, chi2 test or correlations.</p>"]
    return ["<h2>Estimates</h2>", _estimates(solved),
            "<h2>Fit quality (chi2 test)</h2>", _chi2(solved),
            "<h2>Residuals per sample</h2>", *_residual_figures(solved),
            "<h2>Residual distribution</h2>",
            '<p class="note">Whitened residuals (residual / noise sigma) after the solve; with '
            "the right noise model they follow N(0, 1) (fewer degrees of freedom than samples "
            "make them a little narrower).</p>", *_histograms(solved)]


def build_report(solved: Solved, document: Mapping[str, object]) -> str:
    """The page's HTML (module docstring); ``document``: its result.json
    (:func:`casadi_calib.batch.result_document`), for what a solve does not hold (versions,
    times, the files written)."""
    spec = solved.spec
    status = str(document.get("status", solved.status))
    validation_table, validation_figures = _validation(solved)
    versions = ", ".join(f"{k} {v}" for k, v in _table_of(document, "versions").items())
    lost = ", ".join(escape(f) for f in _table_of(document, "outputs_not_written"))
    reason = status_reason(solved, status, _names_of(document, "weak", solved.weakness))
    outputs = _names_of(document, "outputs", ())
    sections = [
        f"<h1>{escape(spec.name)} <small>({escape(spec.kind)})</small></h1>",
        f'<p>Fit: <span class="{status}">{status}</span>; {escape(reason)}.</p>',
        *[f"<p>{escape(solve)}: {escape(m.describe())}; in every 1-sigma and held-out "
          "prediction below.</p>"
          for solve, r in solved.results.items()
          for m in r.model_error.values()],
        _held_line(solved),
        "<h2>Calibration</h2>", calibration_section(solved, outputs, _table),
        f'<p class="warn">Not written (see the warnings): {lost}.</p>' if lost else "",
        f'<p class="note">Problem file {escape(str(document.get("file_relative", spec.path)))}'
        f"; created {escape(str(document.get('created_utc', '')))}; {escape(versions)}.</p>",
        *_pictures(solved),
        *_solve_sections(solved),
        "<h2>Held-out validation</h2>", validation_table, *validation_figures,
        *(["<h2>Parameter correlation</h2>", *_correlations(solved)] if solved.results
          else []),
        "<h2>Identifiability and warnings</h2>", _identifiability(solved, document),
        "<h2>Against the truth</h2>", _truth(solved),
    ]
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>{escape(spec.name)}: casadi_calib report</title><style>{STYLE}</style>"
            "</head><body>\n" + "\n".join(sections) + "\n</body></html>\n")


def write_report(folder: Path, solved: Solved, document: Mapping[str, object]) -> Path:
    return atomic_write(folder / "report.html", build_report(solved, document))


class IndexRow(Protocol):
    """One problem of a batch as index.html lists it (``casadi_calib.batch.Outcome``)."""

    name: str
    kind: str
    status: str
    folder: Path | None
    headline: str
    error: str
    chi2: str
    """chi2/dof per solve with the gate's range over dof (``1.02 [0.74-1.31]``)."""
    warnings: list[str]
    created_utc: str


def write_index(out: Path, outcomes: Sequence[IndexRow]) -> Path:
    """``out/index.html``: one row per problem of the batch with its status, chi2/dof (the
    gate's range over dof), its number of warnings, when it was solved, its report link and
    its headline (or, failed, why)."""
    rows = []
    for o in outcomes:
        link = "-"
        if o.status != "failed" and o.folder is not None and (o.folder / "report.html").is_file():
            link = f'<a href="{escape(o.folder.name)}/report.html">report</a>'
        cls = label = o.status
        solved = o.status != "failed"
        rows.append([escape(o.name), escape(o.kind), f'<span class="{cls}">{escape(label)}</span>',
                     escape(o.chi2 or "-"), str(len(o.warnings)) if solved else "-",
                     escape(o.created_utc or "-"), link, escape(o.headline or o.error or "")])
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>casadi_calib results</title><style>{STYLE}</style></head><body>"
            "<h1>casadi_calib results</h1>"
            + _table(["problem", "kind", "status", "chi2/dof [99.9 % range]", "warnings",
                      "solved (UTC)", "report", "result"], rows, left=8)
            + '<p class="note">chi2/dof per solve with its two-sided 99.9 % range over dof; '
            "the warnings are listed in each report.</p></body></html>\n")
    path = atomic_write(out / "index.html", page)
    os.chmod(path, 0o666 & ~process_umask())  # the atomic writer's temporary file is private (0600)
    return path

"""What ``verify`` writes: ``verify.json`` (self-describing, like result.json), ``verify.html``
(old against new per component with 1-sigma bars and the thresholds, and the new recording
under the old calibration) and the command's table.

verify.json (format ``casadi_calib.verify/1``): ``status`` (holds, drifted, suspect),
``exit_code``, ``reasons`` and ``notes`` (a line each), ``moved`` (the components, as
``estimate.component``), ``replace`` (the old folder's output files to replace), ``tolerance``
(mm, deg), ``changes`` (per component: ``change`` = ``log(T_old^-1 T_new)`` for a transform,
``new - old`` otherwise, ``sigma_old``, ``sigma_new``, ``sigma`` combined, ``n_sigma``,
``threshold`` = ``max(3 sigma, tolerance)``, ``detectable`` = ``3 sigma``, ``too_weak``, all in
SI units ``unit`` and again in ``shown_unit``), ``evaluation`` (the new recording under the old
calibration, or null with why), ``new_fit`` (the re-estimate's status, fit quality and
estimates), ``old`` (folder, file, status, created_utc, model_error when it has one),
``problem``, ``file``, ``kind``, ``created_utc``, ``versions``, ``time_s``.
"""

from __future__ import annotations

import json
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from casadi_calib.outputs import svg
from casadi_calib.outputs.calibration_files import atomic_write
from casadi_calib.outputs.json_data import plain
from casadi_calib.outputs.provenance import fit_quality, utc_now, versions
from casadi_calib.verify.compare import SCALE
from casadi_calib.verify.run import Verification

FORMAT = "casadi_calib.verify/1"


def _model_error(old: dict[str, Any]) -> dict[str, Any]:
    """The old result's unmodelled error per solve, when it has one (result.json's
    ``solves.<solve>.model_error``)."""
    out = {}
    for name, s in old.get("solves", {}).items():
        if isinstance(s, dict) and s.get("model_error"):
            out[name] = s["model_error"]
    return out


def document(v: Verification) -> dict[str, Any]:
    """verify.json (module doc)."""
    old = v.old.document
    return plain({
        "format": FORMAT,
        "problem": v.spec.name,
        "kind": v.spec.kind,
        "file": str(v.spec.path),
        "status": v.status,
        "exit_code": v.exit_code,
        "reasons": v.reasons,
        "notes": v.notes,
        "moved": [c.label for c in v.moved],
        "too_weak": [c.label for c in v.too_weak if c.sigma is not None],
        "replace": v.replace,
        "tolerance": {"position_mm": v.tolerance.position_mm,
                      "rotation_deg": v.tolerance.rotation_deg},
        "changes": [c.as_dict() for c in v.changes],
        "evaluation": v.evaluation if v.evaluation is not None else {
            "available": False,
            "reason": f"a {v.spec.kind} problem is compared by its components only"},
        "new_fit": {
            "status": v.solved.status,
            "warnings": v.solved.warnings,
            "fit_quality": {n: fit_quality(r).to_json() for n, r in v.solved.results.items()},
            "estimates": v.solved.estimates.to_json(),
        },
        "old": {"folder": str(v.old.folder), "file": old.get("file"),
                "status": old.get("status"), "created_utc": old.get("created_utc"),
                "model_error": _model_error(old) or None},
        "shared_inputs": v.shared_inputs,
        "shared_uses": v.shared_uses,
        "units": "SI (m, rad) in change, sigma_*, tolerance, threshold, detectable; mm, deg in "
                 "shown",
        "created_utc": utc_now(),
        "versions": versions(),
        "time_s": v.time_s,
    })


def table(v: Verification) -> str:
    """The command's table: a line per compared component, then the decision."""
    rows = [("component", "change", "combined 1-sigma", "n sigma", "threshold", "3-sigma "
             "detectable", "")]
    for c in v.changes:
        flag = "MOVED" if c.moved else ("undetermined" if c.sigma is None else
                                         "too weak" if c.too_weak else "ok")
        if c.sigma == 0.0 and c.change == 0.0:
            flag = "held"
        rows.append((c.label, c.shown(c.change), c.shown(c.sigma),
                     "-" if c.n_sigma is None else f"{c.n_sigma:.1f}", c.shown(c.threshold),
                     c.shown(c.detectable), flag))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True)).rstrip()
             for r in rows]
    ev = v.evaluation
    if ev is not None and ev.get("available", True) and "chi2" in ev:
        lines.append(f"under the old calibration: chi2 {ev['chi2']:.4g} for {ev['dof']} dof, "
                     f"range [{ev['range'][0]:.4g}, {ev['range'][1]:.4g}] ({ev['status']}); "
                     f"per-sample RMS {ev['rms_mm']:.3g} mm, {ev['rms_deg']:.3g} deg")
    lines.append(f"{v.spec.name}: {v.status.upper()} against {v.old.folder}")
    lines += [f"  {r}" for r in v.reasons]
    lines += [f"note: {n}" for n in v.notes]
    return "\n".join(lines)


def _figures(v: Verification) -> list[str]:
    out = []
    for name in dict.fromkeys(c.estimate for c in v.changes):
        for unit in ("m", "rad", None):
            group = [c for c in v.changes if c.estimate == name
                     and (c.unit == unit if unit else c.unit not in SCALE)]
            if not group:
                continue
            factor, shown = SCALE.get(group[0].unit, (1.0, group[0].unit))
            nan = float("nan")
            old = np.zeros(len(group))
            new = np.array([factor * c.change for c in group])
            s_old = np.array([nan if c.sigma_old is None else factor * c.sigma_old
                              for c in group])
            s_new = np.array([nan if c.sigma_new is None else factor * c.sigma_new
                              for c in group])
            limits = np.array([nan if c.threshold is None else factor * c.threshold
                               for c in group])
            out.append(svg.errorbars(
                [c.component for c in group],
                [("old (at 0)", old, s_old), ("new", new, s_new)],
                f"{name}: new minus old, +-1 sigma", shown, limits,
                "threshold max(3 sigma, tolerance)"))
    return out


def html(v: Verification) -> str:
    """verify.html (module doc)."""
    status = {"holds": "#2ca02c", "drifted": "#d62728", "suspect": "#ff7f0e"}[v.status]
    parts = [
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\">",
        f"<title>verify {escape(v.spec.name)}: {v.status}</title>",
        "<style>body{font-family:sans-serif;max-width:60em;margin:1em auto}"
        "td,th{padding:2px 8px;text-align:right}.l{text-align:left}</style></head><body>",
        f"<h1>verify {escape(v.spec.name)} ({escape(v.spec.kind)}): "
        f"<span style=\"color:{status}\">{v.status}</span></h1>",
        f"<p>New recording: {escape(str(v.spec.path))}; old result: "
        f"{escape(str(v.old.folder))} (created {escape(str(v.old.document.get('created_utc')))}"
        ").</p>",
        "<ul>" + "".join(f"<li>{escape(r)}</li>" for r in v.reasons + v.notes) + "</ul>",
        "<h2>Components</h2><table><tr><th class=\"l\">component</th><th>change</th>"
        "<th>old 1-sigma</th><th>new 1-sigma</th><th>combined</th><th>n sigma</th>"
        "<th>threshold</th><th>moved</th></tr>",
    ]
    for c in v.changes:
        parts.append(
            f"<tr><td class=\"l\">{escape(c.label)}</td><td>{c.shown(c.change)}</td>"
            f"<td>{c.shown(c.sigma_old)}</td><td>{c.shown(c.sigma_new)}</td>"
            f"<td>{c.shown(c.sigma)}</td>"
            f"<td>{'-' if c.n_sigma is None else f'{c.n_sigma:.2f}'}</td>"
            f"<td>{c.shown(c.threshold)}</td><td>{'yes' if c.moved else 'no'}</td></tr>")
    parts.append("</table>")
    parts += [f"<figure>{f}</figure>" for f in _figures(v)]
    ev = v.evaluation
    parts.append("<h2>The new recording under the old calibration</h2>")
    if ev is None or "chi2" not in ev:
        reason = "" if ev is None else str(ev.get("reason", ""))
        parts.append(f"<p>Not available for a {escape(v.spec.kind)} problem {escape(reason)}"
                     "(the components above decide).</p>")
    else:
        parts.append(f"<p>chi2 {ev['chi2']:.4g} for {ev['dof']} dof, 99.9 % range "
                     f"[{ev['range'][0]:.4g}, {ev['range'][1]:.4g}]: {escape(ev['status'])}; "
                     f"RMS {ev['rms_mm']:.3g} mm, {ev['rms_deg']:.3g} deg per sample.</p>")
        err = ev.get("per_sample", {})
        if err.get("position_mm"):
            idx = np.arange(len(err["position_mm"]), dtype=float)
            parts.append("<figure>" + svg.scatter(
                [("position", idx, np.asarray(err["position_mm"], float))],
                "per-sample position error under the old calibration", "sample", "mm",
                hline=(float(ev.get("expected_mm", 0.0)), "expected RMS")) + "</figure>")
            parts.append("<figure>" + svg.scatter(
                [("rotation", idx, np.asarray(err["rotation_deg"], float))],
                "per-sample rotation error under the old calibration", "sample", "deg",
                hline=(float(ev.get("expected_deg", 0.0)), "expected RMS")) + "</figure>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write(v: Verification, out: Path) -> list[Path]:
    """verify.json and verify.html into ``out``, made with its missing parents as ``solve``
    makes its folder (each file written whole or not at all)."""
    text = json.dumps(document(v), indent=1, allow_nan=False) + "\n"
    Path(out).mkdir(parents=True, exist_ok=True)
    return [atomic_write(Path(out) / "verify.json", text),
            atomic_write(Path(out) / "verify.html", html(v))]

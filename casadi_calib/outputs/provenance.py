"""result.json's self-describing entries: versions, UTC time, relative paths, units of every
estimate, frames, cross-covariances of the estimated blocks and the fit-quality test.

The fit-quality entries come from the engine's gate (``Result.status``, ``chi2``, ``dof``) in
one place, :func:`fit_quality`.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from casadi_calib.engine.result import Result
from casadi_calib.records.estimates import FloatArray
from casadi_calib.records.json_types import JsonObject
from casadi_calib.records.solved import Solved, Validation

DISTRIBUTION = "casadi-calib"
"""The distribution's name, whose version pyproject.toml states (the one place it is kept)."""
UNKNOWN_VERSION = "0+unknown"
"""The version of a source tree that is not installed (no metadata to read)."""
PACKAGES = ("casadi", "pin", "pinocchio", "rosbags", "numpy")


def package_version() -> str:
    """casadi_calib's version as installed (``pip install`` copies pyproject.toml's into the
    package metadata); :data:`UNKNOWN_VERSION` when it is not installed."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return UNKNOWN_VERSION


def versions() -> dict[str, str | None]:
    """The package's version and its dependencies' (None: not installed)."""
    out: dict[str, str | None] = {"casadi_calib": package_version(),
                                  "python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    if out.get("pinocchio") is None:
        out["pinocchio"] = out.pop("pin", None)
    else:
        out.pop("pin", None)
    return out


def utc_now() -> str:
    """ISO 8601 UTC time; ``SOURCE_DATE_EPOCH`` (reproducible builds) fixes it."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    now = (_dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc) if epoch and epoch.isdigit()
           else _dt.datetime.now(_dt.timezone.utc))
    return now.replace(microsecond=0).isoformat().replace("+00:00", "Z")


def relative(path: Path, to: Path) -> str:
    """``path`` relative to the folder ``to`` (POSIX separators; ``..`` where needed)."""
    return Path(os.path.relpath(path, to)).as_posix()


def cross_covariances(result: Result) -> dict[str, JsonObject]:
    """Between each pair of blocks with free components: the covariance of their perturbations
    (rows: the first block's components, columns: the second's; m and rad)."""
    labels = list(result.labels)
    names = list(result.blocks)
    out: dict[str, JsonObject] = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ra = [k for k, lab in enumerate(labels) if lab.startswith(f"{a}.")]
            rb = [k for k, lab in enumerate(labels) if lab.startswith(f"{b}.")]
            if not ra or not rb:
                continue
            M = np.asarray(result.covariance)[np.ix_(ra, rb)]
            out[f"{a}|{b}"] = {
                "rows": [labels[k] for k in ra], "columns": [labels[k] for k in rb],
                "matrix": [[float(v) if np.isfinite(v) else None for v in row] for row in M],
                "unit": "m^2, m rad, rad^2 by component",
            }
    return out


def correlation(result: Result) -> tuple[list[str], FloatArray]:
    """The parameters' correlation matrix (NaN where a standard deviation is 0 or infinite)."""
    C = np.asarray(result.covariance, dtype=float)
    s = np.sqrt(np.abs(np.diag(C)))
    with np.errstate(invalid="ignore", divide="ignore"):
        R = C / np.outer(s, s)
    R[~np.isfinite(R)] = np.nan
    return list(result.labels), R


def fit_quality(result: Result) -> FitQuality:
    """The engine's fit-quality gate of one solve: chi2 (whitened residuals and priors
    squared), its degrees of freedom, chi2/dof, the two-sided 99.9 % range as used, the
    distribution it is of (chi-square(dof) for noise given by hand; ``dof F(dof / kappa, nu)``
    with ``noise_dof`` nu for noise estimated from the data, engine/quality.py) and the status."""
    dof = int(result.dof)
    nu = float(getattr(result, "gate_noise_dof", np.inf))
    kappa = float(getattr(result, "gate_correlation", 1.0))
    if np.isinf(nu):
        law = "chi-square(dof)" if kappa == 1.0 else f"{kappa:.4g} chi-square(dof / {kappa:.4g})"
    else:
        law = f"dof F(dof / {kappa:.4g}, {nu:.4g})" if kappa != 1.0 else f"dof F(dof, {nu:.4g})"
    chi2 = float(result.chi2)
    if result.chi2_range is None:
        test = f"chi2 {chi2:.4g} for {dof} dof not tested (the gate is off, or no dof left)"
    else:
        lo, hi = result.chi2_range
        side = "above" if chi2 > hi else "below" if chi2 < lo else "inside"
        test = (f"chi2 {chi2:.4g} for {dof} dof tested against the two-sided 99.9 % range "
                f"[{lo:.4g}, {hi:.4g}] of {law}: {side}")
    tests = [test] + [t for m in result.model_error.values() if (t := m.test()) is not None]
    return FitQuality(chi2, dof, chi2 / dof if dof > 0 else None,
                      None if result.chi2_range is None else
                      (float(result.chi2_range[0]), float(result.chi2_range[1])),
                      nu if np.isfinite(nu) else None, kappa, law, result.status,
                      "; ".join(tests))


@dataclass(frozen=True)
class FitQuality:
    """result.json's ``fit_quality`` of one solve (:func:`fit_quality`): chi2, its degrees of
    freedom, chi2/dof (None without dof), the gate's range as used (None: not tested), the
    noise estimate's dof (None: given by hand), the samples' correlation factor kappa, the
    distribution tested against, the status and the test in words."""

    chi2: float
    dof: int
    chi2_per_dof: float | None
    range: tuple[float, float] | None
    noise_dof: float | None
    correlation: float
    distribution: str
    status: str
    test: str

    def to_json(self) -> JsonObject:
        return {"chi2": self.chi2, "dof": self.dof, "chi2_per_dof": self.chi2_per_dof,
                "range": None if self.range is None else list(self.range),
                "noise_dof": self.noise_dof, "correlation": self.correlation,
                "distribution": self.distribution, "status": self.status, "test": self.test}


def validation_json(validation: Mapping[str, Validation]) -> object:
    """result.json's ``validation``: the one solve's record, or each solve's by name."""
    if len(validation) == 1:
        return next(iter(validation.values())).to_json()
    return {solve: v.to_json() for solve, v in validation.items()}


def describe(solved: Solved) -> dict[str, object]:
    """The entries result.json adds to the existing ones (batch.result_document)."""
    spec = solved.spec
    folder = Path(spec.path).parent
    return {
        "created_utc": utc_now(),
        "versions": versions(),
        "file_relative": Path(spec.path).name,
        "inputs_relative": [relative(p, folder) for p in spec.input_files()],
        "uses_relative": {role: relative(p, folder) for role, p in spec.uses.items()},
        "units": {
            "estimates": solved.estimates.units(),
            "si": "m, rad, N, s inside; reports in mm and deg",
        },
        "frames": {name: frame.to_json() for name, frame in solved.frames.items()},
        "time_offsets": {name: t.to_json() for name, t in solved.time_offsets.items()},
        "cross_covariance": {n: cross_covariances(r) for n, r in solved.results.items()},
        "fit_quality": {n: fit_quality(r).to_json() for n, r in solved.results.items()},
        "validation": validation_json(solved.validation),
    }

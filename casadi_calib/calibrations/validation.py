"""Held-out validation: each calibration re-solved without some of its samples, and its
prediction of the left-out samples compared with what they measured and with what the noise
model says the prediction error should be.

Folds. Up to :data:`LOO_MAX_SAMPLES` samples (static windows, or drives for the yaw), each is
left out in turn (leave-one-window-out); above it the samples are split into :data:`K_FOLDS`
interleaved folds (sample ``i`` in fold ``i mod K``), each left out in turn (k-fold). A fold whose
held-in samples cannot be solved (too few orientations, a failed solve) is skipped, counted and
warned about (the first fold's error named). Each fold is solved as the full problem is: the
same priors, bounds, constraints and start.

Prediction error. For a held-out sample with measurement covariance ``S`` (the noise model)
and a prediction ``p(x)`` from parameters with held-in covariance ``P``, the error
``e = measured - p`` has covariance ``S + J P J^T``. The arm computes ``J`` exactly (the
adjoint of the residual's right perturbations, as its closed-form Jacobian); the other kinds
use the least-squares average ``S (1 + n_p / n_in)`` (``n_p`` free parameters, ``n_in`` held-in
samples). :func:`summary` gives the held-out RMS and the RMS the noise model predicts; a held-out
RMS more than :func:`warn_ratio` times the predicted one is a warning (the model, the noise or a
sample is wrong).

Units in the result: the arm's position errors in mm and rotation errors in deg (a marker's,
``measurement = "point"``: positions in mm, :func:`validate_point`); centres in mm;
the yaw's drive directions in deg; forces in N.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.arm_point import point_covariance
from casadi_calib.calibrations.chain import residual_covariance
from casadi_calib.engine.chi2 import chi2_quantile
from casadi_calib.errors import CalibError, silenced

LOO_MAX_SAMPLES = 30
"""Leave-one-window-out up to this many samples; k-fold above."""
K_FOLDS = 10
WARN_RATIO = 2.0
"""Held-out RMS above this multiple of the predicted RMS is a warning (with enough samples:
:func:`warn_ratio`)."""
WARN_PROBABILITY = 0.999
"""Few held-out samples warn only beyond this quantile of their ratio (:func:`warn_ratio`)."""


def warn_ratio(k: int) -> float:
    """The held-out RMS ratio above which a group of ``k`` held-out numbers (samples times the
    group's components) warns: :data:`WARN_RATIO`, or ``sqrt(chi2_0.999(k) / k)`` when that is
    larger, so that chance alone warns in at most 0.1 % of correct fits (``ratio^2 ~ chi2(k) /
    k`` for independent, isotropic errors): 3.29 for k = 1, 2.63 for 2, 2.33 for 3, 2.0 from
    about k = 6 on."""
    return max(WARN_RATIO, float(np.sqrt(chi2_quantile(WARN_PROBABILITY, k) / k)))


def chi2_per_dof(result: Any) -> float | None:
    """The fit's chi2/dof (chi2 of the whitened residuals and priors over the degrees of freedom
    left), as result.json's fit-quality entry prints it; None without degrees of freedom."""
    dof = int(result.dof)
    return float(result.chi2) / dof if dof > 0 else None


def folds(n: int) -> tuple[str, list[np.ndarray]]:
    """The method's name and the held-out indices of each fold."""
    if n <= LOO_MAX_SAMPLES:
        return "leave-one-window-out", [np.array([i]) for i in range(n)]
    return f"{K_FOLDS}-fold", [np.arange(k, n, K_FOLDS) for k in range(K_FOLDS)]


def cross_validate(
    n: int,
    fit: Callable[[np.ndarray], Any],
    predict: Callable[[Any, np.ndarray], tuple[np.ndarray, np.ndarray]],
    reasons: list[str] | None = None,
) -> tuple[str, np.ndarray, np.ndarray, int]:
    """Fit on each fold's held-in samples, predict its held-out ones: the method, the errors
    (n, m) and their predicted covariances (n, m, m), NaN where the fold was skipped, and the
    number of skipped folds. ``predict(fitted, held_out) -> (errors, covariances)``;
    ``reasons`` gets each skipped fold's error."""
    method, groups = folds(n)
    errors: np.ndarray | None = None
    covs: np.ndarray | None = None
    skipped = 0
    for out in groups:
        held_in = np.setdiff1d(np.arange(n), out)
        try:
            with silenced():  # the folds' own warnings are not the result's
                fitted = fit(held_in)
            e, c = predict(fitted, out)
        except CalibError as err:
            skipped += 1
            if reasons is not None:
                reasons.append(str(err))
            continue
        if errors is None or covs is None:
            errors = np.full((n, e.shape[1]), np.nan)
            covs = np.full((n, e.shape[1], e.shape[1]), np.nan)
        errors[out], covs[out] = e, c
    if errors is None or covs is None:
        return method, np.zeros((n, 0)), np.zeros((n, 0, 0)), skipped
    return method, errors, covs, skipped


def _rms(values: np.ndarray) -> float | None:
    v = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(v**2))) if v.size else None


@dataclass(frozen=True)
class HeldOutGroup:
    """One group of components (``position``, ``rotation``, ``direction``, ``force``) of a
    held-out validation, in ``unit`` (mm, deg, N): the RMS over the held-out samples of the
    error's norm, the RMS the noise model predicts, their ratio, and (with the full fit's
    chi2/dof) the prediction of the noise model rescaled by it; None where undefined."""

    name: str
    unit: str
    rms: float | None
    predicted_rms: float | None
    ratio: float | None
    predicted_rms_fitted_noise: float | None = None


@dataclass(frozen=True)
class HeldOutSample:
    """One held-out sample: per group its error's norm (group unit; None: not finite) and per
    component its error (the component's unit)."""

    sample: int
    norms: tuple[float | None, ...]
    """Per group of :attr:`HeldOut.groups`, in their order."""
    error: tuple[tuple[str, float | None], ...]


@dataclass
class HeldOut:
    """result.json's ``validation`` of one solve (:func:`summary`): the method (``"none"``
    when no fold could be solved, ``reason`` then says why), samples, skipped folds,
    warnings, the groups' RMS, per component its unit and each sample's errors; a separate
    recording predicted by the calibration, and for an arm with its geometry calibrated the
    frames alone on the same folds (``frames_only``)."""

    method: str
    samples: int
    skipped_folds: int
    warnings: list[str]
    reason: str | None = None
    groups: tuple[HeldOutGroup, ...] = ()
    units: tuple[tuple[str, str], ...] = ()
    per_sample: tuple[HeldOutSample, ...] | None = None
    separate_recording: HeldOut | None = None
    frames_only: HeldOut | None = None

    def to_json(self) -> dict[str, object]:
        """The JSON data: ``<group>_rms_<unit>``, ``<group>_predicted_rms_<unit>``,
        ``<group>_ratio`` (and ``<group>_predicted_rms_<unit>_fitted_noise``) per group;
        ``per_sample`` entries with ``<group>_<unit>`` and ``error``."""
        out: dict[str, object] = {"method": self.method, "samples": self.samples,
                                  "skipped_folds": self.skipped_folds,
                                  "warnings": list(self.warnings)}
        if self.reason is not None:
            out["reason"] = self.reason
        for g in self.groups:
            out[f"{g.name}_rms_{g.unit}"] = g.rms
            out[f"{g.name}_predicted_rms_{g.unit}"] = g.predicted_rms
            out[f"{g.name}_ratio"] = g.ratio
            if g.predicted_rms_fitted_noise is not None:
                out[f"{g.name}_predicted_rms_{g.unit}_fitted_noise"] = (
                    g.predicted_rms_fitted_noise)
        if self.per_sample is not None:
            out["units"] = dict(self.units)
            out["per_sample"] = [
                {"sample": s.sample,
                 **{f"{g.name}_{g.unit}": v for g, v in zip(self.groups, s.norms, strict=True)},
                 "error": dict(s.error)}
                for s in self.per_sample]
        if self.separate_recording is not None:
            out["separate_recording"] = self.separate_recording.to_json()
        if self.frames_only is not None:
            out["frames_only"] = self.frames_only.to_json()
        return out


@dataclass(frozen=True)
class NotValidated:
    """No held-out validation, and why (one drive, no recording, not asked for:
    :data:`NOT_ASKED`)."""

    reason: str
    warnings: tuple[str, ...] = ()
    reason_last: bool = False
    """result.json's order of the keys: ``method, warnings, reason`` (the zero pose's) instead
    of ``method, reason, warnings``."""

    method = "none"
    separate_recording = None
    frames_only = None

    def to_json(self) -> dict[str, object]:
        if self.reason_last:
            return {"method": "none", "warnings": list(self.warnings), "reason": self.reason}
        return {"method": "none", "reason": self.reason, "warnings": list(self.warnings)}


NOT_ASKED = ("not asked for: a solve with validate=False (casadi-calib verify's re-estimate, "
             "which compares the estimates and holds no sample out)")
"""The reason of a solve's :class:`NotValidated` when its held-out fits were skipped."""


def summary(
    method: str,
    errors: np.ndarray,
    covs: np.ndarray,
    skipped: int,
    groups: dict[str, tuple[Sequence[int], float, str]],
    components: Sequence[str],
    variance_factor: float | None = None,
    reasons: Sequence[str] = (),
) -> HeldOut:
    """result.json's ``validation``: per group (name -> (component indices, scale, unit)) the
    held-out RMS of the error's norm, the RMS the noise model predicts and their ratio; each
    sample's errors; a warning when a ratio exceeds :func:`warn_ratio`, and one when folds
    were skipped (``reasons``: their errors, the first is named). With ``variance_factor``
    (the full fit's chi2/dof) also the prediction of the noise model scaled to the fit's
    residuals."""
    warnings: list[str] = []
    first = f": the first: {reasons[0]}" if reasons else ""
    if errors.shape[1] == 0:
        warnings.append(f"no held-out validation: none of the {skipped} folds of "
                        f"held-in samples could be solved{first}")
        return HeldOut("none", len(errors), skipped, warnings,
                       reason="no fold of held-in samples could be solved" + first)
    if skipped:
        warnings.append(f"held-out validation: {skipped} folds of held-in samples could "
                        f"not be solved and were skipped{first}")
    found: list[HeldOutGroup] = []
    norms: list[list[float | None]] = [[] for _ in range(len(errors))]
    for name, (idx, scale, unit) in groups.items():
        ix = list(idx)
        norm = scale * np.linalg.norm(errors[:, ix], axis=1)
        var = scale**2 * np.trace(covs[:, ix][:, :, ix], axis1=1, axis2=2)
        rms = _rms(norm)
        predicted = _rms(np.sqrt(var))
        ratio = None if rms is None or not predicted else rms / predicted
        fitted = None
        if variance_factor is not None and predicted is not None and variance_factor > 0:
            # the noise model rescaled by the fit's chi2/dof: what the residuals say the noise is
            fitted = float(predicted * np.sqrt(variance_factor))
        found.append(HeldOutGroup(name, unit, rms, predicted, ratio, fitted))
        counted = int(np.isfinite(norm).sum()) * len(ix)
        if ratio is not None and ratio > warn_ratio(counted):
            warnings.append(
                f"held-out {name} error {rms:.3g} {unit} RMS is {ratio:.1f} times what the noise "
                f"model predicts ({predicted:.3g} {unit}): the model, the noise sigmas or some "
                "samples are wrong"
            )
        for i, row in enumerate(norms):
            row.append(float(norm[i]) if np.isfinite(norm[i]) else None)
    scale_unit = {k: (scale, unit) for idx, scale, unit in groups.values() for k in idx}
    per_sample = tuple(
        HeldOutSample(i, tuple(norms[i]), tuple(
            (c, float(scale_unit[k][0] * errors[i, k]) if np.isfinite(errors[i, k]) else None)
            for k, c in enumerate(components)))
        for i in range(len(errors)))
    units = tuple((c, scale_unit[k][1]) for k, c in enumerate(components))
    return HeldOut(method, len(errors), skipped, warnings, groups=tuple(found), units=units,
                   per_sample=per_sample)


ARM_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
MM, DEG = 1e3, float(np.degrees(1.0))


def arm_groups() -> dict[str, Any]:
    return {"position": ((0, 1, 2), MM, "mm"), "rotation": ((3, 4, 5), DEG, "deg")}


def arm_errors(cal: Any, calibrator: Any, q: np.ndarray, T_wt: np.ndarray, T_wb: np.ndarray,
               noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Measured minus predicted tool poses ``log(T_pred^-1 T_wt)`` (N, 6; m, rad) and their
    covariances (N, 6, 6): the samples' noise ``noise`` (N, 6) variances or (N, 6, 6)
    covariances (the chain's: tool and base) plus ``cal``'s uncertainty propagated,
    ``J P J^T`` with ``J`` the predicted pose's right perturbation per free component (frames,
    offsets and joint placements alike: ``ArmCalibrator.prediction``)."""
    T_bt, J = calibrator.prediction(cal, q)
    T_pred = T_wb @ T_bt
    e = np.array([np.asarray(lie.se3_log(lie.se3_inverse(P) @ M)).ravel()
                  for P, M in zip(T_pred, T_wt, strict=True)])
    P = np.array(cal.result.covariance, dtype=float)
    P[~np.isfinite(P)] = 0.0
    S = noise if noise.ndim == 3 else np.einsum("ni,ij->nij", noise, np.eye(6))
    return e, S + J @ P @ J.transpose(0, 2, 1)


def noise_variances(result: Any, term: str, fallback: np.ndarray) -> np.ndarray:
    """Each sample's noise variances as the solve whitened it, ``(raw / whitened)^2`` per
    component (exact for a diagonal noise model; ``fallback`` where a residual is 0), so the
    prediction follows the calibration's noise model, whatever weighting it uses."""
    r = result.residuals[term]
    with np.errstate(invalid="ignore", divide="ignore"):
        var = (np.asarray(r.raw_after) / np.asarray(r.whitened_after)) ** 2
    return np.where(np.isfinite(var) & (var > 0), var, fallback)


def validate_arm(calibrator: Any, q: np.ndarray, T_wt: np.ndarray, T_wb: np.ndarray | None,
                 cal: Any, sigma: tuple[float, float],
                 extra: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
                 cov_T_wt: np.ndarray | None = None, cov_T_wb: np.ndarray | None = None,
                 initial: Any = "closed_form",
                 ) -> HeldOut:
    """result.json's ``validation`` of an arm calibration (module docstring); ``extra``: the
    samples (q, T_wt, T_wb) of a separate recording, predicted by ``cal``; ``cov_T_wt``,
    ``cov_T_wb``: the samples' covariances the full solve was weighted with, which the held-in
    solves use too (their own fit-quality gate is off: only the held-out errors are judged);
    ``initial``: where the full solve started (``[options] start``), where the folds start
    too. The calibrator carries the full problem's priors, bounds and constraints.
    ``cal.model_error``, the unmodelled error per sample the full fit found (or was given),
    weights the held-in fits and is in each held-out sample's predicted covariance (the
    held-in fits take it as given: its estimate's own uncertainty is left out)."""
    n = len(q)
    base = np.broadcast_to(np.eye(4), (n, 4, 4)) if T_wb is None else np.asarray(T_wb)
    found = getattr(cal, "model_error", None)
    # the unmodelled error the full fit found, in every held-in fit and held-out prediction
    model_error = None if found is None else (float(found.sigma[0]), float(found.sigma[1]))
    extra_var = np.zeros(6) if found is None else np.repeat(found.sigma**2, 3)

    def fit(held_in: np.ndarray) -> Any:
        return calibrator.solve(
            q[held_in], T_wt[held_in], T_wb=base[held_in], gate="off", initial=initial,
            cov_T_wt=None if cov_T_wt is None else cov_T_wt[held_in],
            cov_T_wb=None if cov_T_wb is None or T_wb is None else cov_T_wb[held_in],
            model_error=model_error,
        )

    fallback = np.array([sigma[0] ** 2] * 3 + [sigma[1] ** 2] * 3) + extra_var
    # each sample's noise as the solve weighted it: the chain's covariance, or the sigmas,
    # with the unmodelled error (the sigmas' whitening already holds it)
    var: np.ndarray = (
        noise_variances(cal.result, "tool", fallback) if cov_T_wt is None
        else residual_covariance(base, T_wt, cov_T_wt,
                                 None if T_wb is None else cov_T_wb) + np.diag(extra_var)
    )

    def predict(fitted: Any, out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return arm_errors(fitted, calibrator, q[out], T_wt[out], base[out], var[out])

    reasons: list[str] = []
    method, errors, covs, skipped = cross_validate(n, fit, predict, reasons)
    doc = summary(method, errors, covs, skipped, arm_groups(), ARM_COMPONENTS,
                  chi2_per_dof(cal.result), reasons)
    if extra is not None:
        q2, T2, B2 = extra
        B2 = np.broadcast_to(np.eye(4), (len(q2), 4, 4)) if B2 is None else B2
        e2, c2 = arm_errors(cal, calibrator, q2, T2, B2,
                            np.broadcast_to(fallback, (len(q2), 6)))
        doc.separate_recording = summary("separate recording", e2, c2, 0, arm_groups(),
                                            ARM_COMPONENTS)
    return doc


POINT_COMPONENTS = ("x", "y", "z")


def point_errors(cal: Any, calibrator: Any, q: np.ndarray, r_w_mw: np.ndarray,
                 T_wb: np.ndarray, noise: np.ndarray, marker: np.ndarray | None = None,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Measured minus predicted marker positions in {b}, ``T_wb^-1 r_w_mw - T_ba T_ae(q)
    r_e_mk`` (N, 3; m; ``marker`` (N,) each sample's marker k, none: the one marker), and
    their covariances (N, 3, 3): the samples' noise ``noise`` (N, 3, 3) in {b} plus ``cal``'s
    uncertainty, ``J P J^T`` with, for ``x = T_ae(q) r_e_mk`` and ``T_ba exp([v; w])``,
    ``J = [C_ba, -C_ba [x]x, C_ba C_ae]`` (columns T_ba's x..rz, then the sample's marker's
    offset x, y, z; those not free left out:
    :meth:`~casadi_calib.calibrations.arm_point.PointCalibrator.point_jacobian`)."""
    inv = np.asarray(lie.se3_inverse(T_wb)).reshape(-1, 4, 4)
    p_b = np.einsum("nij,nj->ni", inv[:, :3, :3], r_w_mw) + inv[:, :3, 3]
    predicted, J, names = calibrator.prediction(cal.result, q, marker)
    e = p_b - predicted
    J = J[:, :, [names.index(label) for label in cal.result.labels]]
    P = np.array(cal.result.covariance, dtype=float)
    P[~np.isfinite(P)] = 0.0
    return e, noise + J @ P @ J.transpose(0, 2, 1)


def validate_point(calibrator: Any, q: np.ndarray, r_w_mw: np.ndarray, T_wb: np.ndarray | None,
                   cal: Any, sigma: float,
                   extra: tuple[np.ndarray, np.ndarray, np.ndarray | None, Any] | None = None,
                   cov_m: np.ndarray | None = None, cov_T_wb: np.ndarray | None = None,
                   marker: np.ndarray | None = None, extra_marker: np.ndarray | None = None,
                   ) -> HeldOut:
    """result.json's ``validation`` of a marker calibration (``measurement = "point"``): the
    held-out marker positions in mm (:func:`point_errors`), each fold solved with the full
    solve's weights (``cov_m`` (N, 3, 3) in {w}, ``cov_T_wb``; ``None``: ``sigma`` (m) per
    component), gate off; ``extra``: a separate recording's (q, r_w_mw, T_wb, cov_m or None)
    predicted by ``cal``; ``marker``, ``extra_marker``: each sample's marker (several)."""
    n = len(q)
    base = np.broadcast_to(np.eye(4), (n, 4, 4)) if T_wb is None else np.asarray(T_wb)

    def noise_in_b(B: np.ndarray, P: np.ndarray, S: np.ndarray | None,
                   S_b: np.ndarray | None) -> np.ndarray:
        if S is None:
            return np.broadcast_to(sigma**2 * np.eye(3), (len(P), 3, 3))
        inv = np.asarray(lie.se3_inverse(B)).reshape(-1, 4, 4)
        p_b = np.einsum("nij,nj->ni", inv[:, :3, :3], P) + inv[:, :3, 3]
        return point_covariance(np.asarray(B), p_b, S, S_b)

    var = noise_in_b(base, r_w_mw, cov_m, None if T_wb is None else cov_T_wb)

    def fit(held_in: np.ndarray) -> Any:
        return calibrator.solve(
            q[held_in], r_w_mw[held_in], T_wb=base[held_in], gate="off",
            cov_m=None if cov_m is None else cov_m[held_in],
            cov_T_wb=None if cov_T_wb is None or T_wb is None else cov_T_wb[held_in],
            marker=None if marker is None else marker[held_in])

    def predict(fitted: Any, out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return point_errors(fitted, calibrator, q[out], r_w_mw[out], base[out], var[out],
                            None if marker is None else marker[out])

    groups: dict[str, tuple[Sequence[int], float, str]] = {"position": ((0, 1, 2), MM, "mm")}
    reasons: list[str] = []
    method, errors, covs, skipped = cross_validate(n, fit, predict, reasons)
    doc = summary(method, errors, covs, skipped, groups, POINT_COMPONENTS,
                  chi2_per_dof(cal.result), reasons)
    if extra is not None:
        q2, P2, B2, S2 = extra
        B2 = np.broadcast_to(np.eye(4), (len(q2), 4, 4)) if B2 is None else B2
        e2, c2 = point_errors(cal, calibrator, q2, P2, B2, noise_in_b(B2, P2, S2, None),
                              extra_marker)
        doc.separate_recording = summary("separate recording", e2, c2, 0, groups,
                                         POINT_COMPONENTS)
    return doc


def generic_groups(components: Sequence[str], scale: float, unit: str, name: str,
                   ) -> dict[str, Any]:
    return {name: (tuple(range(len(components))), scale, unit)}


def leverage_covariance(sigma2: np.ndarray, n_params: int, n_in: int) -> np.ndarray:
    """The least-squares average ``S (1 + n_p / n_in)`` (module docstring); ``sigma2`` (k, m)."""
    factor = 1.0 + n_params / max(n_in, 1)
    return np.array([np.diag(s * factor) for s in sigma2])


def validate_samples(
    n: int,
    fit: Callable[[np.ndarray], Any],
    residual: Callable[[Any, np.ndarray], np.ndarray],
    sigma2: Callable[[np.ndarray], np.ndarray],
    n_params: int,
    components: Sequence[str],
    name: str,
    scale: float,
    unit: str,
    vf: float | None = None,
) -> HeldOut:
    """Cross-validation of a kind whose held-out error is ``residual(fitted, out)`` (k, m) with
    measurement variances ``sigma2(out)`` (k, m); errors reported times ``scale`` in ``unit``."""

    def predict(fitted: Any, out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return residual(fitted, out), leverage_covariance(sigma2(out), n_params, n - len(out))

    reasons: list[str] = []
    method, errors, covs, skipped = cross_validate(n, fit, predict, reasons)
    return summary(method, errors, covs, skipped, generic_groups(components, scale, unit, name),
                   components, vf, reasons)

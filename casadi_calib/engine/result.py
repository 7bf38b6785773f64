"""What a solve returns: estimates, uncertainty, residuals, solver statistics, identifiability,
and the fit-quality gate (chi-square against its 99.9 % range, :mod:`.quality`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.engine.correlation import SampleCorrelation
from casadi_calib.engine.uncertainty import Identifiability
from casadi_calib.engine.variance import ModelError

SMALL_UNITS = {"rad/(N m)": (1e6, "urad/(N m)"), "m/N": (1e6, "um/N")}
"""Units whose values are small (a joint's compliance, 1e-6-1e-4 rad/(N m)), shown scaled."""


@dataclass(frozen=True)
class BlockEstimate:
    """One block's estimate. ``std`` and ``covariance`` are of the perturbation at the estimate
    (``T = T_hat @ exp(xi)``, in m and rad): 0 for fixed components, inf where undetermined."""

    name: str
    kind: str
    value: np.ndarray
    initial: np.ndarray
    components: tuple[str, ...]
    units: tuple[str, ...]
    fixed: tuple[str, ...]
    covariance: np.ndarray
    description: dict[str, Any]

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def xyz(self) -> np.ndarray:
        """Translation (m) of an SE(3) estimate."""
        return self.value[:3, 3].copy()

    @property
    def rpy(self) -> np.ndarray:
        """Roll, pitch, yaw (rad, URDF convention) of an SE(3) or SO(3) estimate."""
        return np.asarray(self.description["rpy"])

    @property
    def quat_xyzw(self) -> np.ndarray:
        return np.asarray(self.description["quat_xyzw"])

    def perturbation(self) -> np.ndarray:
        """``xi`` (6: m, rad) with ``value = initial exp(xi)``: an SE(3) estimate's right
        perturbation from the nominal it was solved about, in its own (child) frame, the
        components ``std`` is of (``log(initial^-1 value)``)."""
        if self.kind != "se3":
            raise ValueError(f"{self.name} is not an SE(3) block")
        return np.asarray(lie.pose_error(self.initial, self.value), dtype=float).ravel()

    def std_display(self) -> list[tuple[str, float, str]]:
        """(component, std, unit) with translations in mm and rotations in degrees."""
        out = []
        for name, unit, s in zip(self.components, self.units, self.std, strict=True):
            if unit == "m":
                out.append((name, float(s) * 1e3, "mm"))
            elif unit == "rad":
                out.append((name, float(np.degrees(s)), "deg"))
            elif unit in SMALL_UNITS:
                scale, shown = SMALL_UNITS[unit]
                out.append((name, float(s) * scale, shown))
            else:
                out.append((name, float(s), unit))
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            **self.description,
            "components": list(self.components),
            "fixed": list(self.fixed),
            "std": dict(zip(self.components, _finite_or_none(self.std), strict=True)),
            "std_display": {
                n: {"value": _json_float(v), "unit": u} for n, v, u in self.std_display()
            },
            "covariance": [_finite_or_none(row) for row in self.covariance],
        }


@dataclass(frozen=True)
class TermResiduals:
    """One residual term's residuals before and after the solve, (N, size) each."""

    components: tuple[str, ...]
    raw_before: np.ndarray
    raw_after: np.ndarray
    whitened_before: np.ndarray
    whitened_after: np.ndarray
    weights: np.ndarray
    mask: np.ndarray

    def rms(self, which: str = "raw_after") -> np.ndarray:
        """Root mean square per component over the included samples."""
        values = getattr(self, which)[self.mask]
        return (
            np.sqrt(np.mean(values**2, axis=0)) if len(values) else np.full(values.shape[1], np.nan)
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "components": list(self.components),
            "samples": int(self.mask.size),
            "included": int(self.mask.sum()),
            "rms_before": dict(zip(self.components, self.rms("raw_before").tolist(), strict=True)),
            "rms_after": dict(zip(self.components, self.rms("raw_after").tolist(), strict=True)),
            "whitened_rms_after": dict(
                zip(self.components, self.rms("whitened_after").tolist(), strict=True)
            ),
            "max_whitened_norm_after": float(
                np.linalg.norm(self.whitened_after[self.mask], axis=1).max(initial=0.0)
            ),
        }


@dataclass(frozen=True)
class WorstSample:
    """One of the samples that fit worst: its term, index, whitened norm (sigmas) and raw
    residual per component (in the residual's units, ``units``; "" where undeclared)."""

    term: str
    index: int
    whitened_norm: float
    residual: tuple[tuple[str, float], ...]
    units: tuple[str, ...]

    def describe(self) -> str:
        parts = ", ".join(
            _display(name, value, unit)
            for (name, value), unit in zip(self.residual, self.units, strict=True)
        )
        return f"{self.term} sample {self.index} ({self.whitened_norm:.1f} sigma: {parts})"

    def as_dict(self) -> dict[str, Any]:
        return {
            "term": self.term,
            "index": self.index,
            "whitened_norm": self.whitened_norm,
            "residual": dict(self.residual),
            "units": list(self.units),
        }


def _display(name: str, value: float, unit: str) -> str:
    if unit == "m":
        return f"{name} {value * 1e3:+.3g} mm"
    if unit == "rad":
        return f"{name} {np.degrees(value):+.3g} deg"
    return f"{name} {value:+.3g}{' ' + unit if unit else ''}"


@dataclass(frozen=True)
class Result:
    """The outcome of a converged solve (a solve that does not converge raises SolveFailed).

    ``solver_status`` is IPOPT's return status. The fit-quality gate (:mod:`.quality`): ``chi2``
    the sum of squared whitened residuals and prior residuals at the solution (robust losses:
    of the samples kept, see :func:`.quality.assess`), ``degrees_of_freedom`` (``dof``) the
    residuals counted less the directions fitted, ``chi2_range`` its two-sided 99.9 % range
    (None when dof <= 0 or the gate is off): chi-square(dof)'s for known noise, else that of
    ``dof F(dof / kappa, nu)`` with ``gate_noise_dof`` (nu: the degrees of freedom of noise
    estimated from the data) and ``gate_correlation`` (kappa), and ``status`` "suspect" outside
    it, else "ok";
    ``worst_samples`` the largest whitened residuals, ``outliers`` the samples a robust loss's
    gate left out, ``weak`` the components whose 1-sigma exceeds the threshold asked for, and
    ``messages`` the warnings issued."""

    blocks: dict[str, BlockEstimate]
    labels: tuple[str, ...]
    covariance: np.ndarray
    residuals: dict[str, TermResiduals]
    cost_initial: float
    cost: float
    degrees_of_freedom: int
    iterations: int
    solve_time: float
    solver_status: str
    identifiability: Identifiability
    stats: dict[str, Any] = field(repr=False, default_factory=dict)
    chi2: float = float("nan")
    chi2_range: tuple[float, float] | None = None
    status: str = "ok"
    worst_samples: tuple[WorstSample, ...] = ()
    outliers: int = 0
    weak: tuple[str, ...] = ()
    messages: tuple[str, ...] = ()
    information: np.ndarray | None = field(default=None, repr=False)
    """The data's Gauss-Newton information ``J^T W J`` at the solution (free components, in the
    order of ``labels``; priors not included), for :meth:`with_systematic`."""
    gate_noise_dof: float = float("inf")
    gate_correlation: float = 1.0
    prior_only: tuple[str, ...] = ()
    """The directions only a prior determines (priors not marked intended), described."""
    model_error: dict[str, ModelError] = field(default_factory=dict)
    """Per term with an unmodelled error in its samples' covariance, its
    :class:`~casadi_calib.engine.variance.ModelError` (estimated or given)."""
    correlation: dict[str, SampleCorrelation] = field(default_factory=dict)
    """Per term whose samples have stamps, the autocorrelation of its whitened residuals
    (:class:`~casadi_calib.engine.correlation.SampleCorrelation`: ``g``, ``kappa``, the lag
    window), by which the covariance allows for noise correlated in time."""
    variance_factors: np.ndarray | None = field(default=None, repr=False)
    """Per free component the factor its variance was multiplied by after the solve
    (:meth:`with_variance_factors`; None: none): the covariance is then not the inverse of
    the fit's Gauss-Newton matrix, which :attr:`fit_covariance` still is."""
    responses_from: np.ndarray | None = field(default=None, repr=False)
    """The fit's own covariance (:attr:`fit_covariance`) when the first error it was not
    fitted to was added (:meth:`with_response`; None: none added): the gain ``P H`` of a
    later :meth:`with_systematic` is the fit's, not widened by the errors added before it."""

    def with_systematic(self, E: np.ndarray, S: np.ndarray) -> Result:
        """This result with the covariance of a systematic error added: an error ``d`` common to
        every sample (``Cov(d) = S``, k x k) that shifts the residuals as the parameters moving
        by ``E d`` would (``E``: len(labels) x k). The constrained least squares answers with
        ``dx = P H E d`` (``P`` the covariance, ``H`` the data's information), so the
        covariance becomes ``P + (P H E) S (P H E)^T``. E.g. a zero pose's error, which every
        base pose carries, into the arm's T_ba."""
        return self.with_response(self.systematic_gain(E), S)

    def systematic_gain(self, E: np.ndarray) -> np.ndarray:
        """``K = P H E`` (len(labels) x k) of :meth:`with_systematic`: how the estimates
        answer a systematic error ``d`` that shifts the residuals as ``E d`` would; zero rows
        for the components without a finite variance."""
        if self.information is None:
            raise ValueError("this result keeps no information matrix")
        P = self.fit_covariance  # the least squares' own gain, not a widened sigma's
        finite = np.all(np.isfinite(P), axis=1)
        K = np.zeros((len(P), np.shape(E)[1]))
        K[finite] = P[np.ix_(finite, finite)] @ self.information[finite] @ np.asarray(E)
        return K

    def with_response(self, K: np.ndarray, S: np.ndarray) -> Result:
        """This result with the covariance ``K S K^T`` added: the estimates answer an error
        ``d`` (``Cov(d) = S``, k x k) they were not fitted to by moving ``K d`` (``K``:
        len(labels) x k), e.g. ``dx*/d tau`` of a clock offset estimated beside the fit
        (:mod:`casadi_calib.calibrations.clock`). Infinite variances stay infinite."""
        P = np.asarray(self.covariance, dtype=float)
        K = np.asarray(K, dtype=float).reshape(len(P), -1)
        extra = K @ np.asarray(S, dtype=float).reshape(K.shape[1], K.shape[1]) @ K.T
        fit = self.fit_covariance
        return replace(self._with_covariance(P + np.where(np.isfinite(P), extra, 0.0)),
                       responses_from=fit)

    def with_variance_factors(self, f: np.ndarray) -> Result:
        """This result with each free component's variance multiplied by ``f`` (len(labels),
        >= 1) and the correlations kept: the covariance ``D P D``, ``D = diag(sqrt(f))``
        (e.g. :func:`~casadi_calib.engine.variance.inflation`, an estimated noise variance's
        own uncertainty). Infinite variances stay infinite."""
        P = np.asarray(self.covariance, dtype=float)
        f = np.asarray(f, dtype=float).reshape(len(P))
        root = np.sqrt(f)
        scaled = root[:, None] * np.where(np.isfinite(P), P, 0.0) * root[None, :]
        total = f if self.variance_factors is None else self.variance_factors * f
        return replace(self._with_covariance(np.where(np.isfinite(P), scaled, P)),
                       variance_factors=total)

    @property
    def fit_covariance(self) -> np.ndarray:
        """The covariance without :attr:`variance_factors`: the inverse of the fit's
        Gauss-Newton matrix (priors, constraints, sandwich as solved), what a score test or a
        least-squares gain ``P H`` needs (the widened 1-sigma are for reporting); without the
        errors :meth:`with_response` added (:attr:`responses_from`)."""
        if self.responses_from is not None:
            return self.responses_from
        P = np.asarray(self.covariance, dtype=float)
        if self.variance_factors is None:
            return P
        root = np.sqrt(self.variance_factors)
        return np.where(np.isfinite(P), P / np.outer(root, root), P)

    def _with_covariance(self, covariance: np.ndarray) -> Result:
        """This result with ``covariance`` (of the free components) in place of its own, in
        the blocks' covariances too."""
        blocks = {}
        for name, b in self.blocks.items():
            rows = [self.labels.index(f"{name}.{c}") if f"{name}.{c}" in self.labels else -1
                    for c in b.components]
            cov = np.array(b.covariance, dtype=float)
            for a, ra in enumerate(rows):
                for c, rc in enumerate(rows):
                    if ra >= 0 and rc >= 0:
                        cov[a, c] = covariance[ra, rc]
            blocks[name] = replace(b, covariance=cov)
        return replace(self, covariance=covariance, blocks=blocks)

    @property
    def weakness(self) -> tuple[str, ...]:
        """What makes this result weak though its fit is not in doubt: each component above its
        weak threshold (:attr:`weak`) and each direction only a prior determines, named."""
        return (*self.weak, *(f"only a prior determines {d}" for d in self.prior_only))

    def __getitem__(self, name: str) -> BlockEstimate:
        return self.blocks[name]

    @property
    def values(self) -> dict[str, np.ndarray]:
        """The estimates by block name: pass as ``nominal=`` to re-solve from here."""
        return {name: b.value for name, b in self.blocks.items()}

    @property
    def dof(self) -> int:
        return self.degrees_of_freedom

    @property
    def variance_factor(self) -> float:
        """``2 cost / dof``: about 1 when the noise model matches the residuals."""
        return 2 * self.cost / self.degrees_of_freedom if self.degrees_of_freedom > 0 else np.nan

    @property
    def chi2_per_dof(self) -> float:
        return self.chi2 / self.degrees_of_freedom if self.degrees_of_freedom > 0 else np.nan

    @property
    def scaled_std(self) -> dict[str, np.ndarray]:
        """Per block ``std * sqrt(chi2 / dof)``: the 1-sigma with the noise scaled to what the
        residuals show, for noise given by hand (a known shape, an unknown scale). With noise
        estimated from the data, ``std`` already carries that estimate's scale; this replaces it
        by the fit's own (known to ``sqrt(1 / (2 dof))`` relative, against the estimate's
        ``sqrt(1 / (2 nu))``), and ``chi2 / dof`` averages ``nu / (nu - 2)``, not 1."""
        factor = np.sqrt(self.chi2_per_dof) if self.degrees_of_freedom > 0 else np.nan
        return {name: b.std * factor for name, b in self.blocks.items()}

    def summary(self) -> str:
        """A short human-readable table of estimates and standard deviations."""
        interval = (
            "not checked"
            if self.chi2_range is None
            else f"99.9 % range [{self.chi2_range[0]:.4g}, {self.chi2_range[1]:.4g}]"
            + describe_range(self.gate_noise_dof, self.gate_correlation)
        )
        lines = [
            f"status {self.status} ({self.solver_status}), {self.iterations} iterations, "
            f"{self.solve_time:.3f} s, cost {self.cost_initial:.6g} -> {self.cost:.6g}",
            f"chi2 {self.chi2:.6g} for {self.degrees_of_freedom} dof (chi2/dof "
            f"{self.chi2_per_dof:.3f}, {interval})",
        ]
        for name, m in self.model_error.items():
            lines.append(f"{name}: {m.describe()}")
        for b in self.blocks.values():
            if b.kind == "se3":
                xyz = ", ".join(f"{v:+.5f}" for v in b.xyz)
                rpy = ", ".join(f"{np.degrees(v):+.4f}" for v in b.rpy)
                lines.append(f"{b.name}: xyz [{xyz}] m, rpy [{rpy}] deg")
            elif b.kind == "so3":
                rpy = ", ".join(f"{np.degrees(v):+.4f}" for v in b.rpy)
                lines.append(f"{b.name}: rpy [{rpy}] deg")
            else:
                vals = ", ".join(
                    f"{n}={v:+.6g}" for n, v in zip(b.components, b.value.ravel(), strict=True)
                )
                lines.append(f"{b.name}: {vals}")
            stds = ", ".join(f"{n} {s:.3g} {u}" for n, s, u in b.std_display() if n not in b.fixed)
            lines.append(f"    1-sigma: {stds or 'all fixed'}")
        shown = set(self.messages)
        for message in self.messages:
            lines.append(f"warning: {message}")
        for message in self.identifiability.messages():
            if not any(message in m for m in shown):
                lines.append(f"note: {message}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        factor = self.chi2_per_dof
        return {
            "status": self.status,
            "solver_status": self.solver_status,
            "chi2": _json_float(self.chi2),
            "chi2_range": None if self.chi2_range is None else list(self.chi2_range),
            "chi2_range_noise_dof": _json_float(self.gate_noise_dof),
            "chi2_range_correlation": self.gate_correlation,
            "chi2_per_dof": _json_float(factor),
            "worst_samples": [w.as_dict() for w in self.worst_samples],
            "outliers": self.outliers,
            "weak": list(self.weak),
            "prior_only": list(self.prior_only),
            "messages": list(self.messages),
            "scaled_std": {
                name: dict(zip(b.components, _finite_or_none(s), strict=True))
                for (name, b), s in zip(self.blocks.items(), self.scaled_std.values(), strict=True)
            },
            "iterations": self.iterations,
            "solve_time_s": self.solve_time,
            "cost_initial": self.cost_initial,
            "cost": self.cost,
            "degrees_of_freedom": self.degrees_of_freedom,
            "variance_factor": _json_float(self.variance_factor),
            "blocks": {name: b.as_dict() for name, b in self.blocks.items()},
            "labels": list(self.labels),
            "residuals": {name: r.as_dict() for name, r in self.residuals.items()},
            "identifiability": self.identifiability.as_dict(),
            **({"model_error": {name: m.as_dict() for name, m in self.model_error.items()}}
               if self.model_error else {}),
            **({"correlation": {name: c.summary() for name, c in self.correlation.items()}}
               if self.correlation else {}),
        }


def describe_range(noise_dof: float, correlation: float) -> str:
    """What the range is of, for messages: ``""`` for chi-square(dof)."""
    parts = []
    if np.isfinite(noise_dof):
        parts.append(f"the noise estimated with {noise_dof:.4g} degrees of freedom")
    if correlation != 1.0:
        parts.append(f"serially correlated samples (kappa {correlation:.3g})")
    return f" (range for {' and '.join(parts)})" if parts else ""


def _json_float(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _finite_or_none(values: np.ndarray) -> list[float | None]:
    return [_json_float(float(v)) for v in np.asarray(values).ravel()]

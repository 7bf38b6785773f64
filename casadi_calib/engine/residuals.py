"""Residual terms: a one-sample CasADi expression, its noise model and an optional robust loss.

A calibration states, for ONE sample, ``r = h(values, data)`` (the raw residual, in its own units)
and the sample's noise: ``r ~ N(0, Sigma)``. The engine whitens it, ``e = W r`` with
``W^T W = Sigma^-1`` (``W = diag(1 / sigma)`` for independent components), maps it over the
samples with ``casadi.Function.map`` and minimises ``1/2 sum_i rho(|e_i|^2)``.

Robust losses ``rho(s)`` of the squared whitened norm ``s`` (``c`` is the scale, in sigmas):

- squared (default): ``rho(s) = s``;
- Huber: ``rho(s) = s`` for ``s <= c^2``, else ``2 c sqrt(s) - c^2``;
- Cauchy: ``rho(s) = c^2 log(1 + s / c^2)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.engine.parameters import sqrt_information
from casadi_calib.errors import InputError
from casadi_calib.lie import all_finite

ResidualFunction = Callable[[Mapping[str, Any], Any], Any]
"""``h(values, sample) -> r``: block values by name (CasADi SX) and one sample's data vector."""


@dataclass(frozen=True)
class Noise:
    """Noise of one sample's raw residual: ``sigma`` per component, or a full ``covariance``."""

    sigma: Sequence[float] | np.ndarray | None = None
    covariance: np.ndarray | None = None

    def sqrt_information(self, size: int, what: str) -> np.ndarray:
        """The whitening matrix ``W`` (size x size) with ``W^T W = Sigma^-1``."""
        if (self.sigma is None) == (self.covariance is None):
            raise InputError(f"{what}: the noise needs exactly one of sigma, covariance")
        if self.sigma is not None:
            sigma = np.asarray(self.sigma, dtype=float).ravel()
            if sigma.size == 1:
                sigma = np.full(size, float(sigma[0]))
            if sigma.size != size:
                raise InputError(
                    f"{what}: noise sigma has {sigma.size} entries, the residual has {size}"
                )
            if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
                raise InputError(f"{what}: noise sigma must be finite and > 0, got {sigma}")
            return np.diag(1.0 / sigma)
        cov = np.asarray(self.covariance, dtype=float)
        if cov.shape != (size, size):
            raise InputError(
                f"{what}: noise covariance has shape {cov.shape}, expected ({size}, {size})"
            )
        return sqrt_information(cov, f"{what}: noise covariance")


@dataclass(frozen=True)
class Loss:
    """A robust loss ``rho`` of the squared whitened residual norm; ``scale`` in sigmas."""

    kind: str = "squared"
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("squared", "huber", "cauchy"):
            raise InputError(f"unknown loss {self.kind!r}; use 'squared', 'huber' or 'cauchy'")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"loss scale must be finite and > 0, got {self.scale}")

    def rho(self, s: Any) -> Any:
        """``rho(s)``."""
        c2 = self.scale**2
        if self.kind == "huber":
            inside = s <= c2
            root = ca.sqrt(ca.if_else(inside, c2, s))
            return ca.if_else(inside, s, 2 * self.scale * root - c2)
        if self.kind == "cauchy":
            return c2 * ca.log1p(s / c2)
        return s

    def weight(self, s: Any) -> Any:
        """``rho'(s)``: the weight of the sample in the Gauss-Newton normal equations."""
        c2 = self.scale**2
        if self.kind == "huber":
            inside = s <= c2
            return ca.if_else(inside, 1.0, self.scale / ca.sqrt(ca.if_else(inside, c2, s)))
        if self.kind == "cauchy":
            return 1.0 / (1.0 + s / c2)
        return ca.DM(1.0) if isinstance(s, ca.DM) else 1.0 + 0 * s

    def curvature(self, s: Any) -> Any:
        """``rho''(s)``: with the weight, the robust loss's own Hessian ``rho' J^T J +
        2 rho'' (J^T e)(J^T e)^T`` of ``rho(|e|^2) / 2`` (Gauss-Newton in e), for the sandwich
        covariance (:mod:`~casadi_calib.engine.uncertainty`). Huber: 0 inside,
        ``-c / (2 s^1.5)`` outside; Cauchy: ``-1 / (c^2 (1 + s / c^2)^2)``."""
        c2 = self.scale**2
        if self.kind == "huber":
            inside = s <= c2
            return ca.if_else(inside, 0.0, -self.scale / (2 * ca.if_else(inside, c2, s) ** 1.5))
        if self.kind == "cauchy":
            return -1.0 / (c2 * (1.0 + s / c2) ** 2)
        return 0 * s


def huber(scale: float = 1.345) -> Loss:
    """Huber loss of the whitened residual's norm ``|e|``; the default scale gives 95 %
    efficiency on Gaussian data for a scalar residual (about 90 % for a 6-vector, whose norm
    is mostly above 1.345: most clean samples are then down-weighted a little)."""
    return Loss("huber", scale)


def cauchy(scale: float = 2.385) -> Loss:
    """Cauchy loss; the default scale gives 95% efficiency on Gaussian data."""
    return Loss("cauchy", scale)


@dataclass(frozen=True)
class Residual:
    """One residual term of a calibration.

    ``function(values, sample)`` returns the raw residual ``r`` (``size`` components) of one sample
    whose data is the vector ``sample`` (``data_size`` numbers); ``blocks`` names the parameter
    blocks it reads. ``noise`` is the default noise model; per-sample noise can be given with the
    data. ``components`` names the residual's components for reports, ``units`` gives their
    units ("m", "rad", "N", ...; reports show mm and degrees).

    ``ideal(values, sample)``, optional, returns the sample with its measured parts replaced by
    what the model predicts at ``values`` (same size as the sample). The engine then decides
    identifiability on these noise-free samples: where a measurement enters the regressor (a
    force rotated by the estimated rotation, a measured pose multiplied into the chain), its
    noise alone would otherwise seem to determine directions the data cannot determine.

    ``jacobian(values, sample)``, optional, returns ``dr/d delta`` in closed form: the raw
    residual's derivative with respect to the tangent perturbations of ``blocks`` (in their
    order, each on its block's side, SO(3) blocks with all three axes) at ``values``; size
    ``size x`` their total tangent dimension. Without it the engine differentiates ``function``;
    with it the compiled code is shorter (for a pose error: ``-Jl^-1(e)`` times adjoints).

    ``prepare(sample)``, optional, maps a sample (``data_size`` numbers) to the vector that
    ``function``, ``jacobian`` and ``ideal`` then receive instead (and ``ideal`` returns). It
    depends on the data only, so the engine evaluates it once per solve rather than once per
    iteration: the forward kinematics of measured joint angles, a product of measured poses.

    ``summary(sample, prepared)``, optional (with ``prepare``), returns numbers of one sample
    that the engine sums over the term's samples in the same pass that prepares them (the
    padding excluded): statistics and checks of the data at no pass of their own (the arm's
    closed-form start and its pose checks). The sums are
    :attr:`~casadi_calib.engine.evaluation.TermArrays.summary`."""

    name: str
    blocks: tuple[str, ...]
    data_size: int
    size: int
    function: ResidualFunction
    noise: Noise
    loss: Loss = Loss()
    components: tuple[str, ...] | None = None
    ideal: ResidualFunction | None = None
    jacobian: ResidualFunction | None = None
    prepare: Callable[[Any], Any] | None = None
    units: tuple[str, ...] | None = None
    summary: Callable[[Any, Any], Any] | None = None

    def __post_init__(self) -> None:
        if self.size < 1 or self.data_size < 0:
            raise InputError(f"residual {self.name}: size must be >= 1 and data_size >= 0")
        if self.components is not None and len(self.components) != self.size:
            raise InputError(
                f"residual {self.name}: {len(self.components)} component names for a residual of "
                f"size {self.size}"
            )
        if self.units is not None and len(self.units) != self.size:
            raise InputError(
                f"residual {self.name}: {len(self.units)} units for a residual of size {self.size}"
            )
        if self.summary is not None and self.prepare is None:
            raise InputError(f"residual {self.name}: a summary needs prepare")
        self.noise.sqrt_information(self.size, f"residual {self.name}")

    @property
    def component_names(self) -> tuple[str, ...]:
        return self.components or tuple(str(i) for i in range(self.size))


@dataclass
class Observations:
    """The samples of one residual term: ``data`` (N, data_size), and optionally per-sample
    noise (``sigma`` (N, size) or ``covariance`` (N, size, size)), an inclusion ``mask`` (N,)
    and ``stamps`` (N,) (s, increasing): given, the samples' noise is taken as correlated in
    time and the covariance and the gate allow for it (:mod:`.correlation`).

    What the fit-quality gate (:mod:`~casadi_calib.engine.quality`) needs to know of the noise:

    - ``noise_dof``: the degrees of freedom ``nu`` of the variance the noise (given or
      default) was estimated with, ``Var(s^2) / sigma^4 = 2 / nu`` (e.g. the static windows'
      pooled per-message covariance, :attr:`casadi_calib.io.noise.NoiseEstimate.dof`); ``inf``
      (the default) for noise known exactly, given by hand or by a sensor's data sheet.
    - ``noise_source``: terms whose noise comes from ONE estimate (the same windows) share it:
      their scale errors are the same, not independent (``""``: all unlabelled terms with a
      finite ``noise_dof`` are taken as one source, the conservative choice).
    - ``correlation``: ``kappa = Var(chi2_term) / (2 m)`` of its m whitened components, 1 for
      independent samples; ``1 + 2 sum_k rho_k^2`` for samples serially correlated with
      autocorrelation ``rho_k`` (k samples apart)."""

    data: np.ndarray
    sigma: np.ndarray | None = None
    covariance: np.ndarray | None = None
    mask: np.ndarray | None = None
    noise_dof: float = math.inf
    noise_source: str = ""
    correlation: float = 1.0
    stamps: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (self.noise_dof > 0):  # inf allowed, NaN refused
            raise InputError(f"noise_dof must be > 0 (inf: the noise is known), "
                             f"got {self.noise_dof}")
        if not (math.isfinite(self.correlation) and self.correlation >= 1.0):
            raise InputError(f"correlation (kappa = 1 + 2 sum rho_k^2) must be finite and >= 1, "
                             f"got {self.correlation}")

    def whitening(self, residual: Residual) -> np.ndarray:
        """Per-sample whitening matrices, (N, size, size)."""
        n, m = self.data.shape[0], residual.size
        what = f"residual {residual.name}"
        if self.sigma is not None and self.covariance is not None:
            raise InputError(f"{what}: give per-sample sigma or covariance, not both")
        if self.sigma is not None:
            sigma = np.asarray(self.sigma, dtype=float)
            if sigma.shape != (n, m):
                raise InputError(
                    f"{what}: per-sample sigma has shape {sigma.shape}, expected ({n}, {m})"
                )
            bad = np.argwhere(~(np.isfinite(sigma) & (sigma > 0)))
            if bad.size:
                i, j = bad[0]
                raise InputError(f"{what}: sample {i}: sigma[{j}] = {sigma[i, j]} must be > 0")
            return np.einsum("ij,jk->ijk", 1.0 / sigma, np.eye(m))
        if self.covariance is not None:
            cov = np.asarray(self.covariance, dtype=float)
            if cov.shape != (n, m, m):
                raise InputError(
                    f"{what}: per-sample covariance has shape {cov.shape}, expected ({n}, {m}, {m})"
                )
            return sqrt_information(cov, what)
        W = residual.noise.sqrt_information(m, what)
        return np.broadcast_to(W, (n, m, m))

    def included(self) -> np.ndarray:
        n = self.data.shape[0]
        if self.mask is None:
            return np.ones(n, dtype=bool)
        mask = np.asarray(self.mask, dtype=bool).ravel()
        if mask.size != n:
            raise InputError(f"mask has {mask.size} entries for {n} samples")
        return mask


def as_observations(residual: Residual, data: Any) -> Observations:
    """Check one term's samples: shape, finiteness; returns them as :class:`Observations`."""
    obs = data if isinstance(data, Observations) else Observations(np.asarray(data, dtype=float))
    arr = np.asarray(obs.data, dtype=float)
    if arr.ndim == 1 and residual.data_size == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != residual.data_size:
        raise InputError(
            f"residual {residual.name}: data has shape {arr.shape}, expected (N, "
            f"{residual.data_size})"
        )
    if not all_finite(arr):  # the position of the first bad value only when there is one
        i, j = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(
            f"residual {residual.name}: sample {i} has a non-finite value ({arr[i, j]}) in "
            f"column {j}"
        )
    stamps = None
    if obs.stamps is not None:
        stamps = np.asarray(obs.stamps, dtype=float).ravel()
        if stamps.size != arr.shape[0] or not np.all(np.isfinite(stamps)):
            raise InputError(
                f"residual {residual.name}: stamps must be {arr.shape[0]} finite times (s), "
                f"got {stamps.size}"
            )
        if np.any(np.diff(stamps) <= 0):
            raise InputError(f"residual {residual.name}: stamps must increase")
    return Observations(arr, obs.sigma, obs.covariance, obs.mask, obs.noise_dof,
                        obs.noise_source, obs.correlation, stamps)

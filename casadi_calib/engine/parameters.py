"""Parameter blocks on manifolds, with a nominal value and a local perturbation.

A block's value is its nominal value moved by a small perturbation ``xi`` in its tangent space:

- :class:`SE3Block`: ``T = T_nominal @ exp(xi)``, ``xi = [v; w]`` (m, rad), components
  ``x, y, z, rx, ry, rz``: translation and rotation along the axes of the block's own frame
  (right perturbation; ``side="left"`` gives ``T = exp(xi) @ T_nominal``, axes of the parent).
- :class:`SO3Block`: ``C = C_nominal @ exp(w)`` (or ``exp(w) @ C_nominal`` with
  ``side="left"``), optionally restricted to a subset of the axes ``rx, ry, rz``.
- :class:`VectorBlock`: ``p = p_nominal + xi`` in R^n.

Per block, components can be held fixed (their perturbation stays 0), bounded (box bounds on the
perturbation, in m or rad from the nominal value) and given a Gaussian prior
``log(mean^-1 value) ~ N(0, Sigma)`` (for vectors ``value - mean ~ N(0, Sigma)``).
The nominal value enters the optimisation problem as a parameter, so a solve can be re-centred
(``T_nominal <- T_nominal @ exp(xi*)``) without rebuilding anything.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.errors import InputError

Bounds = Mapping[str, float] | Sequence[float] | None


@dataclass(frozen=True)
class Prior:
    """Gaussian prior on a block: ``log(mean^-1 value) ~ N(0, covariance)``.

    ``mean`` defaults to the block's nominal value; give either ``sigma`` (one standard deviation
    per free-able component, m or rad; ``inf`` leaves a component without prior) or a full
    ``covariance`` in the block's tangent coordinates.

    A direction the data leave to the prior is a warning after the solve (the data do not
    check it); ``intended=True`` says the prior is there on purpose for such directions (a
    datasheet value, a gauge), and silences it. ``mark`` is how the warning tells its reader to
    do so: the caller's own words for it (a problem file names its key,
    ``set [parameters.T_et] prior_intended = true``); None for a prior its user cannot mark
    (one a calibration sets itself), of which the warning says only to record data."""

    sigma: Sequence[float] | np.ndarray | None = None
    covariance: np.ndarray | None = None
    mean: np.ndarray | None = None
    intended: bool = False
    mark: str | None = "mark the prior Prior(..., intended=True)"


class Block:
    """Common machinery of a parameter block; subclasses say how values are built."""

    kind: str = ""
    names: tuple[str, ...] = ()
    units: tuple[str, ...] = ()

    def __init__(
        self,
        name: str,
        nominal: Any,
        *,
        fixed: Sequence[str] = (),
        lower: Bounds = None,
        upper: Bounds = None,
        prior: Prior | None = None,
    ) -> None:
        if not name or not name.replace("_", "").isalnum():
            raise InputError(f"parameter block name {name!r} must be a non-empty identifier")
        self.name = name
        self.nominal = self._check_value(nominal, "nominal value")
        unknown = [c for c in fixed if c not in self.names]
        if unknown:
            raise InputError(
                f"block {name}: unknown fixed component(s) {unknown}; components are "
                f"{list(self.names)}"
            )
        self.fixed = tuple(c for c in self.names if c in fixed)
        self.lower = self._bounds(lower, -np.inf, "lower")
        self.upper = self._bounds(upper, np.inf, "upper")
        bad = [self.names[i] for i in np.flatnonzero(self.lower > self.upper)]
        if bad:
            raise InputError(f"block {name}: lower bound above upper bound for {bad}")
        self.prior = prior
        self.prior_mean, self.prior_sqrt_info = self._prior(prior)

    @property
    def dim(self) -> int:
        """Number of perturbation components (free and fixed)."""
        return len(self.names)

    @property
    def free(self) -> tuple[int, ...]:
        """Indices of the components that are optimised."""
        return tuple(i for i, c in enumerate(self.names) if c not in self.fixed)

    @property
    def nominal_size(self) -> int:
        return int(np.asarray(self.nominal).size)

    def flatten(self, value: Any) -> np.ndarray:
        """Numeric value -> the flat vector that carries it as an NLP parameter."""
        return np.asarray(self._check_value(value, "value"), dtype=float).ravel(order="F")

    def unflatten(self, flat: Any) -> Any:
        """Inverse of :meth:`flatten` on CasADi symbols."""
        shape = np.asarray(self.nominal).shape
        return ca.reshape(flat, shape[0], shape[1] if len(shape) == 2 else 1)

    def value(self, nominal: Any, xi: Any) -> Any:
        """Value at perturbation ``xi`` (all ``dim`` components) of ``nominal``."""
        raise NotImplementedError

    def local(self, nominal: Any, value: Any) -> Any:
        """Perturbation ``xi`` with ``value(nominal, xi) = value`` (inverse of :meth:`value`)."""
        raise NotImplementedError

    @property
    def tangent_dim(self) -> int:
        """Dimension of the manifold's tangent space (3 for SO(3) even when restricted)."""
        return self.dim

    def step(self, value: Any, delta: Any) -> Any:
        """``value`` moved by a full tangent vector ``delta``, on the block's side."""
        return self.value(value, delta)

    def step_log(self, value: Any, moved: Any) -> Any:
        """Inverse of :meth:`step`: the full tangent vector from ``value`` to ``moved``."""
        return self.local(value, moved)

    def retract(self, nominal: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """Numeric :meth:`value`: the expression of :meth:`value` with ``nominal`` as constants
        (CasADi folds them), evaluated at ``xi``."""
        xs, step = self._symbolic_step
        f = ca.Function("retract", [xs], [self.combine(ca.DM(nominal), xs, step)])
        return np.asarray(f(np.asarray(xi, dtype=float))).reshape(np.asarray(nominal).shape)

    def step_expression(self, xi: Any) -> Any:
        """The part of :meth:`value` that depends on ``xi`` only (an exponential map), or None:
        built once per block for :meth:`retract` (its symbolic construction costs more than the
        evaluation)."""
        return None

    def combine(self, nominal: Any, xi: Any, step: Any) -> Any:
        """:meth:`value` from ``nominal``, ``xi`` and ``step = step_expression(xi)``."""
        return self.value(nominal, xi)

    @functools.cached_property
    def _symbolic_step(self) -> tuple[Any, Any]:
        xs = ca.SX.sym("xi", self.dim)
        return xs, self.step_expression(xs)

    def describe(self, value: np.ndarray) -> dict[str, Any]:
        """Plain-data description of a value, for results and output files."""
        return {"value": np.asarray(value).tolist()}

    def _check_value(self, value: Any, what: str) -> np.ndarray:
        raise NotImplementedError

    def _bounds(self, bounds: Bounds, default: float, what: str) -> np.ndarray:
        out = np.full(self.dim, default)
        if bounds is None:
            return out
        if isinstance(bounds, Mapping):
            for key, val in bounds.items():
                if key not in self.names:
                    raise InputError(
                        f"block {self.name}: {what} bound on unknown component {key!r}; "
                        f"components are {list(self.names)}"
                    )
                out[self.names.index(key)] = float(val)
        else:
            arr = np.asarray(bounds, dtype=float).ravel()
            if arr.size != self.dim:
                raise InputError(
                    f"block {self.name}: {what} bounds have {arr.size} entries, expected {self.dim}"
                )
            out = arr
        if np.any(np.isnan(out)):
            raise InputError(f"block {self.name}: {what} bounds contain nan")
        return out

    def _prior(self, prior: Prior | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Mean value and square-root information matrix ``L^-1`` (``Sigma = L L^T``)."""
        if prior is None:
            return None, None
        mean = self.nominal if prior.mean is None else self._check_value(prior.mean, "prior mean")
        if (prior.sigma is None) == (prior.covariance is None):
            raise InputError(f"block {self.name}: a prior needs exactly one of sigma, covariance")
        if prior.sigma is not None:
            sigma = np.asarray(prior.sigma, dtype=float).ravel()
            if sigma.size != self.dim:
                raise InputError(
                    f"block {self.name}: prior sigma has {sigma.size} entries, expected "
                    f"{self.dim} ({', '.join(self.names)})"
                )
            if np.any(~(sigma > 0)):
                raise InputError(f"block {self.name}: prior sigma must be > 0, got {sigma}")
            return mean, np.diag(1.0 / sigma)
        cov = np.asarray(prior.covariance, dtype=float)
        if cov.shape != (self.dim, self.dim):
            raise InputError(
                f"block {self.name}: prior covariance has shape {cov.shape}, expected "
                f"({self.dim}, {self.dim})"
            )
        return mean, sqrt_information(cov, f"block {self.name}: prior covariance")


def sqrt_information(cov: np.ndarray, what: str) -> np.ndarray:
    """``W`` with ``W^T W = cov^-1``: the inverse of the Cholesky factor ``L`` (``cov = L L^T``).

    ``cov`` is one matrix (m, m) or a stack (N, m, m), factored in one call (LAPACK per matrix,
    so each ``W`` is the one the matrix alone gives); a bad matrix of a stack is named
    ``"<what>: sample i"``."""
    cov = np.asarray(cov, dtype=float)
    stack = cov if cov.ndim == 3 else cov[None]
    finite = np.isfinite(stack).all(axis=(1, 2))
    swapped = np.swapaxes(stack, 1, 2)
    with np.errstate(invalid="ignore"):
        symmetric = (np.abs(stack - swapped) <= 1e-10 * np.abs(swapped)).all(axis=(1, 2))
    bad = np.flatnonzero(~(finite & symmetric))
    if bad.size:
        raise InputError(f"{_which(what, cov.ndim, int(bad[0]))} must be finite and symmetric")
    try:
        L = np.linalg.cholesky(stack)
    except np.linalg.LinAlgError:
        for i, c in enumerate(stack):
            try:
                np.linalg.cholesky(c)
            except np.linalg.LinAlgError as err:
                raise InputError(f"{_which(what, cov.ndim, i)} is not positive definite") from err
        raise
    W = np.linalg.inv(L)
    return W if cov.ndim == 3 else W[0]


def _which(what: str, ndim: int, i: int) -> str:
    return f"{what}: sample {i} covariance" if ndim == 3 else what


_SE3_NAMES = ("x", "y", "z", "rx", "ry", "rz")


def _checked_side(name: str, side: str) -> str:
    if side not in ("right", "left"):
        raise InputError(f"block {name}: side must be 'right' or 'left', got {side!r}")
    return side


def _perturb(side: str, nominal: Any, step: Any) -> Any:
    """``nominal @ step`` (right perturbation) or ``step @ nominal`` (left)."""
    return ca.mtimes(nominal, step) if side == "right" else ca.mtimes(step, nominal)


class SE3Block(Block):
    """A rigid transform ``T`` (4x4): ``T = T_nominal @ exp(xi)`` (``side="left"``: ``exp(xi) @
    T_nominal``). Components ``x, y, z`` (m) and ``rx, ry, rz`` (rad)."""

    kind = "se3"
    names: tuple[str, ...] = _SE3_NAMES
    units: tuple[str, ...] = ("m", "m", "m", "rad", "rad", "rad")

    def __init__(
        self,
        name: str,
        nominal: Any = None,
        *,
        side: Literal["right", "left"] = "right",
        fixed: Sequence[str] = (),
        lower: Bounds = None,
        upper: Bounds = None,
        prior: Prior | None = None,
    ) -> None:
        self.side = _checked_side(name, side)
        super().__init__(
            name,
            np.eye(4) if nominal is None else nominal,
            fixed=fixed,
            lower=lower,
            upper=upper,
            prior=prior,
        )

    def value(self, nominal: Any, xi: Any) -> Any:
        return _perturb(self.side, nominal, lie.se3_exp(xi))

    def step_expression(self, xi: Any) -> Any:
        return lie.se3_exp(xi)

    def combine(self, nominal: Any, xi: Any, step: Any) -> Any:
        return _perturb(self.side, nominal, step)

    def local(self, nominal: Any, value: Any) -> Any:
        if self.side == "right":
            return lie.se3_log(ca.mtimes(lie.se3_inverse(nominal), value))
        return lie.se3_log(ca.mtimes(value, lie.se3_inverse(nominal)))

    def describe(self, value: np.ndarray) -> dict[str, Any]:
        return {
            "matrix": value.tolist(),
            "xyz": value[:3, 3].tolist(),
            "rpy": lie.rotation_to_rpy(value[:3, :3]).tolist(),
            "quat_xyzw": lie.rotation_to_quat_xyzw(value[:3, :3]).tolist(),
        }

    def _check_value(self, value: Any, what: str) -> np.ndarray:
        T = np.asarray(value, dtype=float)
        if T.shape != (4, 4):
            raise InputError(f"block {self.name}: {what} must be a 4x4 transform, got {T.shape}")
        lie.se3_inverse(T)  # raises InputError naming what is wrong with T
        return T


class SO3Block(Block):
    """A rotation ``C`` (3x3): ``C = C_nominal @ exp(w)`` (``side="left"``: ``exp(w) @
    C_nominal``), ``w`` restricted to ``axes`` (subset of ``rx, ry, rz``, rad)."""

    kind = "so3"
    names: tuple[str, ...] = ("rx", "ry", "rz")
    units: tuple[str, ...] = ("rad", "rad", "rad")

    def __init__(
        self,
        name: str,
        nominal: Any = None,
        *,
        axes: Sequence[str] = ("rx", "ry", "rz"),
        side: Literal["right", "left"] = "right",
        fixed: Sequence[str] = (),
        lower: Bounds = None,
        upper: Bounds = None,
        prior: Prior | None = None,
    ) -> None:
        allowed = ("rx", "ry", "rz")
        if not axes or any(a not in allowed for a in axes) or len(set(axes)) != len(axes):
            raise InputError(f"block {name}: axes must be a subset of {allowed}, got {list(axes)}")
        self.side = _checked_side(name, side)
        self.names = tuple(a for a in allowed if a in axes)
        self.units = ("rad",) * len(self.names)
        self._embed = np.eye(3)[:, [allowed.index(a) for a in self.names]]
        super().__init__(
            name,
            np.eye(3) if nominal is None else nominal,
            fixed=fixed,
            lower=lower,
            upper=upper,
            prior=prior,
        )

    def value(self, nominal: Any, xi: Any) -> Any:
        return _perturb(self.side, nominal, self.step_expression(xi))

    def step_expression(self, xi: Any) -> Any:
        return lie.so3_exp(ca.mtimes(ca.DM(self._embed), xi))

    def combine(self, nominal: Any, xi: Any, step: Any) -> Any:
        return _perturb(self.side, nominal, step)

    def local(self, nominal: Any, value: Any) -> Any:
        rel = ca.mtimes(nominal.T, value) if self.side == "right" else ca.mtimes(value, nominal.T)
        return ca.mtimes(ca.DM(self._embed.T), lie.so3_log(rel))

    @property
    def tangent_dim(self) -> int:
        return 3

    def step(self, value: Any, delta: Any) -> Any:
        return _perturb(self.side, value, lie.so3_exp(delta))

    def step_log(self, value: Any, moved: Any) -> Any:
        rel = ca.mtimes(value.T, moved) if self.side == "right" else ca.mtimes(moved, value.T)
        return lie.so3_log(rel)

    def describe(self, value: np.ndarray) -> dict[str, Any]:
        return {
            "matrix": value.tolist(),
            "rpy": lie.rotation_to_rpy(value).tolist(),
            "quat_xyzw": lie.rotation_to_quat_xyzw(value).tolist(),
        }

    def _check_value(self, value: Any, what: str) -> np.ndarray:
        C = np.asarray(value, dtype=float)
        if C.shape != (3, 3):
            raise InputError(f"block {self.name}: {what} must be a 3x3 rotation, got {C.shape}")
        lie.rotation_to_quat_xyzw(C)  # raises InputError if C is not a rotation
        return C


class VectorBlock(Block):
    """A vector ``p`` in R^n: ``p = p_nominal + xi``; components named by ``names``."""

    kind = "rn"

    def __init__(
        self,
        name: str,
        nominal: Sequence[float] | np.ndarray,
        *,
        names: Sequence[str] | None = None,
        units: Sequence[str] | None = None,
        fixed: Sequence[str] = (),
        lower: Bounds = None,
        upper: Bounds = None,
        prior: Prior | None = None,
    ) -> None:
        n = int(np.asarray(nominal).size)
        self.names = tuple(names) if names is not None else tuple(str(i) for i in range(n))
        if len(self.names) != n or len(set(self.names)) != n:
            raise InputError(f"block {name}: needs {n} distinct component names, got {names}")
        self.units = tuple(units) if units is not None else ("",) * n
        super().__init__(name, nominal, fixed=fixed, lower=lower, upper=upper, prior=prior)

    def value(self, nominal: Any, xi: Any) -> Any:
        return nominal + xi

    def local(self, nominal: Any, value: Any) -> Any:
        return value - nominal

    def unflatten(self, flat: Any) -> Any:
        return flat

    def describe(self, value: np.ndarray) -> dict[str, Any]:
        return {"value": dict(zip(self.names, np.asarray(value).ravel().tolist(), strict=True))}

    def _check_value(self, value: Any, what: str) -> np.ndarray:
        p = np.asarray(value, dtype=float).ravel()
        if p.size != len(self.names) or not np.all(np.isfinite(p)):
            raise InputError(
                f"block {self.name}: {what} must be {len(self.names)} finite numbers, got {value}"
            )
        return p

"""What a solve returns: estimates, uncertainty, residuals, solver statistics, identifiability."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from casadi_calib.engine.uncertainty import Identifiability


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

    def std_display(self) -> list[tuple[str, float, str]]:
        """(component, std, unit) with translations in mm and rotations in degrees."""
        out = []
        for name, unit, s in zip(self.components, self.units, self.std, strict=True):
            if unit == "m":
                out.append((name, float(s) * 1e3, "mm"))
            elif unit == "rad":
                out.append((name, float(np.degrees(s)), "deg"))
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
class Result:
    """The outcome of a converged solve (a solve that does not converge raises SolveFailed)."""

    blocks: dict[str, BlockEstimate]
    labels: tuple[str, ...]
    covariance: np.ndarray
    residuals: dict[str, TermResiduals]
    cost_initial: float
    cost: float
    degrees_of_freedom: int
    iterations: int
    solve_time: float
    status: str
    identifiability: Identifiability
    stats: dict[str, Any] = field(repr=False, default_factory=dict)

    def __getitem__(self, name: str) -> BlockEstimate:
        return self.blocks[name]

    @property
    def values(self) -> dict[str, np.ndarray]:
        """The estimates by block name: pass as ``nominal=`` to re-solve from here."""
        return {name: b.value for name, b in self.blocks.items()}

    @property
    def variance_factor(self) -> float:
        """``2 cost / dof``: about 1 when the noise model matches the residuals."""
        return 2 * self.cost / self.degrees_of_freedom if self.degrees_of_freedom > 0 else np.nan

    def summary(self) -> str:
        """A short human-readable table of estimates and standard deviations."""
        lines = [
            f"status {self.status}, {self.iterations} iterations, {self.solve_time:.3f} s, "
            f"cost {self.cost_initial:.6g} -> {self.cost:.6g}, "
            f"chi2/dof {self.variance_factor:.3f}"
        ]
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
        for message in self.identifiability.messages():
            lines.append(f"warning: {message}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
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
        }


def _json_float(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _finite_or_none(values: np.ndarray) -> list[float | None]:
    return [_json_float(float(v)) for v in np.asarray(values).ravel()]

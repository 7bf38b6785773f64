"""The mocap clock's offset refined by the fit itself, for samples cut while the arm moves.

With ``sampling = "motion"`` each mocap message at ``t_m`` is paired with the joints at
``t_m - tau`` (``tau`` the clock offset, mocap stamps minus joint stamps). The correlation of
the two streams' speeds (:func:`~casadi_calib.io.sampling.rotation_offset`) gives ``tau_0``
with a standard error of tens of microseconds; a joint-angle error ``q' dtau`` in every sample,
shared by all of them, is then a systematic error of the arm's fit that no per-sample noise
averages away (0.03 ms at 0.5 rad/s is 15 urad in every sample). The fit is far more
sensitive: the cost changes by about one per few microseconds.

So the offset is estimated with the fit: with ``q_i(dtau) = q_i - q'_i dtau`` (``q'_i`` the
slope of the joint messages bracketing sample i: exact for the linear interpolation the
samples were cut with, as long as no sample changes bracket), the cost at the solution of
the other parameters, ``c(dtau) = min_x 1/2 chi2(x, dtau)``, is the profile of the joint
least squares. Near its minimum ``c(dtau) = c* + k (dtau - dtau*)^2 / 2``, found by parabolas
through three solves ``dtau_c - h, dtau_c, dtau_c + h`` (recentred until the step is below
:data:`CONVERGED` standard errors). Then, exactly for a problem quadratic in (x, dtau):

    Var(dtau*) = 1 / k,       Cov(x) = Cov(x | dtau*) + s s^T / k,   s = dx*/d dtau

(the Schur complement of the joint information; ``s`` by central differences of two more
solves at ``dtau* +- h``, in each block's tangent perturbation at ``x*``). The gate's degrees
of freedom are not reduced by the one extra fitted direction (one of thousands of residual
components). A robust loss's cost is not a chi-square: there ``1 / k`` is the curvature of
the robust cost's profile, not the sandwich variance.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

CONVERGED = 0.05
"""Recentre the parabola until its step is below this many standard errors of dtau."""
ROUNDS = 4
"""At most this many parabolas."""
MIN_STEP_S = 1e-6
"""s: the parabola's half-width never goes below (the solver's tolerance on the cost)."""


@dataclass(frozen=True)
class ClockFit:
    """``delta_s`` (s): the correction to the offset the samples were cut with (the offset
    becomes ``tau_0 + delta_s``); ``std_s`` its standard error (``None`` when the cost does
    not curve: the motion does not determine it); ``sensitivity``: ``dx*/d dtau`` per label of
    the final result (unit / s); ``solves``: how many solves it took; ``curvature`` ``k``
    (1/s^2)."""

    delta_s: float
    std_s: float | None
    sensitivity: dict[str, float]
    solves: int
    curvature: float


def refine(
    solve_at: Callable[[float], Any],
    step_s: float,
    sensitivity: Callable[[Any, Any, Any, float], dict[str, float]],
) -> tuple[ClockFit, Any]:
    """The profile minimum (module docstring). ``solve_at(dtau)`` solves the fit at the
    correction ``dtau`` (s) and returns something with a ``cost`` (1/2 chi2 at its solution);
    ``step_s`` the first half-width (e.g. the correlation's standard error);
    ``sensitivity(at, plus, minus, h)`` gives ``dx*/d dtau`` per label from the solves at
    ``dtau*`` and ``dtau* +- h``. Returns the fit and the solve at ``dtau*``."""
    h = max(float(step_s), MIN_STEP_S)
    centre, solves = 0.0, 0
    k = float("nan")
    for _ in range(ROUNDS):
        c0 = solve_at(centre).cost
        cp, cm = solve_at(centre + h).cost, solve_at(centre - h).cost
        solves += 3
        k = (cp - 2.0 * c0 + cm) / h**2
        if not (np.isfinite(k) and k > 0):
            return ClockFit(0.0, None, {}, solves, k), solve_at(0.0)
        step = -(cp - cm) / (2.0 * h * k)
        std = 1.0 / np.sqrt(k)
        # a step beyond the parabola's points extrapolates: go at most 2 h, and look again
        centre += float(np.clip(step, -2.0 * h, 2.0 * h))
        if abs(step) <= CONVERGED * std:
            break
        h = max(min(h, std), MIN_STEP_S)
    h = max(min(h, 1.0 / np.sqrt(k)), MIN_STEP_S)
    at, plus, minus = solve_at(centre), solve_at(centre + h), solve_at(centre - h)
    solves += 3
    k_final = (plus.cost - 2.0 * at.cost + minus.cost) / h**2
    if np.isfinite(k_final) and k_final > 0:
        k = k_final
    return ClockFit(centre, float(1.0 / np.sqrt(k)), sensitivity(at, plus, minus, h), solves,
                    float(k)), at


def block_sensitivity(blocks: Any, at: Any, plus: Any, minus: Any, h: float) -> dict[str, float]:
    """``dx*/d dtau`` per free label of the engine result ``at`` by central differences of the
    results ``plus``, ``minus`` at ``+-h`` (s): each block's tangent perturbation from its value
    at ``at`` (``Block.local``; right or left as the block is)."""
    out: dict[str, float] = {}
    for b in blocks:
        ref = at[b.name].value
        xp, xm = (np.asarray(b.local(ca.DM(ref), ca.DM(r[b.name].value)), dtype=float).ravel()
                  for r in (plus, minus))
        for i, component in enumerate(b.names):
            label = f"{b.name}.{component}"
            if label in at.labels:
                out[label] = float(xp[i] - xm[i]) / (2.0 * h)
    return out


def refine_arm(
    calibrator: Any,
    q: np.ndarray,
    q_rate: np.ndarray,
    step_s: float,
    solve: Callable[[np.ndarray, Any], Any],
) -> ClockFit:
    """:func:`refine` for an :class:`~casadi_calib.calibrations.arm.ArmCalibrator`: the
    samples' coordinates ``q`` (N, nv) with their rates ``q_rate`` (N, nv; rad/s or m/s),
    ``solve(q, previous)`` a calibration (with a ``result``) of coordinates ``q``, ``previous``
    the first solve's calibration to start from (``None`` for the first)."""
    q = np.asarray(q, dtype=float)
    q_rate = np.asarray(q_rate, dtype=float)
    first: list[Any] = []

    def solve_at(delta: float) -> Any:
        cal = solve(q - q_rate * delta, first[0] if first else None)
        if not first:
            first.append(cal)
        return cal.result

    def sensitivity(at: Any, plus: Any, minus: Any, h: float) -> dict[str, float]:
        return block_sensitivity(calibrator.blocks, at, plus, minus, h)

    fit, _ = refine(solve_at, step_s, sensitivity)
    return fit

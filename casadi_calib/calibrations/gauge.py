"""Joint-angle offsets that a frame absorbs (a gauge, not information): found from the null
space of the noise-free, whitened Jacobian of the arm residual at random configurations, so
they can be held while the rest is estimated."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib import lie
from casadi_calib.engine.parameters import SE3Block
from casadi_calib.kinematics import fk_expression
from casadi_calib.robot import coordinate_names, random_q

GAUGE_CONFIGURATIONS = 24
GAUGE_TOLERANCE = 1e-7
"""Relative singular value (column-equilibrated, noise-free Jacobian) below which a direction
is exactly absorbed."""


def absorbed_offsets(
    model: Any,
    blocks: Sequence[SE3Block],
    offsets: Sequence[str],
    *,
    arm_base: str,
    ee: str,
    sigma: Sequence[float],
    seed: int = 0,
) -> tuple[str, ...]:
    """The joint offsets (names among ``offsets``) that the free components of ``blocks``
    (``T_ba``, ``T_et``) absorb exactly, to be held at 0.

    The whitened pose error's Jacobian with respect to the free components and the offsets is
    evaluated, noise-free, at :data:`GAUGE_CONFIGURATIONS` random configurations (fixed
    ``seed``) and its columns scaled to unit norm; while it has a null direction (relative
    singular value below :data:`GAUGE_TOLERANCE`), the offset that carries the largest share of
    the null space is held and its column removed. Directions no offset takes part in are left
    to the engine's identifiability report."""
    names = coordinate_names(model)
    nv = int(model.nv)
    q = ca.SX.sym("q", nv)
    columns: list[Any] = []
    labels: list[str] = []
    values = []
    for b in blocks:
        free = ca.SX.sym(b.name, len(b.free))
        xi = ca.vertcat(*[free[b.free.index(i)] if i in b.free else 0 for i in range(6)])
        values.append(b.value(ca.DM(b.nominal), xi))
        columns.append(free)
        labels.extend(f"{b.name}.{b.names[i]}" for i in b.free)
    chosen = [names.index(c) for c in offsets]
    d = ca.SX.sym("dq", len(chosen))
    dq = ca.vertcat(*[d[chosen.index(i)] if i in chosen else 0 for i in range(nv)])
    columns.append(d)
    labels.extend(f"dq.{names[i]}" for i in chosen)
    predicted = ca.mtimes([values[0], fk_expression(model, ee, q + dq, base=arm_base), values[1]])
    reference = ca.mtimes(
        [ca.DM(blocks[0].nominal), fk_expression(model, ee, q, base=arm_base),
         ca.DM(blocks[1].nominal)]
    )
    e = ca.mtimes(ca.diag(1.0 / ca.DM(sigma)), lie.pose_error(predicted, reference))
    x = ca.vertcat(*columns)
    jac = ca.Function("gauge", [q, x], [ca.jacobian(e, x)])
    rng = np.random.default_rng(seed)
    Q = np.stack([random_q(model, rng) for _ in range(GAUGE_CONFIGURATIONS)])
    J = np.vstack(
        [np.asarray(jac(qi, np.zeros(x.shape[0])), dtype=float) for qi in Q]
    )
    keep = list(range(J.shape[1]))
    held: list[str] = []
    while True:
        A = J[:, keep]
        norms = np.linalg.norm(A, axis=0)
        A = A / np.where(norms > 0, norms, 1.0)
        _, sv, Vt = np.linalg.svd(A, full_matrices=False)
        null = Vt[sv < GAUGE_TOLERANCE * max(sv.max(initial=0.0), 1e-300)]
        if not null.size:
            break
        share = np.linalg.norm(null, axis=0)
        candidates = [k for k, j in enumerate(keep) if labels[j].startswith("dq.")]
        if not candidates or share[candidates].max() < 0.1:
            break
        best = candidates[int(np.argmax(share[candidates]))]
        held.append(labels[keep[best]][3:])
        del keep[best]
    return tuple(c for c in offsets if c in held)

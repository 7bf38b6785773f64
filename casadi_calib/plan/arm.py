"""The plan of an arm recording: the candidates an arm problem file's ``[plan]`` allows, their
information in the problem the file defines, and the chosen poses in the order to visit them.

Candidates are sampled uniformly in ``home +- span`` (seeded) and kept when the tool frame's
position in {b}, ``T_ba T_ae(q) T_et`` at the nominal values, is inside ``tool_box``. Each
candidate becomes the noise-free sample the arm calibration would read there (``T_wb = I``,
``T_wt = T_ba T_ae(q) T_et``: the base's pose cancels in the residual), whose whitened Jacobian
in the file's problem (its blocks, fixed components, joint offsets, priors, equality
constraints and noise) is its information (:mod:`casadi_calib.plan.design`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from casadi_calib.calibrations.arm import ArmCalibrator
from casadi_calib.errors import CalibError, SpecError
from casadi_calib.kinds.arm import arm_calibrator
from casadi_calib.kinds.arm_plan import span_vector
from casadi_calib.kinds.arm_settings import ArmSpec
from casadi_calib.plan.design import (
    Information,
    candidate_jacobians,
    equality_jacobian,
    path_length,
    path_order,
    prior_information,
    select,
)
from casadi_calib.problem_file.tables import File
from casadi_calib.robot.model import coordinate_names


@dataclass(frozen=True)
class Plan:
    """The poses to record (``q``, K x nv, in visiting order) with the names of their
    coordinates, the predicted 1-sigma of each free component (``labels``, ``units``: m or rad)
    after those K poses, and the predicted sigma of the best set of every size
    1 .. 2K (``curve[k]``); ``candidates`` is the number inside the tool box."""

    joints: tuple[str, ...]
    home: np.ndarray
    q: np.ndarray
    labels: tuple[str, ...]
    units: tuple[str, ...]
    std: np.ndarray
    curve: dict[int, np.ndarray]
    criterion: str
    candidates: int
    path_length: float
    time_s: float


def sample_candidates(
    home: np.ndarray, span: np.ndarray, count: int, seed: int
) -> np.ndarray:
    """``count`` configurations uniform in ``home +- span`` (count, nv)."""
    rng = np.random.default_rng(seed)
    return home + span * rng.uniform(-1.0, 1.0, (count, home.size))


def tool_in_base(calibrator: ArmCalibrator, q: np.ndarray) -> np.ndarray:
    """``T_bt = T_ba T_ae(q) T_et`` (N, 4, 4) at the nominal values."""
    T_ba, T_et = calibrator.blocks[0].nominal, calibrator.blocks[1].nominal
    return np.asarray(T_ba @ calibrator.fk_poses(q) @ T_et)


def arm_samples(calibrator: ArmCalibrator, q: np.ndarray) -> np.ndarray:
    """The noise-free samples ``[T_wb, q, T_wt[, tau]]`` (N, 32 + nv, or 32 + 2 nv with
    compliances) the calibration reads at ``q``, with ``T_wb = I``."""
    n = len(q)
    T_wb = np.broadcast_to(np.eye(4), (n, 4, 4))
    T_wt = tool_in_base(calibrator, q)
    if calibrator.compliant:  # the gravity torques the compliances deflect under
        return np.hstack([_flat(T_wb), q, _flat(T_wt), calibrator.gravity_torques(q)])
    return np.hstack([_flat(T_wb), q, _flat(T_wt)])


def _flat(T: np.ndarray) -> np.ndarray:
    """(N, 16) column-major 4x4s."""
    return np.asarray(T).transpose(0, 2, 1).reshape(len(T), 16)


def information(calibrator: ArmCalibrator, q: np.ndarray) -> Information:
    """The information of candidates ``q`` (N, nv) in the calibrator's problem."""
    problem = calibrator.problem
    J = candidate_jacobians(problem, "tool", arm_samples(calibrator, q))
    return Information(
        tuple(problem.labels), J, prior_information(problem), equality_jacobian(problem)
    )


def units_of(calibrator: ArmCalibrator) -> tuple[str, ...]:
    """The unit (m or rad) of each free component, in the order of the problem's labels."""
    out: list[str] = []
    for b in calibrator.problem.layout.blocks:
        out.extend(b.units[i] for i in b.free)
    return tuple(out)


def _error(spec: ArmSpec, key: str, message: str) -> SpecError:
    return File(spec.path, spec.path.read_text(encoding="utf-8")).error("plan", key, message)


def plan_arm(spec: ArmSpec, calibrator: ArmCalibrator | None = None) -> Plan:
    """The plan of the arm problem file ``spec`` (its ``[plan]`` table)."""
    started = time.perf_counter()
    if spec.plan is None:
        raise SpecError(f"{spec.path}: plan: missing: a [plan] table (poses, home, span)",
                        path=spec.path, key="plan")
    p = spec.plan
    # a given unmodelled error is in every pose's noise (an estimated one is not known yet)
    calibrator = calibrator or arm_calibrator(spec, with_model_error=True)
    names = list(spec.robot.joints) or coordinate_names(calibrator.model)
    home = np.asarray(p.home, dtype=float)
    k = int(p.poses)
    q = sample_candidates(home, span_vector(p, names), int(p.candidates), int(p.seed))
    if p.tool_box is not None:
        low, high = p.tool_box
        r = tool_in_base(calibrator, q)[:, :3, 3]
        inside = np.all((r >= low) & (r <= high), axis=1)
        if not inside.any():
            lo, hi = r.min(axis=0), r.max(axis=0)
            reach = ", ".join(f"{a} {lo[i]:.3f}..{hi[i]:.3f}" for i, a in enumerate("xyz"))
            raise _error(spec, "tool_box", f"no candidate puts the tool inside the box (the "
                         f"candidates reach {reach} m in {{b}})")
        q = q[inside]
    if len(q) < k:
        raise _error(spec, "tool_box" if p.tool_box is not None else "candidates",
                     f"only {len(q)} candidates for {k} poses")
    try:
        info = information(calibrator, q)
        selection = select(info, k, q, criterion=p.criterion,
                           min_distance=float(p.min_distance), up_to=2 * k)
    except CalibError as err:
        raise _error(spec, "span", f"{' '.join(str(err).split())}: widen the span or the box, "
                     "or add priors or constraints") from err
    if k not in selection.by_count:
        raise _error(spec, "min_distance", f"{k} poses at least {p.min_distance:g} apart do "
                     f"not fit among the {len(q)} candidates")
    chosen = selection.by_count[k]
    order = path_order(q[chosen], home)
    poses = q[chosen][order]
    curve = {size: info.std(c) for size, c in selection.by_count.items()}
    return Plan(
        tuple(names), home, poses, tuple(info.labels), units_of(calibrator), curve[k], curve,
        p.criterion, len(q), path_length(poses, home), time.perf_counter() - started,
    )


def summary_rows(labels: tuple[str, ...], units: tuple[str, ...], std: np.ndarray) -> dict:
    """RMS of the predicted sigma per block and kind of component (mm, deg): ``T_ba xyz``,
    ``T_ba rot``, ... ."""
    out: dict[str, list[float]] = {}
    for label, unit, s in zip(labels, units, std, strict=True):
        block = label.split(".")[0]
        kind = "xyz" if unit == "m" else "rot"
        if block == "dq":
            kind = "dq"
        factor = 1e3 if unit == "m" else float(np.degrees(1.0))
        out.setdefault(f"{block} {kind}", []).append(float(s) * factor)
    return {name: float(np.sqrt(np.mean(np.square(v)))) for name, v in out.items()}


def describe(plan: Plan) -> str:
    """The predicted sigma against the number of poses, as a table."""
    rows = {size: summary_rows(plan.labels, plan.units, s) for size, s in plan.curve.items()}
    heads = list(next(iter(rows.values())))
    lines = ["poses  " + "  ".join(f"{h + (' mm' if 'xyz' in h else ' deg'):>13}"
                                   for h in heads)]
    for size, row in rows.items():
        mark = " <- planned" if size == len(plan.q) else ""
        lines.append(f"{size:5d}  " + "  ".join(f"{row[h]:13.4g}" for h in heads) + mark)
    return "\n".join(lines)

"""Runnable examples: simulated recordings with the problem files that solve them.

:func:`write_examples` simulates what problem kinds need (the arm also needs the base, whose
zero pose gives ``T_wb``) into ``out/recordings/`` and writes the matching problem files and a
``truth.json`` per problem beside them. ``problems/generate.py`` and ``casadi-calib simulate``
both call it; with the same seed the recordings are the same bytes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.kinds import KINDS
from casadi_calib.kinds.kind import Example
from casadi_calib.kinds.zero_pose import TOOL_T_VR
from casadi_calib.outputs.calibration_files import atomic_write
from casadi_calib.outputs.json_data import dumps
from casadi_calib.simulate import (
    MotionProfile,
    RobotTruth,
    SensorModel,
    SimConfig,
    Simulated,
    default_model,
    random_joint_errors,
    simulate,
)
from casadi_calib.simulate.faults import Fault
from casadi_calib.simulate.faults import apply as apply_fault
from casadi_calib.simulate.procedures import Arm

EXAMPLES = tuple(name for name, kind in KINDS.items() if kind.example is not None)
"""The kinds that have an example."""
SMALL = SensorModel(vicon_hz=50.0, joint_hz=25.0, wrench_hz=50.0, occlusions_per_minute=0.5)
"""Lower rates than a lab's (200 Hz Vicon) keep the bundled recordings at a few MB."""
MOTION = MotionProfile(hold_s=4.0, move_s=1.5)
POSES = {"base_rotation": 6, "base_drive": 3, "arm": 8, "force": 3}


def _config(
    procedure: str, seed: int, sensors: SensorModel = SMALL, truth: RobotTruth | None = None,
    motion: MotionProfile = MOTION, poses: int | None = None,
) -> SimConfig:
    return SimConfig(
        seed=seed + sorted(POSES).index(procedure),
        poses=POSES[procedure] if poses is None else poses, motion=motion,
        sensors=sensors, truth=RobotTruth() if truth is None else truth,
    )


def joint_error_truth(seed: int) -> RobotTruth:
    """The default truth with the bundled arm's joint placements and encoder offsets off their
    URDF values by a few tenths of a mm and mrad, drawn from ``seed``
    (:func:`~casadi_calib.simulate.random_joint_errors`)."""
    model = default_model()
    arm = Arm.of(model, RobotTruth().tool_nominal_xyz)
    xi, dq = random_joint_errors(model, arm.names, np.random.default_rng([seed, 17]))
    return RobotTruth(joint_placement_xi=xi, joint_offsets=dq)


def _example(name: str) -> Example:
    example = KINDS[name].example
    assert example is not None
    return example


def _needs(name: str) -> list[str]:
    """The example problems ``name`` writes, dependencies first (itself last)."""
    out: list[str] = []
    for need in _example(name).needs:
        out += _needs(need)
    return [*out, name]


def write_examples(
    kinds: Sequence[str], out: str | Path, *, seed: int = 0, urdf: str = "bundled:mobile_ur10",
    fmt: str = "ros1", sensors: SensorModel = SMALL, joint_errors: bool = False,
    truth: RobotTruth | None = None,
    motion: MotionProfile | Mapping[str, MotionProfile] = MOTION,
    poses: Mapping[str, int] | None = None,
    fault: Fault | None = None,
) -> list[Path]:
    """Simulate the recordings of the examples ``kinds`` into ``out/recordings/`` and write their
    problem files (and those they use) into ``out``; returns the problem files, dependencies
    first. ``urdf`` is written into the arm problem (a path relative to ``out``, or
    ``bundled:NAME``); ``sensors`` the simulated lab's rates and noise (default :data:`SMALL`);
    ``joint_errors``: the true arm's joint geometry differs from the URDF
    (:func:`joint_error_truth`, in every recording's truth file); ``truth``: the true robot
    and setup instead (e.g. with an unmodelled ``posture_error`` and compliance); ``motion`` how
    the robot moves and settles (default :data:`MOTION`; a mapping: per procedure, the others
    :data:`MOTION`); ``poses`` the number of stops of some procedures (default :data:`POSES`);
    ``fault``: the robot after one of the faults ``casadi-calib verify`` is for
    (:mod:`casadi_calib.simulate.faults`, in the truth files). Existing problem files are
    never overwritten."""
    for kind in kinds:
        if kind not in EXAMPLES:
            raise InputError(f"unknown example {kind!r}; expected one of {', '.join(EXAMPLES)}")
    problems = list(dict.fromkeys(p for kind in kinds for p in _needs(kind)))
    root = Path(out)
    if root.exists() and not root.is_dir():
        raise InputError(f"cannot write into {root}: it is a file, not a folder; give a "
                         "folder's name")
    for problem in problems:
        target = root / f"{problem}.toml"
        if target.exists():
            raise InputError(f"{target} exists already; not overwriting")
    recordings = root / "recordings"
    truth_cfg = joint_error_truth(seed) if joint_errors else truth
    if fault is not None:
        truth_cfg = apply_fault(truth_cfg or RobotTruth(), fault)
    written = []
    for problem in problems:
        target = root / f"{problem}.toml"
        example = _example(problem)
        bags: dict[str, list[str]] = {}
        sims = [_recording(p, recordings, seed, fmt, sensors, truth_cfg,
                           motion.get(p, MOTION) if isinstance(motion, Mapping) else motion,
                           (poses or {}).get(p))
                for p in example.recordings.values()]
        for key, (bag, _) in zip(example.recordings, sims, strict=True):
            bags[key] = [str(bag.relative_to(root))]
        simulated = sims[-1][1] if sims else {}
        atomic_write(target, example.problem(bags, simulated, urdf))
        truth_doc = _truth(problem, sims)
        if fault is not None:
            truth_doc["fault"] = fault.as_dict()
        atomic_write(root / f"{problem}.truth.json", dumps(truth_doc) + "\n")
        written.append(target)
    return written


def _recording(
    procedure: str, recordings: Path, seed: int, fmt: str, sensors: SensorModel = SMALL,
    truth_cfg: RobotTruth | None = None, motion: MotionProfile = MOTION,
    poses: int | None = None,
) -> tuple[Path, dict]:
    """The bag of one procedure and its truth: simulated, or the one an earlier problem of the
    same example set simulated (problems share recordings)."""
    truth_path = recordings / f"{procedure}.truth.json"
    if truth_path.exists():
        truth = json.loads(truth_path.read_text(encoding="utf-8"))
        return recordings / truth["bag"], truth
    sim: Simulated = simulate(
        procedure, recordings, fmt=fmt,  # type: ignore[arg-type]
        config=_config(procedure, seed, sensors, truth_cfg, motion, poses),
    )
    return sim.bag, sim.truth


def _truth(problem: str, sims: list[tuple[Path, dict]]) -> dict[str, Any]:
    """What the problem should find, in the result's terms, and the simulator's own truth."""
    if not sims:  # the zero_pose example: Z = T_vr^-1
        xyz, quat = TOOL_T_VR
        T_vr = lie.transform(lie.quat_xyzw_to_rotation(np.asarray(quat)), np.asarray(xyz))
        return {"problem": problem, "expected": {"zero_pose": lie.se3_inverse(T_vr).tolist()},
                "recordings": {}}
    t = sims[-1][1]
    T_vb = lie.se3_inverse(np.asarray(t["T_bv"]))
    C_bf = np.asarray(t["C_bf"])
    expected = {
        "theta_vb": float(np.arctan2(T_vb[1, 0], T_vb[0, 0])),
        "r_v_bv": T_vb[:3, 3].tolist(),
        "T_vb": T_vb.tolist(),
        "T_ba": t["T_ba"],
        "T_et": t["T_et"],
        "tilt": float(np.arccos(np.clip(C_bf[2, 2], -1.0, 1.0))),
    }
    return {"problem": problem, "expected": expected,
            "recordings": {tr["kind"]: {"bag": bag.name, "seed": tr["seed"]} for bag, tr in sims}}

"""``casadi-calib demo``: symbolic forward kinematics of the bundled mobile manipulator, checked.

Loads ``mobile_ur10`` with its base as a planar joint and as the composite PX + PY + RZ, builds
T_wt(q), the pose of the tool {t} in the world {w}, as a CasADi function, and compares it with
``pinocchio.framesForwardKinematics`` on random configurations.
"""

from __future__ import annotations

import time

import numpy as np

from casadi_calib.errors import InputError
from casadi_calib.robot.kinematics import evaluate_pose, forward_kinematics, pinocchio_pose
from casadi_calib.robot.model import bundled_urdf, load_urdf, random_q

TOLERANCE = 1e-12
FRAME = "tool"


def run_demo(samples: int, seed: int) -> int:
    """Print build time and max deviation from Pinocchio; 0 if within TOLERANCE, else 1."""
    if samples < 1:
        raise InputError(f"--samples must be at least 1, got {samples}")
    worst = 0.0
    for root_joint in ("planar", "xy_yaw"):
        model = load_urdf(bundled_urdf("mobile_ur10"), root_joint=root_joint)
        start = time.perf_counter()
        fk = forward_kinematics(model, FRAME)
        build_ms = 1e3 * (time.perf_counter() - start)
        rng = np.random.default_rng(seed)
        Q = np.array([random_q(model, rng) for _ in range(samples)])
        T = evaluate_pose(fk, Q)
        T_ref = np.stack([pinocchio_pose(model, FRAME, q) for q in Q])
        error = float(np.max(np.abs(T - T_ref)))
        worst = max(worst, error)
        print(f"mobile_ur10, base joint {root_joint!r} ({model.nv} coordinates): "
              f"T_universe_{FRAME} built in {build_ms:.1f} ms; max |T - T_pinocchio| over "
              f"{samples} random configurations = {error:.1e}")
    ok = worst <= TOLERANCE
    print(f"{'OK' if ok else 'FAILED'}: max deviation {worst:.1e} "
          f"{'<=' if ok else '>'} tolerance {TOLERANCE:.0e}")
    return 0 if ok else 1

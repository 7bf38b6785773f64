"""Runnable examples: simulated recordings with the problem files that solve them.

:func:`write_examples` simulates what problem kinds need (the arm also needs the base, whose
zero pose gives ``T_wb``) into ``out/recordings/`` and writes the matching problem files and a
``truth.json`` per problem beside them. ``problems/generate.py`` and ``casadi-calib simulate``
both call it; with the same seed the recordings are the same bytes.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.errors import InputError
from casadi_calib.outputs import atomic_write
from casadi_calib.simulate import MotionProfile, SensorModel, SimConfig, Simulated, simulate

EXAMPLES = ("base_yaw", "base_centre", "base", "arm", "force", "zero_pose")
NEEDS = {
    "base_yaw": ("base_yaw",),
    "base_centre": ("base_yaw", "base_centre"),
    "base": ("base",),
    "arm": ("base", "arm"),
    "force": ("force",),
    "zero_pose": ("zero_pose",),
}
"""The problem files each example writes, dependencies first."""
RECORDINGS = {
    "base_yaw": ("base_drive",),
    "base_centre": ("base_rotation",),
    "base": ("base_rotation", "base_drive"),
    "arm": ("arm",),
    "force": ("force",),
    "zero_pose": (),
}
TOOL_T_VR = ((0.012, -0.004, 0.153), (0.0, 0.0, 0.7071067811865476, 0.7071067811865476))
"""The zero_pose example: the tool's frame {r} in its Vicon model {v} (m; x, y, z, w), as a
CAD drawing would give it."""
SMALL = SensorModel(vicon_hz=50.0, joint_hz=25.0, wrench_hz=50.0, occlusions_per_minute=0.5)
"""Lower rates than a lab's (200 Hz Vicon) keep the bundled recordings at a few MB."""
MOTION = MotionProfile(hold_s=4.0, move_s=1.5)
POSES = {"base_rotation": 6, "base_drive": 3, "arm": 8, "force": 3}
BASE_TOPIC, TOOL_TOPIC = "/vicon/base/base", "/vicon/tool/tool"
JOINTS_TOPIC, WRENCH_TOPIC = "/joint_states", "/ft_sensor/wrench"


def _config(procedure: str, seed: int) -> SimConfig:
    return SimConfig(
        seed=seed + sorted(POSES).index(procedure), poses=POSES[procedure], motion=MOTION,
        sensors=SMALL,
    )


def _problem(kind: str, bags: dict[str, list[str]], truth: dict[str, Any], urdf: str) -> str:
    def paths(key: str) -> str:
        return "[" + ", ".join(json.dumps(b) for b in bags[key]) + "]"

    if kind == "zero_pose":
        return _zero_pose_problem()
    lines = [f'kind = "{kind}"', f'description = "simulated {kind} calibration (casadi-calib)"', ""]
    lines.append("[data]")
    if kind in ("base_centre", "base"):
        lines.append(f"rotation_bags = {paths('base_rotation')}")
    if kind in ("base_yaw", "base"):
        lines.append(f"drive_bags = {paths('base_drive')}")
    if kind in ("arm", "force"):
        lines.append(f"bags = {paths(kind)}")
    if kind != "force":
        lines.append(f'base_topic = "{BASE_TOPIC}"')
    lines.append(f'joints_topic = "{JOINTS_TOPIC}"')
    if kind == "arm":
        lines += [f'tool_topic = "{TOOL_TOPIC}"', 'time_offset = "estimate"']
    if kind == "force":
        lines.append(f'wrench_topic = "{WRENCH_TOPIC}"')
    if kind == "base_centre":
        lines += ["", "[uses]", 'yaw = "base_yaw.toml"']
    if kind == "arm":
        lines += ["", "[uses]", 'base = "base.toml"']
    if kind in ("base_centre", "base"):
        T_vb = lie.se3_inverse(np.asarray(truth["T_bv"]))
        lines += [
            "",
            "[options]",
            "# height of the base frame's origin in the Vicon model frame {v} (m, measured)",
            f"height = {float(T_vb[2, 3])!r}",
        ]
    if kind == "arm":
        z = float(np.asarray(truth["T_ba"])[2, 3])
        lines += [
            "",
            "[robot]",
            f'urdf = "{urdf}"',
            'arm_base = "arm_base"',
            'ee = "ee"',
            "",
            "[parameters.T_et]",
            "prior_sigma = { x = 0.05, y = 0.05, z = 0.05 }",
            "",
            "# the arm's mount height, measured: a known base height",
            "[[constraints]]",
            'target = "T_ba.z"',
            f"equals = {round(z, 9)!r}",
        ]
    if kind == "force":
        lines += ["", "[options]", 'mode = "tilt"', f"mass_kg = {truth['mass_kg']!r}"]
    noise = (
        ["sigma_force = 0.1"] if kind == "force"
        else ["sigma_position = 0.0005", "sigma_rotation = 0.001"]
    )
    lines += ["", "[noise]", *noise, "", "[outputs]"]
    if kind in ("base_centre", "base"):
        lines += ['vicon_subject = "base"', 'vicon_segment = "base"']
    return "\n".join(lines) + "\n"


def write_examples(
    kinds: Sequence[str], out: str | Path, *, seed: int = 0, urdf: str = "bundled:mobile_ur10",
    fmt: str = "ros1",
) -> list[Path]:
    """Simulate the recordings of the examples ``kinds`` into ``out/recordings/`` and write their
    problem files (and those they use) into ``out``; returns the problem files, dependencies
    first. ``urdf`` is written into the arm problem (a path relative to ``out``, or
    ``bundled:NAME``). Existing problem files are never overwritten."""
    for kind in kinds:
        if kind not in EXAMPLES:
            raise InputError(f"unknown example {kind!r}; expected one of {', '.join(EXAMPLES)}")
    problems = list(dict.fromkeys(p for kind in kinds for p in NEEDS[kind]))
    root = Path(out)
    for problem in problems:
        target = root / f"{problem}.toml"
        if target.exists():
            raise InputError(f"{target} exists already; not overwriting")
    recordings = root / "recordings"
    written = []
    for problem in problems:
        target = root / f"{problem}.toml"
        bags: dict[str, list[str]] = {}
        sims = [_recording(procedure, recordings, seed, fmt) for procedure in RECORDINGS[problem]]
        for procedure, (bag, _) in zip(RECORDINGS[problem], sims, strict=True):
            bags[procedure] = [str(bag.relative_to(root))]
        truth = sims[-1][1] if sims else {}
        atomic_write(target, _problem(problem, bags, truth, urdf))
        atomic_write(root / f"{problem}.truth.json", json.dumps(_truth(problem, sims), indent=1)
                     + "\n")
        written.append(target)
    return written


def _recording(procedure: str, recordings: Path, seed: int, fmt: str) -> tuple[Path, dict]:
    """The bag of one procedure and its truth: simulated, or the one an earlier problem of the
    same example set simulated (problems share recordings)."""
    truth_path = recordings / f"{procedure}.truth.json"
    if truth_path.exists():
        truth = json.loads(truth_path.read_text(encoding="utf-8"))
        return recordings / truth["bag"], truth
    sim: Simulated = simulate(
        procedure, recordings, fmt=fmt, config=_config(procedure, seed)  # type: ignore[arg-type]
    )
    return sim.bag, sim.truth


def _zero_pose_problem() -> str:
    xyz, quat = TOOL_T_VR
    return "\n".join([
        'kind = "zero_pose"',
        'description = "vicon_bridge zero pose of the tool model from its CAD offset"',
        "",
        "[options]",
        "# the tool frame {r} in the Vicon tool model {v}: xyz (m), quat_xyzw",
        f"T_vr = {{ xyz = {list(xyz)!r}, quat_xyzw = {list(quat)!r} }}",
        "",
        "[outputs]",
        'vicon_subject = "tool"',
        'vicon_segment = "tool"',
    ]) + "\n"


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

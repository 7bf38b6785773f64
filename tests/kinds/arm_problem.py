"""The arm problem file that the kinds' problem-file tests write around a simulated bag: the
simulator's topics, the bundled mobile UR10, the clock offset estimated."""

from __future__ import annotations

from pathlib import Path

ARM_PROBLEM = """kind = "arm"
[data]
bags = ["{bag}"]
joints_topic = "/joint_states"
tool_topic = "/vicon/tool/tool"
time_offset = "estimate"
[robot]
urdf = "bundled:mobile_ur10"
arm_base = "arm_base"
ee = "ee"
{robot}
[options]
{options}
[outputs]
"""


def write_arm_problem(folder: Path, bag: Path, *, robot: str = "", options: str = "") -> Path:
    """``folder/arm.toml`` reading ``bag``; ``robot``: lines added to ``[robot]``;
    ``options``: lines (and any tables after them) from ``[options]`` on."""
    path = folder / "arm.toml"
    path.write_text(ARM_PROBLEM.format(bag=bag, robot=robot, options=options))
    return path

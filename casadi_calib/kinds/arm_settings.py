"""An arm problem file's typed settings: one record per table, a field per key the arm
declares (:mod:`casadi_calib.kinds.arm`, :mod:`casadi_calib.kinds.arm_flange`,
:mod:`casadi_calib.kinds.arm_plan`), filled by the parser with the declarations' defaults."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from casadi_calib.calibrations.arm_kinematics import Kinematics
from casadi_calib.kinds.arm_plan import ArmPlan
from casadi_calib.kinds.common import PoseNoise, RecordingData, TransformNames
from casadi_calib.problem_file.declarations import ErrorSize, ProblemSpec, TfPath


@dataclass(frozen=True)
class ArmData(RecordingData):
    """``[data]`` of an arm problem besides its bags, topics and ``time_offset``."""

    tool_tf: TfPath | None
    """Instead of ``tool_topic``: the tool's pose composed along the TF tree."""
    base_tf: TfPath | None
    """Instead of ``base_topic``: the base's pose composed along the TF tree."""
    sampling: Literal["static", "motion", "messages"]
    """One sample per static window, per mocap message while the arm moves, or per joint-state
    message (snapshot bags)."""
    tool_pose: Literal["tool", "inverse"]
    """What the tool's source gives: the tool in the world, or the world in the tool."""
    tool_marker: str | None
    """The marker of a ``vicon_bridge/msg/Markers`` tool topic (point measurement); ``None``:
    the only unlabelled, unoccluded one."""
    ee_tf: TfPath | None
    """Instead of ``ee_topic``: the flange {e} in the arm's base {a} from TF."""
    tool_markers: tuple[str, ...]
    """Several markers on the tool (a rigid cluster), by name on the ``vicon_bridge/msg/Markers``
    ``tool_topic``; empty: one marker."""
    tool_topics: tuple[str, ...]
    """Instead of ``tool_topic``: several markers, one ``geometry_msgs/PointStamped`` topic
    each; empty: one marker."""


@dataclass(frozen=True)
class ArmRobot:
    """``[robot]`` of an arm problem besides ``urdf``: the frames and joints named."""

    arm_base: str
    """Frame {a}."""
    ee: str
    """Frame {e}, the flange."""
    base_frame: str
    """Frame {b}: the nominal ``T_ba`` is {a} in it."""
    tool_frame: str
    """Frame {t}: the nominal ``T_et`` is {t} in {e}."""
    joints: tuple[str, ...]
    """The names on the joints topic in the model's coordinate order; empty: the model's."""
    fixed_joints: Mapping[str, float]
    """Model coordinates held at a value (rad, m), not read from the messages."""
    payload: tuple[float, tuple[float, float, float]] | None
    """What {e} carries: ``(mass_kg, com_m)``, its centre in {e} (kg, m); ``None``: nothing."""


@dataclass(frozen=True)
class ArmOptions:
    """``[options]`` of an arm problem."""

    mode: Literal["both", "T_et", "T_ba"]
    """Which transforms are estimated (the other held at its nominal)."""
    measurement: Literal["pose", "point"]
    """What the tool topic measures."""
    kinematics: Kinematics
    """The arm's own geometry estimated too: none, joint offsets, or offsets and placements."""
    joint_offsets: bool
    """The old spelling of ``kinematics = "offsets"``."""
    compliance: Literal["none", "estimate"]
    """A compliance per joint estimated (the deflection ``c tau(q)`` under gravity), or none."""
    base: Literal["per_window", "still"]
    """A measured base: each window's pose, or one still pose for all (their weighted mean)."""
    start: Literal["closed_form", "nominal"]
    """Where the solve starts."""
    hold_gauge: bool
    """Hold at nominal what the frames and the other parameters absorb exactly."""
    hold_sigma_position: float
    """With ``kinematics``: a retained joint-origin translation (or prismatic offset) whose
    1-sigma exceeds this is held at the URDF's value and solved again without it (m)."""
    hold_sigma_rotation: float
    """The same for a joint origin's rotation (rad)."""
    hold_sigma_offset: float
    """The same for a revolute joint's offset ``dq`` (rad)."""
    weak_position: float
    """A T_ba/T_et translation 1-sigma above this is a warning (m)."""
    weak_rotation: float
    """A T_ba/T_et rotation 1-sigma above this is a warning (rad)."""


@dataclass(frozen=True)
class ArmNoise(PoseNoise):
    """``[noise]`` of an arm problem."""

    model_error: Literal["estimate", "none"] | ErrorSize
    """The unmodelled error per sample: estimated, none, or given ``(m, rad)``."""
    max_model_error: ErrorSize
    """An estimated unmodelled error above this (m, rad) makes the fit suspect."""
    sigma_ee_position: float | None
    """Given: the flange pose's position noise of one sample (m); ``None``: its windows'."""
    sigma_ee_rotation: float | None
    """Given: the flange pose's rotation noise of one sample (rad); ``None``: its windows'."""


ArmSpec = ProblemSpec[ArmData, ArmRobot, ArmOptions, ArmNoise, TransformNames, ArmPlan | None]
"""An arm problem file."""
SETTINGS: Mapping[str, type] = {"data": ArmData, "robot": ArmRobot, "options": ArmOptions,
                                "noise": ArmNoise, "outputs": TransformNames, "plan": ArmPlan}
"""The records of :attr:`ArmKind.settings <casadi_calib.kinds.arm.ArmKind.settings>`."""

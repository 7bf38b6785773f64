"""What to read from a recording: one request per stream, named by the caller.

rec.read({"tool": PoseTopic("/vicon/tool/tool"), "q": JointTopic("/joint_states", names)})
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

POSE_TYPES = (
    "geometry_msgs/msg/TransformStamped",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)
"""Message types a :class:`PoseTopic` accepts (Odometry: its pose, PoseWithCovariance: its mean)."""


@dataclass(frozen=True)
class PoseTopic:
    """A pose topic (TransformStamped, PoseStamped, PoseWithCovarianceStamped, Odometry)."""

    topic: str


@dataclass(frozen=True)
class JointTopic:
    """A JointState topic; ``names`` picks and orders joints (``None``: the first message's)."""

    topic: str
    names: Sequence[str] | None = None


@dataclass(frozen=True)
class WrenchTopic:
    """A WrenchStamped topic."""

    topic: str


@dataclass(frozen=True)
class TfLookup:
    """``T_pc`` of ``frame`` {c} in ``reference`` {p} from the TF tree on ``topics``."""

    frame: str
    reference: str
    topics: tuple[str, ...] = ("/tf", "/tf_static")
    max_gap_s: float | None = None


Request = PoseTopic | JointTopic | WrenchTopic | TfLookup


def request_key(request: Request) -> tuple[object, ...]:
    """What a request asks of its topic; TF lookups all ask the same (every transform)."""
    if isinstance(request, TfLookup):
        return ("TF",)
    if isinstance(request, JointTopic):
        return ("JointTopic", None if request.names is None else tuple(request.names))
    return (type(request).__name__,)

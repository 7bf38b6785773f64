"""result.json's ``frames``: per estimated transform the frames it relates."""

from __future__ import annotations

from dataclasses import dataclass

from casadi_calib.records.json_types import JsonObject


@dataclass(frozen=True)
class FramePair:
    """The transform's parent frame (the one it is expressed in) and child frame."""

    parent: str
    child: str

    def to_json(self) -> JsonObject:
        return {"parent": self.parent, "child": self.child}


@dataclass(frozen=True)
class ZeroPoseFrame:
    """vicon_bridge's zero pose: what it is, and the subject and segment it is written for."""

    meaning: str
    vicon_subject: str
    vicon_segment: str

    def to_json(self) -> JsonObject:
        return {"meaning": self.meaning, "vicon_subject": self.vicon_subject,
                "vicon_segment": self.vicon_segment}


Frame = FramePair | ZeroPoseFrame

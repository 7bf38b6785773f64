"""result.json's ``frames``: per estimated transform the frames it relates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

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


@dataclass(frozen=True)
class Picture:
    """What the report draws of a calibration (``svg.frames_view``), all in the frame
    ``frame``: named frames as their 4x4 poses in it (m), recorded positions, each an (N, 3)
    array (m) with its label, circles (label, centre (3), radius; m) in the x-y plane, and
    the views (``"xy"`` from above, ``"xz"`` from the side)."""

    frame: str
    frames: tuple[tuple[str, npt.NDArray[np.float64]], ...]
    points: tuple[tuple[str, npt.NDArray[np.float64]], ...] = ()
    caption: str = ""
    circles: tuple[tuple[str, npt.NDArray[np.float64], float], ...] = ()
    views: tuple[str, ...] = ("xy", "xz")

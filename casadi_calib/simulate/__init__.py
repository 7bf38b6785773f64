"""Simulated recordings of the calibration procedures, with their ground truth.

    rec = simulate("arm", Path("out"), fmt="mcap", config=SimConfig(seed=3, poses=10))
    rec.bag, rec.truth_path, rec.truth["T_ba"]

writes ``out/arm_mcap/`` (a ROS2 bag) and ``out/arm_mcap.truth.json``; see :mod:`.procedures` for
what each procedure does, :mod:`.config` for the sensor and ground-truth parameters and
:mod:`.joint_errors` for a true arm whose joint geometry differs from its model.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import pinocchio as pin

from casadi_calib.errors import InputError
from casadi_calib.outputs.folders import output_folder
from casadi_calib.simulate.config import RobotTruth, SensorModel, SimConfig
from casadi_calib.simulate.joint_errors import random_joint_errors
from casadi_calib.simulate.motion import MotionProfile
from casadi_calib.simulate.procedures import KINDS, generate
from casadi_calib.simulate.write import FORMATS, Format, bag_path, write_bag, write_truth

__all__ = [
    "FORMATS",
    "KINDS",
    "MotionProfile",
    "RobotTruth",
    "SensorModel",
    "SimConfig",
    "Simulated",
    "default_model",
    "random_joint_errors",
    "simulate",
]


@dataclass(frozen=True)
class Simulated:
    """Where a simulated recording was written, and its ground truth."""

    kind: str
    bag: Path
    truth_path: Path
    truth: dict[str, Any]
    topics: dict[str, str]


def default_model() -> Any:
    """The bundled mobile UR10 (``casadi_calib/data/mobile_ur10.urdf``) as a pinocchio.Model."""
    return pin.buildModelFromUrdf(str(files("casadi_calib") / "data" / "mobile_ur10.urdf"))


def simulate(
    kind: str,
    out_dir: str | Path,
    *,
    fmt: Format = "ros1",
    config: SimConfig | None = None,
    model: Any = None,
    name: str | None = None,
) -> Simulated:
    """Simulate procedure ``kind``; write its bag and ``<bag stem>.truth.json`` into ``out_dir``.

    The bag is ``<name>.bag`` (ROS1) or the directory ``<name>_<fmt>`` (ROS2); neither it nor
    the truth file may exist already.

    ``model`` is a pinocchio.Model with frames ``arm_base`` and ``ee`` (and optionally
    ``base_link``, ``tool`` for the nominal mount and tool poses); the default is
    :func:`default_model`. ``name`` defaults to ``kind``."""
    config = SimConfig() if config is None else config
    name = kind if name is None else name
    path = bag_path(Path(out_dir), name, fmt)
    truth_file = Path(out_dir) / f"{path.stem}.truth.json"
    if truth_file.exists():
        raise InputError(f"{truth_file} exists already; not overwriting")
    # a refused request (a joint named twice, an unknown procedure) writes nothing
    scenario = generate(kind, config, default_model() if model is None else model, fmt != "ros1")
    output_folder(out_dir)
    truth = {**scenario.truth, "format": fmt, "bag": path.name}
    write_bag(path, fmt, scenario.topics)
    truth_path = write_truth(truth_file, truth)
    return Simulated(kind, path, truth_path, truth, dict(truth["topics"]))

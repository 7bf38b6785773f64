"""What an arm problem estimates (:class:`ArmEstimates`) and keeps of its samples for
``casadi-calib verify`` (:class:`ArmArrays`)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from casadi_calib.io.samples import ArmSamples
from casadi_calib.records.estimates import (
    Estimate,
    Estimates,
    FloatArray,
    NamesEstimate,
    PlacementsEstimate,
    ReductionEstimate,
    TransformEstimate,
    VectorEstimate,
)
from casadi_calib.records.frames import Picture
from casadi_calib.records.solved import SolveArrays


@dataclass(frozen=True)
class ArmEstimates(Estimates):
    """What an arm problem estimates: the arm's mount ``T_ba`` ({a} in {b}) and, measuring
    poses, its tool ``T_et`` ({t} in {e}), or, measuring markers, each marker's position in
    {e} (m; ``markers``: by its offset's name, ``r_e_me`` for the one marker, ``r_e_<name>``
    for several, result.json's keys after ``T_ba``); with its geometry calibrated the joint
    offsets ``dq`` (rad) and those held at zero, the base-parameter reduction and the joints'
    calibrated URDF origins; with ``compliance`` each joint's compliance ``c`` (rad/(N m),
    0 where held)."""

    T_ba: TransformEstimate
    T_et: TransformEstimate | None = None
    markers: Mapping[str, VectorEstimate] = field(default_factory=dict)
    dq: VectorEstimate | None = None
    dq_held: NamesEstimate | None = None
    reduction: ReductionEstimate | None = None
    placements: PlacementsEstimate | None = None
    compliance: VectorEstimate | None = None

    def entries(self) -> Iterator[tuple[str, Estimate]]:
        """As :meth:`Estimates.entries`, each marker's offset under its own name."""
        for name, value in super().entries():
            if name == "markers":
                yield from self.markers.items()
            else:
                yield name, value

    def headline(self) -> str:
        """The frames' (or the markers') positions in mm."""
        parts = []
        for name, T in (("T_ba", self.T_ba), ("T_et", self.T_et)):
            if T is not None:
                xyz = ", ".join(f"{1e3 * v:+.1f}" for v in T.xyz)
                parts.append(f"{name} xyz [{xyz}] mm")
        for name, r in self.markers.items():
            xyz = ", ".join(f"{1e3 * v:+.1f}" for v in r.value)
            parts.append(f"marker {name} [{xyz}] mm")
        return "; ".join(parts)

    def picture(self, arrays: Mapping[str, object]) -> Picture | None:
        """The frames in {b}: {b}, the mount {a} = T_ba and, with a tool, the first sample's
        tool {t} = T_wb,0^-1 T_wt,0 as recorded and the flange {e} = T_bt,0 T_et^-1 where the
        calibrated tool puts it; the recorded tool positions T_wb,i^-1 T_wt,i in {b} (m)."""
        arm = arrays.get("arm")
        if not isinstance(arm, ArmArrays):
            return None
        T_wt = np.asarray(arm.samples.T_wt, dtype=float)
        if T_wt.ndim != 3 or not len(T_wt):
            return None
        T_bt = T_wt if arm.T_wb is None else np.linalg.inv(np.asarray(arm.T_wb, float)) @ T_wt
        frames: list[tuple[str, FloatArray]] = [("{b}", np.eye(4)), ("{a}", self.T_ba.T)]
        if self.T_et is not None:
            frames += [("{e}", T_bt[0] @ np.linalg.inv(self.T_et.T)), ("{t}", T_bt[0])]
        return Picture("{b}", tuple(frames), (("tool positions", T_bt[:, :3, 3]),),
                       "{b} the base, {a} the calibrated mount T_ba; {t} the first sample's "
                       "recorded tool and {e} its flange through the calibrated T_et; dots: "
                       "every sample's recorded tool position in {b}.")


@dataclass
class ArmArrays(SolveArrays):
    """The samples an arm problem was solved on, as weighted: the samples, the base's poses
    ``T_wb`` (N, 4, 4; None: no base) through the used zero pose, the covariances the tool's
    and the base's poses were weighted with (N, 6, 6; m^2, m rad, rad^2; None: the file's
    sigmas), the noise estimate's degrees of freedom and the robot model (Pinocchio; None:
    flange poses)."""

    samples: ArmSamples
    T_wb: FloatArray | None
    cov_T_wt: FloatArray | None
    cov_T_wb: FloatArray | None
    noise_dof: float
    model: object | None

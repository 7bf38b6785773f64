"""What an arm problem estimates (:class:`ArmEstimates`) and keeps of its samples for
``casadi-calib verify`` (:class:`ArmArrays`)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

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

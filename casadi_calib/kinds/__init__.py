"""The problem kinds, one module each, and their registry.

A kind (:class:`~casadi_calib.kinds.kind.Kind`) declares its keys per table, what it reads from
its recordings, how it solves (calling :mod:`casadi_calib.calibrations`), what it exports to
the problems that use it and which files it writes. Adding a kind is adding a module here
with a ``KIND`` and listing it below; nothing outside this package names a kind.
"""

from __future__ import annotations

from casadi_calib.kinds import arm, base, base_centre, base_yaw, force, whole_robot, zero_pose
from casadi_calib.kinds.kind import Kind, Solved

KINDS: dict[str, Kind] = {
    k.name: k
    for k in (base_yaw.KIND, base_centre.KIND, base.KIND, arm.KIND, force.KIND, zero_pose.KIND,
              whole_robot.KIND)
}
"""Every kind by its name, in the order the documentation lists them."""


def kind_named(name: str) -> Kind:
    """The kind called ``name`` (a KeyError for a name the parser would have refused)."""
    return KINDS[name]


__all__ = ["KINDS", "Kind", "Solved", "kind_named"]

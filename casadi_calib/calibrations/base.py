"""The mobile base's zero pose from its centre of rotation and forward direction (note secs. 2,
3.1, 3.2): :mod:`.base_centre` (eq. 2) and :mod:`.base_yaw` (eq. 3) take measured Vicon poses
``T_wv,i`` of the base's model {v}, recorded under the same active zero pose, which
:func:`base_zero_pose` is given. Angles in rad, positions in m.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from casadi_calib import lie
from casadi_calib.calibrations.base_centre import BaseCentre
from casadi_calib.calibrations.base_yaw import BaseYaw
from casadi_calib.calibrations.zero_pose import ZeroPose, zero_pose


def base_zero_pose(centre: BaseCentre, yaw: BaseYaw, *, active_zero_pose: Any = None) -> ZeroPose:
    """The base's zero pose, orientation and position together: ``T_vb = [C_z(theta_vb),
    r_v^bv]`` and ``Z = T_vb^-1 Z_0`` (so the translation is ``r_b^vb = -C_bv r_v^bv`` when
    ``Z_0 = I``), with the centre's and the yaw's covariances (independent) propagated.
    Both calibrations must come from poses recorded under the same ``active_zero_pose``."""
    T_vb = lie.transform(yaw.C_vb, centre.r_v_bv)
    cov = np.zeros((6, 6))
    # T_vb exp(xi): a translation error dr in {v} is xi_v = C_bv dr; a yaw error is xi_w,z.
    C_bv = yaw.C_bv
    cov_r = np.where(np.isfinite(centre.covariance), centre.covariance, 0.0)
    cov[:3, :3] = C_bv @ cov_r @ C_bv.T
    cov[5, 5] = yaw.std**2
    return zero_pose(T_vb, cov, active_zero_pose=active_zero_pose)

"""A problem's ``ipopt_options``: a key without a dot is IPOPT's own option and gets the
``ipopt.`` prefix (``max_iter``, tested in test_solve.py); a dotted key is passed as written;
``print_time`` is CasADi's own option of the solver, not IPOPT's."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.engine.parameters import SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.errors import SolveFailed
from tests.engine.pose_fit import flat, noisy, pose_fit_problem
from tests.engine.test_solve import random_pose


def test_dotted_options_and_print_time_are_passed_as_written(
    capfd: pytest.CaptureFixture[str],
) -> None:
    """``ipopt.max_iter`` (already prefixed) stops IPOPT after one iteration, as ``max_iter``
    does: it is not prefixed a second time. ``print_time`` goes to CasADi's nlpsol (there is
    no ``ipopt.print_time``; IPOPT would refuse it when the solver is built), which prints its
    timing table: its column headings are compared as text."""
    rng = np.random.default_rng(60)
    problem = Problem([SE3Block("T")], [pose_fit_problem().residuals[0]], backend="vm",
                      threads=1, ipopt_options={"ipopt.max_iter": 1, "print_time": True})
    capfd.readouterr()
    with pytest.raises(SolveFailed, match="Maximum_Iterations_Exceeded") as info:
        problem.solve({"pose": flat(noisy(rng, random_pose(rng), 10))})
    assert info.value.stats["iter_count"] == 1
    out = capfd.readouterr().out
    assert "t_proc" in out and "t_wall" in out

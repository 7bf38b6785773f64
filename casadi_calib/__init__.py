"""casadi_calib: calibrate mobile manipulators tracked by motion capture."""

# The engine module casadi_calib.solve is loaded before the name is bound to the function
# below, so that importing the module later does not rebind casadi_calib.solve to it.
from casadi_calib import solve as _engine_solve  # noqa: F401
from casadi_calib.constraints import Constraint
from casadi_calib.errors import CalibError, SpecError
from casadi_calib.io.spec import ProblemSpec, load_problem
from casadi_calib.parameters import Prior, SE3Block, SO3Block, VectorBlock
from casadi_calib.pipeline import Solved, solve, solve_problem
from casadi_calib.problem import Problem
from casadi_calib.residuals import Noise, Observations, Residual, cauchy, huber
from casadi_calib.result import Result

__version__ = "0.1.0"

__all__ = [
    "CalibError",
    "Constraint",
    "Noise",
    "Observations",
    "Prior",
    "Problem",
    "ProblemSpec",
    "Residual",
    "Result",
    "SE3Block",
    "SO3Block",
    "Solved",
    "SpecError",
    "VectorBlock",
    "__version__",
    "cauchy",
    "huber",
    "load_problem",
    "solve",
    "solve_problem",
]

"""casadi_calib: calibrate mobile manipulators tracked by motion capture."""

from typing import TYPE_CHECKING

from casadi_calib.engine import (
    Constraint,
    Noise,
    Observations,
    Prior,
    Problem,
    Residual,
    Result,
    SE3Block,
    SO3Block,
    VectorBlock,
    cauchy,
    huber,
)
from casadi_calib.errors import CalibError, SpecError
from casadi_calib.outputs.provenance import package_version
from casadi_calib.pipeline import Solved, load_problem, solve, solve_problem
from casadi_calib.problem_file.spec import ProblemSpec

if TYPE_CHECKING:
    __version__: str
else:  # run time only, so that a type checker still refuses any other missing name

    def __getattr__(name: str) -> str:
        """``casadi_calib.__version__``: pyproject.toml's version, read from the installed
        package's metadata when asked (not at import: no file access then)."""
        if name == "__version__":
            return package_version()
        raise AttributeError(f"module 'casadi_calib' has no attribute {name!r}")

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

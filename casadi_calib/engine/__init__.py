"""The generic least-squares engine: parameter blocks on manifolds, one-sample residuals mapped
over numpy samples, constraints and priors, IPOPT with a Gauss-Newton Hessian, covariance and
identifiability, compiled residuals (the native path, :mod:`.native`, and its one switch).

It knows nothing of problem kinds, recordings, problem files or the command line; the modules
depend on each other in one direction::

    parameters, residuals, constraints  ->  problem (+ evaluation, native/)  ->  solve
                                                                     (uncertainty, result)

``Problem.solve`` calls :func:`casadi_calib.engine.solve.solve`, which takes the problem it is
given without importing :mod:`~casadi_calib.engine.problem` (only for type checking).
"""

from casadi_calib.engine.constraints import Constraint
from casadi_calib.engine.memory import keep_freed_memory
from casadi_calib.engine.parameters import Prior, SE3Block, SO3Block, VectorBlock
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Loss, Noise, Observations, Residual, cauchy, huber
from casadi_calib.engine.result import Result
from casadi_calib.engine.solve import cost_at, se3_thresholds, solve

__all__ = [
    "Constraint",
    "Loss",
    "Noise",
    "Observations",
    "Prior",
    "Problem",
    "Residual",
    "Result",
    "SE3Block",
    "SO3Block",
    "VectorBlock",
    "cauchy",
    "cost_at",
    "huber",
    "keep_freed_memory",
    "se3_thresholds",
    "solve",
]

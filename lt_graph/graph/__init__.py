"""Factor-graph estimation: the Python-driven LM / GN solver and marginal covariances.

The factors themselves live in the top-level ``factors`` package; symbol conventions in
:mod:`lt_graph.graph.keys`.
"""

from .marginals import JointCovariance, Marginals, joint_covariance, position_covariances
from .solver import SolverParams, SolverResult, colamd_ordering, gauss_newton, levenberg_marquardt, optimize

__all__ = ["SolverParams", "SolverResult", "optimize", "levenberg_marquardt", "gauss_newton", "colamd_ordering",
           "Marginals", "JointCovariance", "position_covariances", "joint_covariance"]

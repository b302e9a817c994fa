"""IMM / RMIMM front end: forward filtering of kinematic laser-tracker logs (Ulrich sections III-V).

Module map (one concept each):

* :mod:`~lt_graph.imm.gaussian`    -- log-domain Gaussian densities, log-sum-exp (eq. 15)
* :mod:`~lt_graph.imm.kalman`      -- KF / EKF predict and update, single or stacked (eq. 11, 12)
* :mod:`~lt_graph.imm.unscented`   -- UKF, and the closed-form UKF prediction of the CT model (IV.C)
* :mod:`~lt_graph.imm.mixing`      -- common state of models of different dimensions, mixing (eq. 7-10)
* :mod:`~lt_graph.imm.measurement` -- the tracker reading model per model, latency (eq. 1, 21, 31-33),
  the manufacturer's specification
* :mod:`~lt_graph.imm.imm`         -- the IMM / RMIMM estimator (eq. 13-18)
* :mod:`~lt_graph.imm.run`         -- :func:`run_filter`: a method over a whole log -> ``PathEstimate``
* :mod:`~lt_graph.imm.metrics`     -- mean sigma, RMSE, NEES/ANEES, corner overshoot, mode-detection delay
* :mod:`~lt_graph.imm.comparison`  -- the Table II analogue

Compiled code: the per-step arithmetic is numba-compiled (``@njit(cache=True)``) scalar
kernels, one per piece of logic, each in the module of its concept (``*_into`` and
``*_step`` functions; the motion models' formulas in :mod:`lt_graph.models.motion`).  The
numpy functions of each module and the :class:`IMMEstimator` methods call these kernels;
:func:`run_filter` runs a whole log's loop inside compiled code with the same kernels.
The first use in a fresh checkout compiles them once; numba caches the machine code in
``__pycache__`` and later processes load it instead (``python -m bench imm_step`` reports
both start-ups: ``docs/benchmarks.md``).  The cache
of this package is invalidated by an edit of any kernel source (:mod:`~lt_graph.imm._cache`).

Entry point for the CLI (``lt-graph filter LOG --scene SCENE --method M --out DIR``)::

    from lt_graph.io.inputs import read_inputs
    from lt_graph.io.path import write_path
    from lt_graph.imm import run_filter
    inputs = read_inputs(log_path, scene_path)
    write_path(out / "path.csv", run_filter(inputs.log, inputs.scene, method))
"""

from . import _cache  # noqa: F401  (first: the numba cache of the kernels defined below)
from .comparison import Comparison, compare
from .imm import IMMEstimator, IMMSettings, ModelFilter
from .measurement import PointMeasurement, TrackerReading, readings_of, specification_covariance
from .run import METHODS, FilterOptions, run_filter

__all__ = ["run_filter", "FilterOptions", "METHODS", "IMMEstimator", "IMMSettings", "ModelFilter",
           "TrackerReading", "PointMeasurement", "readings_of", "specification_covariance", "compare",
           "Comparison"]

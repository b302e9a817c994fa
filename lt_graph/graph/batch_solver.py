"""Levenberg-Marquardt on a :class:`~lt_graph.graph.batched.BatchProblem`: the rules of :mod:`.solver`, the
linear algebra of :mod:`.arrow`.

The loop is :func:`lt_graph.graph.solver.optimize` (GTSAM's ``LevenbergMarquardtOptimizer``) step for
step, with the same :class:`~lt_graph.graph.solver.SolverParams`: the damping ``lambda I`` on every
variable, a step accepted when the linearised decrease exceeds eps times the old linearised error and
the model fidelity exceeds ``min_model_fidelity``, the same lambda updates and stopping rules.  Only
the evaluation (batched) and the solve (arrowhead elimination, linear in the epochs) differ; the
linearised decrease is ``-g^T delta - 1/2 delta^T H delta = -1/2 g^T delta + 1/2 lambda |delta|^2``
(from ``(H + lambda I) delta = -g``), so ``H`` is never kept: each trial linearises and factorises in one
pass (:meth:`~lt_graph.graph.batched.BatchProblem.linearize_factored`); a rejected step repeats that pass at
the same point with the larger lambda.
"""

from __future__ import annotations

import time

import numpy as np

from .arrow import NotPositiveDefinite
from .batched import BatchProblem, BatchValues
from .solver import SolverParams, SolverResult, outer_verdict, search_lambda

__all__ = ["optimize_batched"]


def _dot(a: tuple, b: tuple) -> float:
    return float(sum(np.vdot(x, y) for x, y in zip(a, b)))


def optimize_batched(problem: BatchProblem, initial: BatchValues, params: SolverParams | None = None,
                     progress=None, overwrite: bool = False) -> SolverResult:
    """Minimise ``problem.error`` from ``initial``; the result's ``values`` is a ``BatchValues``.

    ``initial`` is not modified unless ``overwrite`` (then its arrays are the loop's first buffer: one state
    array less for a warm start the caller no longer needs).  ``progress(iteration, error)`` is called after
    every outer iteration.
    """
    p = params or SolverParams()
    if p.method not in ("lm", "gn"):
        raise ValueError(f"method must be 'lm' or 'gn', got {p.method!r}")
    start = time.perf_counter()
    values = initial if overwrite else initial.copy()
    trial = initial.copy()  # the two buffers of the loop: no array of the log's size allocated per step
    del initial
    error = problem.error(values)
    result = SolverResult(values, error, error, 0, 0, p.lambda_initial, False, "", [])
    if error <= p.error_tol:
        result.converged, result.reason = True, "error below error_tol"
        return result
    if p.max_iterations <= 0:
        result.reason = "max_iterations"
        return result
    lam, factor = p.lambda_initial, p.lambda_factor
    iterations = inner = 0
    reason = ""
    converged = False
    while True:
        current = error
        if p.method == "gn":
            try:
                system, _ = problem.linearize_factored(values, 0.0)
                delta = system.solve(0.0, in_place=True)
            except NotPositiveDefinite as exc:
                raise RuntimeError("Gauss-Newton: indeterminate linear system (under-constrained variables?)") from exc
            trial = problem.retract(values, delta, out=trial)
            values, trial = trial, values
            error = problem.error(values)
            iterations += 1
            inner += 1
        else:
            def attempt(lam):
                try:  # linearised and factorised in one pass with this lambda (a rejected step repeats it)
                    system, old_linear = problem.linearize_factored(values, lam)
                    delta = system.solve(lam, in_place=True)
                except NotPositiveDefinite:
                    return None

                def evaluate():
                    nonlocal trial
                    trial = problem.retract(values, delta, out=trial)
                    return problem.error(trial)
                return -0.5 * system.gradient_step + 0.5 * lam * _dot(delta, delta), old_linear, evaluate

            accepted, error, lam, factor, tries, why = search_lambda(p, lam, factor, error, attempt)
            inner += tries
            if accepted:
                values, trial = trial, values
                iterations += 1
            reason = why or reason
        result.errors.append(error)
        if progress is not None:
            progress(iterations, error)
        stop, converged, reason = outer_verdict(p, iterations, current, error, reason)
        if stop:
            break
    result.values, result.error = values, error
    result.iterations, result.inner_iterations, result.lambda_ = iterations, inner, lam
    result.converged, result.reason = bool(converged), reason
    result.seconds = time.perf_counter() - start
    return result

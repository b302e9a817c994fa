"""Levenberg-Marquardt and Gauss-Newton driven from Python, in linear time on CustomFactor graphs.

Why (``shared/notes/gtsam-python.md`` section 1): GTSAM's C++ optimizers hand every
``CustomFactor`` callback a fresh Python copy of the whole ``Values``, so one iteration costs
O(N^2) on a graph of N Python factors.  Here the ``Values`` is owned by Python and
``graph.linearize(values)`` / ``graph.error(values)`` pass that very object to the callbacks:
no copy, linear time.  The linear algebra stays in C++ (``GaussianFactorGraph.optimize`` with
a fixed COLAMD ordering, multifrontal Cholesky as GTSAM's default, or QR: ``SolverParams.elimination``).

The loop is GTSAM's ``LevenbergMarquardtOptimizer`` (4.x) step for step, with its defaults:

* damping: a prior ``sqrt(lambda) I`` (or ``sqrt(lambda) sqrt(diag(J^T J))`` clamped to
  ``[min_diagonal, max_diagonal]`` with ``diagonal_damping``) on every variable;
* a trial step is accepted when the linearized cost decreases by more than eps times its
  old value and the model fidelity (nonlinear / linearized decrease) exceeds
  ``min_model_fidelity``; then lambda /= factor (fixed factor) or Nielsen's update;
  otherwise lambda *= factor, giving up at ``lambda_upper_bound``; the lambda search stops
  early when the nonlinear cost change is below ``relative_error_tol * error``;
* outer loop (``NonlinearOptimizer::defaultOptimize``): stop at ``max_iterations``, when
  the error is <= ``error_tol``, or when the decrease is <= ``absolute_error_tol`` or the
  relative decrease <= ``relative_error_tol``.

Only the comparison test and ``bench/solver.py`` run ``gtsam.LevenbergMarquardtOptimizer``
on CustomFactor graphs (through :func:`gtsam_levenberg_marquardt`, which says so).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import gtsam

__all__ = ["SolverParams", "SolverResult", "optimize", "levenberg_marquardt", "gauss_newton", "colamd_ordering",
           "hub_ordering",
           "gtsam_levenberg_marquardt"]

_EPS = np.finfo(float).eps


@dataclass
class SolverParams:
    """Stopping rules and damping; the defaults are GTSAM's ``LevenbergMarquardtParams``."""

    method: str = "lm"  # "lm" (Levenberg-Marquardt) | "gn" (Gauss-Newton)
    max_iterations: int = 100
    relative_error_tol: float = 1e-5
    absolute_error_tol: float = 1e-5
    error_tol: float = 0.0
    lambda_initial: float = 1e-5
    lambda_factor: float = 10.0
    lambda_upper_bound: float = 1e5
    lambda_lower_bound: float = 0.0
    min_model_fidelity: float = 1e-3
    use_fixed_lambda_factor: bool = True
    diagonal_damping: bool = False
    min_diagonal: float = 1e-6
    max_diagonal: float = 1e32
    ordering: gtsam.Ordering | None = None  # None: COLAMD of the graph, computed once
    constrained_last: Sequence[int] | None = None  # keys COLAMD must eliminate last
    hub_degree: int | None = None  # variables in more factors are hubs (default max(64, 4 sqrt(#factors)))
    #: the dense elimination of the linear steps: "cholesky" (GTSAM's default, EliminatePreferCholesky) or "qr"
    #: (EliminateQR on the whitened Jacobian: the condition number is not squared, so priors that hold a
    #: component at 1e-9 next to micrometre readings keep the step; a calibration's choice)
    elimination: str = "cholesky"

    def to_gtsam(self) -> gtsam.LevenbergMarquardtParams:
        """The same settings as ``gtsam.LevenbergMarquardtParams`` (for the comparison)."""
        p = gtsam.LevenbergMarquardtParams()
        p.setMaxIterations(self.max_iterations)
        p.setRelativeErrorTol(self.relative_error_tol)
        p.setAbsoluteErrorTol(self.absolute_error_tol)
        p.setErrorTol(self.error_tol)
        p.setlambdaInitial(self.lambda_initial)
        p.setlambdaFactor(self.lambda_factor)
        p.setlambdaUpperBound(self.lambda_upper_bound)
        p.setlambdaLowerBound(self.lambda_lower_bound)
        p.setUseFixedLambdaFactor(self.use_fixed_lambda_factor)
        p.setDiagonalDamping(self.diagonal_damping)
        if self.ordering is not None:
            p.setOrdering(self.ordering)
        if self.elimination == "qr":
            p.setLinearSolverType("MULTIFRONTAL_QR")
        return p


@dataclass
class SolverResult:
    values: gtsam.Values
    error: float
    initial_error: float
    iterations: int
    inner_iterations: int
    lambda_: float
    converged: bool  # a tolerance was met (not the iteration limit, not lambda at its bound)
    reason: str
    errors: list[float] = field(default_factory=list)  # error after each outer iteration
    seconds: float = 0.0
    ordering: gtsam.Ordering | None = None


@dataclass
class _Plan:
    """The elimination plan, computed once: the full ordering and, with hubs, its split."""

    ordering: gtsam.Ordering
    head: gtsam.Ordering | None = None  # everything but the hubs, eliminated first
    tail: gtsam.Ordering | None = None  # the hubs


def _hub_split(ordering: gtsam.Ordering, hubs: Sequence[int]) -> _Plan:
    if not hubs:
        return _Plan(ordering)
    hub_set = set(int(k) for k in hubs)
    head, tail = gtsam.Ordering(), gtsam.Ordering()
    for i in range(ordering.size()):
        key = ordering.at(i)
        (tail if key in hub_set else head).push_back(key)
    return _Plan(ordering, head, tail)


def colamd_ordering(graph: gtsam.NonlinearFactorGraph, constrained_last: Sequence[int] | None = None,
                    hub_degree: int | None = None) -> gtsam.Ordering:
    """A fill-reducing COLAMD ordering (see :func:`hub_ordering`); hubs and ``constrained_last`` last."""
    return hub_ordering(graph, constrained_last, hub_degree)[0]


def hub_ordering(graph: gtsam.NonlinearFactorGraph, constrained_last: Sequence[int] | None = None,
                 hub_degree: int | None = None) -> tuple[gtsam.Ordering, list[int]]:
    """A fill-reducing COLAMD ordering, computed once; hub variables and ``constrained_last`` go last.

    A hub is a variable in more than ``hub_degree`` factors (default ``max(64, 4 sqrt(n_factors))``):
    a tracker's pose, latency or offset read by thousands of readings.  COLAMD's time grows
    quadratically with such dense columns (one tracker pose on a chain of N epochs makes the
    ordering O(N^2)), so they are left out of the COLAMD problem and appended last, by increasing
    degree; that is also where they belong for fill.  Without hubs (and ``constrained_last``)
    this is exactly GTSAM's default ``Ordering.Colamd(graph)``.  Returns (ordering, hubs).

    Hubs also slow GTSAM's elimination: building the elimination tree walks from every
    factor on a hub up to its root (O(N^2) on a chain of N epochs).  The solver therefore
    eliminates everything but the hubs first (``eliminatePartialSequential``), solves the small
    system left on the hubs, and back-substitutes (``GaussianBayesNet.optimize(given)``): the same
    linear solve, linear time.
    """
    n_factors = graph.size()
    threshold = hub_degree if hub_degree is not None else max(64, int(4 * math.sqrt(max(n_factors, 1))))
    factor_keys = []
    degree: dict[int, int] = {}
    for i in range(n_factors):
        factor = graph.at(i)
        if factor is None:
            continue
        ks = [int(k) for k in factor.keys()]
        factor_keys.append(ks)
        for k in ks:
            degree[k] = degree.get(k, 0) + 1
    last = [int(k) for k in (constrained_last or ())]
    hubs = sorted((k for k, d in degree.items() if d > threshold and k not in last), key=lambda k: (degree[k], k))
    if not hubs:
        if last:
            return gtsam.Ordering.ColamdConstrainedLastNonlinearFactorGraph(graph, last), []
        return gtsam.Ordering.ColamdNonlinearFactorGraph(graph), []
    excluded = set(hubs) | set(last)
    symbolic = gtsam.SymbolicFactorGraph()
    for ks in factor_keys:
        ks = [k for k in ks if k not in excluded]
        if not ks:
            continue
        if len(ks) <= 4:
            symbolic.push_factor(*ks)
        else:  # a clique of pairs has the same fill structure for COLAMD's purposes
            for a in range(len(ks)):
                for b in range(a + 1, len(ks)):
                    symbolic.push_factor(ks[a], ks[b])
    ordering = gtsam.Ordering.ColamdSymbolicFactorGraph(symbolic) if symbolic.size() else gtsam.Ordering()
    placed = set(ordering.at(i) for i in range(ordering.size()))
    for k in degree:  # variables only connected to hubs
        if k not in excluded and k not in placed:
            ordering.push_back(k)
    for k in hubs + last:
        ordering.push_back(k)
    return ordering, hubs + last


def _check_convergence(p: SolverParams, current: float, new: float) -> tuple[bool, str]:
    if new <= p.error_tol:
        return True, "error below error_tol"
    decrease = current - new
    relative = decrease / current if current != 0.0 else 0.0
    if p.relative_error_tol and relative <= p.relative_error_tol:
        return True, "relative decrease below relative_error_tol" if decrease >= 0 else "error increased"
    if decrease <= p.absolute_error_tol:
        return True, "absolute decrease below absolute_error_tol" if decrease >= 0 else "error increased"
    return False, ""


class _Damping:
    """Damping priors per lambda (cached: lambda takes few distinct values)."""

    def __init__(self, dims: dict[int, int]):
        self.keys = sorted(dims)
        self.dims = dims
        self.cache: dict[float, gtsam.GaussianFactorGraph] = {}

    def graph(self, lam: float, sqrt_diagonal: dict[int, np.ndarray] | None) -> gtsam.GaussianFactorGraph:
        if sqrt_diagonal is None and lam in self.cache:
            return self.cache[lam]
        g = gtsam.GaussianFactorGraph()
        sigma = 1.0 / math.sqrt(lam) if lam > 0.0 else math.inf
        models: dict[int, gtsam.noiseModel.Base] = {}
        eyes: dict[int, np.ndarray] = {}
        zeros: dict[int, np.ndarray] = {}
        for key in self.keys:
            dim = self.dims[key]
            if dim not in models:
                models[dim] = gtsam.noiseModel.Isotropic.Sigma(dim, sigma)
                eyes[dim] = np.eye(dim)
                zeros[dim] = np.zeros(dim)
            a = eyes[dim] if sqrt_diagonal is None else np.diag(sqrt_diagonal[key])
            g.push_back(gtsam.JacobianFactor(key, a, zeros[dim], models[dim]))
        if sqrt_diagonal is None:
            if len(self.cache) > 16:
                self.cache.clear()
            self.cache[lam] = g
        return g


def _sqrt_hessian_diagonal(linear: gtsam.GaussianFactorGraph, dims: dict[int, int], p: SolverParams):
    """sqrt(clamp(diag(A^T A))) per key, from the sparse whitened Jacobian (keys in sorted order)."""
    ij = linear.sparseJacobian_()
    cols, vals = ij[1].astype(np.intp) - 1, ij[2]
    keys = sorted(dims)
    n = sum(dims[k] for k in keys)
    keep = cols < n
    diag = np.bincount(cols[keep], weights=vals[keep] ** 2, minlength=n)
    diag = np.sqrt(np.clip(diag, p.min_diagonal, p.max_diagonal))
    out, offset = {}, 0
    for k in keys:
        out[k] = diag[offset:offset + dims[k]]
        offset += dims[k]
    return out


def _solve(system: gtsam.GaussianFactorGraph, plan: _Plan, elimination: str = "cholesky"):
    try:
        if elimination == "qr":
            if plan.tail is None:
                return system.optimize(plan.ordering, gtsam.EliminateQR)
            bayes_net, rest = system.eliminatePartialSequential(plan.head, gtsam.EliminateQR)
            return bayes_net.optimize(rest.optimize(plan.tail, gtsam.EliminateQR))
        if plan.tail is None:
            return system.optimize(plan.ordering)
        bayes_net, rest = system.eliminatePartialSequential(plan.head)
        return bayes_net.optimize(rest.optimize(plan.tail))
    except RuntimeError as exc:
        if "ndetermin" in str(exc):
            return None
        raise


def trial_verdict(p: SolverParams, error: float, new_error: float, lin_change: float, old_linear: float
                  ) -> tuple[bool, bool, float]:
    """GTSAM's test of one damped step with a non-negative linearised decrease: ``(success, stop the lambda
    search, model fidelity)``."""
    success = stop_search = False
    fidelity = 0.0
    cost_change = error - new_error
    if lin_change > _EPS * old_linear:
        fidelity = cost_change / lin_change
        success = fidelity > p.min_model_fidelity
    if abs(cost_change) < p.relative_error_tol * error:
        stop_search = True
    return success, stop_search, fidelity


def next_lambda(p: SolverParams, lam: float, factor: float, success: bool, fidelity: float) -> tuple[float, float]:
    """``(lambda, factor)`` after an accepted (fixed factor or Nielsen's update, at least the lower bound) or a
    rejected step."""
    if success:
        if p.use_fixed_lambda_factor:
            lam = lam / factor
        else:
            lam = lam * max(1.0 / 3.0, 1.0 - (2.0 * fidelity - 1.0) ** 3)
            factor = 2.0 * factor
        return max(p.lambda_lower_bound, lam), factor
    return lam * factor, factor if p.use_fixed_lambda_factor else 2.0 * factor


def search_lambda(p: SolverParams, lam: float, factor: float, error: float, attempt
                  ) -> tuple[bool, float, float, float, int, str]:
    """GTSAM's ``tryLambda`` loop, for every engine's Levenberg-Marquardt: damped steps with growing lambda until
    one is accepted, the search stops (no relative change) or lambda reaches its upper bound.

    ``attempt(lam)``: None when the damped system cannot be solved, else ``(linearised decrease, linearised
    error at zero, new_error)`` with ``new_error()`` the nonlinear error at the step (called only for a
    non-negative decrease).  Returns ``(accepted, error, lambda, factor, inner iterations, reason)``: when
    accepted, the step is the last one ``attempt`` made, for the caller to take (reason non-empty at the upper
    bound).
    """
    tries = 0
    while True:
        trial = attempt(lam)
        success = stop_search = False
        fidelity = 0.0  # unused by a rejected step's lambda update
        new_error = error
        if trial is not None:
            lin_change, old_linear, evaluate = trial
            if lin_change >= 0.0:
                new_error = evaluate()
                success, stop_search, fidelity = trial_verdict(p, error, new_error, lin_change, old_linear)
        if success:
            lam, factor = next_lambda(p, lam, factor, True, fidelity)
            return True, new_error, lam, factor, tries + 1, ""
        if stop_search:
            return False, error, lam, factor, tries, ""
        lam, factor = next_lambda(p, lam, factor, False, fidelity)
        tries += 1
        if lam >= p.lambda_upper_bound:
            return False, error, lam, factor, tries, "lambda reached lambda_upper_bound"


def outer_verdict(p: SolverParams, iterations: int, current: float, error: float, reason: str
                  ) -> tuple[bool, bool, str]:
    """``NonlinearOptimizer::defaultOptimize``'s stop after an outer iteration: ``(stop, converged, reason)``."""
    if iterations >= p.max_iterations:
        reason = reason or "max_iterations"
        return True, _check_convergence(p, current, error)[0] and not reason.startswith("lambda"), reason
    converged, why = _check_convergence(p, current, error)
    if converged or not math.isfinite(current):
        reason = reason or why or "error not finite"
        return True, converged and not reason.startswith("lambda"), reason
    return False, False, ""


def optimize(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, params: SolverParams | None = None,
             callback: Callable[[int, float, float], None] | None = None) -> SolverResult:
    """Minimise ``graph.error`` from ``initial`` (not modified) by LM or GN, driven from Python.

    ``callback(iteration, error_before, error_after)`` runs after every outer iteration
    (as GTSAM's ``iterationHook``).  Never keep references to the Values handed to factors.
    """
    p = params or SolverParams()
    if p.method not in ("lm", "gn"):
        raise ValueError(f"method must be 'lm' or 'gn', got {p.method!r}")
    if p.elimination not in ("cholesky", "qr"):
        raise ValueError(f"elimination must be 'cholesky' or 'qr', got {p.elimination!r}")
    start = time.perf_counter()
    values = gtsam.Values(initial)  # Python-owned: callbacks get this object, no copies
    error = graph.error(values)
    initial_error = error
    result = SolverResult(values, error, initial_error, 0, 0, p.lambda_initial, False, "", [])
    if error <= p.error_tol:
        result.converged, result.reason = True, "error below error_tol"
        return result
    if p.max_iterations <= 0:
        result.reason = "max_iterations"
        return result
    if p.ordering is not None:
        plan = _Plan(p.ordering)
    else:
        plan = _hub_split(*hub_ordering(graph, p.constrained_last, p.hub_degree))
    result.ordering = plan.ordering
    dims = {int(k): int(d) for k, d in values.dims().items()}
    damping = _Damping(dims)
    lam, factor = p.lambda_initial, p.lambda_factor
    iterations = inner = 0
    reason = ""
    while True:
        current = error
        linear = graph.linearize(values)
        if p.method == "gn":
            delta = _solve(linear, plan, p.elimination)
            if delta is None:
                raise RuntimeError("Gauss-Newton: indeterminate linear system (under-constrained variables?)")
            values = values.retract(delta)
            error = graph.error(values)
            iterations += 1
            inner += 1
        else:
            sqrt_diag = _sqrt_hessian_diagonal(linear, dims, p) if p.diagonal_damping else None
            step: dict = {}

            def attempt(lam):
                system = gtsam.GaussianFactorGraph()
                system.push_back(linear)
                system.push_back(damping.graph(lam, sqrt_diag))
                delta = _solve(system, plan, p.elimination)
                if delta is None:
                    return None
                old_lin = linear.error(gtsam.VectorValues.Zero(delta))

                def evaluate():
                    step["values"] = values.retract(delta)
                    return graph.error(step["values"])
                return old_lin - linear.error(delta), old_lin, evaluate

            accepted, error, lam, factor, tries, why = search_lambda(p, lam, factor, error, attempt)
            inner += tries
            if accepted:
                values = step["values"]
                iterations += 1
            reason = why or reason
            step.clear()
        result.errors.append(error)
        if callback is not None:
            callback(iterations, current, error)
        stop, converged, reason = outer_verdict(p, iterations, current, error, reason)
        if stop:
            break
    result.values, result.error = values, error
    result.iterations, result.inner_iterations, result.lambda_ = iterations, inner, lam
    result.converged, result.reason = bool(converged), reason
    result.seconds = time.perf_counter() - start
    return result


def levenberg_marquardt(graph, initial, params: SolverParams | None = None, **overrides) -> SolverResult:
    """:func:`optimize` with ``method='lm'``; keyword overrides of :class:`SolverParams`."""
    p = SolverParams(**{**(vars(params) if params else {}), **overrides, "method": "lm"})
    return optimize(graph, initial, p)


def gauss_newton(graph, initial, params: SolverParams | None = None, **overrides) -> SolverResult:
    """:func:`optimize` with ``method='gn'`` (no damping, every step taken)."""
    p = SolverParams(**{**(vars(params) if params else {}), **overrides, "method": "gn"})
    return optimize(graph, initial, p)


def gtsam_levenberg_marquardt(graph, initial, params: SolverParams | None = None) -> tuple[gtsam.Values, float, int]:
    """GTSAM's C++ ``LevenbergMarquardtOptimizer`` with the same settings: for comparisons only.

    On graphs of CustomFactors it is O(N^2) (every callback copies the Values); the project
    uses :func:`optimize`.  Returns (values, error, iterations).
    """
    p = params or SolverParams()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, p.to_gtsam())
    values = optimizer.optimize()
    return values, graph.error(values), optimizer.iterations()

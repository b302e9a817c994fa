"""Compare two solutions of one factor graph in units of their marginal sigma, not raw units.

Why: a raw difference ``|a - b|`` between two optimizers' answers (or one optimizer and a closed
form) mixes metres, radians and metres per second, and for poorly determined components it is
rounding and stopping-rule noise magnified by the conditioning: it changes with the BLAS kernels
and the CPU (``test_gauss_newton_reaches_the_same_minimum`` failed at 1.87e-8 raw against 1e-8: a
velocity component whose sigma is 0.026 m/s: 9.7e-7 sigma apart).  Whitened by the marginal
covariance, a difference says how far apart the two answers are *relative to what the data
determine*, and the bounds that matter follow from the solvers' own tolerances:

* Near the minimum the graph error is ``f = f* + s^2 / 2``, s the *joint* whitened distance
  ``sqrt(d^T Sigma^-1 d)`` (GTSAM's error is chi^2 / 2 and the joint covariance Sigma is the
  inverse of the whitened ``J^T J``), and a Gauss-Newton / LM step from distance s lowers f by
  about ``s^2 / 2``.  The solvers stop (or LM rejects its last step) once that change is below
  ``max(relative_error_tol * f, absolute_error_tol)`` or lost in the rounding of f itself
  (:func:`cost_rounding`, the rounding of a difference of two evaluations), so each stops within
  ``sqrt(2 (max(rtol f, atol) + rounding))`` of the minimum: :func:`stopping_radius`.  Two such
  solutions are within twice that of each other.
* Each variable's own (marginal) whitened distance ``sqrt(d_k^T Sigma_kk^-1 d_k)`` is at most the
  joint one (it is the joint quadratic form minimised over the other variables), so a bound on
  the joint distance bounds :func:`max_sigma_difference`.
* Two runs that take the same steps (same accept / reject decisions) differ by rounding only.
  The iteration corrects the rounding of its earlier steps (it converges to the same point from
  anywhere near), so what is left is that of the last ones: a whitened residual is rounded to
  ~eps |h| / sigma (1e-10 for 5 m ranges at 1e-5 m), and the least-squares step maps a residual
  perturbation r to a whitened step of length at most |r| (a projection in those units), plus
  the solve's own eps * cond * |step| on a step that is by then tiny.  Hence 1e-6 sigma for
  such comparisons: 1e4 times the expected difference, still 1e-4 of a sigma.

Rounding scales with eps and the problem's own scales (eps |h| / sigma per whitened residual),
not with the machine, so bounds in these units are machine-independent.
"""

from __future__ import annotations

import numpy as np
import gtsam

from lt_graph.graph.marginals import Marginals

__all__ = ["sigma_differences", "max_sigma_difference", "shifted_by_sigma", "stopping_radius", "cost_rounding",
           "solver_floor", "SIGMA_CAP"]

SIGMA_CAP = 1e-3
"""No derived bound may exceed this (a bound computed from a solver's tolerances must stay a test): a disagreement
of 0.01 sigma is always caught."""


def sigma_differences(graph: gtsam.NonlinearFactorGraph, a: gtsam.Values, b: gtsam.Values,
                      marginals: Marginals | None = None) -> dict[int, float]:
    """Per variable of ``b``: ``sqrt(d^T Sigma^-1 d)``, d = ``b.localCoordinates(a)`` (a = b.retract(d)) and Sigma
    the marginal covariance at ``b`` (pass ``marginals`` to reuse one factorization)."""
    marginals = Marginals(graph, b) if marginals is None else marginals
    local = b.localCoordinates(a)
    out = {}
    for key in b.keys():
        d = np.atleast_1d(np.asarray(local.at(key), float))
        covariance = np.atleast_2d(marginals.covariance(key))
        out[int(key)] = float(np.sqrt(d @ np.linalg.solve(covariance, d)))
    return out


def max_sigma_difference(graph: gtsam.NonlinearFactorGraph, a: gtsam.Values, b: gtsam.Values,
                         marginals: Marginals | None = None) -> tuple[float, str]:
    """The largest of :func:`sigma_differences` and the variable it is on (``gtsam.DefaultKeyFormatter``)."""
    per_key = sigma_differences(graph, a, b, marginals)
    key = max(per_key, key=per_key.get)
    return per_key[key], gtsam.DefaultKeyFormatter(key)


def shifted_by_sigma(values: gtsam.Values, marginals: Marginals, key: int, n_sigma: float,
                     rng: np.random.Generator) -> gtsam.Values:
    """``values`` with variable ``key`` moved by exactly ``n_sigma`` marginal sigma (whitened length) along a random
    direction: for negative checks, a disagreement the comparisons must catch."""
    covariance = np.atleast_2d(marginals.covariance(key))
    u = rng.normal(size=covariance.shape[0])
    d = np.linalg.cholesky(covariance) @ (n_sigma * u / np.linalg.norm(u))
    delta = gtsam.VectorValues()
    for k, dim in values.dims().items():
        delta.insert(k, d if int(k) == int(key) else np.zeros(dim))
    return values.retract(delta)


def cost_rounding(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, marginals: Marginals,
                  rng: np.random.Generator, samples: int = 8) -> float:
    """How much ``graph.error`` moves by rounding alone near ``values``: the largest ``|f(x') - f(x) - m|`` over
    random moves of 1e-7 marginal sigma per variable (many ulps of every value), m the change the linearized graph
    predicts (exact to third order in the move, < 1e-18 here).  No solver can see a decrease below it."""
    f0 = graph.error(values)
    linear = graph.linearize(values)
    dims = {int(k): int(d) for k, d in values.dims().items()}
    factors = {k: np.linalg.cholesky(np.atleast_2d(marginals.covariance(k))) for k in dims}
    zero = linear.error(gtsam.VectorValues.Zero(values.zeroVectors()))
    worst = 0.0
    for _ in range(samples):
        delta = gtsam.VectorValues()
        for k, dim in dims.items():
            u = rng.normal(size=dim)
            delta.insert(k, factors[k] @ (1e-7 * u / np.linalg.norm(u)))
        predicted = linear.error(delta) - zero
        worst = max(worst, abs(graph.error(values.retract(delta)) - f0 - predicted))
    return worst


def stopping_radius(error: float, relative_error_tol: float, absolute_error_tol: float, rounding: float) -> float:
    """Joint whitened distance from the minimum within which an LM / GN loop may stop (see the module docstring)."""
    return float(np.sqrt(2.0 * (max(relative_error_tol * error, absolute_error_tol) + rounding)))


def solver_floor(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, relative_error_tol: float,
                 absolute_error_tol: float, marginals: Marginals | None = None, seed: int = 0) -> float:
    """:func:`stopping_radius` at ``values`` with the cost's rounding measured there (:func:`cost_rounding`)."""
    marginals = Marginals(graph, values) if marginals is None else marginals
    rounding = cost_rounding(graph, values, marginals, np.random.default_rng(seed))
    return stopping_radius(graph.error(values), relative_error_tol, absolute_error_tol, rounding)

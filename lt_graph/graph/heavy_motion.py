"""Student-t process noise: a motion whose density changes from interval to interval.

A Gaussian motion model gives every interval the same density ``q`` (its process noise ``Q(q)``).  A real
probe's motion is not so tidy: a robot's tool at "rest" vibrates with an amplitude that comes and goes, and
a Gaussian's one ``q`` is then too large for the quiet stretches and too small for the lively ones (the
held-out NIS of such a log has a heavy tail).  The Student-t process noise of Aravkin, Bell, Burke &
Pillonetto ("An l1-Laplace robust Kalman smoother", and its Student's t sequel: Aravkin, Burke &
Pillonetto 2014, "Robust and trend-following Student's t Kalman smoothers", SIAM J. Control Optim. 52(5),
eq. 2.2 and section 4) gives each interval ``k`` the density

    w_k ~ N(0, Q(q) / lambda_k),   lambda_k ~ Gamma(nu/2, nu/2)

(a Gaussian scale mixture: marginally a ``p``-dimensional t with ``nu`` degrees of freedom and scale
``Q(q)``).  Its MAP path is the fixed point of the iteratively reweighted least squares

    lambda_k = (nu + p) / (nu + r_k^T Q(q)^-1 r_k)                  (the t's EM weight, Lange et al. 1989 eq. 3)

with ``r_k`` the interval's process residual: each interval's density is ``q / lambda_k``.  ``p`` is the
number of rows its ``q`` scales (:data:`PSD_ROWS`: the position-velocity block of CV and rest, position-
velocity-acceleration of CA and CT); mode switches keep their own noise (weight 1).

The scales are rounded to :data:`~lt_graph.graph.batched.SCALE_GRID` steps in log2 (a few dozen classes of
interval covariance instead of one per interval: the batched problem's tables stay small); the smoothed
path's covariance is the Gaussian's at the final scales (conditional on them).

The shape ``nu`` is estimated (:func:`fit_motion_dof`) by the profile likelihood of the intervals' process
distances, deflated by their redundancy, as a ``p``-variate t against the Gaussian (the same likelihood-ratio
rule as the readings' t).  A held-out reading's prediction then mixes two tails, the path's (the process
noise, share ``a`` of its covariance) and the reading's own (share ``1 - a``): its effective dof is the
Welch-Satterthwaite formula of the GUM (JCGM 100:2008, eq. G.2b) over the two shares,
``1 / nu_eff = a^2 / nu_motion + (1 - a)^2 / nu_reading`` (:func:`effective_dof`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["PSD_ROWS", "student_scales", "scales_of_distances", "scales_changed", "reweight_motion", "MAX_REWEIGHTS", "effective_dof", "fit_motion_dof",
           "student_log_likelihood", "process_distances"]

#: the rows of an interval's whitened process residual that its mode's density scales
PSD_ROWS = {"cv": 6, "ca": 9, "ct": 9, "rest": 6}
#: iterations of the reweighting at most (each one a warm-started solve)
MAX_REWEIGHTS = 8
#: the reweighting stops when fewer than this share of the intervals change their scale's grid step
SETTLED_SHARE = 0.01


def process_distances(problem, values, motion: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(d2, p)``: each interval's ``r^T Q(q)^-1 r`` at the unscaled density (its whitened residual's squared
    norm over the density's rows, times the interval's current scale) and its row count ``p`` (0: a switch).
    ``motion``: ``problem.evaluate_motion(values)`` when the caller has it already."""
    motion = problem.evaluate_motion(values) if motion is None else motion
    r = motion["whitened"]
    rows = np.array([PSD_ROWS.get(m, 0) for m in motion["mode"]], np.int64)
    mask = np.arange(r.shape[1])[None, :] < rows[:, None]
    d2 = np.sum(np.where(mask, r, 0.0) ** 2, axis=1)
    if problem.interval_scales is not None:
        d2 = d2 * problem.interval_scales
    return d2, rows


def student_scales(problem, values, dof: float, base: np.ndarray | None = None) -> np.ndarray:
    """Each interval's density scale ``1 / lambda_k`` (module docstring) at ``values``; 1 for switches.
    ``base``: each interval's density scale before the t's (the speed schedule's,
    :mod:`lt_graph.models.speed_densities`): the t's weight is of the distance at that density, and multiplies it."""
    d2, p = process_distances(problem, values)
    return scales_of_distances(d2, p, dof, base)


def scales_of_distances(d2: np.ndarray, p: np.ndarray, dof: float, base: np.ndarray | None = None) -> np.ndarray:
    """:func:`student_scales` from the intervals' distances ``d2`` at the unscaled density and their row counts
    ``p`` (0: a switch, scale ``base`` or 1): ``base (nu + d2 / base) / (nu + p)``."""
    if base is None:
        return np.where(p > 0, (dof + d2) / (dof + np.maximum(p, 1)), 1.0)
    return np.where(p > 0, base * (dof + d2 / base) / (dof + np.maximum(p, 1)), base)


def scales_changed(old: np.ndarray | None, new: np.ndarray | None) -> int:
    """Intervals whose (grid-rounded) density scale differs between ``old`` and ``new`` (None: every interval
    at 1), the reweighting's settling count."""
    if old is None and new is None:
        return 0
    n = len(old if old is not None else new)
    old = np.ones(n) if old is None else old
    new = np.ones(n) if new is None else new
    return int(np.sum(np.abs(np.log2(new) - np.log2(old)) > 1e-9))


def reweight_motion(problem, values, dof: float, solve, say=None, passes: int = MAX_REWEIGHTS,
                    base: np.ndarray | None = None):
    """The Student-t process noise's MAP path: alternate :func:`student_scales` and ``solve(problem, values)
    -> result`` (a warm-started solve of the rescaled problem) until the scales settle, at most ``passes``
    times (the noise estimation's EM takes one per iteration: its own loop carries on).  Returns the list of
    the solves' results (the last one is the answer) and leaves ``problem`` at the final scales."""
    results = []
    modes = list(problem.interval_modes)
    for iteration in range(passes):
        old = problem.interval_scales
        problem.set_modes(modes, student_scales(problem, values, dof, base))
        if old is not None:
            changed = scales_changed(old, problem.interval_scales) / max(len(old), 1)
            if changed < SETTLED_SHARE:
                break
        result = solve(problem, values)
        results.append(result)
        values = result.values
        if say is not None:
            spread = np.percentile(problem.interval_scales, [5, 50, 95])
            say(f"Student-t process noise (nu = {dof:.3g}), pass {iteration + 1}: density scales "
                f"{spread[0]:.3g} / {spread[1]:.3g} / {spread[2]:.3g} (5 / 50 / 95 %)")
    return results


def student_log_likelihood(d2: np.ndarray, p: np.ndarray, dof: float | None) -> tuple[float, float]:
    """``(log L, scale)``: the log-likelihood of squared distances ``d2`` (each of ``p`` rows) as a ``p``-variate
    Student-t with ``dof`` (None: Gaussian) and a common scale ``c`` of its matrix, profiled (the t's EM
    fixed point ``c = sum w d2 / sum p``, Lange et al. 1989 eq. 3), constants common to both models dropped."""
    d2 = np.asarray(d2, float)
    p = np.asarray(p, float)
    if dof is None:
        c = float(np.sum(d2) / np.sum(p))
        return float(np.sum(-0.5 * p * np.log(c) - 0.5 * d2 / c)), c
    from scipy.special import gammaln

    c = float(np.sum(d2) / np.sum(p))
    for _ in range(200):
        w = (dof + p) / (dof + d2 / c)
        new = float(np.sum(w * d2) / np.sum(p))
        if abs(new / c - 1.0) < 1e-10:
            c = new
            break
        c = new
    ll = np.sum(gammaln(0.5 * (dof + p)) - gammaln(0.5 * dof) - 0.5 * p * np.log(0.5 * dof * c)
                - 0.5 * (dof + p) * np.log1p(d2 / (dof * c)))
    return float(ll), c


def effective_dof(process_share, reading_dof: float | None, motion_dof: float | None):
    """The Welch-Satterthwaite dof (module docstring) of predictions whose covariance is ``process_share`` the
    path's (Student-t ``motion_dof``) and the rest the reading's (``reading_dof``); None: both Gaussian.
    An array like ``process_share``, ``inf`` where the shares are Gaussian."""
    if reading_dof is None and motion_dof is None:
        return None
    a = np.clip(np.asarray(process_share, float), 0.0, 1.0)
    inverse = np.zeros_like(a)
    if motion_dof is not None:
        inverse = inverse + a ** 2 / motion_dof
    if reading_dof is not None:
        inverse = inverse + (1.0 - a) ** 2 / reading_dof
    with np.errstate(divide="ignore"):
        return np.where(inverse > 0.0, 1.0 / np.maximum(inverse, 1e-300), np.inf)


def fit_motion_dof(d2: np.ndarray, p: np.ndarray, modes: np.ndarray, bounds: tuple[float, float]
                   ) -> tuple[float, float, float]:
    """``(nu, sigma of nu, 2 (log L_t - log L_Gauss))``: the process noise's shape by the profile likelihood of
    the intervals' (deflated) squared distances ``d2`` of ``p`` rows, each mode with its own profiled scale
    (the densities are refitted per mode), one ``nu`` for all; its sigma from the profile's curvature in
    ``log nu`` (the observed information)."""
    from scipy.optimize import minimize_scalar

    d2, p, modes = np.asarray(d2, float), np.asarray(p, float), np.asarray(modes)
    groups = [np.flatnonzero(modes == m) for m in np.unique(modes)]
    groups = [k for k in groups if len(k)]

    def total(dof):
        return sum(student_log_likelihood(d2[k], p[k], dof)[0] for k in groups)

    found = minimize_scalar(lambda x: -total(float(np.exp(x))), bounds=tuple(np.log(bounds)), method="bounded",
                            options={"xatol": 0.01})
    dof = float(np.exp(found.x))
    h = 0.05
    curvature = (total(dof * np.exp(h)) - 2.0 * total(dof) + total(dof * np.exp(-h))) / h ** 2
    sigma = dof / np.sqrt(-curvature) if curvature < 0.0 else float("nan")
    return dof, float(sigma), 2.0 * (total(dof) - total(None))

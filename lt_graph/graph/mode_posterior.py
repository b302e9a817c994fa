"""Posterior probabilities of the motion modes: a log-domain forward-backward pass over the switching model.

The Viterbi pass of :func:`lt_graph.graph.smoother.viterbi_modes` gives the single most probable mode
sequence; this module gives, for every interval, the marginal posterior probability of each mode under the
*same* hidden Markov model (Rabiner 1989, "A tutorial on hidden Markov models and selected applications in
speech recognition", Proc. IEEE 77(2), sec. III.A, eq. 18-27: the forward-backward procedure, here in the log
domain, Rabiner's scaling replaced by log-sum-exp).

Contract (the conventions of ``viterbi_modes``):

* ``costs`` (n_intervals, 4): each interval's negative log-likelihood under cv, ca, ct and 'switch' (columns
  in that order, :func:`lt_graph.graph.smoother.state_costs`, :func:`factors.switching.interval_costs`); or
  (n_intervals, 3), cv, ca, ct only (no 'switch' emission: entering a mode costs its own column), as
  :func:`kinematic_costs` gives;
* ``models``: the scene's motion models (a subset of cv, ca, ct), the hidden states, in that order;
* the emission of interval ``k`` in mode ``m`` is ``costs[k, m]`` when interval ``k - 1`` was in ``m`` too (or
  ``k = 0``), and the 'switch' column when ``m`` is ca or ct entered from another mode (a CV interval entered
  from anything costs its own column);
* ``transition`` (r, r): the scene's Markov matrix, row = previous mode, column = next; start uniform ``1/r``.

The emission depends on the previous mode, so the model is a first-order HMM whose emission is attached to the
transition: ``alpha_k(j) = logsumexp_i(alpha_{k-1}(i) + log T_ij - e_k(i, j))`` and
``beta_k(i) = logsumexp_j(log T_ij - e_{k+1}(i, j) + beta_{k+1}(j))``, posterior
``gamma_k(j) = exp(alpha_k(j) + beta_k(j) - log Z)``.  The arg-max of the posterior per interval is the
minimum-Bayes-risk labelling for the count of wrong intervals (the Viterbi sequence minimises the risk of a
wrong *sequence*); both agree where the posterior is confident.

Which costs.  Over the switching factors' own costs (:func:`lt_graph.graph.smoother.state_costs`) the posterior is
as degenerate as the Viterbi sequence: at states smoothed under a mode, the richer mode always wins (CT over CA
by its turn-rate row, CA over CV by its acceleration rows: a tight continuation density against CV's broad idle
tie), so both say CT almost everywhere (figures: docs/anees.md).  :func:`kinematic_costs` compares the modes
fairly, as densities of the same three numbers (the smoothed acceleration along and across the velocity), and
:func:`path_mode_probabilities` is the posterior over them that the path rows carry (its agreement with the
simulated truth: docs/anees.md).

Per-epoch probabilities (:func:`epoch_probabilities`) follow :func:`lt_graph.graph.smoother.path_of`: row
``k + 1`` takes interval ``k``'s probabilities, row 0 the first interval's.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "emissions",
    "epoch_probabilities",
    "kinematic_costs",
    "log_evidence",
    "mode_posterior",
    "path_mode_probabilities",
    "posterior_modes",
]

MODE_NAMES = ("cv", "ca", "ct")


def emissions(costs: np.ndarray, models: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``(emission_same, emission_enter)`` (n, r): staying in a mode, and entering it from another one."""
    costs = np.asarray(costs, float)
    index = [MODE_NAMES.index(m) for m in models]
    same = costs[:, index]
    if costs.shape[1] < 4:  # no 'switch' column: entering a mode costs its own emission
        return np.ascontiguousarray(same), np.ascontiguousarray(same)
    enter = np.where(np.array([m in ("ca", "ct") for m in models]), costs[:, 3:4], same)
    return np.ascontiguousarray(same), np.ascontiguousarray(enter)


@njit(cache=True)
def _logsumexp(values):
    top = -np.inf
    for v in values:
        top = max(top, v)
    if top == -np.inf:
        return -np.inf
    total = 0.0
    for v in values:
        total += np.exp(v - top)
    return top + np.log(total)


@njit(cache=True)
def _forward_backward(emission_same, emission_enter, log_transition, start):
    """Log-domain forward and backward passes (compiled: one r x r step per interval)."""
    n, r = emission_same.shape
    alpha = np.empty((n, r))
    beta = np.empty((n, r))
    terms = np.empty(r)
    for j in range(r):
        alpha[0, j] = start[j] - emission_same[0, j]
    for k in range(1, n):
        for cur in range(r):
            for prev in range(r):
                e = emission_same[k, cur] if prev == cur else emission_enter[k, cur]
                terms[prev] = alpha[k - 1, prev] + log_transition[prev, cur] - e
            alpha[k, cur] = _logsumexp(terms)
    for j in range(r):
        beta[n - 1, j] = 0.0
    for k in range(n - 2, -1, -1):
        for prev in range(r):
            for cur in range(r):
                e = emission_same[k + 1, cur] if prev == cur else emission_enter[k + 1, cur]
                terms[cur] = log_transition[prev, cur] - e + beta[k + 1, cur]
            beta[k, prev] = _logsumexp(terms)
    return alpha, beta


def _passes(costs, transition, models):
    models = tuple(models)
    r = len(models)
    same, enter = emissions(costs, models)
    log_transition = np.log(np.clip(np.asarray(transition, float), 1e-300, None))
    start = np.full(r, -np.log(r))
    return _forward_backward(same, enter, np.ascontiguousarray(log_transition), start)


def mode_posterior(costs: np.ndarray, transition: np.ndarray, models: tuple[str, ...]) -> np.ndarray:
    """(n_intervals, r): the posterior probability of each of ``models`` per interval (module docstring).

    Rows sum to one.  An empty ``costs`` gives an empty (0, r) array.
    """
    r = len(models)
    if np.asarray(costs).shape[0] == 0:
        return np.zeros((0, r))
    alpha, beta = _passes(costs, transition, models)
    log_gamma = alpha + beta
    log_gamma -= log_gamma.max(axis=1, keepdims=True)
    gamma = np.exp(log_gamma)
    return gamma / gamma.sum(axis=1, keepdims=True)


def log_evidence(costs: np.ndarray, transition: np.ndarray, models: tuple[str, ...]) -> float:
    """``log p(costs)``: the log of the sum over every mode sequence of its probability (the forward pass's end)."""
    alpha, _ = _passes(costs, transition, models)
    top = alpha[-1].max()
    return float(top + np.log(np.exp(alpha[-1] - top).sum()))


def posterior_modes(costs: np.ndarray, transition: np.ndarray, models: tuple[str, ...]) -> list[str]:
    """The most probable mode of each interval (arg-max of :func:`mode_posterior`)."""
    probabilities = mode_posterior(costs, transition, models)
    return [models[i] for i in np.argmax(probabilities, axis=1)]


def epoch_probabilities(interval_probabilities: np.ndarray, models: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Per path row (n_intervals + 1): ``{"cv": p, "ca": p, "ct": p}``, as :func:`~lt_graph.graph.smoother.path_of`
    lays out the one-hot modes (row ``k + 1`` from interval ``k``, row 0 from interval 0); a mode not in
    ``models`` gets zeros."""
    p = np.asarray(interval_probabilities, float)
    n = p.shape[0]
    out = {m: np.zeros(n + 1 if n else 0) for m in MODE_NAMES}
    if n == 0:
        return out
    for j, m in enumerate(models):
        out[m][0] = p[0, j]
        out[m][1:] = p[:, j]
    return out


def kinematic_costs(states: np.ndarray, sigma_acceleration: float = 0.2, acceleration_scale: float | None = None,
                    min_speed: float = 1e-3) -> np.ndarray:
    """(n_intervals, 3): negative log-likelihoods (up to a common constant) of each interval's end state
    ``states[k + 1]`` (the common 10-state layout of :mod:`factors.switching`) under cv, ca and ct, from its
    acceleration ``a`` split along the velocity (tangential ``a_t``) and across it (normal ``a_n``, two
    components): cv ``a ~ N(0, s^2 I3)``; ca ``a_n ~ N(0, s^2 I2)``, ``a_t ~ N(0, A^2)`` (a straight line, any
    speed change); ct ``a ~ N(0, A^2 I3)`` (any acceleration); ``s = sigma_acceleration`` (the smoothed
    acceleration's noise), ``A = acceleration_scale`` (the target's accelerations; by default the 95th
    percentile of the smoothed ``|a|``, at least ``5 s``: the log's own scale, not a dataset's).  Below ``min_speed`` the
    direction of travel is unknown and all of ``a`` counts as normal.

    Each mode is a density of the *same* three numbers, so the modes compare fairly, unlike the switching
    factors' costs (:func:`factors.switching.interval_costs`), where the richer mode always wins at states
    smoothed under it (docs/anees.md).
    """
    states = np.asarray(states, float)
    a = states[1:, [2, 5, 8]]
    v = states[1:, [1, 4, 7]]
    speed = np.linalg.norm(v, axis=1)
    moving = speed > min_speed
    direction = np.where(moving[:, None], v / np.where(moving, speed, 1.0)[:, None], 0.0)
    a_t = np.sum(a * direction, axis=1)
    a2 = np.sum(a * a, axis=1)
    a_n2 = np.maximum(a2 - a_t**2, 0.0)
    if acceleration_scale is None:
        acceleration_scale = max(5.0 * sigma_acceleration, float(np.percentile(np.sqrt(a2), 95)) if len(a2) else 0.0)
    s2, big2 = sigma_acceleration**2, acceleration_scale**2
    ls, lb = np.log(sigma_acceleration), np.log(acceleration_scale)
    cv = 0.5 * a2 / s2 + 3 * ls
    ca = 0.5 * a_n2 / s2 + 2 * ls + 0.5 * a_t**2 / big2 + lb
    ct = 0.5 * a2 / big2 + 3 * lb
    return np.column_stack([cv, ca, ct])


def path_mode_probabilities(states: np.ndarray, models: tuple[str, ...], transition: np.ndarray
                            ) -> dict[str, np.ndarray]:
    """The path rows' smoothed mode probabilities (``{"cv": p, "ca": p, "ct": p}``, n_epochs each) from the
    smoothed ``states`` (n_epochs, 10): the forward-backward posterior over :func:`kinematic_costs` with the
    scene's ``models`` and Markov ``transition``, laid out by :func:`epoch_probabilities`."""
    states = np.asarray(states, float)
    if len(states) < 2:
        return {m: np.full(len(states), 1.0 if m == "cv" else 0.0) for m in MODE_NAMES}
    models = tuple(models)
    return epoch_probabilities(mode_posterior(kinematic_costs(states), transition, models), models)

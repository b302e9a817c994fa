"""How good a filtered path is, against the simulator's truth: what Ulrich's Table II lacks.

* **Mean standard deviation** (Table II): the mean over epochs of ``sqrt(trace P)`` of the
  3x3 position covariance (:attr:`PathEstimate.sigma_m`, the scalar of fig. 5 and 6).
* **RMSE**: ``sqrt(mean |p_hat - p_true|^2)`` (3-D), truth interpolated at each epoch.
* **NEES / ANEES** (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4): ``e^T P^-1 e`` per epoch,
  its mean over the N epochs, and the two-sided 95 % band of that mean for a consistent
  estimator, ``chi2_{3N}(0.025, 0.975) / N``.  The band assumes independent epochs; the
  errors of a 1 kHz filter are strongly correlated in time, so the band is a yardstick,
  not a test (a 3 dof mean of 3 is the target).
* **Corner overshoot** (fig. 8): at each true model change, the largest position error
  within the following ``window`` (0.3 s).
* **Mode-detection delay**: for each true change to a mode the filter has, the time until
  that mode first becomes the most probable one (``inf`` if not before the next change).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..io.path import PathEstimate
from ..io.truth import Truth

__all__ = ["mean_sigma", "position_errors", "rmse", "nees", "anees", "Consistency", "mode_changes",
           "corner_overshoot", "corner_overshoot_sigmas", "mode_detection_delay"]


def mean_sigma(path: PathEstimate, mask=None) -> float:
    """Table II: mean of ``sqrt(trace P_position)`` (m)."""
    sigma = path.sigma_m
    return float(np.mean(sigma if mask is None else sigma[mask]))


def position_errors(path: PathEstimate, truth: Truth) -> np.ndarray:
    """``p_hat - p_true`` (n, 3) at the path's epochs."""
    return path.position_m - truth.position_at(path.time_s)


def rmse(path: PathEstimate, truth: Truth, mask=None) -> float:
    e = position_errors(path, truth)
    if mask is not None:
        e = e[mask]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def nees(path: PathEstimate, truth: Truth) -> np.ndarray:
    """``e^T P^-1 e`` (n,) with the 3x3 position covariance."""
    e = position_errors(path, truth)
    return np.einsum("ni,ni->n", e, np.linalg.solve(path.covariance_m2, e[:, :, None])[:, :, 0])


@dataclass(frozen=True)
class Consistency:
    anees: float  # mean NEES (3 for a consistent estimator)
    lower: float  # 95 % band of the mean for N independent epochs
    upper: float
    count: int

    @property
    def inside(self) -> bool:
        return self.lower <= self.anees <= self.upper


def anees(path: PathEstimate, truth: Truth, mask=None, dof: int = 3) -> Consistency:
    """Mean NEES and its 95 % chi-square band (module docstring)."""
    values = nees(path, truth)
    if mask is not None:
        values = values[mask]
    n = len(values)
    lower, upper = stats.chi2.ppf([0.025, 0.975], dof * n) / n
    return Consistency(float(np.mean(values)), float(lower), float(upper), n)


def mode_changes(truth: Truth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times of the true mode changes, the mode before and the mode after (arrays)."""
    mode = np.asarray(truth.mode)
    k = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    return truth.time_s[k], mode[k - 1], mode[k]


def corner_overshoot(path: PathEstimate, truth: Truth, window_s: float = 0.3) -> np.ndarray:
    """Largest 3-D error within ``window_s`` after each true model change (m), one per change
    (NaN for a change outside the path's time span)."""
    times, _, _ = mode_changes(truth)
    error = np.linalg.norm(position_errors(path, truth), axis=1)
    start = np.searchsorted(path.time_s, times, side="left")
    stop = np.searchsorted(path.time_s, times + window_s, side="right")
    return np.array([error[a:b].max() if b > a else np.nan for a, b in zip(start, stop)])


def corner_overshoot_sigmas(path: PathEstimate, truth: Truth, window_s: float = 0.3,
                            before_s: float = 0.0) -> np.ndarray:
    """Per true model change: the largest ``|error| / sigma`` (sigma = sqrt(trace P), the reported scalar
    sigma of Table II and fig. 5) from ``before_s`` before the change to ``window_s`` after it.

    "No corner overshoot beyond 3 sigma" is this number <= 3 at every change.  For a consistent 3-D
    covariance ``|e|^2 / trace P`` has mean 1; exceeding 9 has a probability below 1e-5 per epoch
    with isotropic errors, so the bound holds unless the corner biases the estimate.  (A per-axis
    bound would be crossed by chance: a 0.3 s window at 1 kHz holds 900 per-axis samples.)
    """
    times, _, _ = mode_changes(truth)
    ratio = np.linalg.norm(position_errors(path, truth), axis=1) / path.sigma_m
    start = np.searchsorted(path.time_s, times - before_s, side="left")
    stop = np.searchsorted(path.time_s, times + window_s, side="right")
    return np.array([ratio[a:b].max() if b > a else np.nan for a, b in zip(start, stop)])


def mode_detection_delay(path: PathEstimate, truth: Truth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(delay_s, from_mode, to_mode)`` per true change to a mode the path has probabilities for.

    The delay is the time from the change until ``to_mode`` is first the filter's most
    probable mode, ``inf`` if that does not happen before the next true change; 0 if it
    already is at the change.
    """
    if not path.modes:
        raise ValueError("the path has no mode probabilities")
    names = list(path.modes)
    probabilities = np.column_stack([path.modes[n] for n in names])
    best = np.array(names)[np.argmax(probabilities, axis=1)]
    times, before, after = mode_changes(truth)
    ends = np.append(times[1:], np.inf)
    delays, froms, tos = [], [], []
    for t, t_end, a, b in zip(times, ends, before, after):
        if b not in names or not (path.time_s[0] <= t <= path.time_s[-1]):
            continue
        lo, hi = np.searchsorted(path.time_s, [t, t_end], side="left")
        hit = np.flatnonzero(best[lo:hi] == b)
        delays.append(path.time_s[lo + hit[0]] - t if len(hit) else np.inf)
        froms.append(a)
        tos.append(b)
    return np.array(delays, float), np.array(froms), np.array(tos)

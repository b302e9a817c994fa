"""The noise of a log estimated from the log: reading noise per tracker and component, the time-stamp
uncertainty, the Student-t shape and the motion densities, each with its sigma.

The model (:mod:`lt_graph.models.noise`): ``R_i = D_i C D_i + sigma_t^2 u_i u_i^T``, ``D_i = diag(a_c + b_c d_i)``,
per reading (Ulrich eq. 19-21 in the reading's components; ``C`` the identity for a spherical tracker, a
Cartesian tracker's three correlations estimated through Joe's partial correlations, :func:`correlations_of`),
optionally Student-t with ``dof``; each motion mode's
white-noise density ``q_m`` (Ulrich eq. 4-6: ``Q = q_m Qbar(dt)``).

**Method: iterated variance-component estimation** (Förstner 1979; Koch, *Parameter Estimation and
Hypothesis Testing in Linear Models*, 1999, section 3.6; as geodetic network adjustment estimates the
variances of observation groups).  Each iteration smooths with the current noise, then

* **readings**: every residual ``e_i`` of the smoothed solution is deflated by its redundancy,
  ``e~_i = L_i (I - h_i)^{-1/2} L_i^{-1} e_i`` with ``L_i L_i^T = R_i`` and the leverage
  ``h_i = L_i^{-1} J_i P J_i^T L_i^{-T}`` (``P`` the marginal covariance of the reading's epoch state or
  point): for the linearised model ``E[e_i e_i^T] = R_i - J_i P J_i^T``, so ``E[e~_i e~_i^T] = R_i`` — the
  matrix form of Förstner's redundancy numbers.  The parameters of ``R(theta)`` (and the Student-t
  ``dof``) are then the maximum-likelihood fit of ``e~_i ~ N(0, R_i(theta))`` (or ``t_dof``), a few
  unknowns over all readings (scipy's L-BFGS-B).  Their covariance is the sandwich
  ``A^-1 B A^-1`` of that fit (``A`` its Hessian, ``B`` the sum of the per-reading score products),
  which stays honest when the tails are heavier than the model;
* **motion**: each mode's density by Förstner's update ``q_m <- q_m * sum |r_k|^2 / sum (d_k - tr h_k)``
  over its intervals' psd-scaled whitened rows (``r_k``), ``h_k`` the rows' leverage from the joint
  marginal of the interval's two states (:func:`lt_graph.graph.arrow.joint_marginals`); its sigma
  ``q_m sqrt(2 / redundancy)``.

After the iterations, kinematic logs get two refinements from held-out innovations (each reading predicted by a
smooth without it, :func:`predictive_statistics`): the readings' noise refitted to them (the cross-validated
likelihood; a round that would put a component on its floor is not taken: there ``J P J^T`` alone covers the
innovations and says nothing of the readings' noise), then the motion densities scaled so that the held-out NIS
is their dof, one scale per decade of speed (:mod:`lt_graph.models.speed_densities`), or with the rest mode one
for the moving modes and one for the rest mode (innovation covariance matching, Mehra 1972:
:func:`matched_density_scales`).

The fixed point is the (restricted) maximum-likelihood estimate, EM's fixed point, reached in a few
iterations because the deflated residuals are unbiased at any current value (EM's update converges at the
rate of the leverages instead).  The Student-t is taken when it beats the Gaussian by a likelihood ratio
above :data:`HEAVY_TAIL_LR` (its ``dof`` an extra unknown; one ``dof`` shared by the log's trackers).

The process noise gets the same choice (``motion_dof``): a Student-t motion (Aravkin, Burke & Pillonetto
2014; :mod:`lt_graph.graph.heavy_motion`) whose shape is the profile-likelihood fit of the intervals'
redundancy-deflated process distances, kept by the same likelihood-ratio rule.  Each iteration then takes
one reweighting pass of the intervals' densities before its variance components (EM over the scale
mixture's latent scales and the densities together), so that the densities are those of the scale mixture.

A log's resolution is a floor of its noise: each column's quantisation step (:mod:`lt_graph.io.resolution`)
bounds ``a_c`` below by ``step / sqrt(12)`` (uniform rounding), stated in the result.

The leverages are over a reading's target and the tracker unknowns together, their cross-covariance included
(a latency is strongly anti-correlated with the path it shifts).

Limits, stated where they matter: trackers whose rows carry their own per-reading noise keep it; readings of
Leica-corrected and gimbal-mirror trackers are not estimated.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from scipy.optimize import minimize
from scipy.special import gammaln

from .heavy_motion import PSD_ROWS, effective_dof, fit_motion_dof, process_distances, reweight_motion
from ..models.noise import (COMPONENTS, NoiseModel, TrackerNoise, correlation_names, reading_distances,
                            timing_directions)
from ..models.readings import instrument_of
from ..models.speed_densities import CLASS_LABELS, CLASS_NAMES, speed_class
from ..types import Log, ParameterEstimate, Scene

__all__ = ["NoiseEstimate", "estimate_noise", "iterated_density_match", "HEAVY_TAIL_LR", "reading_statistics", "fit_reading_noise"]

#: 2 (log L_t - log L_Gauss) above which the Student-t replaces the Gaussian (its one extra unknown's
#: chi-square(1) at p = 0.0016, conservative for the many readings of a log)
HEAVY_TAIL_LR = 10.0
#: the Student-t's dof searched in [MIN_DOF, MAX_DOF] (below 2.5 the covariance is barely finite)
MIN_DOF, MAX_DOF = 2.5, 200.0
#: readings the estimation works on; a longer log is estimated on its middle stretch of this many (the noise
#: parameters' sigmas at this size are a few per mille: more readings buy no accuracy that matters, only time)
ESTIMATION_READINGS = 200_000
#: a reading enters the noise fit when each direction of its residual keeps this much of its variance
MIN_REDUNDANCY = 0.2
#: informative readings per noise unknown below which a tracker's noise is left at the scene's (undetermined)
MIN_READINGS_PER_UNKNOWN = 10


def informative_count(e: np.ndarray) -> int:
    """Readings that enter the fit (rows of deflated residuals without NaN and not all zero)."""
    finite = np.isfinite(e).all(axis=1)
    return int(np.count_nonzero(finite & (np.abs(np.nan_to_num(e)).sum(axis=1) > 0)))  # the psd-scaled whitened rows of an interval (factors.switching)


@dataclass
class NoiseEstimate:
    """What :func:`estimate_noise` found: the ``model`` to smooth with, every estimate with its sigma
    (``parameters``: ``T1.sigma_range_m``, ``T1.sigma_time_s``, ``T1.noise_dof``, ``motion.psd.ca``, ...),
    the resolution floors per tracker, the iterations' history and notes."""

    model: NoiseModel
    parameters: list[ParameterEstimate]
    floors: dict[str, np.ndarray]
    history: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def to_json(self) -> dict:
        return {"iterations": len(self.history), "floors": {t: [None if not np.isfinite(v) else float(v) for v in f]
                                                            for t, f in self.floors.items()},
                "notes": list(self.notes), "seconds": self.seconds}


# ----------------------------------------------------------------------------------------- statistics

@dataclass
class ReadingStatistics:
    """One tracker's readings at a solution: residual ``error`` (n, 3; absent 0), ``present`` (n, 3),
    ``leverage`` ``J P J^T`` (n, 3, 3), ``distance`` (n,), timing direction ``u`` (n, 3)."""

    tracker_id: str
    kind: str
    error: np.ndarray
    present: np.ndarray
    leverage: np.ndarray
    distance: np.ndarray
    direction: np.ndarray
    # the prediction's own covariance added to R (a held-out reading's J P J^T, :func:`predictive_statistics`);
    # None: ``error`` is a smoothed residual, deflated by its leverage before the fit
    offset: np.ndarray | None = None
    speed: np.ndarray | None = None  # (n,) the target's smoothed speed at each held-out reading [m/s]; NaN: a point
    _patterns: list | None = None

    def patterns(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(components, rows)`` per pattern of present components (computed once)."""
        if self._patterns is None:
            patterns, inverse = np.unique(self.present, axis=0, return_inverse=True)
            self._patterns = [(np.flatnonzero(pattern), np.flatnonzero(inverse.ravel() == p))
                              for p, pattern in enumerate(patterns) if pattern.any()]
        return self._patterns


def reading_statistics(problem, values, chain_cov, point_cov, border_cov=None, chain_cross=None,
                       point_cross=None) -> list[ReadingStatistics]:
    """Residuals and leverages of every batched reading group at ``values`` (groups of a tracker joined).

    The leverage ``J P J^T`` is over the reading's target and the tracker unknowns together when ``border_cov``
    (b, b) and the cross-covariances ``chain_cross`` (N, s, b) and ``point_cross`` (P, 3, b) are given
    (:meth:`lt_graph.graph.arrow.ArrowSystem.border_cross_covariances`); else over the target alone."""
    from ..models.motion import MODELS
    from .validation import joint_prediction_covariance

    velocity_index = MODELS["ct"].velocity_index
    by_tracker: dict[int, list] = {}
    for group in problem.groups:
        out = problem.evaluate(group, values)
        jac = out["target_jacobian"]
        cov = chain_cov[group.target] if group.is_state else point_cov[group.target]
        if border_cov is not None and np.size(border_cov):
            cols = problem._columns(group)
            used = np.flatnonzero(cols >= 0)
            cross = (chain_cross if group.is_state else point_cross)[group.target][:, :, cols[used]]
            leverage = joint_prediction_covariance(jac, cov, out["border_jacobian"][:, :, used],
                                                   border_cov[np.ix_(cols[used], cols[used])], cross)
        else:
            leverage = np.einsum("nik,nkl,njl->nij", jac, cov, jac)
        velocity = values.states[group.target][:, velocity_index] if group.is_state else np.zeros((len(group.rows), 3))
        by_tracker.setdefault(group.tracker_index, []).append((group, out["error"], leverage, velocity))
    stats = []
    log, scene = problem.log, problem.scene
    readings = log.readings()
    for ti, parts in by_tracker.items():
        tracker_id = log.tracker_ids[ti]
        tracker = scene.tracker(tracker_id)
        rows = np.concatenate([g.rows for g, *_ in parts])
        present = np.concatenate([g.present for g, *_ in parts]) > 0
        error = np.concatenate([e for _, e, _, _ in parts])
        leverage = np.concatenate([h for _, _, h, _ in parts])
        velocity = np.concatenate([v for *_, v in parts])
        kind = "cartesian" if instrument_of(tracker).name == "cartesian" else "spherical"
        stats.append(ReadingStatistics(tracker_id, kind, error, present, leverage,
                                       reading_distances(tracker, readings[rows]),
                                       timing_directions(tracker, readings[rows], velocity)))
    return stats


def _deflated(stats: ReadingStatistics, noise: TrackerNoise) -> np.ndarray:
    """``e~ = L (I - h)^{-1/2} L^{-1} e`` per reading (module docstring), on its present components; NaN rows
    for readings whose redundancy is below :data:`MIN_REDUNDANCY` in some direction (a reading that almost
    alone fixes its epoch says nothing about its noise: its residual is ``(1 - h)`` of it, and deflating a
    residual of almost nothing by almost nothing is no estimate)."""
    if stats.offset is not None:  # a held-out innovation: its covariance is R + J P J^T as it stands
        return stats.error
    cov = _model_covariances(stats, noise)
    out = np.zeros_like(stats.error)
    for idx, rows in stats.patterns():
        r = cov[np.ix_(rows, idx, idx)]
        lower = np.linalg.cholesky(r)
        e = stats.error[np.ix_(rows, idx)]
        inv_l = np.linalg.inv(lower)
        eps = np.einsum("nij,nj->ni", inv_l, e)
        h = np.einsum("nij,njk,nlk->nil", inv_l, stats.leverage[np.ix_(rows, idx, idx)], inv_l)
        w, v = np.linalg.eigh(np.eye(len(idx)) - 0.5 * (h + np.swapaxes(h, 1, 2)))
        informative = w.min(axis=1) >= MIN_REDUNDANCY
        w = np.clip(w, MIN_REDUNDANCY, 1.0)
        root = np.einsum("nij,nj,nkj->nik", v, 1.0 / np.sqrt(w), v)
        block = np.einsum("nij,nj->ni", lower, np.einsum("nij,nj->ni", root, eps))
        block[~informative] = np.nan
        out[np.ix_(rows, idx)] = block
    return out


def _model_covariances(stats: ReadingStatistics, noise: TrackerNoise, offset: bool = True) -> np.ndarray:
    cov = noise.covariances(stats.distance, stats.direction)
    if offset and stats.offset is not None:
        cov += stats.offset
    return cov


# ----------------------------------------------------------------------------------------- the M-step

@dataclass
class _Layout:
    """Which reading-noise unknowns a tracker has, and their scales (the fit works in units of them)."""

    floor_scale: np.ndarray  # (3,) a_c scale, 0 for an absent component
    per_metre: bool
    timing: bool
    lower: np.ndarray  # (3,) quantisation floors of a_c
    distance_scale: float
    time_scale: float
    time_floor: float = 0.0  # the stamps' rounding step / sqrt(12): a floor of sigma_t
    correlated: bool = False  # the components' correlations are unknowns (a Cartesian tracker's three axes)

    def size(self) -> int:
        n_comp = int((self.floor_scale > 0).sum())
        return n_comp * (2 if self.per_metre else 1) + (1 if self.timing else 0) + (3 if self.correlated else 0)

    def lowest_floors(self) -> np.ndarray:
        """The lower bounds of ``a_c`` in SI, for the present components (in :meth:`pack`'s order)."""
        comps = np.flatnonzero(self.floor_scale > 0)
        return np.array([lo for lo, _ in self.bounds()[:len(comps)]]) * self.floor_scale[comps]

    def time_index(self) -> int:
        """The position of ``sigma_time_s`` in the packed unknowns (after ``a_c`` and ``b_c``)."""
        return int((self.floor_scale > 0).sum()) * (2 if self.per_metre else 1)

    def unpack(self, x: np.ndarray) -> TrackerNoise:
        comps = np.flatnonzero(self.floor_scale > 0)
        a = np.zeros(3)
        b = np.zeros(3)
        a[comps] = x[:len(comps)] * self.floor_scale[comps]
        at = len(comps)
        if self.per_metre:
            b[comps] = x[at:at + len(comps)] * self.floor_scale[comps] / self.distance_scale
            at += len(comps)
        t = float(x[at]) * self.time_scale if self.timing else 0.0
        at += 1 if self.timing else 0
        correlation = correlations_of(x[at:at + 3]) if self.correlated else (0.0, 0.0, 0.0)
        return TrackerNoise(tuple(a), tuple(b), t, correlation)

    def pack(self, noise: TrackerNoise) -> np.ndarray:
        comps = np.flatnonzero(self.floor_scale > 0)
        x = list(np.asarray(noise.floor)[comps] / self.floor_scale[comps])
        if self.per_metre:
            x += list(np.asarray(noise.per_metre)[comps] * self.distance_scale / self.floor_scale[comps])
        if self.timing:
            x.append(noise.sigma_time_s / self.time_scale)
        if self.correlated:
            x += list(partial_correlations_of(noise.correlation))
        return np.asarray(x, float)

    def bounds(self) -> list[tuple[float, float | None]]:
        comps = np.flatnonzero(self.floor_scale > 0)
        # a_c at least the resolution's floor and 1e-3 of the scene's sigma (a zero noise is no model)
        out = [(max(self.lower[c] / self.floor_scale[c], 1e-3), None) for c in comps]
        if self.per_metre:
            out += [(0.0, None)] * len(comps)
        if self.timing:
            out.append((self.time_floor / self.time_scale, None))
        if self.correlated:
            out += [(-CORRELATION_BOUND, CORRELATION_BOUND)] * 3
        return out


#: the bound of the correlations' unknowns (atanh of a partial correlation): |partial correlation| <= 0.999
CORRELATION_BOUND = math.atanh(0.999)


def correlations_of(z) -> tuple[float, float, float]:
    """The correlations ``(r01, r02, r12)`` of the unknowns ``z``: ``r01 = tanh z0``, ``r02 = tanh z1`` and the
    partial correlation ``r12|0 = tanh z2``, so ``r12 = r12|0 sqrt((1 - r01^2)(1 - r02^2)) + r01 r02`` (the
    partial-correlation parametrisation of Joe, *Generating random correlation matrices based on partial
    correlations*, J. Multivariate Anal. 97, 2006): every ``z`` gives a positive definite ``C``, so the fit
    needs no constraint."""
    r01, r02, p12 = (math.tanh(float(v)) for v in z)
    return r01, r02, p12 * math.sqrt((1.0 - r01 * r01) * (1.0 - r02 * r02)) + r01 * r02


def partial_correlations_of(correlation) -> np.ndarray:
    """The inverse of :func:`correlations_of` (its unknowns ``z`` of a positive definite ``C``)."""
    r01, r02, r12 = (float(v) for v in correlation)
    p12 = (r12 - r01 * r02) / math.sqrt(max((1.0 - r01 * r01) * (1.0 - r02 * r02), 1e-300))
    clip = math.tanh(CORRELATION_BOUND)
    return np.arctanh(np.clip([r01, r02, p12], -clip, clip))


def _per_reading_nll(stats: ReadingStatistics, e: np.ndarray, noise: TrackerNoise, dof: float | None) -> np.ndarray:
    """Each reading's negative log-likelihood of its deflated residual under ``noise`` (and ``dof``); 0 for a
    reading outside the fit (NaN residual), inf where the model's covariance is not positive definite."""
    out = np.empty(len(e))
    offset = stats.offset if stats.offset is not None else np.zeros((0, 3, 3))
    _nll_rows(np.ascontiguousarray(e, float), np.ascontiguousarray(noise.sigmas(stats.distance)),
              noise.correlation_matrix(), np.ascontiguousarray(stats.direction, float), float(noise.sigma_time_s) ** 2,
              np.ascontiguousarray(offset, float), np.ascontiguousarray(stats.present, bool),
              -1.0 if dof is None else float(dof), out)
    if dof is not None:
        k = stats.present.sum(axis=1)
        out += np.where(np.isfinite(e).all(axis=1) & (k > 0),
                        gammaln(0.5 * dof) - gammaln(0.5 * (dof + k)) + 0.5 * k * math.log(dof * math.pi), 0.0)
    return out


@njit(cache=True)
def _nll_rows(e, sigma, correlation, u, time_variance, offset, present, dof, out):
    """Per row over its present components: ``0.5 (log det R + d2 + k log 2 pi)`` (Gaussian, ``dof < 0``) or the
    Student-t's ``0.5 log det R + 0.5 (dof + k) log(1 + d2 / dof)`` (its constant added by the caller), with
    ``R = D C D + time_variance u u^T (+ offset)`` (:meth:`TrackerNoise.covariances`) formed in place and
    factorised by Cholesky on the k x k block (compiled: the fit evaluates it thousands of times)."""
    n = e.shape[0]
    has_offset = offset.shape[0] > 0
    idx = np.empty(3, np.int64)
    lower = np.zeros((3, 3))
    y = np.empty(3)
    for r in range(n):
        k = 0
        bad = False
        for c in range(3):
            if present[r, c]:
                if not math.isfinite(e[r, c]):
                    bad = True
                idx[k] = c
                k += 1
        if bad or k == 0:
            out[r] = 0.0
            continue
        logdet = 0.0
        ok = True
        for i in range(k):
            for j in range(i + 1):
                a, b = idx[i], idx[j]
                acc = time_variance * u[r, a] * u[r, b] + correlation[a, b] * sigma[r, a] * sigma[r, b]
                if has_offset:
                    acc += offset[r, a, b]
                for l in range(j):
                    acc -= lower[i, l] * lower[j, l]
                if i == j:
                    if acc <= 0.0:
                        ok = False
                        break
                    lower[i, i] = math.sqrt(acc)
                    logdet += 2.0 * math.log(lower[i, i])
                else:
                    lower[i, j] = acc / lower[j, j]
            if not ok:
                break
        if not ok:
            out[r] = math.inf
            continue
        d2 = 0.0
        for i in range(k):
            acc = e[r, idx[i]]
            for l in range(i):
                acc -= lower[i, l] * y[l]
            y[i] = acc / lower[i, i]
            d2 += y[i] * y[i]
        if dof < 0.0:
            out[r] = 0.5 * (logdet + d2 + k * math.log(2.0 * math.pi))
        else:
            out[r] = 0.5 * logdet + 0.5 * (dof + k) * math.log1p(d2 / dof)


def fit_reading_noise(stats: ReadingStatistics, e: np.ndarray, layout: _Layout, start: TrackerNoise,
                      dof: float | None) -> tuple[TrackerNoise, float]:
    """The maximum-likelihood ``TrackerNoise`` of deflated residuals ``e`` (and its total NLL); ``start`` as it
    is when fewer than :data:`MIN_READINGS_PER_UNKNOWN` informative readings per unknown are left."""
    if informative_count(e) < MIN_READINGS_PER_UNKNOWN * layout.size():
        return start, _nll_at(stats, e, start, dof)
    def total(x):
        value = float(np.sum(_per_reading_nll(stats, e, layout.unpack(x), dof)))
        return value if math.isfinite(value) else 1e300

    bounds = layout.bounds()
    x0 = np.clip(layout.pack(start), [lo for lo, _ in bounds], [np.inf if hi is None else hi for _, hi in bounds])
    time_at = layout.time_index()
    if layout.timing and x0[time_at] < 0.05:
        x0[time_at] = 0.05  # off the boundary, where the gradient of sigma_t^2 vanishes
    best = minimize(total, x0, method="L-BFGS-B", bounds=bounds, options={"maxiter": 200, "ftol": 1e-12})
    # the boundary start as well: sigma_t = 0 may be the better optimum
    if layout.timing:
        x1 = best.x.copy()
        x1[time_at] = bounds[time_at][0]
        alt = minimize(total, x1, method="L-BFGS-B", bounds=bounds, options={"maxiter": 200, "ftol": 1e-12})
        if alt.fun < best.fun:
            best = alt
    return layout.unpack(best.x), float(best.fun)


def _sandwich(stats, e, layout: _Layout, noise: TrackerNoise, dof: float | None) -> np.ndarray:
    """Covariance of the packed unknowns: ``A^-1 B A^-1`` by central differences of the per-reading NLL."""
    x = layout.pack(noise)
    m = len(x)
    lower = np.array([lo for lo, _ in layout.bounds()])
    step = 1e-3 * np.maximum(np.abs(x), 1e-2)
    def scores(xx):
        g = np.zeros((len(e), m))
        for j in range(m):
            hi, lo = xx.copy(), xx.copy()
            hi[j] += step[j]
            lo[j] = max(lo[j] - step[j], lower[j] if lower[j] > 0 else -np.inf)
            with np.errstate(invalid="ignore"):
                g[:, j] = (_per_reading_nll(stats, e, layout.unpack(hi), dof)
                           - _per_reading_nll(stats, e, layout.unpack(lo), dof)) / (hi[j] - lo[j])
        return np.where(np.isfinite(g), g, 0.0)  # a reading outside the model's domain there: no score
    g = scores(x)
    b = g.T @ g
    a = np.zeros((m, m))
    for j in range(m):
        hi, lo = x.copy(), x.copy()
        hi[j] += step[j]
        lo[j] -= step[j]
        a[:, j] = (scores(hi).sum(0) - scores(lo).sum(0)) / (2 * step[j])
    a = 0.5 * (a + a.T)
    try:
        inv = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.full((m, m), np.nan)
    return inv @ b @ inv


# ----------------------------------------------------------------------------------------- the estimation

def _layouts(log: Log, scene: Scene, stats: list[ReadingStatistics], proportional, timing: bool,
             floors: dict) -> dict[str, _Layout]:
    time_steps = _time_floors(log) if timing else {}
    out = {}
    for s in stats:
        tracker = scene.tracker(s.tracker_id)
        base = tracker.cartesian_sigmas if s.kind == "cartesian" else tracker.measurement_sigmas
        has = s.present.any(axis=0)
        scale = np.where(has & np.isfinite(base), np.nan_to_num(base, nan=1.0), 0.0)
        scale = np.where(has & (scale <= 0), 1.0, scale)
        d = s.distance
        spread = float(np.percentile(d, 95) / max(np.percentile(d, 5), 1e-9)) if len(d) else 1.0
        per_metre = bool(proportional) if proportional != "auto" else spread >= 2.0
        speed = np.linalg.norm(s.direction, axis=1)
        use_timing = timing and bool(np.any(speed > 0))
        floor = floors.get(s.tracker_id, np.full(3, np.nan))
        time_floor = float(np.nan_to_num(time_steps.get(s.tracker_id, math.nan), nan=0.0)) / math.sqrt(12.0)
        out[s.tracker_id] = _Layout(scale, per_metre, use_timing, np.nan_to_num(floor / math.sqrt(12.0), nan=0.0),
                                    float(np.median(d)) if len(d) else 1.0, max(1e-4, time_floor), time_floor,
                                    correlated=s.kind == "cartesian" and bool(s.present.all(axis=1).any()))
    return out


def _time_floors(log: Log) -> dict[str, float]:
    """Per tracker the step its stamps are rounded to (NaN: none), :func:`lt_graph.io.resolution.time_resolution`."""
    try:
        from ..io.resolution import time_resolution

        return time_resolution(log)
    except Exception:  # noqa: BLE001 - no detectable rounding is no floor
        return {}


def _resolution_floors(log: Log) -> dict[str, np.ndarray]:
    try:
        from ..io.resolution import log_resolution
    except ImportError:  # the module is optional to the estimate
        return {}
    try:
        return {t: np.asarray(v, float) for t, v in log_resolution(log).items()}
    except Exception:  # noqa: BLE001 - a resolution that cannot be read is no floor, not a failure
        return {}


def _process_leverages(motion: dict, k: np.ndarray, rows: int, chain_cov, lag_cov) -> np.ndarray:
    """``tr h_k`` of intervals ``k`` (``rows`` rows each): the leverage of their whitened process rows from the
    joint marginal of each interval's two states (:func:`lt_graph.graph.arrow.joint_marginals`)."""
    a, b = motion["jacobian_k"][k, :rows], motion["jacobian_next"][k, :rows]
    return (np.einsum("nij,njk,nik->n", a, chain_cov[k], a) + np.einsum("nij,njk,nik->n", b, chain_cov[k + 1], b)
            + 2.0 * np.einsum("nij,njk,nik->n", b, lag_cov[k], a))


def _motion_shape(problem, values, chain_cov, lag_cov) -> tuple[float, float, float]:
    """The Student-t process noise's ``(nu, sigma, likelihood ratio)`` (:func:`~lt_graph.graph.heavy_motion.
    fit_motion_dof`) on every interval's process distance, deflated by its redundancy ``(p - tr) / p``."""
    motion = problem.evaluate_motion(values)
    d2, p = process_distances(problem, values, motion)
    modes = np.array(motion["mode"])
    keep = np.flatnonzero(p > 0)
    redundancy = np.ones(len(p))
    for rows in np.unique(p[keep]):
        k = keep[p[keep] == rows]
        trace = _process_leverages(motion, k, int(rows), chain_cov, lag_cov)
        redundancy[k] = np.clip((rows - trace) / rows, 0.05, 1.0)
    return fit_motion_dof(d2[keep] / redundancy[keep], p[keep], modes[keep], (MIN_DOF, MAX_DOF))


def _motion_update(problem, values, chain_cov, lag_cov, psd: dict) -> dict[str, tuple[float, float, int]]:
    """Förstner's update per mode: ``{mode: (new q, sigma, n_intervals)}`` (module docstring)."""
    motion = problem.evaluate_motion(values)
    modes = np.array(motion["mode"])
    r = motion["whitened"]
    out = {}
    for mode, rows in PSD_ROWS.items():
        k = np.flatnonzero(modes == mode)
        if len(k) < 10 or mode not in psd:
            continue
        trace = _process_leverages(motion, k, rows, chain_cov, lag_cov)
        redundancy = float(np.sum(rows - trace))
        if redundancy <= 1.0:
            continue
        ratio = float(np.sum(r[k, :rows] ** 2)) / redundancy
        q = psd[mode] * min(max(ratio, 0.1), 10.0)  # at most a decade per iteration: the leverages move with q
        out[mode] = (q, q * math.sqrt(2.0 / redundancy), len(k))
    return out


def estimate_noise(log: Log, scene: Scene, options=None, *, proportional="auto", timing: bool = True,
                   heavy_tails: str = "auto", max_iterations: int = 10, tolerance: float = 0.1,
                   motion: bool = True, predictive: int = 2, match_densities: bool = True,
                   motion_dof: float | str | None = "auto", speed_schedule: bool | None = None) -> NoiseEstimate:
    """Estimate the reading noise (and the motion densities) of ``log`` (module docstring).

    ``proportional``: the ``b d`` term (True / False / "auto": where the distances span a factor of 2);
    ``timing``: the time-stamp uncertainty (kinematic rows); ``heavy_tails``: "auto" (the Student-t when the
    likelihood ratio says so), "gaussian" or "student"; iterations stop when every unknown moved less than
    ``tolerance`` of its sigma; ``predictive``: rounds of the held-out refinement of the readings' noise
    (:func:`predictive_statistics`, two folds of five each round; 0: none); ``match_densities``: after them,
    the motion densities scaled to the held-out innovations (:func:`matched_density_scales`); ``motion_dof``:
    the process noise's Student-t shape, "auto" (estimated, kept when the likelihood ratio says so), a number
    (held) or None (Gaussian motion); ``speed_schedule``: the match per speed class
    (:mod:`lt_graph.models.speed_densities`; None: :data:`SPEED_SCHEDULE`, on; off with the rest mode).
    ``options``: the :class:`~lt_graph.graph.smoother.SmootherOptions` of the smooths (the batched engine).
    One full smooth (IMM front end, modes) with the scene's noise, then each iteration re-solves with the
    modes held (a mode sequence that followed every density would feed back into them) from the last solution.
    """
    from .arrow import joint_marginals
    from .batch_solver import optimize_batched
    from .batched_smoother import noise_problem
    from .smoother import SmootherOptions, batch_supported, smooth
    from .solver import SolverParams

    started = time.perf_counter()
    # the estimate's smooths in this process: it reads at most ESTIMATION_READINGS, which one machine holds, and
    # its held-out smooths need epochs the segmented solve does not take; the segments serve the final smooth
    base_options = replace(options or SmootherOptions(), marginals=False, segments=None, scheduler=None)
    if heavy_tails not in ("auto", "gaussian", "student"):
        raise ValueError("heavy_tails must be auto, gaussian or student")
    if not batch_supported(log, scene):
        from ..errors import InputError

        raise InputError(log.source or "log", "the noise estimation takes spherical and cartesian trackers (the "
                         "batched engine); Leica-corrected and gimbal-mirror readings are not estimated")
    say = _say_of(base_options)
    if len(log) > ESTIMATION_READINGS:  # the noise is the log's, not an epoch's: its middle stretch tells it
        full = len(log)
        log = middle_window(log, ESTIMATION_READINGS)
        window_note = (f"the noise was estimated on the middle {len(log)} of the log's {full} readings "
                       f"({log.time_s.min():.1f}-{log.time_s.max():.1f} s)")
    else:
        window_note = None
    floors = _resolution_floors(log)
    notes = _floor_notes(floors, scene) + ([window_note] if window_note else [])
    if timing and log.kinematic.any():
        for tracker_id, step in _time_floors(log).items():
            if np.isfinite(step):
                notes.append(f"{tracker_id}: its time stamps are rounded to {step * 1e3:.3g} ms: sigma_time_s is at least "
                             f"{step / math.sqrt(12) * 1e6:.0f} us (step/sqrt(12))")
    model = _start_model(log, scene, base_options)
    say("noise estimation: a first smooth with the scene's noise")
    first = smooth(log, scene, replace(base_options, noise=model, progress=False))
    if motion_dof not in ("auto", None):
        model = replace(model, motion_dof=float(motion_dof))
    values = first.solves[-1].values
    modes = list(first.model.interval_modes) if len(values.states) > 1 else None
    params = SolverParams(max_iterations=base_options.max_iterations)
    layouts = None
    history: list[dict] = []
    covariances: dict[str, np.ndarray] = {}
    psd_sigma: dict[str, tuple[float, int]] = {}
    shape_fit: dict[str, float] = {}
    speed_sigma: dict[int, float] = {}  # each speed class's density scale: the sigma of its log
    stats = deflated = None
    scales = None
    for iteration in range(max_iterations):
        current = replace(base_options, noise=model)
        if model.motion_dof is None:
            scales = None
        if iteration or (model.motion_dof is not None and modes):
            problem = noise_problem(log, scene, current, model, values, modes, points=_points(values, first),
                                    interval_scales=scales)
            if model.motion_dof is not None and modes:
                solves = reweight_motion(problem, values, model.motion_dof,
                                         lambda p, v: optimize_batched(p, v, params, overwrite=True), passes=1)
                values = solves[-1].values if solves else values
                scales = problem.interval_scales
            else:
                values = optimize_batched(problem, values, params, overwrite=True).values
        problem = noise_problem(log, scene, current, model, values, modes, points=_points(values, first),
                                for_marginals=True, interval_scales=scales)
        system, _ = problem.linearize_factored(values, 0.0)
        chain_cov, lag_cov, point_cov, border_cov = joint_marginals(system)
        chain_cross, point_cross = system.border_cross_covariances(np.arange(chain_cov.shape[-1]), border_cov)
        stats = reading_statistics(problem, values, chain_cov, point_cov, border_cov, chain_cross, point_cross)
        if layouts is None:
            layouts = _layouts(log, scene, stats, proportional, timing and bool(log.kinematic.any()), floors)
        trackers = dict(model.trackers)
        deflated = {s.tracker_id: _deflated(s, trackers[s.tracker_id]) for s in stats}
        trackers, dof = _fit_readings(stats, deflated, layouts, trackers, heavy_tails, model.dof)
        psd = dict(model.psd or {})
        if motion and modes:
            used = problem.motion.psd  # the densities the smooth used (the smoother's jerk floor applied)
            for mode, (q, sq, n) in _motion_update(problem, values, chain_cov, lag_cov, used).items():
                psd[mode] = q
                psd_sigma[mode] = (sq, n)
        shape = model.motion_dof
        if motion and modes and motion_dof == "auto":
            shape, shape_sigma, shape_lr = _motion_shape(problem, values, chain_cov, lag_cov)
            if not (shape_lr > HEAVY_TAIL_LR and shape < 0.95 * MAX_DOF):
                shape = None
            shape_fit.update(sigma=shape_sigma, likelihood_ratio=shape_lr)
        new = NoiseModel(trackers, dof, psd or None, shape)
        covariances = {s.tracker_id: _sandwich(s, deflated[s.tracker_id], layouts[s.tracker_id],
                                               trackers[s.tracker_id], dof) for s in stats}
        moved = _largest_move(model, new, layouts, covariances, psd_sigma)
        history.append({"iteration": iteration + 1, "largest_move_sigma": moved, "dof": dof,
                        "motion_dof": shape,
                        "trackers": {t: _plain_noise(n) for t, n in trackers.items()}, "psd": dict(psd)})
        model = new
        say(f"noise estimation: iteration {iteration + 1}, largest change {moved:.3g} sigma")
        if moved < tolerance:
            break
    else:
        notes.append(f"the noise estimate had not settled after {max_iterations} iterations "
                     f"(last change {history[-1]['largest_move_sigma']:.2g} sigma)")
    if predictive and log.kinematic.any() and layouts:
        # the readings' noise once more, from held-out innovations: where the smoother's path follows its readings
        # closely (low rates, large densities) their residuals say little about the noise (leverage near 1), a
        # held-out reading's innovation says all of it (the cross-validated likelihood the validation scores)
        held_out = None
        for round_ in range(predictive):
            say(f"noise estimation: held-out refinement {round_ + 1}/{predictive}")
            stats = held_out = predictive_statistics(log, scene, base_options, model)
            if not stats:
                break
            trackers = dict(model.trackers)
            held_deflated = {s.tracker_id: s.error for s in stats}
            trackers, dof = _fit_readings(stats, held_deflated, layouts, trackers, heavy_tails, model.dof)
            collapsed = _collapsed(model.trackers, trackers, layouts, stats)
            if collapsed:
                # the prediction covariance J P J^T alone already covers the innovations (densities far too large
                # for the quiet stretches): the held-out fit can only push the readings' noise to its floor, which
                # says nothing about it; the in-sample estimate stands and the density match below scales P
                notes.append(f"the held-out refinement would put {', '.join(collapsed)} on the lower bound (the "
                             "held-out readings' prediction covariance alone covers their innovations): the "
                             "in-sample estimate is kept")
                break
            deflated = held_deflated
            covariances = {s.tracker_id: _sandwich(s, deflated[s.tracker_id], layouts[s.tracker_id],
                                                   trackers[s.tracker_id], dof) for s in stats}
            new = NoiseModel(trackers, dof, model.psd, model.motion_dof)
            moved = _largest_move(model, new, layouts, covariances, {})
            history.append({"iteration": len(history) + 1, "stage": "held-out", "largest_move_sigma": moved,
                            "dof": dof, "trackers": {t: _plain_noise(n) for t, n in trackers.items()},
                            "psd": dict(model.psd or {})})
            model = new
            if moved < tolerance:
                break
        else:
            if held_out and match_densities and motion and modes and model.psd:
                # the innovations were predicted under the noise before the last refit: the density match
                # needs them under the model it scales (its other two points are smoothed with that model)
                held_out = predictive_statistics(log, scene, base_options, model)
        if match_densities and motion and modes and model.psd and held_out:
            total: dict[str, dict] = {}
            say("noise estimation: the motion densities matched to the held-out innovations")
            model, rounds = iterated_density_match(log, scene, base_options, model, held_out,
                                                   speed_schedule=speed_schedule)
            for round_, (matched, psd_after) in enumerate(rounds):
                for group, scale in matched.items():
                    history.append({"iteration": len(history) + 1, "stage": "held-out density match",
                                    "group": group, "round": round_ + 1,
                                    "largest_move_sigma": abs(math.log(scale["scale"])) / scale["log_sigma"],
                                    **scale, "psd": psd_after})
                    for m in scale["modes"]:
                        if m in psd_sigma:  # the matched density's sigma: Förstner's, scaled, and the scale's own
                            sq, n = psd_sigma[m]
                            psd_sigma[m] = (math.hypot(sq * scale["scale"], psd_after[m] * scale["log_sigma"]), n)
                    for c in scale.get("speed_classes", ()):  # a speed class's scale: its last round's sigma
                        speed_sigma[c] = scale["log_sigma"]
                    seen = total.setdefault(group, {"scale": 1.0, "modes": scale["modes"], "rounds": 0,
                                                    "speed_classes": scale.get("speed_classes", [])})
                    seen.update(scale=seen["scale"] * scale["scale"], readings=scale["readings"],
                                rounds=seen["rounds"] + 1)
            for group, seen in total.items():
                what = f"the {group} densities ({', '.join(seen['modes'])})" if seen["modes"] else \
                    f"the motion densities at {', '.join(CLASS_LABELS[c] for c in seen['speed_classes'])}"
                notes.append(f"{what} were scaled by {seen['scale']:.3g} so that their held-out readings' mean NIS "
                             f"is their dof ({seen['readings']} readings, {seen['rounds']} round(s); innovation "
                             "covariance matching)")
    parameters = _named(model, layouts or {}, covariances, psd_sigma, stats or [], deflated or {}, shape_fit,
                        speed_sigma)
    bounded = [p.name for p in parameters if p.reason and p.reason.startswith("at its lower bound (the resolution")]
    if bounded:
        notes.append(f"{', '.join(bounded)} at the lower bound: the smoothed path follows the readings there, so the "
                     "data do not tell that reading noise from motion, and the path's sigmas rest on the motion "
                     "model alone")
    if model.motion_dof is not None and "likelihood_ratio" in shape_fit:
        notes.append(f"the process noise is Student-t with {model.motion_dof:.3g} degrees of freedom (likelihood "
                     f"ratio {shape_fit['likelihood_ratio']:.3g} against the Gaussian): each interval's density "
                     "is reweighted to its motion")
    return NoiseEstimate(model, parameters, floors, history, notes, time.perf_counter() - started)


#: log-step of the densities' scales at which the held-out innovations are sampled (1 / 1.6 and 1.6)
SCALE_STEP = math.log(1.6)
#: held-out readings a group needs for its densities to be matched
MIN_MATCH_READINGS = 30
#: the least change of a group's log mean NIS between the scales 1/1.6 and 1.6 for its densities to be matched:
#: below it the readings' own noise decides their predictions, and a large change of the densities for a small
#: change of the NIS would be paid where they do matter, at the motion onsets (docs/noise.md)
MIN_RESPONSE = 0.1
#: rounds of the density match at most: a round whose scale reaches its clamp (the line's extrapolation,
#: ``SCALE_STEP`` twice) is followed by another from there
MATCH_ROUNDS = 3
#: the density match per speed class (:mod:`lt_graph.models.speed_densities`) by default
SPEED_SCHEDULE = True
#: a speed class's density scale is searched upwards at most this far
CLASS_SEARCH_UP = 1e3
#: and downwards at most this far
CLASS_SEARCH_DOWN = 1e-6


def held_out_nis(stats: ReadingStatistics, model: NoiseModel) -> tuple[np.ndarray, np.ndarray]:
    """Each held-out reading's NIS (:func:`lt_graph.graph.validation.chi2_equivalent`) under ``model``'s reading
    noise, ``d2 = e^T (J P J^T + R)^-1 e`` over its present components (NaN where it has none), and their
    number (its dof)."""
    from .validation import chi2_equivalent

    noise = model.trackers[stats.tracker_id]
    r = noise.covariances(stats.distance, stats.direction if noise.sigma_time_s > 0.0 else None)
    s_full = r + (stats.offset if stats.offset is not None else 0.0)
    d2 = np.full(len(stats.error), np.nan)
    k = np.zeros(len(stats.error), int)
    share = np.zeros(len(stats.error))
    for comps, rows in stats.patterns():
        block = s_full[np.ix_(rows, comps, comps)]
        e = stats.error[np.ix_(rows, comps)]
        d2[rows] = np.einsum("ni,ni->n", e, np.linalg.solve(block, e[:, :, None])[:, :, 0])
        k[rows] = len(comps)
        r_block = r[np.ix_(rows, comps, comps)]
        share[rows] = 1.0 - np.trace(np.linalg.solve(block, r_block), axis1=1, axis2=2) / len(comps)
    out = np.full(len(d2), np.nan)
    ok = np.isfinite(d2) & (k > 0)
    out[ok] = chi2_equivalent(d2[ok], k[ok], effective_dof(share[ok], model.dof, model.motion_dof))
    return out, k


def matched_density_scales(log: Log, scene: Scene, options, model: NoiseModel, stats: list[ReadingStatistics],
                           speed_schedule: bool | None = None) -> tuple[NoiseModel, dict]:
    """The motion densities scaled so that the held-out readings' mean NIS equals their dof, per group: with
    ``speed_schedule`` (None: :data:`SPEED_SCHEDULE`) and without the rest mode, each speed class of
    :mod:`lt_graph.models.speed_densities` (its scale goes to ``model.speed_scales``; classes of fewer than
    :data:`MIN_MATCH_READINGS` held-out readings joined to a neighbour); else the moving readings (every density
    but the rest mode's; smoothed speed at or above the rest mode's bound, or the validation's at-rest band,
    5 mm/s, without the rest mode) and, with the rest mode, the readings at rest (the ``rest`` density).
    Innovation covariance matching (Mehra, *Approaches to adaptive filtering*, IEEE TAC 17, 1972; Myers &
    Tapley, *Adaptive sequential estimation with unknown noise statistics*, IEEE TAC 21, 1976) on the
    cross-validated innovations of :func:`predictive_statistics`.

    Why: Förstner's update fits each density to the smoothed path's own process residuals, one interval long.
    A real target's motion is no white noise of one density at every time scale, and a held-out reading is
    predicted across two intervals; where the prediction's own covariance dominates (a moving target) its
    density is what the held-out test measures, and the one-interval fit can miss it by tens of per cent.  One
    scale per group keeps the modes' ratios as the data fitted them.  The readings' noise is not refitted
    after: in the moving group the prediction's covariance dominates ``R``, at rest the rest density scales
    the small rest of it.

    The mean NIS at ``s = 1 / 1.6, 1, 1.6`` (``stats`` the one at 1; the others each smooth the two folds
    again, both groups' densities scaled together) is fitted by a line in ``(log s, log mean)`` and solved
    for ``log dof``, clamped to ``[1/1.6^2, 1.6^2]`` (:func:`estimate_noise` goes on from a clamped scale, at most
    :data:`MATCH_ROUNDS` rounds); the log-scale's sigma follows from the mean's sampling
    sigma ``sqrt(2 dof / n)`` through the line's slope.  The rest group where that line is flat, and a speed
    class whose solution lies beyond the clamp, are searched over decades instead (:func:`_bracketed_scale`);
    a flat speed class is left as it is, as the moving group.  Returns ``(model, {group: scale dict})``."""
    from .validation import BANDS

    rest_speed = getattr(options, "rest_speed_m_s", None)
    rest_on = rest_speed is not None and "rest" in model.psd
    speed_on = (SPEED_SCHEDULE if speed_schedule is None else speed_schedule) and not rest_on
    groups = {} if speed_on else {"moving": [m for m in model.psd if m != "rest"]}  # (the rest density: unused)
    if rest_on:
        groups["rest"] = ["rest"]
    classes: dict[str, list[int]] = {}  # speed-class groups: their scales go to model.speed_scales
    base_speed = dict(model.speed_scales or {})
    h = SCALE_STEP

    def at(u: dict) -> NoiseModel:
        psd = {m: q * math.exp(next((u[g] for g, ms in groups.items() if m in ms), 0.0))
               for m, q in model.psd.items()}
        if not classes:
            return replace(model, psd=psd)
        scales = dict(base_speed)
        scales.update({c: base_speed.get(c, 1.0) * math.exp(u.get(g, 0.0)) for g, cs in classes.items() for c in cs})
        return replace(model, psd=psd, speed_scales=scales)

    if not any(s.tracker_id in model.trackers for s in stats):
        return model, {}

    def nis_and_speed(st):
        mine = [s for s in st if s.tracker_id in model.trackers]
        if not mine:  # a re-smoothed fold that predicted nothing
            return np.zeros(0), np.zeros(0, int), np.zeros(0)
        nis, k = zip(*(held_out_nis(s, model) for s in mine))
        return np.concatenate(nis), np.concatenate(k), np.concatenate([s.speed for s in mine])

    nis0, components, speed = nis_and_speed(stats)
    # a static point's held-out reading (speed NaN) is no motion's: in no speed class
    klass = np.where(np.isfinite(speed), speed_class(np.nan_to_num(speed)), -1)
    if speed_on:
        classes = _class_groups(klass[klass >= 0], CLASS_NAMES)
    # the moving group is the readings whose prediction the moving densities govern: a target at rest (below the
    # rest mode's bound, or the validation's at-rest band without it) is predicted by its readings and, with the
    # rest mode, by the rest density; its NIS would pull the moving densities' match off
    still = ~(speed >= (rest_speed if rest_on else BANDS[0][2]))
    membership = {} if speed_on else {"moving": ~still}
    if rest_on:
        membership["rest"] = still
    for g, cs in classes.items():
        membership[g] = np.isin(klass, cs)
    samples = {0.0: nis0}
    for u in (-h, h):
        nis_u, _, _ = nis_and_speed(predictive_statistics(log, scene, options, at({g: u for g in membership})))
        if len(nis_u) != len(nis0):
            return model, {}
        samples[u] = nis_u
    chosen, out = {}, {}
    for group, rows in membership.items():
        ok = rows & np.all([np.isfinite(v) for v in samples.values()], axis=0)
        n = int(ok.sum())
        if n < MIN_MATCH_READINGS:
            continue
        us = np.array(sorted(samples))
        means = np.array([np.mean(samples[u][ok]) for u in us])
        dof = float(np.mean(components[ok]))
        slope, intercept = np.polyfit(us, np.log(means), 1)
        log_sigma = math.sqrt(2.0 * dof / n) / dof / abs(slope) if slope else math.inf
        flat = not slope < 0.0 or abs(slope) * 2.0 * h < MIN_RESPONSE or log_sigma > h
        # a speed class beyond the line's reach is searched too (its response flattens where R takes over); a
        # flat one is left as it is, as the moving group (at 1 kHz its readings decide its predictions)
        beyond = group in classes and not flat and abs((math.log(dof) - intercept) / slope) > 2.0 * h
        if (flat and group == "rest") or beyond:
            if group == "rest":
                bounds = (math.log(REST_SEARCH_DOWN), math.log(max(model.psd.get("cv", model.psd["rest"])
                                                                  / model.psd["rest"], 1.0)))
            else:
                bounds = (math.log(CLASS_SEARCH_DOWN), math.log(CLASS_SEARCH_UP))
            found = _bracketed_scale(lambda u: nis_and_speed(predictive_statistics(
                log, scene, options, at({**chosen, group: u})))[0], ok, dof, float(means[1]), bounds)
            if found is not None:
                u_best, log_sigma, tried = found
                chosen[group] = u_best
                out[group] = {"scale": math.exp(u_best), "log_sigma": log_sigma, "modes": groups.get(group, []),
                              "readings": n, "bracketed": True,
                              "mean_nis": {f"{math.exp(u):.4g}": v for u, v in sorted(tried.items())}}
                continue
        if flat:  # the NIS hardly moves with the densities (R dominates): nothing they should be fitted to
            continue
        u_best = float(np.clip((math.log(dof) - intercept) / slope, -2.0 * h, 2.0 * h))
        chosen[group] = u_best
        out[group] = {"scale": math.exp(u_best), "log_sigma": log_sigma, "modes": groups.get(group, []),
                      "readings": n, "mean_nis": {f"{math.exp(u):.4g}": float(v) for u, v in zip(us, means)}}
    for group in out.keys() & classes.keys():
        out[group]["speed_classes"] = classes[group]
    return (at({g: chosen.get(g, 0.0) for g in membership}) if chosen else model), out


def _class_groups(klass: np.ndarray, names) -> dict[str, list[int]]:
    """The speed classes of the held-out readings (``klass``) joined into groups of at least
    :data:`MIN_MATCH_READINGS`: a class with fewer joins its neighbour with more readings."""
    groups = [[c] for c in range(len(names)) if np.any(klass == c)]
    count = lambda g: int(np.isin(klass, g).sum())
    while len(groups) > 1 and min(count(g) for g in groups) < MIN_MATCH_READINGS:
        i = min(range(len(groups)), key=lambda j: count(groups[j]))
        neighbours = [j for j in (i - 1, i + 1) if 0 <= j < len(groups)]
        j = max(neighbours, key=lambda k: count(groups[k]))
        a, b = sorted((i, j))
        groups[a:b + 1] = [groups[a] + groups[b]]
    return {"speed " + "+".join(names[c] for c in g): g for g in groups}


#: the rest density's search downwards reaches this factor below its estimate at most
REST_SEARCH_DOWN = 1e-3
#: evaluations (two-fold held-out smooths) of a bracketed search at most
SEARCH_STEPS = 8
#: a bracketed search's first step outwards (log scale): a decade
SEARCH_FIRST_STEP = math.log(10.0)


def _bracketed_scale(mean_at_scale, rows, dof: float, mean_now: float, bounds: tuple[float, float]):
    """``(log scale, its sigma, {log scale: mean NIS})`` of a group's density (the rest mode's, or a speed
    class's) at which its held-out readings (``rows`` of ``mean_at_scale(u)``'s NIS) have a mean NIS of ``dof``;
    None when the mean is already within three of its sampling sigmas, or no scale within ``bounds`` (log scale
    down, up) gets there.

    Why a search: near its Förstner estimate a small density may not move the NIS at all (the readings decide
    a stand-still's path) while that NIS is far from ``dof``; it then moves it steeply once the density is a
    few decades larger (figures of a real stream: docs/noise.md), which a line through 1/1.6, 1, 1.6 cannot
    see.  The held-out mean NIS falls with the density: steps outwards in its log (a decade, then doubling)
    bracket the crossing, a bisection closes in on it, at most :data:`SEARCH_STEPS` evaluations in all;
    for the rest mode upwards at most to the CV density (a stand-still is no livelier than the cruise) and
    downwards at most :data:`REST_SEARCH_DOWN`, for a speed class within :data:`CLASS_SEARCH_DOWN`,
    :data:`CLASS_SEARCH_UP`.  The answer is interpolated in ``(log s, log mean)`` between the bracketing pair;
    its sigma follows from the mean's sampling sigma through that pair's slope.  A crossing where that slope is as
    flat as the line's test (:data:`MIN_RESPONSE`, a log-sigma above the step) is no answer: there the NIS is
    off for another reason than the density (a reading noise or time-stamp term not quite right), and a density
    a thousand times larger would buy a few per cent of it."""
    tried: dict[float, float] = {0.0: mean_now}
    sampling = math.sqrt(2.0 * dof / max(int(np.sum(rows)), 1))
    if abs(mean_now - dof) < 3.0 * sampling:
        return None
    sign = 1.0 if mean_now > dof else -1.0  # too tight: a larger density; too loose: a smaller one
    limit = bounds[1] if sign > 0.0 else -bounds[0]
    if limit < SCALE_STEP:
        return None

    def mean(u):
        if u not in tried:
            nis = mean_at_scale(u)
            if len(nis) != len(rows):
                return math.nan
            tried[u] = float(np.mean(nis[rows & np.isfinite(nis)]))
        return tried[u]

    # outwards first, a decade and then doubling steps in the log (the far end only where it is needed: a
    # smooth at a millionth of the density is a slow one), then a bisection of the bracket
    inner, step = 0.0, SEARCH_FIRST_STEP
    while True:
        outer = min(step, limit)
        value = mean(sign * outer)
        if not math.isfinite(value):
            return None
        if (value - dof) * (mean_now - dof) <= 0.0:
            break
        if outer >= limit:
            return None  # the whole range stays on one side of dof
        inner, step = outer, 2.0 * step
    lo, hi = sorted((sign * inner, sign * outer))
    while hi - lo >= SCALE_STEP and len(tried) <= SEARCH_STEPS:
        mid = 0.5 * (lo + hi)
        value = mean(mid)
        if not math.isfinite(value):
            return None
        if value > dof:
            lo = mid
        else:
            hi = mid
    m_lo, m_hi = mean(lo), mean(hi)
    slope = (math.log(m_hi) - math.log(m_lo)) / (hi - lo)
    if not slope < 0.0:
        return None
    sigma = sampling / dof / abs(slope)
    if abs(slope) * 2.0 * SCALE_STEP < MIN_RESPONSE or sigma > SCALE_STEP:
        return None  # as flat at the crossing as the line was: the density does not govern these readings
    u = lo + (math.log(dof) - math.log(m_lo)) / slope
    return float(np.clip(u, lo, hi)), sigma, tried


def iterated_density_match(log: Log, scene: Scene, options, model: NoiseModel, stats: list[ReadingStatistics],
                           rounds: int = MATCH_ROUNDS, speed_schedule: bool | None = None
                           ) -> tuple[NoiseModel, list[dict]]:
    """:func:`matched_density_scales` in rounds: a round whose scale reached the clamp of the line's
    extrapolation (``SCALE_STEP`` twice: the densities were more than 2.56x off) is followed by another from
    there, with the held-out innovations predicted anew under the scaled model, at most ``rounds``.  Returns
    ``(model, [each round's ({group: scale dict}, the densities after it)])``."""
    out = []
    for round_ in range(rounds):
        model, matched = matched_density_scales(log, scene, options, model, stats, speed_schedule)
        out.append((matched, dict(model.psd)))
        if not any(abs(math.log(v["scale"])) >= 2.0 * SCALE_STEP * (1.0 - 1e-9) and not v.get("bracketed")
                   for v in matched.values()):
            break
        if round_ + 1 < rounds:
            stats = predictive_statistics(log, scene, options, model)
    return model, out


def middle_window(log: Log, readings: int) -> Log:
    """The log's middle ``readings`` rows by time (the whole log when it is no longer)."""
    if len(log) <= readings:
        return log
    order = np.argsort(log.time_s, kind="stable")
    start = (len(log) - readings) // 2
    keep = np.zeros(len(log), bool)
    keep[order[start:start + readings]] = True
    return log.select(keep)


def predictive_statistics(log: Log, scene: Scene, options, model: NoiseModel, folds=(0, 2), every: int = 5
                          ) -> list[ReadingStatistics]:
    """Held-out innovations of ``folds`` of a ``every``-fold split (:func:`lt_graph.graph.validation.fold_split`):
    each fold smoothed without its readings under ``model``, each held-out reading's innovation ``e`` and its
    prediction covariance ``J P J^T``; per tracker, for the predictive fit ``e ~ N(0, J P J^T + R(theta))``."""
    from .smoother import smooth
    from .validation import fold_split, predict_held_out

    split = fold_split(log, every)
    parts: dict[str, list] = {}
    readings = log.readings()
    for f in folds:
        held = split == f
        if not held.any():
            continue
        held_log = log.select(held)
        extra = np.unique(held_log.time_s[held_log.kinematic]) if held_log.kinematic.any() else None
        fold_options = replace(options, noise=model, extra_epoch_times=extra, marginals=False, progress=False)
        result = smooth(log.select(~held), scene, fold_options)
        prediction = predict_held_out(result, held_log, scene, model, fold_options)
        if "error" not in prediction:
            continue
        rows = np.flatnonzero(held)[prediction["index"]]
        for k, tracker_id in enumerate(log.tracker_ids):
            mine = log.tracker[rows] == k
            if mine.any():
                parts.setdefault(tracker_id, []).append((rows[mine], prediction["error"][mine],
                                                         prediction["predicted"][mine], prediction["present"][mine],
                                                         prediction["velocity_m_s"][mine]))
    out = []
    for tracker_id, chunks in parts.items():
        tracker = scene.tracker(tracker_id)
        rows = np.concatenate([c[0] for c in chunks])
        velocity = np.concatenate([c[4] for c in chunks])
        kind = "cartesian" if instrument_of(tracker).name == "cartesian" else "spherical"
        out.append(ReadingStatistics(tracker_id, kind, np.concatenate([c[1] for c in chunks]),
                                     np.concatenate([c[3] for c in chunks]), np.zeros((len(rows), 3, 3)),
                                     reading_distances(tracker, readings[rows]),
                                     timing_directions(tracker, readings[rows], velocity),
                                     offset=np.concatenate([c[2] for c in chunks]),
                                     speed=np.where(log.kinematic[rows], np.linalg.norm(velocity, axis=1), np.nan)))
    return out


def _say_of(options):
    def say(message: str) -> None:
        if options.progress:
            from ..progress import stage

            stage(message)
    return say


def _points(values, result):
    if not len(values.points):
        return None
    index = result.model.point_keys
    problem_index = getattr(result.model, "_problem", None)
    order = sorted(index) if problem_index is None else sorted(problem_index.point_index,
                                                               key=problem_index.point_index.get)
    return {j: values.points[i] for i, j in enumerate(order)}


def _floor_notes(floors, scene) -> list[str]:
    notes = []
    for tracker_id, steps in floors.items():
        kind = "cartesian" if instrument_of(scene.tracker(tracker_id)).name == "cartesian" else "spherical"
        finite = [f"{name.rsplit('_', 1)[0]} {step:.3g} {name.rsplit('_', 1)[1]}"
                  for name, step in zip(COMPONENTS[kind], steps) if np.isfinite(step)]
        if finite:
            notes.append(f"{tracker_id}: the log's resolution ({', '.join(finite)}) floors its noise at "
                         "step/sqrt(12)")
    return notes


def _fit_readings(stats, deflated, layouts, trackers, heavy_tails: str, previous: float | None):
    """Every tracker's ML noise, Gaussian and (unless ``gaussian``) Student-t with one shared dof; the t where
    it wins by :data:`HEAVY_TAIL_LR` (``auto``)."""
    gaussian = {s.tracker_id: fit_reading_noise(s, deflated[s.tracker_id], layouts[s.tracker_id],
                                                trackers[s.tracker_id], None) for s in stats}
    if heavy_tails == "gaussian":
        return {**trackers, **{t: n for t, (n, _) in gaussian.items()}}, None
    from scipy.optimize import minimize_scalar

    def profile(log_dof):
        dof = math.exp(log_dof)
        return sum(_nll_at(s, deflated[s.tracker_id], gaussian[s.tracker_id][0], dof) for s in stats)

    found = minimize_scalar(profile, bounds=(math.log(MIN_DOF), math.log(MAX_DOF)), method="bounded",
                            options={"xatol": 0.01})
    dof = math.exp(found.x)
    student = {s.tracker_id: fit_reading_noise(s, deflated[s.tracker_id], layouts[s.tracker_id],
                                               gaussian[s.tracker_id][0], dof) for s in stats}
    # one refinement of the shape at the t's own scales
    found = minimize_scalar(lambda t: sum(_nll_at(s, deflated[s.tracker_id], student[s.tracker_id][0], math.exp(t))
                                          for s in stats),
                            bounds=(math.log(MIN_DOF), math.log(MAX_DOF)), method="bounded", options={"xatol": 0.01})
    dof = math.exp(found.x)
    t_total = sum(_nll_at(s, deflated[s.tracker_id], student[s.tracker_id][0], dof) for s in stats)
    g_total = sum(v for _, v in gaussian.values())
    use_t = heavy_tails == "student" or (2.0 * (g_total - t_total) > HEAVY_TAIL_LR and dof < 0.95 * MAX_DOF)
    chosen = student if use_t else gaussian
    return {**trackers, **{t: n for t, (n, _) in chosen.items()}}, (dof if use_t else None)


def _collapsed(before: dict, after: dict, layouts, stats: list[ReadingStatistics]) -> list[str]:
    """The names (``T1.sigma_x_m``) of the components that ``after`` puts on their lower bound where ``before``
    had them above it."""
    out = []
    for s in stats:
        t, layout = s.tracker_id, layouts.get(s.tracker_id)
        if layout is None or t not in before or t not in after:
            continue
        lowest = layout.lowest_floors()
        for i, c in enumerate(np.flatnonzero(layout.floor_scale > 0)):
            if after[t].floor[c] <= lowest[i] * (1.0 + 1e-6) < before[t].floor[c]:
                out.append(f"{t}.sigma_{COMPONENTS[s.kind][c]}")
    return out


def _nll_at(stats, e, noise: TrackerNoise, dof) -> float:
    value = float(np.sum(_per_reading_nll(stats, e, noise, dof)))
    return value if math.isfinite(value) else 1e300


def _start_model(log: Log, scene: Scene, options) -> NoiseModel:
    from .smoother import motion_settings

    trackers = {}
    for tracker_id in log.tracker_ids:
        tracker = scene.tracker(tracker_id)
        if instrument_of(tracker).name not in ("spherical", "cartesian"):
            continue
        base = tracker.cartesian_sigmas if instrument_of(tracker).name == "cartesian" else tracker.measurement_sigmas
        trackers[tracker_id] = TrackerNoise(tuple(np.nan_to_num(base, nan=1.0)), (0.0, 0.0, 0.0), 0.0)
    psd = None
    if log.kinematic.any() and scene.motion is not None:
        psd = dict(motion_settings(scene, replace(options, noise=None)).psd)
    return NoiseModel(trackers, None, psd)


def _largest_move(old: NoiseModel, new: NoiseModel, layouts, covariances, psd_sigma) -> float:
    moves = [0.0]
    for t, layout in layouts.items():
        if t not in old.trackers or t not in new.trackers:
            continue
        sd = np.sqrt(np.abs(np.diag(covariances.get(t, np.zeros((0, 0))))))
        delta = np.abs(layout.pack(new.trackers[t]) - layout.pack(old.trackers[t]))
        if len(sd) == len(delta):
            moves.append(float(np.max(delta / np.maximum(sd, 1e-12))))
    for mode, (sq, _) in psd_sigma.items():
        if old.psd and new.psd and mode in old.psd:
            moves.append(abs(new.psd[mode] - old.psd[mode]) / max(sq, 1e-300, 1e-12 * new.psd[mode]))
    if (old.dof is None) != (new.dof is None):
        moves.append(np.inf)
    elif old.dof is not None:
        moves.append(abs(math.log(new.dof / old.dof)) / 0.05)
    return float(max(moves))


def _plain_noise(noise: TrackerNoise) -> dict:
    return {"floor": list(map(float, noise.floor)), "per_metre": list(map(float, noise.per_metre)),
            "sigma_time_s": float(noise.sigma_time_s), "correlation": list(map(float, noise.correlation))}


def _named(model: NoiseModel, layouts, covariances, psd_sigma, stats, deflated, shape_fit=None, speed_sigma=None
           ) -> list[ParameterEstimate]:
    shape_fit = shape_fit or {}
    speed_sigma = speed_sigma or {}
    out = []
    for t, layout in layouts.items():
        noise = model.trackers[t]
        cov = covariances.get(t)
        sd = np.sqrt(np.abs(np.diag(cov))) if cov is not None else None
        e = deflated.get(t)
        if e is None or informative_count(e) < MIN_READINGS_PER_UNKNOWN * layout.size():
            reason = (f"not determined: {0 if e is None else informative_count(e)} of the log's readings of {t} "
                      "are redundant enough to show their noise (a point read once, or a path that follows its "
                      "readings, says nothing about it); the scene's value is kept")
            kind = next((s.kind for s in stats if s.tracker_id == t), "spherical")
            for c in np.flatnonzero(layout.floor_scale > 0):
                out.append(ParameterEstimate(f"{t}.sigma_{COMPONENTS[kind][c]}", float(noise.floor[c]), None,
                                             reason=reason))
            continue
        if sd is not None and not np.all(np.isfinite(sd)):
            sd = None
        kind = next(s.kind for s in stats if s.tracker_id == t)
        comps = np.flatnonzero(layout.floor_scale > 0)
        lowest = layout.lowest_floors()
        for i, c in enumerate(comps):
            name = COMPONENTS[kind][c]
            if noise.floor[c] <= lowest[i] * (1.0 + 1e-6):  # on its bound: no curvature to read
                out.append(ParameterEstimate(
                    f"{t}.sigma_{name}", float(noise.floor[c]), None,
                    reason="at its lower bound (the resolution's floor or 1e-3 of the scene's sigma): the path "
                           "follows the readings, and the data do not tell this component's noise from motion"))
                continue
            sigma = None if sd is None else float(sd[i] * layout.floor_scale[c])
            out.append(ParameterEstimate(f"{t}.sigma_{name}", float(noise.floor[c]), sigma))
        at = len(comps)
        if layout.per_metre:
            for i, c in enumerate(comps):
                name = COMPONENTS[kind][c].rsplit("_", 1)
                sigma = None if sd is None else float(sd[at + i] * layout.floor_scale[c] / layout.distance_scale)
                out.append(ParameterEstimate(f"{t}.sigma_{name[0]}_{name[1]}_per_m", float(noise.per_metre[c]),
                                             sigma))
            at += len(comps)
        if layout.timing:
            sigma = None if sd is None else float(sd[at] * layout.time_scale)
            if noise.sigma_time_s <= layout.time_floor * (1.0 + 1e-9):  # on its bound: no curvature to read
                out.append(ParameterEstimate(
                    f"{t}.sigma_time_s", float(noise.sigma_time_s), None,
                    reason=f"at its lower bound ({'the stamps rounding floor' if layout.time_floor else 'zero'}): "
                           "the data show no time-stamp noise above it"))
            else:
                out.append(ParameterEstimate(f"{t}.sigma_time_s", float(noise.sigma_time_s), sigma))
            at += 1
        if layout.correlated:
            z = layout.pack(noise)[at:at + 3]
            step = 1e-6
            jac = np.column_stack([(np.asarray(correlations_of(z + step * np.eye(3)[j]))
                                    - np.asarray(correlations_of(z - step * np.eye(3)[j]))) / (2 * step)
                                   for j in range(3)])
            block = None if cov is None or sd is None else jac @ cov[at:at + 3, at:at + 3] @ jac.T
            flat = bool(np.any(np.abs(z) >= CORRELATION_BOUND * (1.0 - 1e-6)))
            for j, name in enumerate(correlation_names(kind)):
                if flat:  # the fit at the edge of the positive definite matrices: no curvature to read
                    out.append(ParameterEstimate(
                        f"{t}.{name}", float(noise.correlation[j]), None,
                        reason="a partial correlation at its bound (0.999): the readings scatter almost along a "
                               "line or a plane (a 6DoF probe's tip, say), and the data say only that"))
                else:
                    out.append(ParameterEstimate(f"{t}.{name}", float(noise.correlation[j]),
                                                 None if block is None else float(math.sqrt(max(block[j, j], 0.0)))))
    if model.dof is not None:
        for t in layouts:
            out.append(ParameterEstimate(f"{t}.noise_dof", float(model.dof), None,
                                         reason="the Student-t shape (one for the log's trackers): no sigma estimated"))
    for mode, (sq, _) in sorted(psd_sigma.items()):
        out.append(ParameterEstimate(f"motion.psd.{mode}", float(model.psd[mode]), float(sq)))
    if model.motion_dof is not None:
        sq = shape_fit.get("sigma")
        out.append(ParameterEstimate("motion.dof", float(model.motion_dof),
                                     float(sq) if sq is not None and np.isfinite(sq) else None,
                                     reason=None if sq is not None and np.isfinite(sq) else "given, not estimated"))
    for c, scale in sorted((model.speed_scales or {}).items()):
        log_sigma = speed_sigma.get(c)
        out.append(ParameterEstimate(f"motion.speed_scale.{CLASS_NAMES[c]}", float(scale),
                                     None if log_sigma is None or not np.isfinite(log_sigma) else
                                     float(scale * log_sigma),
                                     reason=None if log_sigma is not None and np.isfinite(log_sigma) else
                                     "not matched: its held-out NIS hardly moved with its density"))
    return out

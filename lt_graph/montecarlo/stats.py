"""Consistency over Monte Carlo runs: ANEES with its chi-square band, coverage, RMSE, and a verdict.

Bar-Shalom, Li & Kirubarajan (2001), *Estimation with Applications to Tracking and
Navigation*, sec. 5.4: for an estimator whose stated covariance ``P`` is the covariance of
its error ``e`` (and Gaussian errors), the normalised estimation error squared
``NEES = e^T P^-1 e`` is chi-square with ``d`` degrees of freedom, ``d = dim e``.  Over
``N`` independent runs the average NEES (ANEES) times ``N`` is chi-square with ``d N``
degrees of freedom, so the two-sided 95 % band of the ANEES is
``chi2_{dN}(0.025, 0.975) / N`` around its mean ``d``.

* **Path** (d = 3): the per-epoch NEES of every run (:func:`lt_graph.imm.metrics.nees`);
  the ANEES at epoch ``k`` is the mean over the N runs (the epochs are the same stamps in
  every run); its band is ``chi2_{3N} / N``.  Reported: the share of epochs whose ANEES
  lies in the band (95 % for a consistent estimator, in expectation), and the ANEES
  averaged over the epochs, the number the verdict uses, against the same band.  The
  band of one epoch is the conservative yardstick for that average: a 1 kHz path's errors
  are strongly correlated in time, so the average is not much steadier than one epoch
  (its spread over the runs, a 95 % interval from the runs' per-run means, is reported as
  well, :attr:`PathSummary.spread_verdict`: the sharper test).
* **Parameters**: per run the NEES of the vector of every named component with a stated
  sigma, with the joint covariance the method states (:func:`parameter_nees`; ``d`` its
  rank; a unit normal counts its two tangent components); the ANEES is the mean over the
  runs, its band ``chi2_{D} / N`` with ``D`` the sum of the runs' ``d``.  The same per
  parameter (``T2.position_m``: d = 3).
* **Coverage** of the 95 % ellipsoid: the share of runs (of run-epochs for a path) with
  ``NEES <= chi2_d(0.95)``: 0.95 for a consistent estimator.
* **Verdict**: ``consistent`` when the ANEES is inside its band; else ``optimistic``
  (above: the stated sigmas are too small by the factor ``sqrt(ANEES / d)``, the factor
  the covariance's square root would need) or ``conservative`` (below: too large by
  ``sqrt(d / ANEES)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ..imm.metrics import Consistency

__all__ = ["LEVEL", "anees_band", "coverage_limit", "Verdict", "verdict", "parameter_nees", "PathSummary",
           "ParameterBlock", "ParameterSummary", "MethodSummary", "path_summary", "parameter_summary",
           "summarise_method", "RANK_TOLERANCE"]

LEVEL = 0.95
RANK_TOLERANCE = 1e-10  # eigenvalues of the correlation matrix below this times the largest: a null direction


def anees_band(dof_total: float, runs: int, level: float = LEVEL) -> tuple[float, float]:
    """Two-sided ``level`` band of the ANEES of ``runs`` runs whose NEES sum has ``dof_total`` dof (sec. 5.4)."""
    lower, upper = stats.chi2.ppf([(1 - level) / 2, (1 + level) / 2], dof_total) / runs
    return float(lower), float(upper)


def coverage_limit(dof, level: float = LEVEL):
    """``chi2_d(level)``: the NEES below which the ``level`` confidence ellipsoid holds the truth."""
    return stats.chi2.ppf(level, dof)


def consistency_of(values: np.ndarray, dof_total: float, runs: int) -> Consistency:
    """The ANEES of ``values`` (per-run NEES or per-epoch ANEES) with the band of ``runs`` runs."""
    lower, upper = anees_band(dof_total, runs)
    return Consistency(float(np.mean(values)), lower, upper, runs)


@dataclass(frozen=True)
class Verdict:
    label: str  # "consistent" | "optimistic" | "conservative" | "no data"
    factor: float  # sqrt(ANEES / d): what the stated sigmas should be multiplied by
    text: str


def verdict(consistency: Consistency, dof: float) -> Verdict:
    """Consistent inside the band; else optimistic or conservative by ``sqrt(ANEES / d)`` (module docstring)."""
    a = consistency.anees
    if not math.isfinite(a) or dof <= 0:
        return Verdict("no data", math.nan, "no finite NEES")
    factor = math.sqrt(a / dof) if a > 0 else math.inf
    band = f"[{consistency.lower:.3g}, {consistency.upper:.3g}]"
    if consistency.inside:
        return Verdict("consistent", factor, f"consistent: ANEES {a:.3g} inside the 95 % band {band} (d = {dof:g})")
    if a > consistency.upper:
        return Verdict("optimistic", factor, f"optimistic: ANEES {a:.3g} above the 95 % band {band} (d = {dof:g}): "
                       f"the stated sigmas are too small by a factor {factor:.3g}")
    return Verdict("conservative", factor, f"conservative: ANEES {a:.3g} below the 95 % band {band} (d = {dof:g}): "
                   f"the stated sigmas are too large by a factor {1 / factor:.3g}")


def parameter_nees(error: np.ndarray, covariance: np.ndarray,
                   tolerance: float = RANK_TOLERANCE) -> tuple[float, int]:
    """``(e^T P^+ e, rank P)``: NEES with the pseudo-inverse, safe for covariances with null directions.

    The covariance is scaled to a correlation matrix (the components' units differ by many
    orders: seconds, metres, degrees), eigen-decomposed, and the directions with
    eigenvalues below ``tolerance`` times the largest are left out; ``d`` is the number
    kept.  The runs pass unit normals by their tangent components
    (:func:`lt_graph.montecarlo.runs.unit_vectors_to_tangent`), so their covariances are
    full rank; a rank-deficient one (a normal with a component missing) still gets its
    rank as ``d``.
    """
    error = np.asarray(error, float)
    covariance = np.asarray(covariance, float)
    if error.size == 0:
        return math.nan, 0
    scale = np.sqrt(np.clip(np.diag(covariance), 1e-300, None))
    correlation = covariance / np.outer(scale, scale)
    values, vectors = np.linalg.eigh(0.5 * (correlation + correlation.T))
    keep = values > tolerance * max(values.max(), 1e-300)
    projected = vectors[:, keep].T @ (error / scale)
    return float(np.sum(projected**2 / values[keep])), int(np.count_nonzero(keep))


# ------------------------------------------------------------------------------------------------ paths
@dataclass(eq=False)
class PathSummary:
    runs: int
    time_s: np.ndarray | None  # epochs of the per-epoch ANEES (None when the runs' epochs differ)
    anees_per_epoch: np.ndarray | None  # (K,) mean over the runs of the NEES at each epoch
    consistency: Consistency  # ANEES averaged over the epochs, with the per-epoch band chi2_{3N} / N
    epochs_inside: float  # share of epochs whose ANEES is inside the band
    epochs_above: float
    epochs_below: float
    coverage: float  # share of run-epochs with NEES <= chi2_3(0.95)
    run_mean_nees: np.ndarray  # (N,) per-run mean NEES
    run_interval: tuple[float, float]  # 95 % interval of the average from the runs' spread
    rmse_m: float  # sqrt(mean over runs of the per-run mean squared 3-D error)
    mean_sigma_m: float
    verdict: Verdict
    pooled_nees: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # a sample for histograms
    dof: int = 3

    @property
    def spread_verdict(self) -> Verdict:
        """The sharper test: is ``d`` inside the 95 % interval the runs' spread gives the average?

        The runs are independent, so the per-run mean NEES are too, whatever the correlation
        over the epochs; a t interval over them (``mean +- t_{N-1}(0.975) s / sqrt(N)``) tests the
        time-averaged ANEES against ``d`` without assuming independent epochs.
        """
        low, high = self.run_interval
        return verdict(Consistency(self.consistency.anees, self.dof + (self.consistency.anees - high),
                                   self.dof + (self.consistency.anees - low), self.runs), self.dof) \
            if math.isfinite(low) else Verdict("no data", math.nan, "fewer than two runs")


def path_summary(time_s: Sequence[np.ndarray], nees: Sequence[np.ndarray], rmse_m: Sequence[float],
                 mean_sigma_m: Sequence[float], dof: int = 3, sample: int = 200000) -> PathSummary:
    """Aggregate the paths of N runs (module docstring); ``time_s``/``nees`` one array per run."""
    n = len(nees)
    same = n > 0 and all(len(t) == len(time_s[0]) and np.array_equal(t, time_s[0]) for t in time_s)
    run_means = np.array([np.mean(v) for v in nees])
    lower, upper = anees_band(dof * n, n)
    if same:
        per_epoch = np.mean(np.vstack(nees), axis=0)
        average = float(np.mean(per_epoch))
        inside = float(np.mean((per_epoch >= lower) & (per_epoch <= upper)))
        above, below = float(np.mean(per_epoch > upper)), float(np.mean(per_epoch < lower))
        times = np.asarray(time_s[0], float)
    else:
        per_epoch = times = None
        average = float(np.mean(run_means))
        inside = above = below = math.nan
    consistency = Consistency(average, lower, upper, n)
    pooled = np.concatenate(nees) if n else np.zeros(0)
    coverage = float(np.mean(pooled <= coverage_limit(dof))) if pooled.size else math.nan
    half = float(stats.t.ppf(0.975, n - 1) * np.std(run_means, ddof=1)) / math.sqrt(n) if n > 1 else math.nan
    if pooled.size > sample:
        pooled = pooled[np.linspace(0, pooled.size - 1, sample).astype(int)]
    return PathSummary(n, times, per_epoch, consistency, inside, above, below, coverage, run_means,
                       (float(np.mean(run_means)) - half, float(np.mean(run_means)) + half),
                       float(np.sqrt(np.mean(np.square(rmse_m)))), float(np.mean(mean_sigma_m)),
                       verdict(consistency, dof), pooled, dof)


# ------------------------------------------------------------------------------------------------ parameters
@dataclass(eq=False)
class ParameterBlock:
    """One named parameter (all its components) over the runs."""

    name: str
    components: tuple[str, ...]
    runs: int
    nees: np.ndarray  # (runs,)
    dof: np.ndarray  # (runs,)
    consistency: Consistency
    coverage: float
    z_rms: np.ndarray  # per component: rms over the runs of error / sigma (1 when honest)
    error_rms: np.ndarray  # per component: rms error over the runs (units of the name)
    sigma_rms: np.ndarray  # per component: rms stated sigma
    verdict: Verdict


@dataclass(eq=False)
class ParameterSummary:
    runs: int
    nees: np.ndarray  # (N,) per-run NEES of all the components together
    dof: np.ndarray  # (N,) their ranks
    consistency: Consistency
    coverage: float  # share of runs with NEES <= chi2_d(0.95)
    verdict: Verdict
    blocks: dict[str, ParameterBlock]


def _block_name(component: str) -> str:
    return component.split("[", 1)[0] if component.endswith("]") else component


def _summarise(nees: np.ndarray, dof: np.ndarray) -> tuple[Consistency, float, Verdict]:
    n = len(nees)
    consistency = consistency_of(nees, float(np.sum(dof)), n)
    coverage = float(np.mean(nees <= coverage_limit(dof)))
    return consistency, coverage, verdict(consistency, float(np.mean(dof)))


def parameter_summary(names: Sequence[Sequence[str]], errors: Sequence[np.ndarray],
                      covariances: Sequence[np.ndarray]) -> ParameterSummary | None:
    """Aggregate the parameter errors of N runs (module docstring); one names/error/covariance per run."""
    n = len(errors)
    if n == 0:
        return None
    total = [parameter_nees(e, c) for e, c in zip(errors, covariances)]
    nees = np.array([t[0] for t in total])
    dof = np.array([t[1] for t in total])
    consistency, coverage, overall = _summarise(nees, dof)
    order = list(dict.fromkeys(_block_name(c) for run in names for c in run))
    blocks = {}
    for block in order:
        components = list(dict.fromkeys(c for run in names for c in run if _block_name(c) == block))
        values, ranks, z, err, sig = [], [], [], [], []
        for run_names, e, c in zip(names, errors, covariances):
            rows = [i for i, name in enumerate(run_names) if _block_name(name) == block]
            if not rows:
                continue
            sub = np.asarray(c)[np.ix_(rows, rows)]
            v, r = parameter_nees(np.asarray(e)[rows], sub)
            values.append(v)
            ranks.append(r)
            if len(rows) == len(components):
                sigma = np.sqrt(np.diag(sub))
                z.append(np.asarray(e)[rows] / sigma)
                err.append(np.asarray(e)[rows])
                sig.append(sigma)
        values, ranks = np.array(values), np.array(ranks)
        c_block, cov_block, v_block = _summarise(values, ranks)
        rms = (lambda a: np.sqrt(np.mean(np.square(a), axis=0)) if a else np.full(len(components), np.nan))
        blocks[block] = ParameterBlock(block, tuple(components), len(values), values, ranks, c_block, cov_block,
                                       rms(z), rms(err), rms(sig), v_block)
    return ParameterSummary(n, nees, dof, consistency, coverage, overall, blocks)


# ------------------------------------------------------------------------------------------------ methods
@dataclass(eq=False)
class MethodSummary:
    method: str
    runs: int  # runs that succeeded
    failed: int
    failures: list[str]  # "seed: message" of the first few failures
    seconds_mean: float
    path: PathSummary | None = None
    parameters: ParameterSummary | None = None
    rms_whitened_mean: float | None = None
    point_rmse_m: float | None = None


def summarise_method(method: str, runs: Sequence) -> MethodSummary:
    """Aggregate one method over the runs (:class:`lt_graph.montecarlo.runs.RunResult`)."""
    done = [(r.seed, r.methods[method]) for r in runs if method in r.methods]
    ok = [m for _, m in done if m.error is None]
    failures = [f"seed {seed}: {m.error}" for seed, m in done if m.error is not None]
    paths = [m.path for m in ok if m.path is not None]
    path = path_summary([p.time_s for p in paths], [p.nees for p in paths], [p.rmse_m for p in paths],
                        [p.mean_sigma_m for p in paths]) if paths else None
    parameters = [m.parameters for m in ok if m.parameters is not None]
    parameter = parameter_summary([p.names for p in parameters], [p.error for p in parameters],
                                  [p.covariance for p in parameters]) if parameters else None
    whitened = [m.rms_whitened for m in ok if m.rms_whitened is not None]
    points = [m.point_rmse_m for m in ok if m.point_rmse_m is not None]
    return MethodSummary(method, len(ok), len(failures), failures[:5],
                         float(np.mean([m.seconds for m in ok])) if ok else math.nan, path, parameter,
                         float(np.mean(whitened)) if whitened else None,
                         float(np.sqrt(np.mean(np.square(points)))) if points else None)

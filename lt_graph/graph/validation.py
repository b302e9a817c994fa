"""Validation without truth: held-out readings predicted by the smoother, their NIS against chi-square.

A real log has no true path to score the stated uncertainty against; its own readings are the only
truth there is.  :func:`validate` runs K-fold cross-validation over the log:

* **Kinematic readings, by epochs.**  The distinct kinematic time stamps (the epochs of
  :func:`lt_graph.graph.build.epochs_of`, before any gap epochs) are numbered in time order; fold ``f``
  holds out every reading of the epochs whose index ``% K == f``.  The folds interleave, so every
  held-out epoch keeps training neighbours on both sides, and every kinematic reading is held out
  exactly once.
* **Static points, by points' readings** ("leave points out instead of epochs").  A point's readings
  (in row order: one per tracker, or its repeated readings) go to the folds in turn, the point's
  ``i``-th reading to fold ``(j + i) % K`` (``j`` the point's index: the folds stay balanced), and a
  reading is held out only if the point keeps, in that fold, at least one other reading and at least
  three reading components (a full spherical or Cartesian reading alone fixes a point; range-only
  readings need three trackers).  A reading that would leave its point undetermined in every fold is
  never held out (``ValidationResult.not_held_out`` counts them).  The geometry (three ranges from
  nearly collinear trackers) and the plane constraints are not looked at.

Each fold is smoothed (:func:`lt_graph.graph.smoother.smooth`) on the log without its held-out rows,
with ``SmootherOptions.extra_epoch_times`` at the held-out stamps: the path then has an epoch at each
of them, with the intervals' modes of observed epochs.  Each held-out reading is predicted at the
fold's solution by the smoother's own measurement model (the batched engine's
:meth:`lt_graph.graph.batched.BatchProblem.evaluate`: latency, range offset, pose as estimated; the
GTSAM factor of :func:`lt_graph.graph.build.reading_factor` for the trackers the batched engine does
not evaluate), with the predicted covariance

    S = J_x P_x J_x^T + J_b P_b J_b^T + J_x P_xb J_b^T + J_b P_xb^T J_x^T + R,

``J_x`` the reading's Jacobian on the target (an epoch's position, velocity and acceleration, through
the latency; or a point), ``P_x`` that target's marginal covariance (the full 9 x 9 kinematic block,
:meth:`lt_graph.graph.arrow.ArrowSystem.marginals`), ``J_b``, ``P_b`` the same for the tracker unknowns
the fold estimated (pose, latency, range offset), ``P_xb`` their cross-covariance
(:meth:`~lt_graph.graph.arrow.ArrowSystem.border_cross_covariances`), ``R`` the reading's noise.  The
cross term matters: a latency shifts the readings along the path, the path's own time shift nearly
undoes it, and the two are strongly anti-correlated; without it ``S`` is too large.  The GTSAM route
takes the joint marginal of all the factor's keys.  The innovation is whitened by ``R`` and
``d2 = e^T S^-1 e`` computed in that frame (``S_w = I + W J P J^T W^T``).

``d2`` of a correct Gaussian model is chi-square with ``p`` degrees of freedom, ``p`` the reading's
present components.  For Student-t readings (``NoiseModel.dof = nu``) the predictive distribution is
approximated as a multivariate t with scale ``S``: ``m = d2 / p ~ F(p, nu)``, mapped to its chi-square
equivalent ``nis = chi2.ppf(F.cdf(m, p, nu), p)`` (computed through the survival functions, for the
tail's precision); for Gaussian readings ``nis = d2``.  Both are kept.

Noise (``noise``): ``"scene"`` takes the scene's sigmas and the log's own per-reading noise;
``"estimate"`` estimates the noise once on the whole log (:func:`lt_graph.graph.noise_estimation.
estimate_noise`) and runs every fold with that model (``SmootherOptions(noise=...)``).  Estimating it
again inside each fold would be the stricter cross-validation; once on the whole log costs one
estimate instead of K, and a handful of noise parameters fitted to tens of thousands of readings do
not learn the held-out ones measurably (the held-out share of the fit is 1/K of a few parameters'
worth).  A :class:`~lt_graph.models.noise.NoiseModel` may also be given as it is.

The statistics (:func:`nis_statistics`): mean, median and 95th percentile of the NIS and of the raw
``d2``, over the readings of the modal ``dof`` (the statistics of every ``dof`` when they are mixed are
in ``by_dof``), overall and per speed band of the fold's smoothed speed at the epoch (at rest below
5 mm/s, slow 5-50 mm/s, fast from 50 mm/s; static points are at rest).  The verdict
(:func:`verdict_of`) is "consistent" when the mean is within 10 % of ``dof`` and the 95th percentile
within 25 % of ``chi2.ppf(0.95, dof)``, overall and in every band with at least 30 readings; for a band
of few readings the bound is the statistic's own 95 % sampling band where that is wider
(:func:`tolerances`), so that a right model does not fail on the sampling noise of 30 readings.  Else
the numbers name the misfit: "tails heavier than the model" (the 95th percentile too large, and its ratio to
the median wider than chi-square's by as much: a shape, not a scale), "sigmas too small" (mean or 95th
percentile too large), "sigmas too large" (the rest).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from scipy import stats

from ..progress import stage
from ..types import Log, Scene
from .heavy_motion import effective_dof

__all__ = ["validate", "held_out_check", "ValidationResult", "fold_split", "nis_statistics", "verdict_of", "failing_band",
           "predict_held_out", "BANDS", "FORMAT"]

FORMAT = "lt-graph validation v1"
#: speed bands of the smoothed speed at the held-out epoch [m/s]: (name, lower bound, upper bound)
BANDS = (("rest", 0.0, 0.005), ("slow", 0.005, 0.05), ("fast", 0.05, np.inf))
MIN_BAND = 30  # a band's numbers take part in the verdict from this many readings
MEAN_TOLERANCE = 0.10  # |mean / dof - 1|
P95_TOLERANCE = 0.25  # |p95 / chi2.ppf(0.95, dof) - 1|
VERDICTS = ("consistent", "sigmas too large", "sigmas too small", "tails heavier than the model")
_STATE_BLOCK = np.arange(9)  # position, velocity, acceleration of the 10-state layout (the reading's Jacobian)


# ----------------------------------------------------------------------------------------------- folds

def fold_split(log: Log, folds: int) -> np.ndarray:
    """(n_rows,) the fold that holds each row out, -1 for a row never held out (module docstring).

    Kinematic rows: ``epoch index % folds``; static rows: a point's readings in turn, each only where the
    point keeps at least one other reading and three components in that fold.
    """
    if folds < 1:
        raise ValueError("folds must be at least 1")
    out = np.full(len(log), -1, np.int64)
    kinematic = np.flatnonzero(log.kinematic)
    if len(kinematic):
        _, epoch = np.unique(log.time_s[kinematic], return_inverse=True)
        out[kinematic] = epoch.ravel() % folds
    static = np.flatnonzero(~log.kinematic)
    if not len(static) or folds < 2:
        return out
    components = np.isfinite(log.readings()).sum(axis=1)
    order = np.argsort(log.point[static], kind="stable")
    rows_sorted = static[order]
    points, starts = np.unique(log.point[rows_sorted], return_index=True)
    ends = np.append(starts[1:], len(rows_sorted))
    for j, a, b in zip(points.tolist(), starts.tolist(), ends.tolist()):
        rows = rows_sorted[a:b]
        total, count = int(components[rows].sum()), len(rows)
        removed = np.zeros(folds, np.int64)
        removed_rows = np.zeros(folds, np.int64)
        for i, row in enumerate(rows.tolist()):
            for step in range(folds):
                f = (j + i + step) % folds
                if total - removed[f] - components[row] >= 3 and count - removed_rows[f] - 1 >= 1:
                    out[row] = f
                    removed[f] += components[row]
                    removed_rows[f] += 1
                    break
    return out


# ----------------------------------------------------------------------------------------------- numbers

def chi2_equivalent(d2: np.ndarray, dof: np.ndarray, nu) -> np.ndarray:
    """The NIS of each ``d2`` (module docstring): ``d2`` itself for Gaussian readings; for Student-t readings
    with ``nu`` degrees of freedom ``chi2.isf(F.sf(d2 / p, p, nu), p)``.  ``nu``: one for all, or one per
    reading (:func:`lt_graph.graph.heavy_motion.effective_dof`; ``inf`` for a Gaussian one)."""
    d2 = np.asarray(d2, float)
    if nu is None:
        return d2.copy()
    nu = np.broadcast_to(np.asarray(nu, float), d2.shape)
    out = d2.copy()
    t = np.isfinite(nu)
    if t.any():
        p = np.broadcast_to(np.asarray(dof, float), d2.shape)[t]
        tail = np.clip(stats.f.sf(d2[t] / p, p, nu[t]), 1e-300, 1.0)
        out[t] = stats.chi2.isf(tail, p)
    return out


def _summary(nis: np.ndarray, d2: np.ndarray, dof: int) -> dict:
    n = len(nis)
    chi2_p95 = float(stats.chi2.ppf(0.95, dof))
    out = {"n": n, "dof": int(dof), "chi2_mean": float(dof), "chi2_median": float(stats.chi2.median(dof)),
           "chi2_p95": chi2_p95}
    if n:
        out.update(nis_mean=float(np.mean(nis)), nis_median=float(np.median(nis)),
                   nis_p95=float(np.percentile(nis, 95)), d2_mean=float(np.mean(d2)),
                   d2_median=float(np.median(d2)), d2_p95=float(np.percentile(d2, 95)),
                   # the mean's sampling sigma if the model is right (chi-square variance 2 dof)
                   mean_sigma=float(np.sqrt(2.0 * dof / n)))
    else:
        out.update(nis_mean=None, nis_median=None, nis_p95=None, d2_mean=None, d2_median=None, d2_p95=None,
                   mean_sigma=None)
    return out


def nis_statistics(nis: np.ndarray, d2: np.ndarray, dof: np.ndarray, speed_m_s: np.ndarray) -> dict:
    """Overall and per-band statistics (module docstring): the modal ``dof``'s readings at the top level,
    ``bands`` {rest, slow, fast}, and ``by_dof`` when readings of several ``dof`` are mixed."""
    dof = np.asarray(dof, np.int64)
    if not len(dof):
        return {**_summary(np.zeros(0), np.zeros(0), 3), "bands": {name: _summary(np.zeros(0), np.zeros(0), 3)
                                                                   for name, _, _ in BANDS}, "by_dof": {}}
    values, counts = np.unique(dof, return_counts=True)
    modal = int(values[np.argmax(counts)])
    mine = dof == modal
    out = _summary(nis[mine], d2[mine], modal)
    out["bands"] = {}
    for name, low, high in BANDS:
        rows = mine & (speed_m_s >= low) & (speed_m_s < high)
        out["bands"][name] = _summary(nis[rows], d2[rows], modal)
    out["by_dof"] = {int(v): _summary(nis[dof == v], d2[dof == v], int(v)) for v in values} if len(values) > 1 \
        else {}
    return out


def _diagnosis(summary: dict) -> str | None:
    """None when ``summary`` passes (module docstring), else what its numbers say."""
    if not summary["n"]:
        return None
    mean_tolerance, p95_tolerance = tolerances(summary["n"], summary["dof"])
    mean_ratio = summary["nis_mean"] / summary["dof"]
    p95_ratio = summary["nis_p95"] / summary["chi2_p95"]
    median_ratio = summary["nis_median"] / summary["chi2_median"]
    if abs(mean_ratio - 1.0) <= mean_tolerance and abs(p95_ratio - 1.0) <= p95_tolerance:
        return None
    # the tail too far out and the distribution's shape (95th percentile over median) wider than chi-square's:
    # a heavier-tailed noise, not a scale (a scale moves both alike)
    if p95_ratio > 1.0 + p95_tolerance and p95_ratio / max(median_ratio, 1e-12) > 1.0 + p95_tolerance:
        return "tails heavier than the model"
    if mean_ratio > 1.0 + mean_tolerance or p95_ratio > 1.0 + p95_tolerance:
        return "sigmas too small"
    return "sigmas too large"


def tolerances(n: int, dof: int) -> tuple[float, float]:
    """The relative bounds on the mean and the 95th percentile for ``n`` readings of ``dof``: 10 % and 25 %,
    or the statistic's own 95 % sampling band where that is wider (a band of 30 readings: the mean's
    sampling sigma alone is ``sqrt(2 dof / n)`` = 15 % of ``dof`` at ``dof`` 3; a correct model must not
    fail on sampling noise).  The 95th percentile's sampling sigma is ``sqrt(0.05 0.95 / n) / f(q95)``."""
    if n <= 0:
        return MEAN_TOLERANCE, P95_TOLERANCE
    q95 = stats.chi2.ppf(0.95, dof)
    mean_band = 1.96 * np.sqrt(2.0 * dof / n) / dof
    p95_band = 1.96 * np.sqrt(0.05 * 0.95 / n) / stats.chi2.pdf(q95, dof) / q95
    return float(max(MEAN_TOLERANCE, mean_band)), float(max(P95_TOLERANCE, p95_band))


def failing_band(statistics: dict) -> tuple[str, dict, str] | None:
    """``(name, band statistics, diagnosis)`` of the speed band of at least :data:`MIN_BAND` readings that fails
    farthest in its mean (the one the verdict names when the overall numbers pass), None when none fails."""
    failing = [(name, s, d) for name, s in statistics["bands"].items() if s["n"] >= MIN_BAND
               and (d := _diagnosis(s)) is not None]
    if not failing:
        return None
    return max(failing, key=lambda item: abs(item[1]["nis_mean"] / item[1]["dof"] - 1.0))


def verdict_of(statistics: dict) -> tuple[str, str]:
    """``(verdict, reason)``: one of :data:`VERDICTS` and the numbers behind it in words."""
    def words(name: str, s: dict) -> str:
        text = (f"{name}: mean NIS {s['nis_mean']:.3g} (chi-square {s['chi2_mean']:.3g}), median "
                f"{s['nis_median']:.3g} ({s['chi2_median']:.3g}), 95th percentile {s['nis_p95']:.3g} "
                f"({s['chi2_p95']:.3g}), n {s['n']}")
        if s["n"] and s["nis_median"] > 0:
            shape = (s["nis_p95"] / s["nis_median"]) / (s["chi2_p95"] / s["chi2_median"])
            if shape > 1.0 + tolerances(s["n"], s["dof"])[1]:
                text += (f"; the 95th percentile is {shape:.2f}x as far from the median as chi-square's: the tails "
                         "are heavier than a Gaussian's too")
        return text

    overall = _diagnosis(statistics)
    if overall is not None:
        return overall, words("overall", statistics)
    failing = failing_band(statistics)
    if failing is not None:
        name, s, d = failing
        return d, f"overall within the bounds, but not in every speed band; {words(name, s)}"
    if not statistics["n"]:
        return "consistent", "no reading held out"
    return "consistent", words("overall", statistics) + "; every band with at least 30 readings within the bounds"


# ----------------------------------------------------------------------------------------------- result

@dataclass(eq=False)
class ValidationResult:
    """The held-out readings' NIS and what they say.

    Per held-out reading (arrays of equal length): ``row`` (the log's row), ``fold``, ``time_s``,
    ``tracker`` (index in ``log.tracker_ids``), ``dof`` (present components), ``d2`` (the raw Mahalanobis
    distance ``e^T S^-1 e``), ``nis`` (its chi-square equivalent: ``d2`` for Gaussian readings), ``speed_m_s``
    (the fold's smoothed speed at the epoch; 0 for static points).  ``statistics``: :func:`nis_statistics`;
    ``verdict``, ``reason``: :func:`verdict_of`; ``folds``: K (1 for :func:`held_out_check`, whose
    ``held_out_every`` says which share was held out); ``noise``: "scene" | "estimate" | "given";
    ``noise_dof``: the readings' Student-t dof (None: Gaussian); ``not_held_out``: readings the split could
    not hold out (static points that would lose their determination); ``seconds``: the wall time.
    """

    row: np.ndarray
    fold: np.ndarray
    time_s: np.ndarray
    tracker: np.ndarray
    dof: np.ndarray
    d2: np.ndarray
    nis: np.ndarray
    speed_m_s: np.ndarray
    statistics: dict
    verdict: str
    reason: str
    folds: int
    noise: str
    noise_dof: float | None = None
    not_held_out: int = 0
    seconds: float = 0.0
    source: str = "log"
    held_out_every: int | None = None
    fold_seconds: list = field(default_factory=list)
    noise_model: object = field(default=None, repr=False)
    motion_dof: float | None = None

    @property
    def n(self) -> int:
        return int(self.statistics["n"])

    def to_json(self) -> dict:
        """``validation.json`` (``lt-graph validation v1``): the overall numbers, the bands, the verdict."""
        s = self.statistics
        keys = ("n", "dof", "nis_mean", "nis_median", "nis_p95", "chi2_mean", "chi2_median", "chi2_p95",
                "d2_mean", "d2_median", "d2_p95", "mean_sigma")
        out = {"format": FORMAT, **{k: s[k] for k in keys}, "verdict": self.verdict, "reason": self.reason,
               "folds": int(self.folds), "noise": self.noise, "noise_dof": self.noise_dof,
               "motion_dof": self.motion_dof,
               "bands": {name: {k: b[k] for k in keys} | {"speed_m_s": [low, None if not np.isfinite(high)
                                                                           else high]}
                         for (name, low, high), b in zip(BANDS, (s["bands"][n] for n, _, _ in BANDS))},
               "by_dof": {str(d): {k: v[k] for k in keys} for d, v in s.get("by_dof", {}).items()},
               "held_out": len(self.row), "not_held_out": int(self.not_held_out),
               "seconds": float(self.seconds)}
        if self.held_out_every is not None:
            out["held_out_every"] = int(self.held_out_every)
        return out

    def write(self, out_dir, *, title: str | None = None) -> list[Path]:
        """``validation.json`` and ``report.html`` in ``out_dir``, each written to a temporary name and renamed;
        the report is made first, so a failure in it leaves nothing written.  Returns the paths."""
        import json

        from ..io.atomic import write_text
        from ..report.html import Report
        from ..report.validation import validation_sections

        report = Report(title or f"lt-graph validate: {self.source}",
                        f"Held-out validation of {self.source}: {self.folds}-fold, noise from the "
                        f"{'scene' if self.noise == 'scene' else self.noise}.")
        validation_sections(report, self)
        html = report.render()
        text = json.dumps(self.to_json(), indent=1) + "\n"
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / "validation.json", text)
        write_text(out / "report.html", html)
        return [out / "validation.json", out / "report.html"]


# ----------------------------------------------------------------------------------------------- running

def _smoother_options(options):
    """The folds' options: the caller's, silent, without the smoother's own marginals (the validation takes
    the 9 x 9 kinematic blocks itself)."""
    from .smoother import SmootherOptions

    options = options or SmootherOptions()
    if options.segments is not None or options.scheduler is not None:
        raise ValueError("validation runs each fold in this process: segments and scheduler are not supported")
    return replace(options, progress=False, marginals=False)


def _has_noise_option() -> bool:
    from .smoother import SmootherOptions

    return "noise" in {f.name for f in fields(SmootherOptions)}


def _resolve_noise(log: Log, scene: Scene, noise, options, progress: bool):
    """``(label, NoiseModel or None)`` for ``noise``: None (the options' own noise model, if any), "scene"
    (the scene's sigmas, whatever the options carry), "estimate", or a NoiseModel."""
    if noise is None:
        model = getattr(options, "noise", None)
        return ("scene" if model is None else "given"), model
    if isinstance(noise, str) and noise == "scene":
        return "scene", None
    if isinstance(noise, str):
        if noise != "estimate":
            raise ValueError(f"noise must be 'scene', 'estimate' or a NoiseModel, got {noise!r}")
        try:
            from .noise_estimation import estimate_noise
        except ImportError as err:
            raise NotImplementedError("noise='estimate' needs lt_graph.graph.noise_estimation (not in this build)") \
                from err
        if progress:
            stage("validation: estimating the noise on the whole log (used by every fold)")
        return "estimate", estimate_noise(log, scene, options).model
    return "given", noise


def validate(log: Log, scene: Scene, *, folds: int = 5, noise="scene", options=None,
             progress: bool = False) -> ValidationResult:
    """K-fold held-out validation of the smoother's stated uncertainty (module docstring).

    ``folds``: K >= 2; ``noise``: "scene", "estimate" or a :class:`~lt_graph.models.noise.NoiseModel`;
    ``options``: the :class:`~lt_graph.graph.smoother.SmootherOptions` every fold runs with (robust loss,
    gap epochs, ...; its marginals and progress are the validation's own).  Progress on stderr with
    ``progress``.  Each fold is one smooth of (K-1)/K of the log and one extra factorisation for the
    marginals of the held-out epochs.
    """
    if int(folds) != folds or folds < 2:
        raise ValueError(f"folds must be an integer of at least 2, got {folds}")
    return _run(log, scene, fold_split(log, int(folds)), range(int(folds)), int(folds), noise, options, progress)


def held_out_check(log: Log, scene: Scene, options=None, every: int = 10, *, progress: bool = False
                   ) -> ValidationResult:
    """The single-fold version for the smooth report: every ``every``-th epoch held out (the epochs whose
    index ``% every == every // 2``: neither end of the log), static points as :func:`fold_split` does with
    ``every`` folds; one smooth of the rest, the same predictions and statistics.  The noise is
    ``options.noise`` where the options carry one, else the scene's."""
    if int(every) != every or every < 2:
        raise ValueError(f"every must be an integer of at least 2, got {every}")
    every = int(every)
    result = _run(log, scene, fold_split(log, every), [every // 2], 1, None, options, progress)
    result.held_out_every = every
    return result


def _run(log: Log, scene: Scene, split: np.ndarray, fold_ids, folds: int, noise, options,
         progress: bool) -> ValidationResult:
    from ..io.inputs import resolve_readings
    from .smoother import smooth

    start = time.perf_counter()
    log = resolve_readings(log, scene)
    base = _smoother_options(options)
    label, model = _resolve_noise(log, scene, noise, base, progress)
    if model is not None:
        if not _has_noise_option():
            raise NotImplementedError("a noise model needs SmootherOptions.noise (not in this build)")
        base = replace(base, noise=model)
    elif _has_noise_option():
        base = replace(base, noise=None)
    nu = getattr(model, "dof", None)
    motion_nu = getattr(model, "motion_dof", None)
    parts, fold_seconds = [], []
    for f in fold_ids:
        fold_start = time.perf_counter()
        held = split == f
        if not held.any():
            continue
        train = log.select(~held)
        held_log = log.select(held)
        extra = np.unique(held_log.time_s[held_log.kinematic]) if held_log.kinematic.any() else None
        if progress:
            stage(f"validation fold {f + 1}/{max(folds, 1)}: smoothing {len(train)} readings, predicting "
                  f"{int(held.sum())} held out")
        fold_options = replace(base, extra_epoch_times=extra)
        result = smooth(train, scene, fold_options)
        prediction = predict_held_out(result, held_log, scene, model, fold_options)
        prediction["row"] = np.flatnonzero(held)[prediction["index"]]
        prediction["fold"] = np.full(len(prediction["row"]), f, np.int64)
        parts.append(prediction)
        fold_seconds.append(time.perf_counter() - fold_start)
    keys = ("row", "fold", "dof", "d2", "speed_m_s", "share")
    joined = {k: np.concatenate([p[k] for p in parts]) if parts else np.zeros(0) for k in keys}
    order = np.argsort(joined["row"], kind="stable")
    joined = {k: v[order] for k, v in joined.items()}
    row = joined["row"].astype(np.int64)
    dof = joined["dof"].astype(np.int64)
    nis = chi2_equivalent(joined["d2"], dof, effective_dof(joined["share"], nu, motion_nu))
    statistics = nis_statistics(nis, joined["d2"], dof, joined["speed_m_s"])
    verdict, reason = verdict_of(statistics)
    return ValidationResult(row, joined["fold"].astype(np.int64), log.time_s[row], log.tracker[row], dof,
                            joined["d2"], nis, joined["speed_m_s"], statistics, verdict, reason, folds, label,
                            None if nu is None else float(nu), int((split < 0).sum()),
                            time.perf_counter() - start, Path(log.source).name if log.source else "log",
                            fold_seconds=fold_seconds, noise_model=model,
                            motion_dof=None if motion_nu is None else float(motion_nu))


# ----------------------------------------------------------------------------------------------- prediction

def _held_out_covariances(held: Log, scene: Scene, model, velocity: np.ndarray | None) -> np.ndarray | None:
    """Each held-out row's ``R`` (n, 3, 3) as the fold's smoother takes it, or None for the scene's sigmas
    (shared per tracker, as the factors take them)."""
    from .build import row_covariances

    if model is None:
        return row_covariances(held, scene)
    return model.reading_covariances(held, scene, velocity)


def predict_held_out(result, held: Log, scene: Scene, noise_model=None, options=None) -> dict:
    """The held-out rows of ``held`` predicted at a fold's solution ``result`` (a
    :class:`~lt_graph.graph.smoother.SmootherResult` whose epochs include every held-out stamp).

    Returns arrays over the predicted rows: ``index`` (row of ``held``), ``dof``, ``d2``, ``speed_m_s``.
    The batched engine's rows by :meth:`BatchProblem.evaluate` and the arrowhead marginals; others (and
    all rows when the fold ran on GTSAM, or its elimination met a non-positive pivot) by their GTSAM
    factor and the joint marginal of its keys (module docstring).
    """
    values = result.solves[-1].values if result.solves else None
    epoch_times = np.asarray(result.model.epoch_times, float)
    states = getattr(values, "states", None)
    held_epoch = np.full(len(held), -1, np.int64)
    kin = np.flatnonzero(held.kinematic)
    if len(kin):
        held_epoch[kin] = np.searchsorted(epoch_times, held.time_s[kin])
        if held_epoch[kin].max() >= len(epoch_times) or not np.array_equal(epoch_times[held_epoch[kin]],
                                                                           held.time_s[kin]):
            raise ValueError("the fold's epochs do not include every held-out stamp (extra_epoch_times)")
    if states is not None:
        velocity_epochs = states[:, [1, 4, 7]]
    else:
        gvalues = result.values
        velocity_epochs = np.array([np.asarray(gvalues.atVector(k), float)[[1, 4, 7]]
                                    for k in result.model.epoch_keys]).reshape(-1, 3)
    velocity = np.zeros((len(held), 3))
    if len(kin):
        velocity[kin] = velocity_epochs[held_epoch[kin]]
    speed = np.linalg.norm(velocity, axis=1)
    covariances = _held_out_covariances(held, scene, noise_model, velocity)

    done = np.zeros(len(held), bool)
    out = {"index": [], "dof": [], "d2": [], "share": []}
    innovations = {}
    if states is not None:
        batched = _predict_batched(result, held, scene, values, covariances, noise_model, options, innovations)
        if batched is not None:
            index, dof, d2, share = batched
            done[index] = True
            out["index"].append(index), out["dof"].append(dof), out["d2"].append(d2), out["share"].append(share)
    rest = np.flatnonzero(~done)
    if len(rest):
        index, dof, d2, share = _predict_gtsam(result, held, scene, rest, covariances, held_epoch, options)
        out["index"].append(index), out["dof"].append(dof), out["d2"].append(d2), out["share"].append(share)
    index = np.concatenate(out["index"]).astype(np.int64)
    order = np.argsort(index)
    prediction = {"index": index[order], "dof": np.concatenate(out["dof"]).astype(np.int64)[order],
                  "d2": np.concatenate(out["d2"])[order], "speed_m_s": speed[index[order]],
                  "share": np.concatenate(out["share"])[order],
                  "velocity_m_s": velocity[index[order]]}
    if innovations and not len(rest):  # the raw innovations (noise estimation, lt_graph.graph.noise_estimation)
        at = np.argsort(innovations["index"])
        prediction.update(error=innovations["error"][at], predicted=innovations["predicted"][at],
                          present=innovations["present"][at])
    return prediction


def joint_prediction_covariance(j_target: np.ndarray, p_target: np.ndarray, j_border: np.ndarray,
                                p_border: np.ndarray, cross: np.ndarray) -> np.ndarray:
    """(n, 3, 3) ``J P J^T`` of readings whose Jacobian is ``[j_target, j_border]`` (n, 3, t) and (n, 3, b), with
    ``P = [[p_target, cross], [cross^T, p_border]]`` (p_target (n, t, t), cross (n, t, b), p_border (b, b))."""
    out = np.einsum("nij,njk,nlk->nil", j_target, p_target, j_target)
    if j_border.shape[2]:
        out += np.einsum("nij,jk,nlk->nil", j_border, p_border, j_border)
        mixed = np.einsum("nij,njk,nlk->nil", j_target, cross, j_border)
        out += mixed + np.swapaxes(mixed, 1, 2)
    return out


def _mahalanobis(whitened: np.ndarray, s_whitened: np.ndarray, present: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(dof, d2, share)`` per row over its present components: ``e_w^T S_w^-1 e_w`` and the path's share of
    the prediction's covariance, ``1 - tr(S_w^-1) / dof`` (``S_w = I + A P A^T`` whitened by ``R``)."""
    n = len(whitened)
    d2 = np.empty(n)
    share = np.zeros(n)
    dof = present.sum(axis=1).astype(np.int64)
    patterns, inverse = np.unique(present, axis=0, return_inverse=True)
    for p, pattern in enumerate(patterns):
        rows = np.flatnonzero(inverse.ravel() == p)
        idx = np.flatnonzero(pattern)
        e = whitened[np.ix_(rows, idx)]
        s = s_whitened[np.ix_(rows, idx, idx)]
        if not len(idx):
            d2[rows] = 0.0
            continue
        s_inv = np.linalg.inv(s)  # one inverse for the distance and the share
        d2[rows] = np.einsum("ni,nij,nj->n", e, s_inv, e)
        share[rows] = 1.0 - np.trace(s_inv, axis1=1, axis2=2) / len(idx)
    return dof, d2, share


def _predict_batched(result, held: Log, scene: Scene, values, covariances, noise_model, options, innovations=None):
    """The batched engine's prediction: ``(index, dof, d2, share)`` of the rows it evaluates, None when the fold's
    elimination cannot give the marginals (the caller then takes the GTSAM route).  ``innovations`` (a dict)
    receives the rows' unwhitened ``error`` (n, 3), the prediction's own covariance ``predicted``
    (``J P J^T``, n x 3 x 3, without the reading noise) and ``present``."""
    from .arrow import NotPositiveDefinite
    from .batched import BatchProblem, BatchValues

    problem = getattr(result.model, "_problem", None)
    if problem is None:
        return None
    if noise_model is not None and getattr(noise_model, "dof", None) is not None:
        # a Student-t fold is solved by reweighting: its marginals are those of the t's expected information,
        # as the smoother reports them (lt_graph.graph.batched_smoother.noise_problem), not of the last weights
        from .batched_smoother import noise_problem

        problem = noise_problem(problem.log, scene, options, noise_model, values, problem.interval_modes,
                                points={j: values.points[i] for j, i in problem.point_index.items()},
                                for_marginals=True, interval_scales=problem.interval_scales)
    try:
        system, _ = problem.linearize_factored(values, 0.0)
        chain, points, border = system.marginals(_STATE_BLOCK)
        chain_cross, point_cross = system.border_cross_covariances(_STATE_BLOCK, border)
    except NotPositiveDefinite:
        return None
    finally:
        problem.release()
    point_values = {j: values.points[i] for j, i in problem.point_index.items()}
    held_points = np.unique(held.point[held.point >= 0])
    if any(int(j) not in problem.point_index for j in held_points):
        raise ValueError("a held-out point is not in the fold (fold_split keeps every point)")
    target = BatchProblem(held, scene, values.states if len(problem.epoch_keys) else None,
                          problem.interval_modes if len(problem.epoch_keys) else None, problem.motion,
                          {int(j): point_values[int(j)] for j in held_points},
                          epoch_times=problem.epoch_times if len(problem.epoch_keys) else None,
                          reading_covariances=covariances)
    if target.border_keys != problem.border_keys:
        raise ValueError("the held-out readings' unknowns differ from the fold's")
    held_values = BatchValues(values.states, np.array([point_values[int(j)] for j in sorted(
        target.point_index, key=target.point_index.get)]).reshape(-1, 3), values.border)
    index, dofs, d2s, shares = [], [], [], []
    raw_error, raw_predicted, raw_present = [], [], []
    for group in target.groups:
        evaluated = target.evaluate(group, held_values)
        w = np.broadcast_to(group.whiten, (len(group.rows), 3, 3))
        jt = evaluated["target_jacobian"]
        if group.is_state:
            p_target = chain[group.target]
            cross = chain_cross[group.target]
        else:
            point_of = np.array([problem.point_index[int(j)] for j in held.point[group.rows]], np.int64)
            p_target = points[point_of]
            cross = point_cross[point_of]
        cols = target._columns(group)
        used = np.flatnonzero(cols >= 0)
        jb = evaluated["border_jacobian"][:, :, used]
        jt_used = jt[:, :, :9] if group.is_state else jt[:, :, :3]
        # J P J^T over the target and the border together: their cross-covariance too (a latency and the path
        # it shifts are strongly anti-correlated, and without it the prediction's covariance is too large)
        predicted = joint_prediction_covariance(jt_used, p_target, jb, border[np.ix_(cols[used], cols[used])],
                                                cross[:, :, cols[used]])
        s = w @ predicted @ np.swapaxes(w, 1, 2)
        if innovations is not None:
            raw_error.append(evaluated["error"]), raw_predicted.append(predicted), raw_present.append(group.present > 0)
        s += np.eye(3)[None]
        dof, d2, share = _mahalanobis(np.where(group.present > 0, evaluated["whitened"], 0.0), s,
                                      group.present > 0)
        index.append(group.rows), dofs.append(dof), d2s.append(d2), shares.append(share)
    if not index:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    if innovations is not None:
        innovations.update(index=np.concatenate(index), error=np.concatenate(raw_error),
                           predicted=np.concatenate(raw_predicted), present=np.concatenate(raw_present))
    return np.concatenate(index), np.concatenate(dofs), np.concatenate(d2s), np.concatenate(shares)


def _predict_gtsam(result, held: Log, scene: Scene, rows: np.ndarray, covariances, held_epoch, options):
    """``(index, dof, d2, share)`` of ``rows`` of ``held`` by their GTSAM reading factors at the fold's solution and
    the exact joint marginal of each factor's keys (:class:`lt_graph.graph.marginals.Marginals`)."""
    from .build import STATE_MODEL, reading_factor, scene_unknowns
    from .marginals import Marginals

    values = result.values
    model = result.model
    marginals = Marginals(model.graph, values)
    parts = scene_unknowns(scene, values)
    readings = held.readings()
    dofs, d2s, shares = np.empty(len(rows), np.int64), np.empty(len(rows)), np.empty(len(rows))
    cache: dict = {}
    for i, row in enumerate(rows.tolist()):
        setup = parts.tracker(held.tracker_ids[int(held.tracker[row])])
        if held.point[row] >= 0:
            key, state_model = model.point_keys[int(held.point[row])], None
        else:
            key, state_model = model.epoch_keys[int(held_epoch[row])], STATE_MODEL
        factor = reading_factor(setup, key, state_model, readings[row].tolist(), int(held.face[row]),
                                covariance=None if covariances is None else covariances[row])
        linear = factor.linearize(values)
        keys = [int(k) for k in linear.keys()]
        a, b = linear.jacobian()
        a, b = np.asarray(a, float), np.asarray(b, float)
        signature = tuple(keys)
        joint = cache.get(signature)
        if joint is None:  # repeated readings of a point share their keys
            if len(cache) > 4096:
                cache.clear()
            joint = cache[signature] = marginals.joint(keys).matrix
        s = np.eye(len(b)) + a @ joint @ a.T
        dofs[i] = len(b)
        s_inv = np.linalg.inv(s)
        d2s[i] = float(b @ s_inv @ b)
        shares[i] = 1.0 - float(np.trace(s_inv)) / len(b)
    return rows, dofs, d2s, shares

"""Report section of a range-only calibration: the points coloured by their sigma, the trackers' error ellipsoids.

Range-only trackers (laser tracers, interferometers) read distances only; Zhuang et al. section 3.2, eq. 31-38,
calibrate the trackers' positions and beam-length offsets (eq. 10) from those distances and the planes the
points lie on.  :func:`range_only_section` shows what such a calibration determines:

* every estimated point's marginal covariance (:func:`lt_graph.graph.point_covariances.point_covariances`, one
  elimination of the final graph, either engine), summarised by the scalar ``sigma_max = sqrt(lambda_max)``,
  the largest eigenvalue of its 3x3 world-frame covariance (the semi-major axis of its 1-sigma ellipsoid);
* every estimated tracker's position error ellipsoid, from the 3x3 block of ``Tk.position_m`` in the
  calibration's joint covariance (``CalibrationResult.covariance``); a projection of the ellipsoid onto a
  coordinate plane is the ellipse of the 2x2 marginal block of those two coordinates;
* with the true points, each point's NEES ``e^T Sigma^-1 e`` (chi-square with 3 degrees of freedom when the
  stated covariance is right; the points share the parameters' errors, so their NEES are correlated).

:func:`range_only_demo_section` simulates the set-up of :mod:`lt_graph.sim.multilateration`, calibrates it and
adds the section with the calibrated parameters against the truth.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

import numpy as np
from matplotlib.patches import Ellipse
from scipy.stats import chi2

from ..graph.calibration import CalibrationOptions, CalibrationResult, calibrate
from ..graph.point_covariances import point_covariances
from ..io.log import Log
from ..io.parameters import ParameterSet
from .html import Report, plt

__all__ = ["PROJECTIONS", "ellipsoid_axes", "magnification_for", "range_only_demo_section", "range_only_section",
           "tracker_position_covariances"]

PROJECTIONS = ((0, 1), (0, 2), (1, 2))  # x-y, x-z, y-z
AXES = "xyz"
UM = 1e6


def ellipsoid_axes(covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 1-sigma ellipsoid of a (3, 3) covariance: semi-axes (3,), largest first (the square roots of its
    eigenvalues), and the unit directions as columns (each signed so its largest component is positive)."""
    values, vectors = np.linalg.eigh(0.5 * (covariance + covariance.T))
    order = np.argsort(values)[::-1]
    values, vectors = values[order], vectors[:, order]
    signs = np.sign(vectors[np.argmax(np.abs(vectors), axis=0), np.arange(vectors.shape[1])])
    return np.sqrt(np.clip(values, 0.0, None)), vectors * np.where(signs == 0, 1.0, signs)


def tracker_position_covariances(result: CalibrationResult) -> dict[str, np.ndarray]:
    """Each estimated tracker's (3, 3) world-frame position covariance (m^2): the ``Tk.position_m[0..2]`` block
    of the calibration's joint covariance (the parameter's own covariance when the joint one is absent)."""
    names = list(result.covariance_names)
    out: dict[str, np.ndarray] = {}
    for p in result.parameters.parameters:
        if not p.name.endswith(".position_m"):
            continue
        tracker = p.name[: -len(".position_m")]
        wanted = [f"{p.name}[{i}]" for i in range(3)]
        if all(w in names for w in wanted):
            index = [names.index(w) for w in wanted]
            out[tracker] = np.asarray(result.covariance, float)[np.ix_(index, index)].copy()
        elif p.covariance is not None:
            out[tracker] = np.asarray(p.covariance, float).copy()
    return out


def magnification_for(semi_axis_m: float, extent_m: float, fraction: float = 0.1) -> float:
    """A 1-2-5 factor that draws a semi-axis of ``semi_axis_m`` at about ``fraction`` of ``extent_m``."""
    if not semi_axis_m > 0 or not extent_m > 0:
        return 1.0
    raw = fraction * extent_m / semi_axis_m
    exponent = math.floor(math.log10(raw))
    mantissa = raw / 10 ** exponent
    step = 1 if mantissa < 2 else 2 if mantissa < 5 else 5
    return float(max(step * 10 ** exponent, 1.0))


def _ellipse(ax, centre: np.ndarray, covariance: np.ndarray, i: int, j: int, scale: float, **style) -> None:
    """The projection onto axes (i, j) of the 1-sigma ellipsoid of ``covariance`` about ``centre``, ``scale``
    times (the ellipse of the 2x2 marginal block)."""
    block = covariance[np.ix_([i, j], [i, j])]
    values, vectors = np.linalg.eigh(0.5 * (block + block.T))
    values = np.sqrt(np.clip(values, 0.0, None))
    angle = math.degrees(math.atan2(vectors[1, 1], vectors[0, 1]))
    ax.add_patch(Ellipse((centre[i], centre[j]), 2 * scale * values[1], 2 * scale * values[0], angle=angle,
                         fill=False, **style))


def _truth_of(truth_points, j: int) -> np.ndarray | None:
    if isinstance(truth_points, Mapping):
        value = truth_points.get(j)
        return None if value is None else np.asarray(value, float)
    array = np.asarray(truth_points, float)
    return array[j] if 0 <= j < len(array) else None


def _tracker_positions(result: CalibrationResult, log: Log) -> dict[str, np.ndarray]:
    """Calibrated tracker centres (the calibrated scene's; estimated ones from the parameters)."""
    out: dict[str, np.ndarray] = {}
    if result.scene is not None:
        for tracker in result.scene.trackers:
            out[tracker.id] = np.asarray(tracker.position_m, float)
    for p in result.parameters.parameters:
        if p.name.endswith(".position_m"):
            out[p.name[: -len(".position_m")]] = np.asarray(p.value, float)
    return {t: out[t] for t in log.tracker_ids if t in out}


def range_only_section(report: Report, result: CalibrationResult, log: Log, title: str,
                       truth_points=None) -> dict:
    """Add ``"{title}: range-only uncertainty"`` to ``report``; returns its numbers.

    The section (Zhuang et al. section 3.2, eq. 31-38): (a) the estimated points in the x-y, x-z and y-z
    projections coloured by ``sigma_max`` (the square root of the largest eigenvalue of each point's 3x3
    marginal covariance, in um), the trackers as labelled markers with (b) their position error ellipsoids
    (1 sigma, projected, magnified by the stated factor) and a figure of the ellipses at true scale in um; a
    table per tracker: position sigmas per axis, the ellipsoid's semi-axes and the direction of the largest, the
    range offset and its sigma when estimated; (c) the points' ``sigma_max`` (min / median / max) and, with
    ``truth_points`` (an (n, 3) array whose row j is log point j, or a mapping point index -> position), the
    points' NEES against chi-square(3).

    Returned (SI units): ``point_sigma_max_m`` (point index -> sigma_max), ``point_sigma_m`` (min, median,
    max of sigma_max), ``magnification``, ``trackers`` (id -> ``position_m``, ``position_sigma_m`` (3,),
    ``semi_axes_m`` (3,, largest first), ``major_axis`` (unit (3,)), ``range_offset_m``,
    ``range_offset_sigma_m`` (None when not estimated), ``estimated``), and with the truth ``nees`` (point
    index -> NEES), ``nees_mean``, ``nees_max``, ``nees_interval`` (the 95 % interval of the mean of n
    independent chi-square(3)), ``nees_above_95`` (the fraction above chi-square(3)'s 95 % quantile).
    """
    covariances = point_covariances(result)
    indices = sorted(covariances)
    positions = np.array([result.points[j] for j in indices]).reshape(-1, 3)
    sigma_max = np.array([math.sqrt(max(np.linalg.eigvalsh(covariances[j]).max(), 0.0)) for j in indices])
    trackers = _tracker_positions(result, log)
    tracker_cov = tracker_position_covariances(result)

    out: dict = {"point_sigma_max_m": {j: float(s) for j, s in zip(indices, sigma_max)}}
    if len(sigma_max):
        out["point_sigma_m"] = {"min": float(sigma_max.min()), "median": float(np.median(sigma_max)),
                                "max": float(sigma_max.max())}
    everything = np.vstack([positions] + [p[None] for p in trackers.values()])
    extent = float(np.ptp(everything, axis=0).max()) if len(everything) else 1.0
    largest = max((ellipsoid_axes(c)[0][0] for c in tracker_cov.values()), default=0.0)
    magnification = magnification_for(largest, extent)
    out["magnification"] = magnification

    s = report.section(f"{title}: range-only uncertainty")
    s.text(f"{len(indices)} points and {len(trackers)} trackers. A point's sigma here is sigma_max, the square "
           "root of the largest eigenvalue of its 3x3 marginal covariance (world frame): the semi-major axis of "
           "its 1-sigma error ellipsoid. The covariances are those of the final graph linearised at the "
           "solution (Zhuang et al. section 3.2, eq. 31-38, distances only).")

    # (a) + (b): the points by sigma, the trackers and their magnified ellipsoids
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4), constrained_layout=True)
    colours = plt.cm.tab10.colors
    vmin, vmax = (float(sigma_max.min() * UM), float(sigma_max.max() * UM)) if len(sigma_max) else (0.0, 1.0)
    scatter = None
    for ax, (i, j) in zip(axes, PROJECTIONS):
        if len(positions):
            scatter = ax.scatter(positions[:, i], positions[:, j], c=sigma_max * UM, cmap="viridis", s=18,
                                 vmin=vmin, vmax=vmax if vmax > vmin else vmin + 1e-9, edgecolors="none")
        for k, (tid, centre) in enumerate(trackers.items()):
            colour = colours[k % len(colours)]
            ax.plot(centre[i], centre[j], "^", color=colour, ms=7, mec="k", alpha=0.8, zorder=2)
            ax.annotate(tid, (centre[i], centre[j]), textcoords="offset points", xytext=(6, 6), fontsize=9)
            if tid in tracker_cov:
                _ellipse(ax, centre, tracker_cov[tid], i, j, magnification, color=colour, lw=1.6, zorder=4)
        ax.set_xlabel(f"{AXES[i]} [m]"), ax.set_ylabel(f"{AXES[j]} [m]")
        ax.set_title(f"{AXES[i]}-{AXES[j]}")
        ax.set_aspect("equal", adjustable="datalim")
    if scatter is not None:
        fig.colorbar(scatter, ax=list(axes), label="point sigma_max [um]", shrink=0.85)
    fig.suptitle(f"Points coloured by sigma_max; trackers (triangles) with 1-sigma position ellipsoids x "
                 f"{magnification:g}")
    s.figure(fig, f"The estimated points in three projections, coloured by sigma_max (um); the trackers as "
                  f"labelled triangles, each estimated tracker's 1-sigma position error ellipsoid projected onto "
                  f"the plane and magnified {magnification:g} times (the reference and fixed trackers have none).")

    rows, tracker_numbers = [], {}
    for tid, centre in trackers.items():
        offset = result.parameters[f"{tid}.range_offset_m"] if f"{tid}.range_offset_m" in \
            result.parameters.names() else None
        offset_value = None if offset is None else float(offset.value)
        offset_sigma = None if offset is None or offset.sigma is None else float(offset.sigma)
        numbers = {"position_m": centre.tolist(), "estimated": tid in tracker_cov,
                   "range_offset_m": offset_value, "range_offset_sigma_m": offset_sigma}
        if tid in tracker_cov:
            covariance = tracker_cov[tid]
            semi, directions = ellipsoid_axes(covariance)
            sigma = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
            numbers.update(position_sigma_m=sigma.tolist(), semi_axes_m=semi.tolist(),
                           major_axis=directions[:, 0].tolist())
            cells = [*(float(x * UM) for x in sigma), *(float(x * UM) for x in semi),
                     "(" + ", ".join(f"{x:+.3f}" for x in directions[:, 0]) + ")"]
        else:
            numbers.update(position_sigma_m=None, semi_axes_m=None, major_axis=None)
            cells = ["held"] * 6 + ["-"]
        tracker_numbers[tid] = numbers
        rows.append([tid, "(" + ", ".join(f"{x:.4f}" for x in centre) + ")", *cells,
                     "-" if offset_value is None else f"{offset_value:.7f}",
                     "-" if offset_sigma is None else float(offset_sigma * UM)])
    out["trackers"] = tracker_numbers
    s.table(["tracker", "position [m]", "sigma x [um]", "sigma y [um]", "sigma z [um]", "semi-axis 1 [um]",
             "semi-axis 2 [um]", "semi-axis 3 [um]", "direction of semi-axis 1", "range offset [m]",
             "range offset sigma [um]"], rows,
            "Trackers: position sigmas per world axis, the 1-sigma position ellipsoid's semi-axes (largest first) "
            "and the direction of the largest; 'held': the reference or a fixed tracker; the beam-length offset "
            "(eq. 10) and its sigma where it is estimated.")

    if tracker_cov:  # the ellipses at true scale, about each tracker's estimate
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.9), constrained_layout=True)
        reach = 1.15 * max(ellipsoid_axes(c)[0][0] for c in tracker_cov.values()) * UM
        for ax, (i, j) in zip(axes, PROJECTIONS):
            for k, tid in enumerate(trackers):
                if tid in tracker_cov:
                    _ellipse(ax, np.zeros(3), tracker_cov[tid] * UM ** 2, i, j, 1.0,
                             color=colours[k % len(colours)], lw=1.6, label=tid)
            ax.set_xlim(-reach, reach), ax.set_ylim(-reach, reach), ax.set_aspect("equal")
            ax.axhline(0, color="k", lw=0.4), ax.axvline(0, color="k", lw=0.4)
            ax.set_xlabel(f"{AXES[i]} error [um]"), ax.set_ylabel(f"{AXES[j]} error [um]")
            ax.set_title(f"{AXES[i]}-{AXES[j]}")
        axes[0].legend(fontsize=8)
        fig.suptitle("Trackers' 1-sigma position error ellipsoids, projected, true scale")
        s.figure(fig, "Each estimated tracker's 1-sigma position error ellipsoid projected onto the coordinate "
                      "planes (the ellipses of the 2x2 marginal blocks), about its estimate, in um, unmagnified.")

    # (c) the points' sigmas and, with the truth, their NEES
    rows = []
    if len(sigma_max):
        rows.append(["sigma_max [um]", float(sigma_max.min() * UM), float(np.median(sigma_max) * UM),
                     float(sigma_max.max() * UM)])
        traces = np.array([math.sqrt(max(np.trace(covariances[j]), 0.0)) for j in indices])
        rows.append(["sqrt(trace) [um]", float(traces.min() * UM), float(np.median(traces) * UM),
                     float(traces.max() * UM)])
        out["point_sqrt_trace_m"] = {"min": float(traces.min()), "median": float(np.median(traces)),
                                     "max": float(traces.max())}
    if truth_points is not None:
        nees = {}
        for j in indices:
            truth = _truth_of(truth_points, j)
            if truth is not None:
                error = result.points[j] - truth
                nees[j] = float(error @ np.linalg.solve(covariances[j], error))
        values = np.array(list(nees.values()))
        if len(values):
            n = len(values)
            interval = (float(chi2.ppf(0.025, 3 * n) / n), float(chi2.ppf(0.975, 3 * n) / n))
            q95 = float(chi2.ppf(0.95, 3))
            out.update(nees=nees, nees_mean=float(values.mean()), nees_max=float(values.max()),
                       nees_interval=interval, nees_above_95=float(np.mean(values > q95)))
            rows.append(["NEES", float(values.min()), float(np.median(values)), float(values.max())])
    s.table(["quantity", "min", "median", "max"], rows,
            "Points: sigma_max and sqrt(trace) of the 3x3 marginal covariance; with the truth, the NEES "
            "e^T Sigma^-1 e of each point's error (chi-square(3): mean 3, median 2.37).")
    if "nees_mean" in out:
        lo, hi = out["nees_interval"]
        s.text(f"Points' NEES: mean {out['nees_mean']:.3g} over {len(out['nees'])} points (chi-square(3): 3; "
               f"95 % interval of the mean of independent draws {lo:.3g} .. {hi:.3g}), max {out['nees_max']:.3g}, "
               f"{100 * out['nees_above_95']:.1f} % above chi-square(3)'s 95 % quantile "
               f"{chi2.ppf(0.95, 3):.3g} (5 % expected). The points share the calibrated parameters' errors, so "
               "their NEES are correlated and the interval is narrower than their spread allows.")
    return out


# ------------------------------------------------------------------------------------------------ demo
def _against_truth(parameters: ParameterSet, truth: ParameterSet) -> list[list]:
    """Rows: component, truth, estimate - truth (um), sigma (um), (estimate - truth) / sigma."""
    rows = []
    for t in truth.parameters:
        if t.name not in parameters.names():
            continue
        p = parameters[t.name]
        value, true = np.atleast_1d(np.asarray(p.value, float)), np.atleast_1d(np.asarray(t.value, float))
        sigma = None if p.sigma is None else np.atleast_1d(np.asarray(p.sigma, float))
        for i in range(len(value)):
            label = t.name if len(value) == 1 else f"{t.name}[{i}]"
            z = float((value[i] - true[i]) / sigma[i]) if sigma is not None and sigma[i] > 0 else float("nan")
            rows.append([label, f"{true[i]:.7f}", float((value[i] - true[i]) * UM),
                         float(sigma[i] * UM) if sigma is not None else "-", z])
    return rows


def range_only_demo_section(report: Report) -> dict:
    """Simulate :mod:`lt_graph.sim.multilateration` (seed 0: three relative-range trackers on points of three
    known planes, and the same with a fourth tracker), calibrate each (one-shot) and add its
    :func:`range_only_section` with a text of what was simulated, the number of unknowns, the calibrated
    parameters against the truth in units of sigma and the points' sigmas.

    Returns per set-up (``"3 trackers"``, ``"4 trackers"``): the section's numbers plus ``z`` (parameter
    component -> (estimate - truth) / sigma), ``z_rms``, ``unknowns`` (instrument components, point
    coordinates) and ``seconds`` (simulation and calibration).
    """
    from ..sim.multilateration import simulate

    out: dict = {}
    for trackers in (3, 4):
        start = time.perf_counter()
        sim = simulate(seed=0, trackers=trackers, ranges="relative", planes="known")
        result = calibrate(sim.log, sim.scene, CalibrationOptions(progress=False))
        seconds = time.perf_counter() - start
        name = f"{trackers} trackers"
        rows = _against_truth(result.parameters, sim.truth_parameters)
        z = {r[0]: r[4] for r in rows}
        instrument = result.observability.n_parameters if result.observability is not None else len(rows)
        coordinates = 3 * len(result.points)
        s = report.section(f"Range-only multilateration, {name}: simulation and calibration")
        s.text(f"Simulated (lt_graph.sim.multilateration, seed 0): {'; '.join(sim.notes)}. Range-only trackers "
               "read distances only (Zhuang et al. section 3.2, eq. 31-38): T1 is the reference, the others' "
               "positions and every beam-length offset are estimated from 5 mm and 1 mm priors; a distance does not "
               f"see a tracker's rotation, which is held. Unknowns: {instrument} instrument components and "
               f"{coordinates} point coordinates ({len(result.points)} points) from {len(sim.log)} ranges and the "
               f"planes. Calibrated in {seconds:.2f} s (simulation included); whitened residual RMS "
               f"{result.parameters.rms_whitened:.3f}.")
        finite = np.array([v for v in z.values() if np.isfinite(v)])
        z_rms = float(np.sqrt(np.mean(finite ** 2))) if len(finite) else float("nan")
        s.table(["parameter", "truth [m]", "estimate - truth [um]", "sigma [um]", "(estimate - truth) / sigma"], rows,
                f"Calibrated parameters against the truth; RMS of the normalised errors {z_rms:.3g} (1 expected).")
        numbers = range_only_section(report, result, sim.log, f"Range-only multilateration, {name}",
                                     truth_points=sim.truth.position_m)
        summary = numbers.get("point_sigma_m")
        if summary:
            s.text(f"The points' sigma_max: {summary['min'] * UM:.3g} .. {summary['max'] * UM:.3g} um (median "
                   f"{summary['median'] * UM:.3g} um); the next section shows them.")
        numbers.update(z=z, z_rms=z_rms, unknowns={"instrument": instrument, "point_coordinates": coordinates},
                       seconds=seconds)
        out[name] = numbers
    return out

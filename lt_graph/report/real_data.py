"""Report section of a real stream: imported from the tracker software's file, smoothed, its noise checked.

The path from import to report is the one a user takes: :func:`lt_graph.import_file` (what was
decided is listed, repeats dropped are counted), :func:`lt_graph.starter_scene` (noise from the
file's uncertainties or the manufacturer's specification), :func:`lt_graph.smooth`.  The residuals
are then set against the stated noise: a whitened reading residual is ``N(0, 1 - h)`` when the
stated noise is right (``h`` the reading's leverage, small when the motion model carries many
readings per degree of freedom), so its RMS per axis says by how much the stated noise is off.
That ratio is reported in numbers.  Then the stream is validated without truth (:func:`lt_graph.validate`,
five folds: every held-out reading predicted, its NIS against chi-square), once with the starter scene's
noise and once with the noise estimated from the stream itself (``noise="estimate"``); and the
stream replayed with that estimate (:class:`lt_graph.Replay`, lag :data:`REPLAY_LAG_S`) against the smoother.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .figures import path_3d
from .html import Report, plt

__all__ = ["real_stream_section"]

#: path epochs at most this far apart through the stream's beam breaks (sigma shown growing through them)
GAP_EPOCH_S = 0.1
#: the fixed-lag replay's lag in the report [s]
REPLAY_LAG_S = 0.5


def real_stream_section(report: Report, source: str | os.PathLike, out: str | os.PathLike, *,
                        title: str | None = None) -> dict:
    """Import ``source`` (format detected), write the log and its starter scene into ``out``, smooth, report.

    Returns the section's numbers: rows, repeats dropped, the import's notes, the residuals' RMS per
    component in units of the stated sigma, and the times taken.
    """
    import time

    import lt_graph as lt
    from ..graph.smoother import whitened_residuals
    from ..io.atomic import write_text

    source, out = Path(source), Path(out)
    numbers: dict = {}
    start = time.perf_counter()
    imported = lt.import_file(source)
    numbers["import_s"] = time.perf_counter() - start
    log_path, scene_path = out / f"{source.stem}.log.csv", out / f"{source.stem}.scene.toml"
    imported.write(log_path)
    write_text(scene_path, lt.starter_scene(imported.to_log()))
    log, scene = lt.read(log_path, scene_path)
    start = time.perf_counter()
    result = lt.smooth(log, scene, gap_epoch_s=GAP_EPOCH_S)
    numbers["smooth_s"] = time.perf_counter() - start
    numbers.update(rows=len(log), repeats_dropped=imported.repeats_dropped, notes=list(imported.notes),
                   format=imported.format)

    s = report.section(title or f"Real data: {source.name}, imported and smoothed")
    s.text(f"{source.name} ({source.stat().st_size / 1e3:.0f} kB) imported as '{imported.format}': {len(log)} "
           f"readings kept, {imported.repeats_dropped} repeated stale samples dropped, in "
           f"{numbers['import_s']:.2f} s; smoothed in {numbers['smooth_s']:.1f} s with the starter scene "
           f"({scene_path.name}, written beside this report with the imported log {log_path.name}).")
    if imported.notes:
        s.table(["what the importer decided"], [[note] for note in imported.notes])
    path = result.path
    sigma = path.sigma_m
    numbers["median_sigma_m"] = float(np.median(sigma))
    numbers["max_sigma_m"] = float(sigma.max())
    s.figure(path_3d(path.position_m, np.log10(sigma * 1e6), "log10 sigma [um]",
                     "Smoothed path coloured by its marginal sigma", cmap="plasma"),
             f"The smoothed path; colour: sqrt(trace P) of each epoch (median {1e6 * numbers['median_sigma_m']:.1f} "
             f"um, largest {1e6 * numbers['max_sigma_m']:.0f} um, in the beam breaks where path epochs at most "
             f"{GAP_EPOCH_S} s apart carry the motion model alone).")

    speed = np.linalg.norm(path.velocity_m_s, axis=1)
    numbers["max_speed_m_s"] = float(speed.max())
    stamps = np.unique(log.time_s)
    breaks = np.flatnonzero(np.diff(stamps) > 0.3)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    ax1.plot(path.time_s, speed * 1e3, lw=0.8)
    ax1.set_ylabel("speed [mm/s]")
    ax2.semilogy(path.time_s, sigma * 1e6, lw=0.8, color="tab:purple")
    ax2.set_ylabel("sigma [um]"), ax2.set_xlabel("time [s]")
    for k in breaks:
        for ax in (ax1, ax2):
            ax.axvspan(stamps[k], stamps[k + 1], color="grey", alpha=0.2, lw=0)
    s.figure(fig, f"Smoothed speed (largest {numbers['max_speed_m_s'] * 1e3:.0f} mm/s) and sigma over time; grey: "
                  f"{len(breaks)} breaks in the readings longer than 0.3 s.")

    whitened = whitened_residuals(result.details.model, result.details.values, log)
    components = ("x", "y", "z") if log.cartesian.any() else ("range", "azimuth", "zenith")
    rms = np.sqrt(np.nanmean(whitened ** 2, axis=0))
    numbers["whitened_rms"] = dict(zip(components, rms.tolist()))
    stated = _stated_sigmas(log, scene)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    grid = np.linspace(-5, 5, 201)
    for c, ax in enumerate(axes):
        values = whitened[:, c][np.isfinite(whitened[:, c])]
        ax.hist(np.clip(values, -5, 5), bins=60, density=True, color="tab:blue", alpha=0.6, label="residuals")
        ax.plot(grid, np.exp(-grid ** 2 / 2) / np.sqrt(2 * np.pi), "k", lw=1, label="stated noise N(0, 1)")
        ax.set_title(f"{components[c]}: RMS {rms[c]:.2f} sigma")
        ax.set_xlabel("residual / stated sigma")
    axes[0].legend(fontsize=8)
    s.figure(fig, "Whitened reading residuals at the solution against the stated noise (stated sigma per axis: "
             + ", ".join(f"{n} {1e6 * v:.1f} um" for n, v in zip(components, stated)) + ").")
    off = [f"{n}: residual RMS {r:.2f}x the stated sigma" for n, r in zip(components, rms)]
    verdict = "fits" if np.all((rms > 0.7) & (rms < 1.3)) else "does not fit"
    numbers["noise_verdict"] = verdict
    s.text(f"The stated noise {verdict} the residuals: " + "; ".join(off) + ". A right noise gives an RMS a little "
           "below 1 (each residual is N(0, 1 - leverage)); far below 1 means the stated sigma is too large (the "
           "reported path sigmas are then too pessimistic), far above 1 that it is too small or that the motion "
           "model's densities are too stiff for this motion.")
    _validation(report, log, scene, source, numbers)
    return numbers


def _validation(report: Report, log, scene, source: Path, numbers: dict) -> None:
    """Held-out validation (5 folds) with the scene's noise and with the noise estimated from the stream."""
    import time

    import lt_graph as lt
    from .noise import noise_section
    from .validation import held_out_section

    estimate = smoothed = None
    for noise in ("scene", "estimate"):
        start = time.perf_counter()
        if noise == "estimate":  # once, shown below; every fold runs with it
            smoothed = lt.smooth(log, scene, noise="estimate", gap_epoch_s=GAP_EPOCH_S)
            estimate = smoothed.noise_estimate
        result = lt.validate(log, scene, folds=5, noise=noise if estimate is None else estimate.model,
                             gap_epoch_s=GAP_EPOCH_S)
        numbers[f"validate_{noise}_s"] = time.perf_counter() - start
        s = result.statistics
        numbers[f"validate_{noise}"] = {k: s[k] for k in ("nis_mean", "nis_median", "nis_p95", "n")} | {
            "verdict": result.verdict, "bands": {b: {k: v.get(k) for k in ("n", "nis_mean", "nis_p95")}
                                                 for b, v in s["bands"].items()}}
        held_out_section(report, result, f"{source.name}: held-out validation (5 folds), "
                         + ("the starter scene's noise" if noise == "scene" else "the noise estimated from the stream"))
        if estimate is not None:
            noise_section(report, estimate, source.name)
    _replay(report, log, scene, source, smoothed, numbers)


def _replay(report: Report, log, scene, source: Path, smoothed, numbers: dict) -> None:
    """The fixed-lag replay (lag :data:`REPLAY_LAG_S`) with the noise estimated from the stream, against the batch
    smoother with the same estimate: the position sigmas over time and their median ratio per speed band."""
    import time

    import lt_graph as lt
    from ..graph.smoother import SmootherOptions
    from ..graph.validation import BANDS

    start = time.perf_counter()
    online = lt.Replay(scene, lag_s=REPLAY_LAG_S, noise=smoothed.noise_estimate.model,
                       smoother=SmootherOptions(progress=False, gap_epoch_s=GAP_EPOCH_S))
    parts = [online.push(log), online.close()]
    numbers["replay_s"] = time.perf_counter() - start
    time_s = np.concatenate([p.time_s for p in parts])
    sigma = np.sqrt(np.concatenate([np.trace(p.covariance_m2, axis1=1, axis2=2) for p in parts]))
    batch = smoothed.path
    index = np.clip(np.searchsorted(batch.time_s, time_s), 0, len(batch.time_s) - 1)
    same = np.abs(batch.time_s[index] - time_s) < 1e-9
    ratio, speed = (sigma / batch.sigma_m[index])[same], np.linalg.norm(batch.velocity_m_s[index], axis=1)[same]
    rows, bands = [], {}
    for name, low, high in BANDS:
        band = (speed >= low) & (speed < high)
        if band.any():
            bands[name] = float(np.median(ratio[band]))
            rows.append([name, int(band.sum()), f"{bands[name]:.3f}", f"{np.percentile(ratio[band], 5):.3f}",
                         f"{np.percentile(ratio[band], 95):.3f}"])
    numbers["replay_sigma_ratio"] = bands
    s = report.section(f"{source.name}: fixed-lag replay with the estimated noise (lag {REPLAY_LAG_S:g} s)")
    s.text("The same stream read as it arrives (lt.Replay, as `lt-graph replay --noise-from parameters.json`): the "
           "estimate's reading noise, densities, Student-t shapes and speed scales in a window of "
           f"{REPLAY_LAG_S:g} s; each epoch leaves with its marginal covariance at that moment. Against the batch "
           "smoother with the same estimate, which has the whole stream: the replay's sigma is at least the "
           f"smoother's where the lag cuts off data the smoother uses. {len(time_s)} epochs in "
           f"{numbers['replay_s']:.1f} s.")
    fig, ax = plt.subplots(figsize=(10, 3))
    ax.semilogy(batch.time_s, batch.sigma_m * 1e6, lw=0.8, label="batch smoother")
    ax.semilogy(time_s, sigma * 1e6, lw=0.8, ls="--", label=f"replay, lag {REPLAY_LAG_S:g} s")
    ax.set_xlabel("time [s]"), ax.set_ylabel("sigma [um]"), ax.legend()
    s.figure(fig, "Position sigma over time, both with the noise estimated from the stream.")
    s.table(["speed band", "epochs", "median sigma ratio replay / smoother", "5 %", "95 %"], rows)


def _stated_sigmas(log, scene) -> np.ndarray:
    """The scene's sigma per component of the first tracker (the file's own median where it gives them)."""
    tracker = scene.tracker(log.tracker_ids[0])
    if log.cartesian.any():
        return np.nan_to_num(tracker.cartesian_sigmas)
    return np.nan_to_num(tracker.measurement_sigmas)

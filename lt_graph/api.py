"""The public Python API: what ``lt-graph`` does, callable from scripts and notebooks.

``import lt_graph as lt`` and::

    log, scene = lt.read("log.csv", "scene.toml")        # validated, SI; lt.InputError on bad input
    result = lt.smooth(log, scene)                        # the path and every unknown, with marginals
    result.path.time_s, result.path.position_m, result.path.covariance_m2
    result.parameters["T2.position_m"].value, result.parameters["T2.position_m"].sigma
    result.covariance("T2.position_m", "T2.latency_s")    # joint block in the scene's coordinates
    result.warnings                                       # what the data do not determine
    result.write("out/")                                  # path.csv, parameters.json, report.html
    cal = lt.calibrate(log, scene)                        # the same, plus cal.observability
    obs = lt.observability(log, scene)                    # rank, condition number, named null space
    replay = lt.Replay(scene, lag_s=0.5)                  # replay.push(rows) -> epochs that left the window

Every function is silent unless ``progress=True`` (then progress goes to stderr), runs GTSAM's
recursions on a large-stack thread itself, and reports covariances in the scene's coordinates
(positions in m, rotations as roll-pitch-yaw in degrees, latencies in s), not in GTSAM's
tangent spaces.  The command line (:mod:`lt_graph.cli`) is a thin layer over these functions.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import InputError
from .graph.observability import Observability
from .io.atomic import write_text
from .io.inputs import read_inputs, resolve_readings
from .io.parameters import write_parameters
from .io.path import write_path
from .types import Log, ParameterSet, PathEstimate, Scene

__all__ = ["read", "import_file", "starter_scene", "smooth", "calibrate", "observability", "validate", "Result",
           "ObservabilityResult"]


@dataclass(frozen=True, eq=False)
class ObservabilityResult:
    """What the data determine: the measurement Jacobian's rank over the named parameter components
    (Zhuang section 4), its singular values and condition number, and each null direction by name.

    ``null_space`` holds one ``{component name: coefficient}`` per undetermined direction (a
    unit vector in the parameters' scaled coordinates); ``direction_notes`` says which gauge each
    direction is, where it is one (else None); ``notes`` what else could not be analysed.
    """

    rank: int
    n_parameters: int
    condition_number: float
    singular_values: np.ndarray
    names: tuple[str, ...]
    null_space: tuple[dict[str, float], ...]
    direction_notes: tuple[str | None, ...] = ()
    notes: tuple[str, ...] = ()
    analysis: Observability | None = field(default=None, repr=False)  # the graph layer's analysis behind it
    #: why the set-up has the null space it has, in Zhuang's terms (range-only set-ups:
    #: :func:`lt_graph.graph.range_geometry.range_findings`), and the discrete choices made
    findings: tuple[str, ...] = ()

    @classmethod
    def of(cls, analysis: Observability | None, findings: tuple[str, ...] = ()) -> "ObservabilityResult":
        if analysis is None:
            return cls(0, 0, float("inf"), np.zeros(0), (), (), findings=tuple(findings))
        notes = tuple(analysis.direction_notes) + (None,) * (len(analysis.directions) - len(analysis.direction_notes))
        return cls(analysis.rank, analysis.n_parameters, analysis.condition_number,
                   np.asarray(analysis.singular_values, float), tuple(analysis.names), tuple(analysis.directions),
                   notes, tuple(analysis.notes), analysis, tuple(findings))

    def describe(self) -> list[str]:
        """Each undetermined direction in words (its gauge's name where it is one), then the notes."""
        from .graph.observability import describe

        return [note or describe(d) for d, note in zip(self.null_space, self.direction_notes)] + list(self.notes)

    def to_json(self) -> dict:
        """``observability.json`` (formats: ``lt-graph observability v1``; ``findings`` when there are any)."""
        if self.analysis is not None:
            out = self.analysis.to_json()
        else:
            out = {"format": "lt-graph observability v1", "n_parameters": 0, "rank": 0, "condition_number": None,
                   "singular_values": [], "unobservable": []}
        if self.findings:
            out["findings"] = list(self.findings)
        return out

    def write(self, out_dir: str | os.PathLike) -> Path:
        path = Path(out_dir) / "observability.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(self.to_json(), indent=1) + "\n")
        return path


@dataclass(frozen=True, eq=False)
class Result:
    """The outcome of :func:`smooth` or :func:`calibrate`.

    ``path``: the smoothed epochs (None for static readings); ``parameters``: every estimated
    non-path quantity by name (``T2.position_m``, ``T2.rotation_rpy_deg``, ``T1.latency_s``,
    ``T1.range_offset_m``, ``T1.alignment.<name>``, ``P1.normal``, ...), with value, sigma and
    covariance; ``warnings``: what the data do not determine; ``observability``: of the
    unknowns at the solution (calibrate: always; smooth: when it has unknowns); ``details``: the
    underlying smoother or calibration result (graph, values, timings) for further analysis.
    """

    path: PathEstimate | None
    parameters: ParameterSet
    warnings: tuple[str, ...]
    observability: ObservabilityResult | None
    details: object
    log: Log = field(repr=False)
    scene: Scene = field(repr=False)
    kind: str = "smooth"  # "smooth" | "calibrate"
    options: object = field(default=None, repr=False)  # the smoother's or calibration's options
    # the noise estimated from the log (lt_graph.graph.noise_estimation.NoiseEstimate) when ``noise="estimate"``
    noise_estimate: object = field(default=None, repr=False)

    @property
    def points(self) -> dict[str, np.ndarray] | None:
        """Calibrate: the estimated static points (world frame, m) by their id in the log."""
        estimated = getattr(self.details, "points", None)
        if estimated is None:
            return None
        return {self.log.point_ids[j]: np.asarray(p, float) for j, p in estimated.items()}

    def covariance(self, *names: str) -> np.ndarray:
        """The joint covariance of the named quantities, in the order given, each with all its components
        (``"T2.position_m"`` is three rows; ``"T2.position_m[2]"`` one), in the scene's units."""
        all_names = list(self.details.covariance_names)
        index = {name: i for i, name in enumerate(all_names)}
        rows = []
        for name in names:
            if name in index:
                rows.append(index[name])
                continue
            components = [i for i, n in enumerate(all_names) if n.startswith(name + "[")]
            if not components:
                known = sorted({n.split("[")[0] for n in all_names})
                raise KeyError(f"{name!r} is not an estimated quantity; estimated: {', '.join(known) or 'none'}")
            rows += components
        matrix = np.asarray(self.details.covariance, float)
        return matrix[np.ix_(rows, rows)]

    def write(self, out_dir: str | os.PathLike, *, title: str | None = None, held_out: bool = True) -> list[Path]:
        """``path.csv`` (smooth), ``parameters.json``, ``observability.json`` (calibrate), ``report.html``;
        each written to a temporary name and renamed.  Returns the paths written.

        ``held_out``: the smooth report's held-out check (:func:`lt_graph.graph.validation.held_out_check`:
        every tenth epoch left out and predicted; one more smooth of nine tenths of the log)."""
        from .report.html import Report

        from .report.smoothing import log_notes_section

        source = Path(self.log.source).name if self.log.source else "log"
        # the report first: a failure in its computations leaves no file written
        if self.kind == "calibrate":
            from .graph.calibration import residual_curve
            from .report.calibration import calibration_sections

            # the residual against the number of points (Zhuang fig. 11 / 12), when the points lie on planes
            curve = residual_curve(self.log, self.scene, self.options) if self.log.plane_ids else None
            report = Report(title or f"lt-graph calibrate: {source}", f"Self-calibration of {source} "
                            f"({self.options.procedure}, {self.options.measurements}).")
            log_notes_section(report, self.log, source)
            calibration_sections(report, self.details, self.log, source, curve)
            from .graph.range_geometry import range_only_trackers

            if len(range_only_trackers(self.log, self.scene)) >= 3 and self.details.points:
                from .report.range_only import range_only_section

                try:
                    range_only_section(report, self.details, self.log, source)
                except ValueError as err:  # a point the data and priors leave undetermined: no covariance
                    report.section(f"{source}: range-only uncertainty").text(
                        f"The points' covariances are not shown: {err}.")
        else:
            from .report.smoothing import smoother_sections

            report = Report(title or f"lt-graph smooth: {source}", f"Joint batch smoothing of {source}.")
            log_notes_section(report, self.log, source)
            smoother_sections(report, self.details, source)
            if held_out and self.path is not None and len(self.path) >= 20:
                from .graph.validation import held_out_check
                from .report.validation import held_out_section

                check_log, check_options, note = self.log, self.options, None
                if self.options is not None and (self.options.segments is not None
                                                 or self.options.scheduler is not None):
                    # the check's smooth has epochs at the held-out times, which the segments do not take: it
                    # runs in this process, on at most the readings the noise estimate reads
                    from .graph.noise_estimation import ESTIMATION_READINGS, middle_window

                    check_log = middle_window(self.log, ESTIMATION_READINGS)
                    check_options = replace(self.options, segments=None, scheduler=None)
                    note = (f"The smooth ran in segments; this check smoothed {len(check_log)} of the log's "
                            f"{len(self.log)} readings (its middle stretch, {check_log.time_s.min():.1f}-"
                            f"{check_log.time_s.max():.1f} s) in one piece.")
                held_out_section(report, held_out_check(check_log, self.scene, check_options), note=note)
        if self.noise_estimate is not None:
            from .report.noise import noise_section

            noise_section(report, self.noise_estimate, source)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        if self.path is not None:
            write_path(out / "path.csv", self.path)
            written.append(out / "path.csv")
        write_parameters(out / "parameters.json", self.parameters)
        written.append(out / "parameters.json")
        if self.kind == "calibrate":
            written.append((self.observability or ObservabilityResult.of(None)).write(out))
        report.write(out / "report.html")
        written.append(out / "report.html")
        return written


def read(log_path: str | os.PathLike, scene_path: str | os.PathLike) -> tuple[Log, Scene]:
    """Read a log and its scene, validated against each other and converted to SI.

    Raises :class:`InputError` (``FILE:LINE: what is wrong``, or the scene's key path) on bad input.
    """
    inputs = read_inputs(log_path, scene_path)
    return inputs.log, inputs.scene


def import_file(path: str | os.PathLike, format: str = "auto", *, tracker: str = "T1", keep_repeats: bool = False,
                rate_hz: float | str | None = None, columns: str | None = None,
                mapping: str | os.PathLike | None = None, length_unit: str | None = None,
                angle_unit: str | None = None, delimiter: str | None = None, decimal: str | None = None,
                keep_nominal: bool = False):
    """Read a file a tracker's software or SpatialAnalyzer wrote (docs/formats.md: importers).

    ``format``: ``auto`` (detected from the content; the choice and its reason are the first note),
    ``sa``, ``emscon``, ``tmac`` or ``delimited`` (with ``columns`` or a ``mapping`` file).  Returns an
    :class:`~lt_graph.io.importers.result.ImportResult`: ``.to_log()`` the readings as a :class:`Log` in SI,
    ``.write(path)`` an ``lt-graph log v1``, ``.notes`` every decision taken (units, confidence level,
    repeats dropped), ``.repeats_dropped``.  Stale repeated samples are dropped unless ``keep_repeats``;
    time stamps coarser than the sample rate are an error unless ``rate_hz`` re-stamps them (a rate in Hz,
    or ``"auto"``: each stamp's rows spread evenly up to the next stamp, for a feed whose rate varies); a
    SpatialAnalyzer export's nominal points (never measured) are left out unless ``keep_nominal``.
    """
    from .io.importers import import_file as run_import

    return run_import(path, format, tracker=tracker, keep_repeats=keep_repeats, rate_hz=rate_hz, columns=columns,
                      mapping=mapping, length_unit=length_unit, angle_unit=angle_unit, delimiter=delimiter,
                      decimal=decimal, keep_nominal=keep_nominal)


def starter_scene(log: Log, *, instrument: str | None = None) -> str:
    """A scene (TOML text) for ``log``: every tracker it reads, its model guessed from its columns, noise from
    the file's own uncertainties or a manufacturer specification (``instrument``, a key of
    :data:`lt_graph.io.starter_scene.SPECIFICATIONS`), a ``[motion]`` block for kinematic logs; every guessed
    value commented as a guess."""
    from .errors import did_you_mean
    from .io.starter_scene import SPECIFICATIONS, starter_scene as make

    if instrument is not None and instrument not in SPECIFICATIONS:
        raise InputError("--instrument", f"unknown tracker class {instrument!r}"
                         f"{did_you_mean(instrument, SPECIFICATIONS)}")
    return make(log, instrument=instrument)


def smooth(log: Log, scene: Scene, *, strategy: str = "viterbi", robust: str | None = None,
           gap_epoch_s: float | None = None, progress: bool = False, segments: int | None = None,
           scheduler=None, noise="scene", rest_speed_m_s: float | None = None, options=None) -> Result:
    """Joint batch smoothing of the path and every unknown of the scene, with marginals.

    ``strategy``: how the motion modes are chosen (``viterbi`` or ``imm``); ``robust``: a robust loss
    on the readings (``huber`` / ``cauchy``); ``gap_epoch_s``: path epochs at most that far apart through
    beam breaks; ``segments``: solve over that many segments of the path (the same solution;
    :mod:`lt_graph.graph.segments`); ``scheduler``: a dask.distributed address or ``Client`` to run the
    segments on; ``noise``: ``"scene"`` (the scene's sigmas, the log's own per-reading noise), ``"estimate"``
    (estimated from the log first, :func:`lt_graph.graph.noise_estimation.estimate_noise`: every estimate with
    its sigma joins ``parameters``), a :class:`~lt_graph.models.noise.NoiseModel`, or the path of an earlier
    ``parameters.json`` holding one; ``rest_speed_m_s``: stand-stills slower than this get a motion mode of
    their own (``rest``, :func:`lt_graph.graph.smoother.rest_modes`; with ``noise="estimate"`` its density is
    estimated as ``motion.psd.rest``); ``options``: a full :class:`lt_graph.graph.smoother.SmootherOptions`
    (the keywords above override its fields).
    """
    from .graph.smoother import SmootherOptions, smooth as smooth_graph

    options = replace(options or SmootherOptions(), strategy=strategy, robust=robust, gap_epoch_s=gap_epoch_s,
                      progress=progress, segments=segments, scheduler=scheduler)
    if rest_speed_m_s is not None:
        options = replace(options, rest_speed_m_s=rest_speed_m_s)
    log = resolve_readings(log, scene)
    options, estimate = _with_noise(log, scene, noise, options)
    result = smooth_graph(log, scene, options)
    parameters = result.parameters
    if estimate is not None:
        parameters = ParameterSet(tuple(parameters.parameters) + tuple(estimate.parameters), parameters.rms_whitened,
                                  parameters.residual_count, {**parameters.extra, "noise": estimate.to_json()})
        result.parameters = parameters
    observability = ObservabilityResult.of(result.observability) if result.observability is not None else None
    return Result(result.path, parameters, tuple(result.warnings) + tuple(estimate.notes if estimate else ()),
                  observability, result, log, scene, options=options, noise_estimate=estimate)


def _noise_model(log: Log, scene: Scene, noise, options, **estimate_options):
    """``(NoiseModel or None, NoiseEstimate or None)`` for the ``noise`` keyword of :func:`smooth`."""
    from .models.noise import NoiseModel, read_noise_model

    if noise is None or (isinstance(noise, str) and noise == "scene"):
        return None, None
    if isinstance(noise, NoiseModel):
        return noise, None
    if isinstance(noise, str) and noise == "estimate":
        from .graph.noise_estimation import estimate_noise

        estimate = estimate_noise(log, scene, options, **estimate_options)
        return estimate.model, estimate
    if isinstance(noise, (str, os.PathLike)):
        return read_noise_model(noise, scene), None
    raise ValueError(f"noise must be 'scene', 'estimate', a NoiseModel or a parameters.json path, got {noise!r}")


def _with_noise(log: Log, scene: Scene, noise, options):
    model, estimate = _noise_model(log, scene, noise, options)
    return (options if model is None else replace(options, noise=model)), estimate


def _require_static(log: Log) -> None:
    if log.kinematic.any():
        first = int(log.line[log.kinematic][0]) if log.line is not None else None
        raise InputError(log.source or "log", "has kinematic readings (rows without a point): calibrate and "
                         "observability take static readings of points; use smooth for a moving target", first)


def calibrate(log: Log, scene: Scene, *, procedure: str = "one-shot", measurements: str = "angles-and-distance",
              progress: bool = False, noise="scene", options=None) -> Result:
    """Self-calibration from static readings of points (Zhuang et al. section 3): tracker poses, beam-length
    offsets, alignment or mirror parameters, planes known or free, and the points themselves.

    ``procedure``: ``one-shot`` or ``two-stage``; ``measurements``: ``angles-and-distance`` or ``distance``;
    ``noise``: as :func:`smooth`'s (``"estimate"``: the readings' Gaussian noise per tracker and component
    estimated on the one-shot graph of the points, then given to the calibration as each reading's own
    sigmas; the Student-t and the time-stamp term are the kinematic smoother's).
    """
    from .graph.calibration import CalibrationOptions, calibrate as calibrate_graph
    from .graph.smoother import SmootherOptions

    _require_static(log)
    log = resolve_readings(log, scene)
    options = replace(options or CalibrationOptions(), procedure=procedure, measurements=measurements,
                      progress=progress)
    model, estimate = _noise_model(log, scene, noise, SmootherOptions(progress=progress), heavy_tails="gaussian",
                                   timing=False) if noise != "scene" else (None, None)
    if model is not None:
        log = model.with_reading_sigmas(log, scene)
    result = calibrate_graph(log, scene, options)
    parameters = result.parameters
    if estimate is not None:
        parameters = ParameterSet(tuple(parameters.parameters) + tuple(estimate.parameters), parameters.rms_whitened,
                                  parameters.residual_count, {**parameters.extra, "noise": estimate.to_json()})
        result.parameters = parameters
    return Result(None, parameters, tuple(result.warnings) + tuple(estimate.notes if estimate else ()),
                  ObservabilityResult.of(result.observability, result.findings), result, log, scene, kind="calibrate",
                  options=options,
                  noise_estimate=estimate)


def validate(log: Log, scene: Scene, *, folds: int = 5, noise="scene", gap_epoch_s: float | None = None,
             robust: str | None = None, progress: bool = False, rest_speed_m_s: float | None = None, options=None):
    """Validation without truth: K-fold held-out prediction of the readings, their NIS against chi-square
    (:mod:`lt_graph.graph.validation`).  ``noise``: as :func:`smooth`'s (``"estimate"``: once on the whole
    log, every fold with it).  Returns a :class:`~lt_graph.graph.validation.ValidationResult`: ``.statistics``
    (nis_mean, nis_median, nis_p95, dof, n, per speed band), ``.verdict``, ``.write(out_dir)``
    (validation.json, report.html); ``rest_speed_m_s``: as :func:`smooth`'s."""
    from .graph.smoother import SmootherOptions
    from .graph.validation import validate as run_validation

    options = replace(options or SmootherOptions(), gap_epoch_s=gap_epoch_s, robust=robust)
    if rest_speed_m_s is not None:
        options = replace(options, rest_speed_m_s=rest_speed_m_s)
    log = resolve_readings(log, scene)
    if not (isinstance(noise, str) and noise in ("scene", "estimate")):  # a model, or a parameters.json
        noise, _ = _noise_model(log, scene, noise, replace(options, progress=progress))
    return run_validation(log, scene, folds=folds, noise=noise, options=options, progress=progress)


def observability(log: Log, scene: Scene, *, measurements: str = "angles-and-distance") -> ObservabilityResult:
    """What the readings of static points can determine at the scene's values, without solving: the
    measurement Jacobian's rank over the named unknowns and its null space (Zhuang section 4)."""
    from .graph.build import build
    from .graph.calibration import target_points
    from .graph.model_observability import observability_of
    from .graph.range_geometry import range_findings
    from .graph.stack import with_large_stack

    _require_static(log)
    log = resolve_readings(log, scene)

    def analyse():
        model = build(log, scene, initial_points=target_points(log, scene, on_line=True),
                      angles=measurements != "distance")
        return observability_of(model, model.initial, scene)

    return ObservabilityResult.of(with_large_stack(analyse), range_findings(log, scene))

"""Multi-beam self-calibration with planar constraints (Zhuang et al. section 3), in the factor graph.

A static log (every row names a target point, most on a plane) and a scene
whose ``*_sigma`` entries say what is unknown: the non-reference trackers' poses, the
beam-length offsets (eq. 10), the gimbal-mirror parameters (section 2, Table 2), the planes
(``n . p = a``, Table 1; known: the paper's first strategy, free: its second).  Target
points are nuisance unknowns.  The practical ranges of eq. (40) are the scene's priors,
never clamps.

Initial points (:func:`target_points`): from each point's readings by the trilateration of
eq. (2)-(5) (:func:`lt_graph.models.trilateration.multibeam_targets`, the root nearer the
trackers' angle-and-distance targets) when three gimbal-mirror trackers read it, else the
mean of the trackers' angle-and-distance targets; a point with no complete reading (range-only
interferometers, the classic multilateration set-up) from its ranges alone
(:func:`lt_graph.graph.initial_points.range_points`: eq. 2-5 for three trackers, least squares
for more).

Two procedures (``CalibrationOptions.procedure``):

* ``one-shot``: every unknown in one graph, solved once (Levenberg-Marquardt).
* ``two-stage`` (the paper's, section 3 and 4.1): **stage 1** calibrates each tracker
  alone from its own angles and distances: its gimbal-mirror parameters and beam-length
  offset, with the planes known (its pose is estimated against them) or free (in its
  own frame: the tracker is its own reference, the planes and points are estimated
  there, and its pose relative to the reference tracker follows from the points both
  saw by the closed-form rigid registration of Arun et al. / Horn, Zhuang's [11]);
  **stage 2** holds the mirror parameters and rotations at stage 1's values and
  estimates the translations, the beam-length offsets (and free planes) from all the
  trackers' readings, with angles and distances or with distances only (Case 2,
  eq. 31-38).  The stage-2 sigmas are conditional on stage 1's values (the
  correlation between the stages is not carried); the result says so.

``CalibrationOptions.measurements``: ``angles-and-distance`` (default) or ``distance``
(the angles only place the beam on the mirror, eq. 21; Zhuang fig. 7 against fig. 8).

``CalibrationOptions.engine``: ``gtsam`` solves the GTSAM graph of :func:`lt_graph.graph.build.build` (one
``CustomFactor`` per reading) with :func:`lt_graph.graph.solver.optimize`; ``batched`` the same problem with
each tracker's gimbal-mirror readings evaluated at once (:mod:`lt_graph.graph.batched_calibration`), the same
Levenberg-Marquardt steps, marginals and observability from the points-and-border elimination; ``auto``
(default) takes ``batched`` where it applies (every static log but one with gimbal-mirror rows lacking a
component: :func:`lt_graph.graph.batched_calibration.supported`).  A test holds the two engines' parameters, sigmas and
points equal to 1e-8 of a sigma where both stop on the same step (``relative_error_tol`` 1e-9 on
``datasets/multibeam``) and to 1e-6 at the defaults on small set-ups; at the default 1e-10 the last steps reach
the cost's rounding, and whether one more step of ~1e-6 sigma is taken is decided by rounding (measured 1.3e-6
sigma between the engines on ``datasets/multibeam``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np

from ..errors import InputError
from ..io.log import Log
from ..io.parameters import ParameterEstimate, ParameterSet
from ..io.scene import PlaneSpec, Scene, TrackerSpec
from ..models import gimbal_mirror
from ..models.frames import rpy_from_rotation
from ..models.instruments import GimbalMirror
from ..models.readings import TrackerPose, instrument_of
from ..models.trilateration import multibeam_targets
from ..progress import stage as _stage
from . import batched_calibration as batched
from .build import ModelGraph, build, gimbal_noise_varies
from .determinacy import apply_observability
from .marginals import Marginals, StructuredMarginals
from .model_observability import observability_of
from .naming import named_covariance, named_parameters
from .observability import Observability
from .initial_points import complete_points, range_points
from .range_geometry import range_findings
from .smoother import whitened_residuals
from .solver import SolverParams, SolverResult, optimize
from .stack import with_large_stack

__all__ = ["CalibrationOptions", "CalibrationResult", "calibrate", "PROCEDURES", "MEASUREMENTS", "register_points",
           "target_points", "plane_residuals", "residual_curve", "calibrated_scene"]

PROCEDURES = ("one-shot", "two-stage")
POOR_FIT = 3.0  # whitened residual RMS above which the result is flagged
RANGE_RESTARTS = 6  # _replace_range_points: solves from points placed again by their ranges
SAME_MINIMUM = 1e-3  # _replace_range_points: solves whose whitened RMS agree to this share ended in one minimum
MEASUREMENTS = ("angles-and-distance", "distance")
ENGINES = ("auto", "batched", "gtsam")


@dataclass(frozen=True)
class CalibrationOptions:
    procedure: str = "one-shot"
    measurements: str = "angles-and-distance"
    max_iterations: int = 100
    relative_error_tol: float = 1e-10
    noise_passes: int = 1  # re-solves with the gimbal-mirror readings' noise at the last solution (_solve_graph)
    marginals: bool = True
    progress: bool = True
    engine: str = "auto"  # "auto" | "batched" | "gtsam" (module docstring)


@dataclass(frozen=True)
class Stage:
    name: str
    seconds: float
    iterations: int
    error: float  # final cost of the stage's graph
    limited: bool = False  # its last solve stopped unconverged: at the iteration limit, or no step taken at all


@dataclass(eq=False)
class CalibrationResult:
    parameters: ParameterSet
    observability: Observability | None  # of the final graph's unknowns at the solution
    model: ModelGraph  # the final graph
    values: gtsam.Values
    whitened: np.ndarray  # (n_readings, 3) of the final graph
    points: dict[int, np.ndarray]  # estimated target points (log point index -> world position)
    covariance_names: list[str] = field(default_factory=list)
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    stages: list[Stage] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    scene: Scene | None = None  # the scene with the calibrated values (for verification)
    #: why a range-only set-up has its null space (:func:`lt_graph.graph.range_geometry.range_findings`; also
    #: among the warnings)
    findings: tuple[str, ...] = ()
    #: the final graph's marginals (the batched engine's :class:`~lt_graph.graph.marginals.StructuredMarginals`
    #: hold every point's covariance: :func:`lt_graph.graph.point_covariances.point_covariances` reads them)
    marginals: object | None = field(default=None, repr=False)

    @property
    def seconds(self) -> float:
        return float(sum(s.seconds for s in self.stages))


def _say(options: CalibrationOptions, message: str) -> None:
    if options.progress:
        _stage(message)


def calibrate(log: Log, scene: Scene, options: CalibrationOptions | None = None, *,
              initial_points: dict[int, np.ndarray] | None = None) -> CalibrationResult:
    """Calibrate the scene's unknowns from a static log (on a large-stack thread, as the smoother).

    ``initial_points`` (log point index -> world position): the points' starting values instead of
    :func:`target_points` (points not in it are placed by :func:`target_points`); one-shot only (the
    two-stage procedure's stage 1 works in each tracker's frame).
    """
    options = options or CalibrationOptions()
    if options.procedure not in PROCEDURES:
        raise ValueError(f"procedure must be one of {PROCEDURES}")
    if options.measurements not in MEASUREMENTS:
        raise ValueError(f"measurements must be one of {MEASUREMENTS}")
    if options.engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}")
    if log.kinematic.any():
        raise ValueError("calibration takes static readings only (every row names a point)")
    if initial_points is not None:
        if options.procedure != "one-shot":
            raise ValueError("initial_points is taken by the one-shot procedure only")
        return with_large_stack(lambda: _one_shot(log, scene, options, initial_points))
    run = _one_shot if options.procedure == "one-shot" else _two_stage
    return with_large_stack(lambda: run(log, scene, options))


# ------------------------------------------------------------------------------------------------ initial points
def target_points(log: Log, scene: Scene, *, on_line: bool = False) -> dict[int, np.ndarray]:
    """Initial points: eq. (2)-(5) where three gimbal-mirror trackers read a point, else the mean of its complete
    readings' targets; a point without a complete reading from its ranges
    (:func:`lt_graph.graph.initial_points.range_points`; ``on_line`` as there).

    Raises :class:`InputError` for a point that cannot be placed (see ``range_points``).
    """
    points = _angle_points(log, scene)
    points.update(range_points(log, scene, points, on_line=on_line))
    return points


def _angle_points(log: Log, scene: Scene) -> dict[int, np.ndarray]:
    """Eq. (2)-(5) where three gimbal-mirror trackers read a point, else the mean of its complete readings."""
    points = complete_points(log, scene)
    gimbals = [k for k, tid in enumerate(log.tracker_ids) if isinstance(instrument_of(scene.tracker(tid)), GimbalMirror)]
    if len(gimbals) < 3:
        return points
    gimbals = gimbals[:3]
    trackers = [scene.tracker(log.tracker_ids[k]) for k in gimbals]
    rows = {}
    for column, k in enumerate(gimbals):
        for row in np.flatnonzero(log.tracker == k):
            rows.setdefault(int(log.point[row]), [None] * 3)[column] = row
    complete = [j for j, r in rows.items() if all(x is not None for x in r)
                and not np.isnan(log.range_m[r]).any() and not np.isnan(log.azimuth_rad[r]).any()]
    if not complete:
        return points
    index = np.array([rows[j] for j in complete])
    poses = [TrackerPose.of(t) for t in trackers]
    found = multibeam_targets(log.range_m[index], log.azimuth_rad[index], log.zenith_rad[index],
                              np.stack([p.rotation for p in poses]), np.stack([p.position for p in poses]),
                              np.stack([gimbal_mirror.params_from_dict(t.alignment) for t in trackers]),
                              np.array([t.range_offset_m for t in trackers]))
    for j, point in zip(complete, found):
        if np.all(np.isfinite(point)):
            points[j] = point
    return points


# ------------------------------------------------------------------------------------------------ one graph
@dataclass(eq=False)
class Solved:
    """A solved calibration graph on either engine: the model, every variable's value, and what :func:`_finish`
    asks of it (marginals, whitened reading residuals, observability), each computed on request."""

    model: ModelGraph
    values: gtsam.Values
    error: float
    marginals: Callable[[], Marginals | StructuredMarginals]
    whitened: Callable[[], np.ndarray]  # (n_readings, 3), as lt_graph.graph.smoother.whitened_residuals
    observability: Callable[[Scene], Observability]


def _engine(log: Log, scene: Scene, options: CalibrationOptions) -> str:
    if options.engine == "auto":
        return "batched" if batched.supported(log, scene) else "gtsam"
    return options.engine


def _unconverged(result) -> bool:
    """A solve that stopped at the iteration limit, or took no step at all (lambda at its bound from the start)."""
    return result.reason == "max_iterations" or (result.reason.startswith("lambda") and result.iterations == 0)


def _solver_params(options: CalibrationOptions) -> SolverParams:
    # um-level noise: scale-free damping; the GTSAM engine's steps by QR (held components' 1e-9 priors beside
    # micrometre readings square to a normal matrix Cholesky cannot factor at a thousand points)
    return SolverParams(max_iterations=options.max_iterations, relative_error_tol=options.relative_error_tol,
                        absolute_error_tol=0.0, diagonal_damping=True, lambda_upper_bound=1e12, elimination="qr")


def _solve_graph(name: str, log: Log, scene: Scene, options: CalibrationOptions, angles: bool,
                 initial_points: dict[int, np.ndarray] | None = None) -> tuple[Solved, Stage]:
    """Solve; then ``noise_passes`` times again from the solution with the gimbal-mirror readings' noise
    ``J S J^T`` at its mirror parameters and offsets (``build(noise_values=)``): made at the scene's guesses
    (10 mrad off in the beam direction), it turns the 70 um angle axis of the noise into the 0.6 um
    range direction, which misweighs the readings and understates the covariance."""
    start = time.perf_counter()
    if initial_points is None:
        points = target_points(log, scene)
    else:
        points = {int(j): np.asarray(p, float) for j, p in initial_points.items()}
        missing = set(np.unique(log.point[log.point >= 0]).tolist()) - set(points)
        if missing:
            placed = target_points(log, scene)
            points.update({j: placed[j] for j in missing})
    solve = _solve_batched if _engine(log, scene, options) == "batched" else _solve_gtsam
    solved, iterations, limited = solve(name, log, scene, options, angles, points)
    return solved, Stage(name, time.perf_counter() - start, iterations, solved.error, limited)


def _solve_gtsam(name: str, log: Log, scene: Scene, options: CalibrationOptions, angles: bool, points):
    model = build(log, scene, initial_points=points, angles=angles)
    _say(options, f"{name}: {model.graph.size()} factors, {model.initial.size()} variables")
    params = _solver_params(options)
    result: SolverResult = optimize(model.graph, model.initial, params)
    iterations = result.iterations
    for _ in range(options.noise_passes if angles and gimbal_noise_varies(model, scene) else 0):
        model = build(log, scene, initial_points=points, angles=angles, noise_values=result.values)
        result = optimize(model.graph, result.values, params)
        iterations += result.iterations
    values = result.values
    return Solved(model, values, result.error, lambda: Marginals(model.graph, values),
                  lambda: whitened_residuals(model, values, log),
                  lambda scene_: observability_of(model, values, scene_)), iterations, _unconverged(result)


def _solve_batched(name: str, log: Log, scene: Scene, options: CalibrationOptions, angles: bool, points):
    problem = batched.CalibrationProblem(log, scene, points, angles=angles)
    _say(options, f"{name}: {len(log)} readings, {len(problem.point_index)} points, {problem.border_dim} "
                  "instrument unknown components (batched)")
    params = _solver_params(options)
    result = batched.optimize_calibration(problem, problem.initial, params)
    iterations = result.iterations
    for _ in range(options.noise_passes if angles and gimbal_noise_varies(problem, scene) else 0):
        problem = problem.with_noise_at(result.values)
        result = batched.optimize_calibration(problem, result.values, params)
        iterations += result.iterations
    values = result.values
    model = batched.DeferredCalibrationGraph(problem)
    full = problem.gtsam_values(values)

    def marginals():
        found = problem.marginals(values)
        if found is None:  # a pivot of the elimination failed: GTSAM's marginals (with their QR fallback)
            _say(options, "marginals: the elimination met a non-positive pivot; GTSAM's marginals instead")
            return Marginals(model.graph, full)
        return found

    return Solved(model, full, result.error, marginals, lambda: problem.whitened_residuals(values),
                  lambda scene_: batched.observability(problem, values, scene_, model)), iterations, \
        _unconverged(result)


def _finish(log: Log, scene: Scene, solved: Solved, stages: list[Stage], options: CalibrationOptions,
            warnings: list[str], replaced: ParameterSet | None = None) -> CalibrationResult:
    """Marginals, named parameters, observability, residuals of the final graph."""
    start = time.perf_counter()
    model, values = solved.model, solved.values
    marginals = solved.marginals() if options.marginals else None
    parameters = named_parameters(model, values, marginals, scene)
    names, covariance = named_covariance(model, values, marginals) if (marginals is not None and model.unknowns) \
        else ([], np.zeros((0, 0)))
    if replaced is not None:  # stage-1 quantities that stage 2 held fixed
        held = set(replaced.names())
        parameters = ParameterSet(replaced.parameters + tuple(p for p in parameters.parameters if p.name not in held))
    whitened = solved.whitened()
    finite = whitened[np.isfinite(whitened)]
    parameters = ParameterSet(parameters.parameters, float(np.sqrt(np.mean(finite ** 2))) if finite.size else None,
                              int(finite.size))
    observability = solved.observability(scene) if model.unknowns else None
    parameters, more = apply_observability(parameters, observability, scene)
    limited = [st.name for st in stages if st.limited]
    if limited:
        more.append(f"not converged: {'; '.join(limited)} stopped at the iteration limit ({options.max_iterations}) "
                    "or took no step; the estimates may not be the least-squares solution")
    if parameters.rms_whitened is not None and parameters.rms_whitened > POOR_FIT:
        more.append(f"poor fit: whitened residual RMS {parameters.rms_whitened:.3g} (a local minimum from the scene's "
                    "guesses, or a model that does not match the data)")
    # why a range-only set-up has its null space; the roots' reasons at the solution's poses, not the guesses'
    findings = range_findings(log, calibrated_scene(scene, parameters))
    more += [f for f in findings if f not in more]
    warnings = list(warnings) + [w for w in more if w not in warnings]
    if warnings:  # every warning in parameters.json too, once
        parameters = ParameterSet(parameters.parameters, parameters.rms_whitened, parameters.residual_count,
                                  {**parameters.extra, "warnings": warnings})
    points = {j: np.asarray(values.atPoint3(key), float) for j, key in model.point_keys.items()}
    stages = stages + [Stage("marginals and observability", time.perf_counter() - start, 0, 0.0)]
    return CalibrationResult(parameters, observability, model, values, whitened, points, names, covariance, stages,
                             warnings, calibrated_scene(scene, parameters), findings, marginals)


def _one_shot(log: Log, scene: Scene, options: CalibrationOptions,
              initial_points: dict[int, np.ndarray] | None = None) -> CalibrationResult:
    angles = options.measurements != "distance"
    solved, stage = _solve_graph("one-shot joint solve", log, scene, options, angles, initial_points)
    stages, warnings = [stage], []
    if initial_points is None:
        solved, stages, warnings = _replace_range_points(log, scene, options, angles, solved, stages)
    return _finish(log, scene, solved, stages, options, warnings)


def _rms_whitened(solved: Solved) -> float:
    whitened = solved.whitened()
    finite = whitened[np.isfinite(whitened)]
    return float(np.sqrt(np.mean(finite ** 2))) if finite.size else 0.0


def _replace_range_points(log: Log, scene: Scene, options: CalibrationOptions, angles: bool, solved: Solved,
                          stages: list[Stage]) -> tuple[Solved, list[Stage], list[str]]:
    """Points placed by their ranges alone are only as good as the poses they were placed with: with the scene's
    guesses a decimetre or more off, eq. (2)-(5) put them as far off, some on the wrong side of the trackers'
    plane, and the joint solve stops in a local minimum.  While the fit is poor (whitened RMS above
    :data:`POOR_FIT`), the points are placed again from their ranges with the last solution's poses and offsets,
    and solved again (the poses' starts and priors stay the scene's: only the points' starts change), at most
    :data:`RANGE_RESTARTS` times.  The last solution, not the best, seeds the next placement: a worse minimum's
    poses place the points elsewhere again, a walk between minima.  It stops early when a converged solve ends
    where an earlier converged one did (their RMS within :data:`SAME_MINIMUM`): placing the points again leads
    back to the same poor fit, so it is no local minimum of their starts (understated noise, or a model that
    does not match).  The best fit is kept, and only its stage keeps its "not converged" flag.
    """
    if all(instrument_of(scene.tracker(t)).range_needs_angles for t in log.tracker_ids):
        return solved, stages, []  # gimbal mirrors: their points are placed from angles, not ranges
    complete = complete_points(log, scene)
    if all(int(j) in complete for j in np.unique(log.point[log.point >= 0])):
        return solved, stages, []  # every point placed by complete readings: no range placement to redo
    first = len(stages) - 1
    best, best_rms, best_stage = solved, _rms_whitened(solved), first
    first_rms, solves = best_rms, 0
    seen = [] if stages[first].limited else [best_rms]
    why = f"{RANGE_RESTARTS} restarts"
    while best_rms > POOR_FIT:
        if solves >= RANGE_RESTARTS:
            break
        current = calibrated_scene(scene, named_parameters(solved.model, solved.values, None, scene))
        try:
            points = target_points(log, current)
        except InputError:  # the last solution's poses cannot place them: keep the best
            why = "the last solution's poses could place the points no more"
            break
        solves += 1
        solved, stage = _solve_graph(f"one-shot joint solve, points placed again from the ranges ({solves})", log,
                                     scene, options, angles, points)
        stages.append(stage)
        rms = _rms_whitened(solved)
        if rms < best_rms:
            best, best_rms, best_stage = solved, rms, len(stages) - 1
        if not stage.limited:
            if any(abs(rms - r) <= SAME_MINIMUM * r for r in seen):
                why = "a converged solve ended where an earlier one had"
                break
            seen.append(rms)
    if not solves:
        return best, stages, []
    stages[:] = [st if i == best_stage else replace(st, limited=False) for i, st in enumerate(stages)]
    again = f"placed again from the ranges with the solution's poses {solves} time{'s' if solves > 1 else ''}"
    if best_rms <= POOR_FIT:
        text = (f"the first solve from the scene's guesses ended at whitened RMS {first_rms:.3g}, away from the "
                f"fit the data allow: the points placed by their ranges with the guessed poses; {again}: RMS "
                f"{best_rms:.3g}")
    elif why.startswith("a converged solve"):
        text = (f"the first solve ended at whitened RMS {first_rms:.3g}; the points {again}: {why} (RMS "
                f"{best_rms:.3g}), so the poor fit is not the points' starts (understated noise, or a model that "
                "does not match)")
    else:
        text = (f"the first solve ended at whitened RMS {first_rms:.3g}; the points {again}, stopped after {why}: "
                f"RMS {best_rms:.3g}, still poor (the guesses may be too far off for the ranges to place the points)")
    return best, stages, [text]


# ------------------------------------------------------------------------------------------------ two stages
def _alone(log: Log, k: int) -> Log:
    """Tracker k's rows as a one-tracker log."""
    rows = log.select(log.tracker == k)
    return replace(rows, tracker=np.zeros(len(rows), rows.tracker.dtype), tracker_ids=(log.tracker_ids[k],))


def _plane_in(plane: PlaneSpec, rotation: np.ndarray, position: np.ndarray, tracker: TrackerSpec) -> PlaneSpec:
    """A world plane n . p = a in a tracker's frame (p = R q + t: (R^T n) . q = a - n . t), priors widened by the pose's."""
    normal = rotation.T @ np.asarray(plane.normal)
    offset = plane.offset_m - float(np.dot(plane.normal, position))
    rotation_sigma = tracker.rotation_sigma_rad or 0.0
    position_sigma = tracker.position_sigma_m or 0.0
    normal_sigma = float(np.hypot(plane.normal_sigma_rad or 0.0, rotation_sigma))
    offset_sigma = float(np.sqrt((plane.offset_sigma_m or 0.0) ** 2 + position_sigma ** 2
                                 + (rotation_sigma * np.linalg.norm(position)) ** 2))
    return replace(plane, normal=tuple(normal), offset_m=offset, normal_sigma_rad=normal_sigma or None,
                   offset_sigma_m=offset_sigma or None)


def register_points(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid motion (R, t) with target ~ R source + t, least squares (Arun, Huang & Blostein 1987; Zhuang's [11])."""
    source, target = np.asarray(source, float), np.asarray(target, float)
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - cs).T @ (target - ct))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, ct - rotation @ cs


def _two_stage(log: Log, scene: Scene, options: CalibrationOptions) -> CalibrationResult:
    for k, tracker_id in enumerate(log.tracker_ids):  # stage 1 places each tracker's points by its own readings
        rows = np.flatnonzero(log.tracker == k)
        if len(rows) and not np.any(~np.isnan(log.azimuth_rad[rows]) & ~np.isnan(log.zenith_rad[rows])):
            raise InputError(log.source or "log", f"tracker {tracker_id} has no angle readings: the two-stage "
                             "procedure calibrates each tracker alone from its own angles and distances first "
                             "(stage 1); use the one-shot procedure for range-only trackers", int(log.line[rows[0]]))
    free_planes = any(p.normal_sigma_rad is not None or p.offset_sigma_m is not None for p in scene.planes)
    stages: list[Stage] = []
    calibrated: dict[str, TrackerSpec] = {}
    stage_one: list = []
    own_points: dict[str, dict[int, np.ndarray]] = {}
    for k, tracker_id in enumerate(log.tracker_ids):
        tracker = scene.tracker(tracker_id)
        pose = TrackerPose.of(tracker)
        if free_planes:  # the tracker as its own reference, the planes in its frame
            alone = replace(tracker, reference=True, position_m=(0.0, 0.0, 0.0), rotation_rpy_rad=(0.0, 0.0, 0.0),
                            position_sigma_m=None, rotation_sigma_rad=None)
            planes = tuple(_plane_in(p, pose.rotation, pose.position, tracker) for p in scene.planes)
        else:
            alone, planes = tracker, scene.planes
        sub_scene = Scene((alone,), planes, None)
        solved, stage = _solve_graph(f"stage 1, {tracker_id} alone", _alone(log, k), sub_scene, options, True)
        stages.append(stage)
        model, values = solved.model, solved.values
        own_points[tracker_id] = {j: np.asarray(values.atPoint3(key), float) for j, key in model.point_keys.items()}
        marginals = solved.marginals() if options.marginals else None
        stage_one.append(named_parameters(model, values, marginals, sub_scene))
        spec = calibrated_scene(sub_scene, stage_one[-1]).tracker(tracker_id)
        calibrated[tracker_id] = replace(tracker, alignment=dict(spec.alignment), range_offset_m=spec.range_offset_m,
                                         **({} if free_planes else {"position_m": spec.position_m,
                                                                    "rotation_rpy_rad": spec.rotation_rpy_rad}))
    warnings = []
    if free_planes:  # each tracker's pose relative to the reference from the points both estimated
        reference = scene.reference
        ref_points = own_points[reference.id]
        ref_pose = TrackerPose.of(reference)
        for tracker_id, points in own_points.items():
            if tracker_id == reference.id:
                continue
            common = sorted(set(points) & set(ref_points))
            if len(common) < 3:
                warnings.append(f"{tracker_id}: fewer than 3 points shared with {reference.id}; pose left at the scene's")
                continue
            rotation, position = register_points(np.array([points[j] for j in common]),
                                                 np.array([ref_points[j] for j in common]))
            rotation, position = ref_pose.rotation @ rotation, ref_pose.rotation @ position + ref_pose.position
            calibrated[tracker_id] = replace(calibrated[tracker_id], position_m=tuple(position),
                                             rotation_rpy_rad=tuple(rpy_from_rotation(rotation)))
    # stage 2: translations, beam-length offsets (and free planes) from every tracker; the rest held
    second = Scene(tuple(replace(calibrated.get(t.id, t), rotation_sigma_rad=None, alignment_sigma={})
                         for t in scene.trackers), scene.planes, scene.motion)
    angles = options.measurements != "distance"
    solved, stage = _solve_graph("stage 2, translations and beam-length offsets", log, second, options, angles)
    stages.append(stage)
    held = [p for ps in stage_one for p in ps.parameters if ".alignment." in p.name or p.name.endswith("rotation_rpy_deg")]
    if free_planes:  # the registered rotations: a closed-form estimate, no covariance of its own
        for t in second.trackers:
            if not t.reference and t.id in own_points:
                rpy = np.degrees(np.asarray(t.rotation_rpy_rad, float))
                held.append(ParameterEstimate(f"{t.id}.rotation_rpy_deg", rpy, None, None,
                                              "two-stage: from the rigid registration of stage 1's points, held "
                                              "fixed in stage 2; no covariance is computed for it"))
    held = ParameterSet(tuple(held))
    warnings.append("two-stage: the stage-2 sigmas are conditional on stage 1's mirror parameters and rotations")
    return _finish(log, second, solved, stages, options, warnings, held)


# ------------------------------------------------------------------------------------------------ plane residuals
def plane_residuals(result: CalibrationResult, log: Log) -> dict[str, np.ndarray]:
    """Per plane: the signed distances (m) of its estimated points from the calibrated plane (fig. 11/12's residue)."""
    scene = result.scene
    out: dict[str, np.ndarray] = {}
    for k, plane_id in enumerate(log.plane_ids):
        plane = scene.plane(plane_id)
        normal = np.asarray(plane.normal, float)
        points = np.unique(log.point[(log.plane == k) & (log.point >= 0)])
        found = np.array([result.points[int(j)] for j in points if int(j) in result.points]).reshape(-1, 3)
        out[plane_id] = found @ normal - plane.offset_m
    return out


def residual_curve(log: Log, scene: Scene, options: CalibrationOptions, fractions=(0.25, 0.5, 0.75, 1.0)):
    """Fig. 11/12: (number of points used, max, mean, min |plane residual|) for calibrations on growing subsets.

    The first ``fraction`` of each plane's points (in log order) are used; the residuals are those of
    the points used, against the planes that calibration estimated.
    """
    rows = []
    quiet = replace(options, progress=False, marginals=False)
    for fraction in fractions:
        keep = np.zeros(len(log), bool)
        for k in range(len(log.plane_ids)):
            points = np.unique(log.point[(log.plane == k) & (log.point >= 0)])
            keep |= np.isin(log.point, points[: max(1, int(round(fraction * len(points))))])
        keep |= (log.plane < 0) & (log.point >= 0)
        subset = log.select(keep)
        result = calibrate(subset, scene, quiet)
        residuals = np.abs(np.concatenate(list(plane_residuals(result, subset).values()) or [np.zeros(0)]))
        if residuals.size:
            rows.append((len(np.unique(subset.point)), float(residuals.max()), float(residuals.mean()),
                         float(residuals.min())))
    return rows


# ------------------------------------------------------------------------------------------------ results as a scene
def calibrated_scene(scene: Scene, parameters: ParameterSet) -> Scene:
    """The scene with its estimated quantities replaced by ``parameters``' values (sigmas unchanged)."""
    values = {p.name: p.value for p in parameters.parameters}
    trackers = []
    for t in scene.trackers:
        changes = {}
        if f"{t.id}.position_m" in values:
            changes["position_m"] = tuple(float(x) for x in values[f"{t.id}.position_m"])
        if f"{t.id}.rotation_rpy_deg" in values:
            changes["rotation_rpy_rad"] = tuple(float(x) for x in np.radians(values[f"{t.id}.rotation_rpy_deg"]))
        if f"{t.id}.range_offset_m" in values:
            changes["range_offset_m"] = float(values[f"{t.id}.range_offset_m"])
        if f"{t.id}.latency_s" in values:
            changes["latency_s"] = float(values[f"{t.id}.latency_s"])
        alignment = {name: float(values.get(f"{t.id}.alignment.{name}", value)) for name, value in t.alignment.items()}
        trackers.append(replace(t, alignment=alignment, **changes))
    planes = []
    for p in scene.planes:
        changes = {}
        if f"{p.id}.normal" in values:
            changes["normal"] = tuple(float(x) for x in values[f"{p.id}.normal"])
        if f"{p.id}.offset_m" in values:
            changes["offset_m"] = float(values[f"{p.id}.offset_m"])
        planes.append(replace(p, **changes))
    return Scene(tuple(trackers), tuple(planes), scene.motion)

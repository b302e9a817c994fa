"""Zhuang et al. section 4.1, figures 7 and 8: distance-only against angle-and-distance calibration.

The paper: three gimbal-mirror trackers (Tables 2, 3) calibrated on three planes (Table 1),
"the y axes [of fig. 7 and 8] represent the maximum, mean and minimum values of the
difference between the computed target coordinates and the actual target coordinates; the x
axis the number of measurements ...  The condition numbers for both calibrations are between
10^3 and 10^4 ... the target coordinate error from the calibration using both angular and
distance measurements is by order of magnitude smaller than that from the calibration using
distance measurements only."  Section 4.2 calibrates on one data set and verifies on another.

What :func:`run_study` computes, for every seed ``s`` and number ``n`` of points per plane:

* **calibration set**: :func:`lt_graph.sim.multibeam.simulate` ``(seed=s, points_per_plane=n)``;
  the x axis of the figures is the number of calibration points, ``3 n`` (every point is
  read by the three trackers, so ``9 n`` readings).
* **planes**: ``known`` (default): the scene's planes replaced by the true Table 1 planes and
  held fixed, the paper's first strategy (section 3: "one of the planes is used to define a
  reference coordinate system, and the plane parameters are treated as known"); the world
  frame is then defined by the planes and the computed targets are compared with the true
  ones directly.  ``free``: the planes estimated (the second strategy); the frame is then
  only weakly defined, and the verification targets are compared after the best rigid
  motion onto the true ones (:func:`lt_graph.graph.calibration.register_points`).
* **calibrations**: ``ideal/distance`` (fig. 7 as the paper defines it, :func:`ideal_calibrate`:
  section 2.1's ideal system, "using only distance measurements ... can be accurate only when the
  laser tracking system is ideal"; each tracker a sphere centre fixed at its origin, the nominal
  mirror centre, the readings l = l_m + l_r of eq. 10 with the mirror term l_s dropped and no
  angle; unknowns the translations 1t_2, 1t_3 and the beam-length offsets of eq. 31-38, one-shot;
  no rotation: with c_k = 0 the rotations drop out of eq. 20-21, Theorem 2),
  ``two-stage/distance`` (stage 1 per tracker from its angles and distances, stage 2 the
  translations and beam-length offsets from the distances only, eq. 31-38, the angles still
  placing the beam on the mirror with stage 1's mirror parameters: not the ideal model),
  ``two-stage/angles-and-distance`` (fig. 8, the paper's procedure, stage 2 from every reading)
  and, beyond the paper, ``one-shot/angles-and-distance`` (every parameter in one graph), by
  :func:`lt_graph.graph.calibration.calibrate`.
* **verification set**: ``simulate(seed=verification_seed_offset + s,
  points_per_plane=verification_points_per_plane)`` (1000 + s, 10 by default), independent of
  the calibration set.  Its
  targets are computed from their readings alone, every calibrated value held fixed and no
  plane constraint: the ideal calibration by eq. (2)-(5) from its fixed centres and l_m + l_r
  (:func:`ideal_targets`; the root, which the paper leaves to "the configuration", nearer the
  targets placed by the angles with the uncalibrated guesses), a distance-only calibration with
  the mirror model by the trilateration of eq. (2)-(5) with the
  calibrated poses, beam-length offsets and mirror parameters
  (:func:`lt_graph.models.trilateration.multibeam_targets`; the angles only place the beam
  on the mirror and pick the root of eq. 4), an angle-and-distance calibration by the
  per-point least squares of the three trackers' full readings (a graph in which nothing but
  the points is estimated).  Reported: max, mean and min of ``|computed - true|`` over the
  verification points (pooled over the seeds), the condition number of the calibration
  (:attr:`CalibrationResult.observability`: the column-scaled, whitened measurement Jacobian
  of the final graph with the points eliminated; for the two-stage procedure that is
  stage 2's), its time and the calibrated parameters' errors.
* **floor**: the same verification computations with the *true* parameters: what the reading
  noise alone leaves (for the ideal trilateration: the true positions and beam-length offsets
  with the mirror terms dropped, what ignoring the mirror offsets costs before any calibration).

:func:`summary_json` is the script's ``summary.json``; docs/zhuang.md holds the measured study.

:func:`zhuang_section` adds the figures, the table and the comparison with the paper to a
:class:`~lt_graph.report.html.Report`; :data:`DEMO_CONFIG` is a reduced configuration for the
demo (one seed, three sizes: the study's shape at a fraction of its cost); :func:`ideal_figure` is the
fig. 7 / fig. 8 comparison of the ideal distance-only calibration with the angle-and-distance ones.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..graph.build import build
from ..graph.calibration import CalibrationOptions, calibrate, calibrated_scene, register_points
from ..graph.initial_points import complete_points
from ..graph.solver import SolverParams, optimize
from ..io.log import Log
from ..io.parameters import ParameterSet
from ..io.scene import Scene
from ..models import gimbal_mirror
from ..models.frames import rotation_from_rpy
from ..models.instruments import GimbalMirror
from ..models.readings import TrackerPose, absolute_range, instrument_of
from ..models.trilateration import multibeam_targets, trilaterate
from ..sim import Simulation, multibeam
from ..sim.multibeam import simulate
from .html import Report, plt

__all__ = ["Method", "METHODS", "StudyConfig", "DEMO_CONFIG", "StudyResult", "run_study", "known_planes",
           "fixed_scene", "trilaterated_targets", "least_squares_targets", "verification_targets", "ideal_scene",
           "ideal_log", "ideal_targets", "angle_targets", "ideal_calibrate", "summary_json", "ideal_figure",
           "parameter_errors", "summary_rows", "floor_rows", "table_rows", "comparison", "format_table",
           "error_figure", "condition_figure", "zhuang_section", "zhuang_demo_section"]

VERIFICATIONS = ("trilateration", "least-squares", "ideal-trilateration")
GIMBAL_VERIFICATIONS = VERIFICATIONS[:2]  # need the gimbal-mirror model (a calibrated gimbal-mirror scene)
PAPER_CONDITION = (1e3, 1e4)  # "the condition numbers for both calibrations are between 10^3 and 10^4"
NEAR_PLANE_M = 0.05  # verification targets this close to the plane of the three trackers are counted apart
ANGLE_SIGMA_RAD = multibeam.ANGLE_NOISE_RAD / math.sqrt(3)  # the simulated joint-angle noise, 1 sigma


@dataclass(frozen=True)
class Method:
    key: str
    label: str
    procedure: str  # CalibrationOptions.procedure
    measurements: str  # CalibrationOptions.measurements
    verification: str  # how the verification targets are computed: one of VERIFICATIONS
    model: str = "gimbal-mirror"  # "gimbal-mirror" (Zhuang section 2.2) | "ideal" (section 2.1: fixed centres)


METHODS = {m.key: m for m in (
    Method("ideal/distance", "distance only, ideal model (fig. 7)", "one-shot", "distance", "ideal-trilateration",
           "ideal"),
    Method("two-stage/distance", "distance only (two-stage, fig. 7)", "two-stage", "distance", "trilateration"),
    Method("two-stage/angles-and-distance", "angles and distance (two-stage, fig. 8)", "two-stage",
           "angles-and-distance", "least-squares"),
    Method("one-shot/angles-and-distance", "angles and distance (one-shot, all parameters)", "one-shot",
           "angles-and-distance", "least-squares"),
)}


@dataclass(frozen=True)
class StudyConfig:
    points_per_plane: tuple[int, ...] = (4, 6, 8, 12, 16, 20, 25, 30)
    seeds: tuple[int, ...] = (0, 1, 2)
    methods: tuple[str, ...] = tuple(METHODS)
    verification_points_per_plane: int = 10
    verification_seed_offset: int = 1000
    planes: str = "known"  # "known" (Table 1, held: the paper's first strategy) | "free" (estimated)

    def __post_init__(self):
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown methods {unknown}; choose from {tuple(METHODS)}")
        if self.planes not in ("known", "free"):
            raise ValueError("planes must be 'known' or 'free'")
        if min(self.points_per_plane, default=0) < 3 or self.verification_points_per_plane < 1:
            raise ValueError("at least 3 calibration points per plane and 1 verification point per plane")


DEMO_CONFIG = StudyConfig(points_per_plane=(6, 12, 20), seeds=(0,))


@dataclass
class StudyResult:
    config: StudyConfig
    records: list[dict]  # one per (seed, points per plane, method)
    floor: list[dict]  # one per (seed, verification computation): the true parameters
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {"config": asdict(self.config), "seconds": self.seconds, "notes": self.notes,
                "summary": summary_rows(self), "floor_summary": floor_rows(self),
                "records": self.records, "floor": self.floor}


# ------------------------------------------------------------------------------------------------ scenes
def known_planes(scene: Scene, truth_parameters: ParameterSet) -> Scene:
    """The scene with its planes at their true values and held fixed (Zhuang's first strategy)."""
    planes = tuple(replace(p, normal=tuple(float(v) for v in truth_parameters[f"{p.id}.normal"].value),
                           offset_m=float(truth_parameters[f"{p.id}.offset_m"].value),
                           normal_sigma_rad=None, offset_sigma_m=None) for p in scene.planes)
    return replace(scene, planes=planes)


def fixed_scene(scene: Scene) -> Scene:
    """The scene's trackers with every ``*_sigma`` stripped (nothing estimated) and no planes."""
    trackers = tuple(replace(t, position_sigma_m=None, rotation_sigma_rad=None, range_offset_sigma_m=None,
                             latency_sigma_s=None, alignment_sigma={}) for t in scene.trackers)
    return Scene(trackers, (), None)


def _reading_rows(log: Log) -> np.ndarray:
    """(n_points, n_trackers) log row of each tracker's reading of each point (every point read by all)."""
    rows = np.full((len(log.point_ids), len(log.tracker_ids)), -1, np.int64)
    rows[log.point, log.tracker] = np.arange(len(log))
    if (rows < 0).any():
        raise ValueError("every verification point must be read by every tracker")
    return rows


# ------------------------------------------------------------------------------------------------ verification
def trilaterated_targets(log: Log, scene: Scene) -> np.ndarray:
    """Eq. (2)-(5) with the scene's values: (n_points, 3), row j = point j (distance-only targets)."""
    rows = _reading_rows(log)
    trackers = [scene.tracker(tid) for tid in log.tracker_ids]
    if len(trackers) != 3 or any(not isinstance(instrument_of(t), GimbalMirror) for t in trackers):
        raise ValueError("trilateration needs exactly three gimbal-mirror trackers")
    poses = [TrackerPose.of(t) for t in trackers]
    return multibeam_targets(log.range_m[rows], log.azimuth_rad[rows], log.zenith_rad[rows],
                             np.stack([p.rotation for p in poses]), np.stack([p.position for p in poses]),
                             np.stack([gimbal_mirror.params_from_dict(t.alignment) for t in trackers]),
                             np.array([t.range_offset_m for t in trackers]))


def least_squares_targets(log: Log, scene: Scene, initial: np.ndarray | None = None) -> np.ndarray:
    """Each point from all its readings (angles and distances), the scene's values held: (n_points, 3).

    One graph of the points alone (the trackers fixed, no plane factors): the points are
    independent, so this is the per-point least squares.  Starts from ``initial`` or the
    trilateration.
    """
    free_points = replace(log, plane=np.full(len(log), -1), plane_ids=())
    start = trilaterated_targets(log, scene) if initial is None else np.asarray(initial, float)
    model = build(free_points, fixed_scene(scene), initial_points={j: start[j] for j in range(len(start))},
                  angles=True)
    result = optimize(model.graph, model.initial, SolverParams(
        max_iterations=50, relative_error_tol=1e-10, absolute_error_tol=0.0, diagonal_damping=True,
        lambda_upper_bound=1e12))
    return np.array([result.values.atPoint3(model.point_keys[j]) for j in range(len(start))])


# ------------------------------------------------------------------------------------------------ the ideal system
def ideal_scene(scene: Scene) -> Scene:
    """The ideal system of section 2.1: each tracker a range-only sphere centre at its frame's origin.

    Every tracker becomes a ``spherical`` instrument with ``range = "relative"``: the distance from its
    origin ``1t_k`` (the nominal mirror centre, where the gimbal-mirror beam meets the mirror when c_k,
    a1 and e2 are zero) is ``l_k = l_m,k + l_r,k`` (eq. 10 with the mirror term l_s dropped).  Kept: the
    positions and their priors, the beam-length offsets and their priors, the range noise, the planes.
    Dropped: the mirror parameters, the angle sigmas and the rotations' priors: with c_k = 0 the rotation
    ``1R_k`` multiplies a zero vector in eq. (20)-(21) and (31) and drops out (Theorem 2), so the ideal
    calibration's unknowns are exactly Case 2's ``1t_2, 1t_3, dl_k`` (eq. 31-38) and no rotation is needed.
    """
    trackers = tuple(replace(t, model="spherical", range_kind="relative", rotation_sigma_rad=None,
                             sigma_azimuth_rad=None, sigma_zenith_rad=None, alignment={}, alignment_sigma={})
                     for t in scene.trackers)
    return Scene(trackers, scene.planes, scene.motion)


def ideal_log(log: Log) -> Log:
    """The log with its angle cells empty: the ideal system's readings are the interferometer distances only."""
    return replace(log, azimuth_rad=np.full(len(log), np.nan), zenith_rad=np.full(len(log), np.nan))


def ideal_targets(log: Log, scene: Scene, hint: np.ndarray) -> np.ndarray:
    """Eq. (2)-(5) from fixed centres: (n_points, 3), row j = point j, the root nearer ``hint`` (n_points, 3).

    The centres are the trackers' positions ``1t_k``, the distances ``l_m + l_r`` (the ideal model of
    :func:`ideal_scene`; ``scene`` may be a gimbal-mirror scene, of which only the positions and the
    beam-length offsets are used).  The two roots are mirror images through the centres' plane; the paper
    leaves the choice to "the configuration", here the root nearer ``hint`` (:func:`angle_targets` with the
    scene's uncalibrated guesses: only the side of the plane is taken from it).
    """
    rows = _reading_rows(log)
    trackers = [scene.tracker(tid) for tid in log.tracker_ids]
    if len(trackers) != 3:
        raise ValueError("the ideal trilateration needs exactly three trackers")
    centres = np.array([t.position_m for t in trackers], float)
    lengths = np.column_stack([absolute_range(log.range_m[rows[:, k]], t) for k, t in enumerate(trackers)])
    first, _ = trilaterate(np.broadcast_to(centres, (len(lengths), 3, 3)), lengths, hint=hint)
    return first


def angle_targets(log: Log, scene: Scene) -> np.ndarray:
    """(n_points, 3): each point as the mean of its trackers' single angle-and-distance targets, the scene's values.

    The ideal model's root hint and starting points: unlike eq. (2)-(5), this is well conditioned near the plane
    of the trackers (the angles place the point across it).
    """
    found = complete_points(log, scene)
    if sorted(found) != list(range(len(log.point_ids))):
        raise ValueError("every point must have a complete (angle and distance) reading")
    return np.array([found[j] for j in range(len(log.point_ids))])


def ideal_calibrate(log: Log, scene: Scene, options: CalibrationOptions):
    """Calibrate the ideal system (:func:`ideal_scene`) on the distances alone, one-shot.

    The unknowns are those of eq. (31)-(38): the non-reference translations and every beam-length offset
    (and the planes when free), the points as nuisance.  Starting points: :func:`angle_targets` with the
    gimbal-mirror scene's guesses; the paper starts stage 2 from the pre-calibration of the trackers by their
    own angles and distances (section 3.1, "the initial condition is not difficult to obtain").  The range-only
    default (:func:`lt_graph.graph.initial_points.range_points`, eq. 2-5 from the guessed centres) does not do
    here: the three trackers of Table 3 lie in the plane y = 0, the normals of planes 1 and 3 lie in it too, so
    neither the planes nor the distances choose the side of y = 0, and eq. (4) is ill conditioned near it.
    """
    start = angle_targets(log, scene)
    return calibrate(ideal_log(log), ideal_scene(scene), replace(options, procedure="one-shot",
                                                                   measurements="distance"),
                     initial_points={j: start[j] for j in range(len(start))})


def verification_targets(log: Log, scene: Scene, computation: str, hint: np.ndarray | None = None) -> np.ndarray:
    """The verification set's targets (n_points, 3) by one of :data:`VERIFICATIONS`, the scene's values held.

    ``ideal-trilateration`` takes the root nearer ``hint`` (required for it).
    """
    if computation == "trilateration":
        return trilaterated_targets(log, scene)
    if computation == "least-squares":
        return least_squares_targets(log, scene)
    if computation == "ideal-trilateration":
        if hint is None:
            raise ValueError("the ideal trilateration needs a hint for the root")
        return ideal_targets(log, scene, hint)
    raise ValueError(f"computation must be one of {VERIFICATIONS}")


def _errors(computed: np.ndarray, truth: np.ndarray, align: bool) -> np.ndarray:
    if align:  # the frame is not defined by the data: compare shapes after the best rigid motion
        rotation, translation = register_points(computed, truth)
        computed = computed @ rotation.T + translation
    return np.linalg.norm(computed - truth, axis=1)


def _stats(errors) -> dict:
    errors = np.asarray(errors, float)
    return {"max_m": float(errors.max()), "mean_m": float(errors.mean()), "min_m": float(errors.min())}


# ------------------------------------------------------------------------------------------------ parameters
def _rotation(rpy_deg) -> np.ndarray:
    return rotation_from_rpy(*np.radians(np.asarray(rpy_deg, float)))


def parameter_errors(parameters: ParameterSet, truth: ParameterSet) -> dict:
    """``|estimate - truth|`` per true parameter (rotations: the angle between them, rad; vectors: the norm).

    Summaries: ``position_um`` (largest tracker translation error), ``rotation_urad``,
    ``range_offset_um``, ``mirror_center_um`` (largest |(dc_x, dc_y)|); ``z``: per parameter with a sigma,
    ``(estimate - truth) / sigma`` per component (rotations per roll, pitch, yaw; the two-stage procedure's
    rotations and mirror parameters with stage 1's sigmas), ``z_rms`` and ``z_max`` over them all.
    """
    names = set(parameters.names())
    each, z = {}, {}
    for p in truth.parameters:
        if p.name not in names:
            continue
        value = parameters[p.name].value
        sigma = parameters[p.name].sigma
        if sigma is not None:  # error / sigma per component (rotations: roll, pitch, yaw)
            scores = (np.atleast_1d(np.asarray(value, float)) - np.atleast_1d(np.asarray(p.value, float))) \
                / np.atleast_1d(np.asarray(sigma, float))
            if np.all(np.isfinite(scores)):
                z[p.name] = scores.tolist()
        if p.name.endswith("rotation_rpy_deg"):
            relative = _rotation(value).T @ _rotation(p.value)
            each[p.name] = float(np.arccos(np.clip((np.trace(relative) - 1.0) / 2.0, -1.0, 1.0)))
        else:
            each[p.name] = float(np.linalg.norm(np.atleast_1d(np.asarray(value, float) - np.asarray(p.value, float))))
    trackers = sorted({name.split(".")[0] for name in each if not name.startswith("P")})

    def largest(suffix: str, scale: float) -> float:
        found = [v for k, v in each.items() if k.endswith(suffix)]
        return float(max(found) * scale) if found else math.nan

    centre = [math.hypot(each.get(f"{t}.alignment.mirror_center_x_m", math.nan),
                         each.get(f"{t}.alignment.mirror_center_y_m", math.nan)) for t in trackers]
    centre = [c for c in centre if math.isfinite(c)]
    scores = np.concatenate([np.asarray(v, float) for v in z.values()]) if z else np.zeros(0)
    return {"each": each, "z": z, "z_rms": float(np.sqrt(np.mean(scores ** 2))) if scores.size else math.nan,
            "z_max": float(np.abs(scores).max()) if scores.size else math.nan,
            "position_um": largest(".position_m", 1e6),
            "rotation_urad": largest(".rotation_rpy_deg", 1e6),
            "range_offset_um": largest(".range_offset_m", 1e6),
            "mirror_center_um": float(max(centre) * 1e6) if centre else math.nan}


# ------------------------------------------------------------------------------------------------ the study
def _calibration_scene(sim: Simulation, planes: str) -> Scene:
    return known_planes(sim.scene, sim.truth_parameters) if planes == "known" else sim.scene


def _plane_distance(points: np.ndarray, scene: Scene) -> np.ndarray:
    """Distance of each point from the plane through the three trackers' positions (where eq. 4 degenerates)."""
    a, b, c = (np.asarray(t.position_m, float) for t in scene.trackers[:3])
    normal = np.cross(b - a, c - a)
    return np.abs((points - a) @ (normal / np.linalg.norm(normal)))


def _hint(verification: Simulation) -> np.ndarray:
    """The ideal model's root hint: the verification targets from the angles, with the verification scene's guesses."""
    return angle_targets(verification.log, verification.scene)


def _one(method: Method, calibration: Simulation, verification: Simulation, planes: str) -> dict:
    options = CalibrationOptions(procedure=method.procedure, measurements=method.measurements, progress=False)
    scene = _calibration_scene(calibration, planes)
    start = time.perf_counter()
    if method.model == "ideal":
        result = ideal_calibrate(calibration.log, scene, options)
    else:
        result = calibrate(calibration.log, scene, options)
    seconds = time.perf_counter() - start
    truth = verification.truth.position_m  # row k = point k
    align = planes == "free"
    errors = {}
    computations = ("ideal-trilateration",) if method.model == "ideal" else GIMBAL_VERIFICATIONS
    hint = _hint(verification)
    for computation in computations:
        errors[computation] = _errors(verification_targets(verification.log, result.scene, computation, hint),
                                      truth, align)
    calibration_points = np.array([result.points[j] for j in range(len(calibration.log.point_ids))])
    observability = result.observability
    if method.model == "ideal":  # no rotation or mirror parameter in the ideal model (the scene's guesses remain)
        own = ParameterSet(tuple(p for p in result.parameters.parameters if ".alignment." not in p.name
                                 and not p.name.endswith("rotation_rpy_deg")))
        params = {**parameter_errors(own, calibration.truth_parameters), "rotation_urad": math.nan,
                  "mirror_center_um": math.nan}
    else:
        params = parameter_errors(result.parameters, calibration.truth_parameters)
    held = [p for p in result.parameters.parameters if ".alignment." in p.name or p.name.endswith("rotation_rpy_deg")]
    stage_one = parameter_errors(ParameterSet(tuple(held)), calibration.truth_parameters) \
        if method.procedure == "two-stage" and method.model != "ideal" else None
    return {
        "seed": calibration.seed, "verification_seed": verification.seed, "method": method.key,
        "points_per_plane": len(calibration.log.point_ids) // len(calibration.log.plane_ids),
        "calibration_points": len(calibration.log.point_ids), "readings": len(calibration.log),
        "verification": method.verification,
        **{f"error_{k}": v for k, v in _stats(errors[method.verification]).items()},
        "errors_m": errors[method.verification].tolist(),
        "other_verification": {c: _stats(e) for c, e in errors.items()},
        "calibration_points_error_mean_m": float(_errors(calibration_points, calibration.truth.position_m,
                                                         align).mean()),
        "condition_number": observability.condition_number if observability is not None else math.nan,
        "rank": observability.rank if observability is not None else 0,
        "n_parameters": observability.n_parameters if observability is not None else 0,
        "seconds": seconds,
        "stages": [{"name": s.name, "seconds": s.seconds, "iterations": s.iterations, "limited": s.limited}
                   for s in result.stages],
        "rms_whitened": result.parameters.rms_whitened,
        "parameter_errors": params,
        # two-stage: stage 1's rotations and mirror parameters against the truth, in units of stage 1's sigmas
        "stage_one_z_rms": stage_one["z_rms"] if stage_one else math.nan,
        "stage_one_z_max": stage_one["z_max"] if stage_one else math.nan,
        "warnings": list(result.warnings),
    }


def _floor(verification: Simulation, align: bool) -> list[dict]:
    """The verification computations with the true parameters (``align``: after the best rigid motion, as the rest)."""
    scene = calibrated_scene(verification.scene, verification.truth_parameters)
    truth = verification.truth.position_m
    near = _plane_distance(truth, scene) < NEAR_PLANE_M
    hint = _hint(verification)
    out = []
    for computation in VERIFICATIONS:
        errors = _errors(verification_targets(verification.log, scene, computation, hint), truth, align)
        out.append({"seed": verification.seed, "verification": computation, **_stats(errors),
                    "errors_m": errors.tolist(), "near_plane": near.tolist(),
                    "mean_near_plane_m": float(errors[near].mean()) if near.any() else math.nan,
                    "mean_elsewhere_m": float(errors[~near].mean()) if (~near).any() else math.nan})
    return out


def run_study(config: StudyConfig = StudyConfig(), progress: Callable[[str], None] | None = None) -> StudyResult:
    """Calibrate on every (seed, points per plane) and verify on an independent set; see the module doc."""
    say = progress or (lambda message: None)
    start = time.perf_counter()
    records, floor = [], []
    total = len(config.seeds) * len(config.points_per_plane) * len(config.methods)
    done = 0
    for seed in config.seeds:
        verification = simulate(seed=config.verification_seed_offset + seed,
                                points_per_plane=config.verification_points_per_plane)
        floor += _floor(verification, config.planes == "free")
        for n in config.points_per_plane:
            calibration = simulate(seed=seed, points_per_plane=n)
            for key in config.methods:
                record = _one(METHODS[key], calibration, verification, config.planes)
                records.append(record)
                done += 1
                say(f"[{done}/{total}] seed {seed}, {n} points per plane, {key}: {record['seconds']:.1f} s, "
                    f"condition {record['condition_number']:.3g}, verification mean "
                    f"{record['error_mean_m'] * 1e6:.1f} um ({time.perf_counter() - start:.0f} s so far)")
    notes = [f"planes {config.planes}" + (" (Table 1, held fixed: the world frame is the planes')"
                                          if config.planes == "known" else
                                          " (estimated; errors after the best rigid motion onto the truth)")]
    return StudyResult(config, records, floor, time.perf_counter() - start, notes)


# ------------------------------------------------------------------------------------------------ summaries
def _geomean(values) -> float:
    values = np.asarray([v for v in values if np.isfinite(v) and v > 0], float)
    return float(np.exp(np.mean(np.log(values)))) if len(values) else math.nan


def _max(values) -> float:
    values = [v for v in values if np.isfinite(v)]
    return float(max(values)) if values else math.nan


def _mean(values) -> float:
    values = [v for v in values if np.isfinite(v)]
    return float(np.mean(values)) if values else math.nan


def summary_rows(result: StudyResult) -> list[dict]:
    """Per (method, points per plane), pooled over seeds: verification max/mean/min, condition, time, parameters."""
    rows = []
    for key in result.config.methods:
        for n in result.config.points_per_plane:
            mine = [r for r in result.records if r["method"] == key and r["points_per_plane"] == n]
            if not mine:
                continue
            errors = np.concatenate([r["errors_m"] for r in mine])
            conditions = [r["condition_number"] for r in mine]
            other = {c: float(np.mean([r["other_verification"][c]["mean_m"] for r in mine]))
                     for c in VERIFICATIONS if c in mine[0]["other_verification"]}
            rows.append({
                "method": key, "points_per_plane": n, "calibration_points": mine[0]["calibration_points"],
                "seeds": len(mine), "verification": mine[0]["verification"], **_stats(errors),
                "mean_by_verification_m": other,
                "condition_number": _geomean(conditions), "condition_min": float(np.nanmin(conditions)),
                "condition_max": float(np.nanmax(conditions)), "n_parameters": mine[0]["n_parameters"],
                "rank_min": int(min(r["rank"] for r in mine)),
                "seconds": float(np.mean([r["seconds"] for r in mine])),
                "rms_whitened": float(np.mean([r["rms_whitened"] for r in mine])),
                "stage_one_z_rms": float(np.sqrt(_mean([r["stage_one_z_rms"] ** 2 for r in mine]))),
                "stage_one_z_max": _max([r["stage_one_z_max"] for r in mine]),
                "z_rms": float(np.sqrt(_mean([r["parameter_errors"]["z_rms"] ** 2 for r in mine]))),
                "iteration_limit_hits": int(sum(any(st["limited"] for st in r["stages"]) for r in mine)),
                "calibration_points_error_mean_m": float(np.mean([r["calibration_points_error_mean_m"] for r in mine])),
                **{k: _mean([r["parameter_errors"][k] for r in mine])
                   for k in ("position_um", "rotation_urad", "range_offset_um", "mirror_center_um")},
            })
    return rows


def floor_rows(result: StudyResult) -> list[dict]:
    rows = []
    for computation in VERIFICATIONS:
        mine = [f for f in result.floor if f["verification"] == computation]
        if not mine:
            continue
        errors = np.concatenate([f["errors_m"] for f in mine])
        near = np.concatenate([f["near_plane"] for f in mine]).astype(bool)
        rows.append({"verification": computation, **_stats(errors),
                     "mean_near_plane_m": float(errors[near].mean()) if near.any() else math.nan,
                     "mean_elsewhere_m": float(errors[~near].mean()) if (~near).any() else math.nan,
                     "near_plane_share": float(near.mean())})
    return rows


SUMMARY_KEYS = {"ideal_distance_only_mean_um": "ideal/distance",
                "angles_and_distance_mean_um": "one-shot/angles-and-distance",
                "two_stage_angles_and_distance_mean_um": "two-stage/angles-and-distance"}


def summary_json(result: StudyResult) -> dict:
    """``summary.json`` of ``scripts/zhuang_simulation.py``: the mean verification errors (um, pooled over the seeds)
    per number of points per plane, of the ideal distance-only calibration, the one-shot angle-and-distance one
    and the two-stage angle-and-distance one (NaN where a method was not run), and each method's condition number
    per number of points (geometric mean over the seeds), the lists aligned with ``points_per_plane``."""
    rows = summary_rows(result)
    sizes = list(result.config.points_per_plane)

    def column(method: str, key: str, scale: float = 1.0) -> list[float]:
        found = {r["points_per_plane"]: r[key] for r in rows if r["method"] == method}
        return [float(found[n] * scale) if n in found else math.nan for n in sizes]

    out: dict = {"points_per_plane": sizes}
    for name, method in SUMMARY_KEYS.items():
        out[name] = column(method, "mean_m", 1e6)
    out["condition_numbers"] = {method: column(method, "condition_number") for method in result.config.methods}
    return out


TABLE_HEADER = ("method", "points/plane", "cal. points", "max [um]", "mean [um]", "min [um]", "condition",
                "cond. range", "params", "time [s]", "fit RMS", "|dt| [um]", "|dl_r| [um]", "rot. [urad]",
                "cal. pts [um]")


def table_rows(result: StudyResult) -> list[list]:
    out = []
    for r in summary_rows(result):
        out.append([r["method"], r["points_per_plane"], r["calibration_points"], r["max_m"] * 1e6, r["mean_m"] * 1e6,
                    r["min_m"] * 1e6, r["condition_number"], f"{r['condition_min']:.3g}-{r['condition_max']:.3g}",
                    f"{r['rank_min']}/{r['n_parameters']}", r["seconds"], r["rms_whitened"], r["position_um"],
                    r["range_offset_um"],
                    r["rotation_urad"], r["calibration_points_error_mean_m"] * 1e6])
    return out


def format_table(result: StudyResult) -> str:
    """The summary as fixed-width text (for the script)."""
    def cell(value) -> str:
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    rows = [list(TABLE_HEADER)] + [[cell(c) for c in row] for row in table_rows(result)]
    widths = [max(len(row[k]) for row in rows) for k in range(len(TABLE_HEADER))]
    lines = ["  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(row, widths))) for row in rows]
    for f in floor_rows(result):
        lines.append(f"true parameters, {f['verification']}: max {f['max_m'] * 1e6:.4g}, mean {f['mean_m'] * 1e6:.4g}, "
                     f"min {f['min_m'] * 1e6:.4g} um")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------ figures
COLOURS = {"max_m": "tab:red", "mean_m": "tab:blue", "min_m": "tab:green"}
METHOD_COLOURS = {"ideal/distance": "tab:orange", "two-stage/distance": "tab:red", "two-stage/angles-and-distance": "tab:blue",
                  "one-shot/angles-and-distance": "tab:purple"}


def _by_method(result: StudyResult) -> dict[str, list[dict]]:
    rows = summary_rows(result)
    return {key: [r for r in rows if r["method"] == key] for key in result.config.methods}


def error_figure(result: StudyResult):
    """Fig. 7 / fig. 8 analogues: max, mean, min verification error against the number of calibration points."""
    groups = _by_method(result)
    floors = {f["verification"]: f for f in floor_rows(result)}
    panels = len(groups) + 1
    columns = 2 if panels == 4 else min(panels, 3)
    rows_ = math.ceil(panels / columns)
    fig, grid = plt.subplots(rows_, columns, figsize=(5.0 * columns, 3.8 * rows_), sharey=True, squeeze=False)
    axes = grid.ravel()
    for ax, (key, rows) in zip(axes, groups.items()):
        x = [r["calibration_points"] for r in rows]
        for stat, label in (("max_m", "max"), ("mean_m", "mean"), ("min_m", "min")):
            ax.plot(x, [r[stat] * 1e6 for r in rows], "o-", ms=3, color=COLOURS[stat], label=label)
        floor = floors.get(METHODS[key].verification)
        if floor is not None:
            ax.axhline(floor["mean_m"] * 1e6, color="k", ls="--", lw=0.8, label="mean, true parameters")
        ax.set_title(METHODS[key].label, fontsize=9)
        ax.set_xlabel("calibration points (3 planes x n)")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    for ax in grid[:, 0]:
        ax.set_ylabel("|computed - true|, verification [um]")
    axes[0].legend(fontsize=7)
    ax = axes[-1]
    for key, rows in groups.items():
        x = [r["calibration_points"] for r in rows]
        ax.fill_between(x, [r["min_m"] * 1e6 for r in rows], [r["max_m"] * 1e6 for r in rows],
                        color=METHOD_COLOURS.get(key, "grey"), alpha=0.12)
        ax.plot(x, [r["mean_m"] * 1e6 for r in rows], "o-", ms=3, color=METHOD_COLOURS.get(key, "grey"), label=key)
    ax.set_title("mean (line) and min-max (band), overlaid", fontsize=9)
    ax.set_xlabel("calibration points (3 planes x n)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle("Verification-set target error after calibration (Zhuang fig. 7 and fig. 8 analogues)", fontsize=10)
    fig.tight_layout()
    return fig


IDEAL_PANELS = (("ideal/distance", "fig. 7: distance only, ideal model"),
                ("one-shot/angles-and-distance", "fig. 8: angles and distance (one-shot)"),
                ("two-stage/angles-and-distance", "fig. 8: angles and distance (two-stage, the paper's)"))


def ideal_figure(result: StudyResult):
    """Fig. 7 against fig. 8 as the paper defines them: max, mean, min verification error against the number of
    calibration points for the ideal distance-only calibration and the angle-and-distance ones (one panel each)."""
    groups = _by_method(result)
    panels = [(key, title) for key, title in IDEAL_PANELS if groups.get(key)]
    if not panels:
        raise ValueError("the study holds none of the methods of fig. 7 / fig. 8")
    floors = {f["verification"]: f for f in floor_rows(result)}
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.8), sharey=True, squeeze=False)
    for ax, (key, title) in zip(axes[0], panels):
        rows = groups[key]
        x = [r["calibration_points"] for r in rows]
        for stat, label in (("max_m", "max"), ("mean_m", "mean"), ("min_m", "min")):
            ax.plot(x, [r[stat] * 1e6 for r in rows], "o-", ms=3, color=COLOURS[stat], label=label)
        floor = floors.get(METHODS[key].verification)
        if floor is not None:
            ax.axhline(floor["mean_m"] * 1e6, color="k", ls="--", lw=0.8,
                       label="mean, true values" + (" (mirror terms dropped)" if key == "ideal/distance" else ""))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("calibration points (3 planes x n)")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("|computed - true|, verification [um]")
    fig.suptitle("Zhuang fig. 7 (ideal distance-only) against fig. 8 (angles and distance)", fontsize=10)
    fig.tight_layout()
    return fig


def condition_figure(result: StudyResult):
    """The calibrations' condition numbers against the number of calibration points, the paper's band shaded."""
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    ax.axhspan(*PAPER_CONDITION, color="grey", alpha=0.15, label="paper: 10^3 - 10^4")
    for key, rows in _by_method(result).items():
        x = [r["calibration_points"] for r in rows]
        colour = METHOD_COLOURS.get(key, "grey")
        ax.fill_between(x, [r["condition_min"] for r in rows], [r["condition_max"] for r in rows], color=colour,
                        alpha=0.15)
        ax.plot(x, [r["condition_number"] for r in rows], "o-", ms=3, color=colour,
                label=f"{key} ({rows[0]['n_parameters']} parameters)")
    ax.set_yscale("log")
    ax.set_xlabel("calibration points (3 planes x n)")
    ax.set_ylabel("condition number")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Condition number of the calibration (geometric mean over seeds, band: min-max)", fontsize=10)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------------ the section
def _range_text(values, scale: float = 1.0, fmt: str = ".3g") -> str:
    values = [v * scale for v in values if np.isfinite(v)]
    if not values:
        return "n/a"
    low, high = min(values), max(values)
    return f"{low:{fmt}}" if f"{low:{fmt}}" == f"{high:{fmt}}" else f"{low:{fmt}} to {high:{fmt}}"


def comparison(result: StudyResult) -> dict:
    """The numbers the comparison with the paper rests on (ratios: distance-only error / the other's)."""
    groups = _by_method(result)
    out: dict = {}

    def ratios(other: str) -> None:
        distance, rows = groups.get("two-stage/distance"), groups.get(other)
        if distance and rows:
            pairs = [(d, a) for d in distance for a in rows if d["points_per_plane"] == a["points_per_plane"]]
            prefix = "" if other == "two-stage/angles-and-distance" else "one_shot_"
            out[f"{prefix}mean_ratio"] = [d["mean_m"] / a["mean_m"] for d, a in pairs]
            out[f"{prefix}max_ratio"] = [d["max_m"] / a["max_m"] for d, a in pairs]
            out[f"{prefix}points_per_plane"] = [d["points_per_plane"] for d, _ in pairs]

    ratios("two-stage/angles-and-distance")
    ratios("one-shot/angles-and-distance")
    ideal = groups.get("ideal/distance")
    for other, prefix in (("one-shot/angles-and-distance", "ideal_"), ("two-stage/angles-and-distance",
                                                                        "ideal_two_stage_")):
        rows = groups.get(other)
        if ideal and rows:
            pairs = [(d, a) for d in ideal for a in rows if d["points_per_plane"] == a["points_per_plane"]]
            out[f"{prefix}mean_ratio"] = [d["mean_m"] / a["mean_m"] for d, a in pairs]
            out[f"{prefix}max_ratio"] = [d["max_m"] / a["max_m"] for d, a in pairs]
            out[f"{prefix}points_per_plane"] = [d["points_per_plane"] for d, _ in pairs]
            out[f"{prefix}mean_ratio_geomean"] = _geomean(out[f"{prefix}mean_ratio"])
    for key, rows in groups.items():
        out[key] = {"condition": [r["condition_number"] for r in rows],
                    "in_paper_band": [PAPER_CONDITION[0] <= r["condition_number"] <= PAPER_CONDITION[1] for r in rows],
                    "mean_first_m": rows[0]["mean_m"], "mean_last_m": rows[-1]["mean_m"],
                    "rms_whitened": [r["rms_whitened"] for r in rows],
                    "rotation_urad": [r["rotation_urad"] for r in rows],
                    "stage_one_z_rms": [r["stage_one_z_rms"] for r in rows],
                    "stage_one_z_max": [r["stage_one_z_max"] for r in rows],
                    "iteration_limit_hits": sum(r["iteration_limit_hits"] for r in rows)}
    return out


def zhuang_section(report: Report, result: StudyResult,
                   title: str = "Multi-beam self-calibration (Zhuang section 4.1, fig. 7 and 8)") -> dict:
    """Add the study's section to ``report``: figures, tables, the comparison with the paper; returns its numbers."""
    config = result.config
    numbers = comparison(result)
    floors = {f["verification"]: f for f in floor_rows(result)}
    s = report.section(title)
    s.text(
        f"Three gimbal-mirror trackers (Zhuang Tables 2 and 3) calibrated on three planes (Table 1) from "
        f"{', '.join(str(n) for n in config.points_per_plane)} points per plane (x axis: the number of calibration "
        f"points, 3 planes x n, each read by the three trackers), {len(config.seeds)} seed(s) "
        f"({', '.join(str(s) for s in config.seeds)}). "
        + ("The planes are known (Table 1, held fixed: the paper's first strategy), so the world frame is the planes' "
           "and computed targets are compared with the true ones directly. " if config.planes == "known" else
           "The planes are estimated (the paper's second strategy); the absolute frame is then only weakly "
           "determined, so the verification targets are compared after the best rigid motion onto the true ones. ")
        + f"Each calibration is verified on an independent set ({config.verification_points_per_plane} points per "
        f"plane, seed {config.verification_seed_offset} + s) whose targets are computed from their readings alone with "
        "the calibrated values held fixed and no plane constraint: after the ideal calibration by eq. (2)-(5) from its "
        "fixed centres and the distances alone (the angles choose only the root), after a distance-only calibration "
        "with the mirror model by the trilateration of eq. (2)-(5) (the angles only place the beam on the mirror and "
        "choose the root of eq. 4), "
        "after an angle-and-distance calibration by the per-point least squares of the three trackers' full readings. "
        f"Errors are |computed - true| pooled over the seeds. The whole study took {result.seconds:.0f} s.")
    if numbers.get("ideal_mean_ratio"):
        s.figure(ideal_figure(result),
                 "Zhuang fig. 7 against fig. 8: max, mean and min verification error against the number of calibration "
                 "points, log scale, for the ideal distance-only calibration (fixed sphere centres, distances only) "
                 "and the angle-and-distance calibrations. Dashed: the same verification computation with the true "
                 "values (for the ideal model: the true positions and offsets with the mirror terms dropped).")
        s.text(_ideal_text(result, numbers, floors))
    s.figure(error_figure(result),
             "Max, mean and min verification error against the number of calibration points, log scale. Dashed: the "
             "mean error of the same verification computation with the true parameters (the reading noise alone).")
    s.figure(condition_figure(result),
             "Condition number of each calibration: of the column-scaled, whitened measurement Jacobian with the "
             "points eliminated, at the solution (two-stage: stage 2's translations and beam-length offsets). Shaded "
             "grey: the paper's 10^3 to 10^4.")
    s.table(TABLE_HEADER, table_rows(result),
            "Verification error (pooled over seeds), condition number (geometric mean, range), identified/total "
            "parameters, calibration time, whitened residual RMS of the (final-stage) fit (about 1 or below when the "
            "model fits the noise), and the largest parameter errors against the truth (tracker translation |dt|, "
            "beam-length offset |dl_r|, rotation), means over seeds; 'cal. pts': mean error of the calibration set's "
            "own points as the calibration estimated them (with the plane constraints).")
    largest = max(config.points_per_plane)
    rows = [[key, *(r["mean_by_verification_m"].get(c, math.nan) * 1e6 for c in VERIFICATIONS)]
            for key in config.methods for r in summary_rows(result)
            if r["method"] == key and r["points_per_plane"] == largest]
    rows.append(["true parameters", *(floors[c]["mean_m"] * 1e6 if c in floors else math.nan for c in VERIFICATIONS)])
    s.table(("calibration", "trilateration, eq. 2-5 [um]", "least squares, angles and distances [um]",
             "ideal trilateration, fixed centres [um]"), rows,
            f"Mean verification error at {largest} points per plane by each computation of the targets that applies "
            "to the calibration (nan: not applicable; the ideal model has no mirror parameters): the calibration's "
            "part and the computation's part of the difference between fig. 7 and fig. 8. 'true parameters': the "
            "truth's poses, offsets and mirror parameters; in the ideal column the true positions and offsets with "
            "the mirror terms dropped, i.e. what ignoring the mirror-centre offsets costs when nothing is calibrated.")
    s.text(_comparison_text(result, numbers, floors))
    return numbers


def _verdict(ratios) -> str:
    spread = _range_text(ratios, fmt=".2g")
    if min(ratios) >= 10:
        return f"smaller by an order of magnitude or more (ratio {spread}): the paper's order of magnitude holds"
    if min(ratios) > 1:
        return (f"smaller by a factor of {spread} only: the paper's order of magnitude does not hold" if max(ratios) < 10
                else f"smaller by a factor of {spread}: an order of magnitude at some sizes only")
    if max(ratios) <= 1:
        return f"not smaller (ratio {spread}): the paper's order of magnitude does not hold"
    return f"not reliably smaller (ratio {spread}): the paper's order of magnitude does not hold"


def _ideal_text(result: StudyResult, numbers: dict, floors: dict) -> str:
    """The paper's comparison as it defines it: the ideal distance-only model (fig. 7) against angles and distance."""
    ratio = numbers.get("ideal_mean_ratio")
    if not ratio:
        return ""
    rows = {r["method"]: r for r in summary_rows(result) if r["points_per_plane"] == max(result.config.points_per_plane)}
    parts = [(
        "Fig. 7 against fig. 8 as the paper defines them. Section 2: \"using only distance measurements in computing "
        "the coordinate measurements can be accurate only when the laser tracking system is ideal\". The ideal "
        "distance-only calibration (ideal/distance) holds every sphere centre at its tracker's origin (no mirror-centre "
        "offset, no dependence on the angles: eq. 20-21 with c_k = 0, so the rotations drop out), reads l = l_m + l_r "
        "(eq. 10 without l_s) and calibrates the translations 1t_2, 1t_3 and the beam-length offsets (eq. 31-38) from "
        "the distances alone, one-shot; its verification targets are the trilateration of eq. (2)-(5) from the fixed "
        "centres (the angles choose only the root). "
        f"The mean verification error of the angle-and-distance calibration (one-shot, every parameter) is "
        f"{_verdict(ratio)} (mean-error ratio ideal / angles-and-distance per number of points per plane "
        f"{', '.join(f'{n}: {x:.2g}' for n, x in zip(numbers['ideal_points_per_plane'], ratio))}; geometric mean "
        f"{numbers['ideal_mean_ratio_geomean']:.2g}; max-error ratio {_range_text(numbers['ideal_max_ratio'], fmt='.2g')}).")]
    two = numbers.get("ideal_two_stage_mean_ratio")
    if two:
        parts.append(f"Against the paper's own two-stage angle-and-distance calibration the ratio is "
                     f"{_range_text(two, fmt='.2g')} (geometric mean {numbers['ideal_two_stage_mean_ratio_geomean']:.2g}).")
    ideal_floor = floors.get("ideal-trilateration")
    ideal, angles = rows.get("ideal/distance"), rows.get("one-shot/angles-and-distance")
    if ideal_floor and ideal and angles:
        parts.append(
            "Why: ignoring the mirror terms costs the ideal model, at the true positions and offsets, a mean error "
            f"of {ideal_floor['mean_m'] * 1e6:.3g} um (max {ideal_floor['max_m'] * 1e6:.3g} um; the Table 2 mirror "
            "offsets of 0.1 mm move the incidence point by a few tenths of a mm and change l_s smoothly over the "
            "patch); the calibration absorbs most of that smooth part into the translations and beam-length offsets, "
            f"leaving {ideal['mean_m'] * 1e6:.3g} um at {ideal['points_per_plane']} points per plane. The "
            f"angle-and-distance calibration gets {angles['mean_m'] * 1e6:.3g} um there, but not far below: its "
            "mirror-centre offsets are hardly identified by the plane constraints (largest error "
            f"{angles['mirror_center_um']:.3g} um against the true offset's "
            f"{math.hypot(multibeam.TRUE_ALIGNMENT['mirror_center_x_m'], multibeam.TRUE_ALIGNMENT['mirror_center_y_m']) * 1e6:.3g}"
            " um), so the "
            "angles predict the incidence points only partly, and the verification itself leaves "
            f"{floors['least-squares']['mean_m'] * 1e6:.3g} um with the true parameters. An order of magnitude "
            "would presumably need mirror offsets whose effect the translations and offsets cannot absorb (larger, "
            "or targets over a wider range of joint angles) or mirror parameters identified much better than "
            "here; that is not tested here.")
    return " ".join(parts)


def _comparison_text(result: StudyResult, numbers: dict, floors: dict) -> str:
    parts = []
    ratio = numbers.get("mean_ratio")
    if ratio:
        low, high = min(ratio), max(ratio)
        spread = _range_text(ratio, fmt=".2g")
        if low >= 10:
            verdict = f"smaller by an order of magnitude or more (ratio {spread}), as the paper states"
        elif low > 1:
            verdict = f"smaller by a factor of {spread} only, not the order of magnitude the paper reports"
        elif high <= 1:
            verdict = f"not smaller: the ratio is {spread}"
        else:
            larger = [n for n, x in zip(numbers["points_per_plane"], ratio) if x <= 1]
            verdict = (f"not reliably smaller: the ratio is {spread}, at or below 1 at "
                       f"{', '.join(str(n) for n in larger)} points per plane")
        parts.append("The project's earlier distance-only calibration (two-stage/distance: stage 2 from the distances "
                     "only, but the angles still place the beam on the mirror with stage 1's mirror parameters, so not "
                     "the paper's ideal model) against the two-stage angle-and-distance one, both by the two-stage "
                     "procedure: the mean verification error after the angle-and-distance calibration is "
                     f"{verdict} (ratio: distance-only error / angle-and-distance error); the ratio of the max errors "
                     f"is {_range_text(numbers.get('max_ratio', []), fmt='.2g')}.")
    angles, one = numbers.get("two-stage/angles-and-distance"), numbers.get("one-shot/angles-and-distance")
    if angles:
        text = (f"The two-stage angle-and-distance fits leave a whitened residual RMS of "
                f"{_range_text(angles['rms_whitened'], fmt='.2g')} (mean over seeds per number of points)")
        if one:
            text += f", the one-shot fits {_range_text(one['rms_whitened'], fmt='.2g')}"
        parts.append(text + ": stage 2 holds stage 1's rotations and mirror parameters, identified by each tracker "
                     f"alone (largest rotation errors {_range_text(angles['rotation_urad'], fmt='.0f')} urad against "
                     f"{ANGLE_SIGMA_RAD * 1e6:.0f} urad of angle noise). That is not a failed stage 1: stage 1 fits its "
                     "own readings to the noise, and its errors are those its own sigmas allow (error / sigma over the "
                     f"rotations and mirror parameters: RMS {_range_text(angles['stage_one_z_rms'], fmt='.2g')}, "
                     f"largest {_range_text(angles['stage_one_z_max'], fmt='.2g')}; docs/zhuang.md holds an independent "
                     "solve of it): one tracker alone sees its rotation and beam only through the planarity of its own "
                     "points, to about a mrad. With those values held, stage 2's angles cannot be fitted and bias the "
                     "translations and beam-length offsets fitted to them, most with few points. The distance-only "
                     "stage 2 is nearly blind to those rotations (they act through the 0.1 mm mirror offset only, "
                     "Theorem 2).")
    one_shot = numbers.get("one_shot_mean_ratio")
    if one_shot:
        size = ("an order of magnitude or more" if min(one_shot) >= 10 else
                "less than an order of magnitude" if max(one_shot) < 10 else "up to an order of magnitude")
        parts.append("Estimating every parameter in one graph from the angles and distances (one-shot, beyond the "
                     f"paper) gives a mean error {_range_text(one_shot, fmt='.2g')} times below the distance-only "
                     f"two-stage calibration's (max: {_range_text(numbers['one_shot_max_ratio'], fmt='.2g')} times): "
                     f"{size}.")
    trilateration, least_squares = floors.get("trilateration"), floors.get("least-squares")
    if trilateration and least_squares:
        parts.append(
            "Part of the difference is not the calibration's: with the true parameters the trilateration of eq. "
            f"(2)-(5) leaves a mean error of {trilateration['mean_m'] * 1e6:.3g} um (max "
            f"{trilateration['max_m'] * 1e6:.3g} um), the least squares of all readings "
            f"{least_squares['mean_m'] * 1e6:.3g} um (max {least_squares['max_m'] * 1e6:.3g} um). The three trackers "
            "of Table 3 all sit at y = 0, so the plane through them is y = 0 and the targets straddle it; near that "
            "plane r_z of eq. (4) is ill-conditioned and the distance-only targets err across it: trilateration mean "
            f"{trilateration['mean_near_plane_m'] * 1e6:.3g} um for the "
            f"{trilateration['near_plane_share'] * 100:.0f} % of targets within {NEAR_PLANE_M * 1e3:.0f} mm of it, "
            f"{trilateration['mean_elsewhere_m'] * 1e6:.3g} um elsewhere.")
    band = []
    for key in result.config.methods:
        info = numbers.get(key)
        if info:
            inside = sum(info["in_paper_band"])
            band.append(f"{key} {_range_text(info['condition'])} ({inside} of {len(info['condition'])} sizes inside)")
    if band:
        parts.append("Condition numbers (paper: between 10^3 and 10^4 for both calibrations): " + "; ".join(band) + ". "
                     "The paper does not say how its Jacobian is scaled; here the columns are scaled to unit norm and "
                     "the points eliminated, so only the order of magnitude is comparable.")
    trend = [f"{key} {numbers[key]['mean_first_m'] * 1e6:.3g} -> {numbers[key]['mean_last_m'] * 1e6:.3g} um"
             for key in result.config.methods if key in numbers]
    if trend:
        parts.append(f"Mean error from the fewest to the most points ({min(result.config.points_per_plane)} -> "
                     f"{max(result.config.points_per_plane)} per plane): " + "; ".join(trend) + ".")
    hits = {key: numbers[key]["iteration_limit_hits"] for key in result.config.methods
            if key in numbers and numbers[key]["iteration_limit_hits"]}
    if hits:
        parts.append("Some stages stopped at the iteration limit of CalibrationOptions.max_iterations (the cost still "
                     "decreasing slowly): " + ", ".join(f"{k} {v} calibrations" for k, v in
                                                                            hits.items()) + ".")
    return " ".join(parts)


def zhuang_demo_section(report: Report, config: StudyConfig = DEMO_CONFIG,
                        progress: Callable[[str], None] | None = None) -> dict:
    """The reduced study (:data:`DEMO_CONFIG`: 6, 12, 20 points per plane, one seed) added to ``report``."""
    result = run_study(config, progress)
    numbers = zhuang_section(report, result)
    numbers["result"] = result
    return numbers

"""Build the factor graph of a log and its scene: states, points, instrument unknowns, factors, priors.

Issue [5/8], "the graph".  From a validated :class:`~lt_graph.io.log.Log` and
:class:`~lt_graph.io.scene.Scene`:

* **Epochs**: one state per distinct time stamp of the kinematic rows (several
  trackers' readings at different times each get their own epoch), in the common
  10-state layout of :mod:`factors.switching`; the state at an epoch is the target
  at that stamp, and a reading with latency L sees it at ``stamp - L`` (Ulrich
  eq. 20, 31, the 4D part of the path).
* **Points**: one ``Point3`` per static point id.
* **Unknowns** as the scene declares them (a ``*_sigma`` makes a prior; a missing one
  holds the quantity fixed): each tracker's pose (the reference tracker's held at
  the world frame), latency, range offset (relative trackers), Leica alignment or
  gimbal-mirror parameters; planes.
* **Factors**: one reading factor per row (spherical / Leica-style:
  :func:`factors.spherical.spherical_factor`; gimbal-mirror:
  :func:`factors.distance_sphere.gimbal_reading_factor`, or the distance sphere when
  the angles are empty), a motion factor per interval by its mode
  (:func:`factors.switching.interval_factor`), point-on-plane factors for rows with a
  plane, priors from the scene, a weak prior on the first state.

:class:`ModelGraph` keeps what is needed to read the solution back by name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from factors.distance_sphere import distance_sphere_factor, gimbal_reading_factor, gimbal_reading_noise
from factors.plane import plane_from_scene, plane_prior_factor, point_on_plane_factor
from factors.spherical import spherical_factor
from factors.switching import DIMENSION, interval_factor, modes_with_switches

from ..errors import InputError
from ..io.log import Log
from ..io.scene import Scene, TrackerSpec
from ..models import gimbal_mirror, leica_mirror
from ..models.readings import TrackerPose
from . import keys as K

STATE_MODEL = "ct"  # the common 10-state layout of factors.switching
FIXED_SIGMA = 1e-9  # prior sigma of a component the scene holds fixed inside an estimated vector or pose


@dataclass(frozen=True)
class MotionSettings:
    """Noise of the switching motion model (see :mod:`factors.switching`)."""

    psd: dict
    turn_rate_psd: float = 25.0
    sigma_idle: float = 1.0
    sigma_switch: float = 5.0
    sigma_turn_switch: float = 10.0


@dataclass(frozen=True)
class Unknown:
    """An estimated quantity of the scene: its name stem (``T2``, ``P1``), kind and key."""

    owner: str  # tracker or plane id
    kind: str  # "pose" | "latency" | "range_offset" | "alignment" | "mirror" | "plane"
    key: int
    names: tuple[str, ...] = ()  # for alignment / mirror: the estimated parameter names, in vector order
    all_names: tuple[str, ...] = ()  # for alignment / mirror: every component of the vector


@dataclass
class ModelGraph:
    graph: gtsam.NonlinearFactorGraph
    initial: gtsam.Values
    epoch_times: np.ndarray
    epoch_keys: list[int]
    interval_modes: list[str]  # the mode of each interval k -> k+1 (before switch marking)
    point_keys: dict[int, int]
    unknowns: list[Unknown]
    reading_factors: np.ndarray  # indices in graph
    reading_rows: np.ndarray  # log row of each reading factor
    motion_factors: np.ndarray  # indices in graph, one per interval
    prior_factors: np.ndarray

    @property
    def parameter_keys(self) -> list[int]:
        return [u.key for u in self.unknowns]


def robust_noise(noise: gtsam.noiseModel.Base, robust: str | None, k: float | None):
    if robust is None:
        return noise
    if robust == "huber":
        estimator = gtsam.noiseModel.mEstimator.Huber.Create(1.345 if k is None else k)
    elif robust == "cauchy":
        estimator = gtsam.noiseModel.mEstimator.Cauchy.Create(2.3849 if k is None else k)
    else:
        raise ValueError(f"unknown robust loss {robust!r}")
    return gtsam.noiseModel.Robust.Create(estimator, noise)


def scene_pose(tracker: TrackerSpec) -> gtsam.Pose3:
    """The scene's world-from-tracker pose as a ``gtsam.Pose3``."""
    pose = TrackerPose.of(tracker)
    return gtsam.Pose3(gtsam.Rot3(pose.rotation), pose.position)


def _vector_prior(values: np.ndarray, names: Sequence[str], sigmas: dict) -> tuple[np.ndarray, tuple[str, ...]]:
    sigma = np.array([sigmas.get(name, FIXED_SIGMA) for name in names])
    return sigma, tuple(name for name in names if name in sigmas)


def epochs_of(log: Log, gap_epoch_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distinct stamps of the kinematic rows and each kinematic row's epoch index.

    With ``gap_epoch_s``, an interval between stamps longer than that gets epochs without
    readings, equally spaced at most ``gap_epoch_s`` apart (see :func:`fill_gaps`).
    """
    rows = np.flatnonzero(log.kinematic)
    stamps, inverse = np.unique(log.time_s[rows], return_inverse=True)
    epoch = np.full(len(log), -1, np.int64)
    times = stamps if gap_epoch_s is None else fill_gaps(stamps, gap_epoch_s)
    epoch[rows] = inverse if len(times) == len(stamps) else np.searchsorted(times, stamps)[inverse]
    return times, epoch


def fill_gaps(stamps: np.ndarray, gap_epoch_s: float) -> np.ndarray:
    """``stamps`` (sorted, distinct) plus equally spaced epochs in every interval longer than ``gap_epoch_s``.

    An interval ``dt`` is cut into ``ceil(dt / gap_epoch_s)`` equal pieces: a beam break
    (issue [8/8]) then has states, and marginal sigmas, through it, bridged by the motion
    model alone.
    """
    if not gap_epoch_s > 0:
        raise ValueError(f"gap_epoch_s must be positive, got {gap_epoch_s}")
    stamps = np.asarray(stamps, float)
    if len(stamps) < 2:
        return stamps
    dt = np.diff(stamps)
    pieces = np.maximum(1, np.ceil(dt / gap_epoch_s * (1 - 1e-9))).astype(np.int64)
    if (pieces == 1).all():
        return stamps
    start = np.repeat(stamps[:-1], pieces)
    fraction = (np.arange(int(pieces.sum())) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / np.repeat(pieces, pieces)
    return np.append(start + fraction * np.repeat(dt, pieces), stamps[-1])


def build(log: Log, scene: Scene, initial_states: np.ndarray | None, interval_modes: Sequence[str] | None,
          motion: MotionSettings | None, initial_points: dict[int, np.ndarray] | None = None,
          robust: str | None = None, robust_k: float | None = None,
          initial_state_sigmas: np.ndarray | None = None, angles: bool = True,
          gap_epoch_s: float | None = None, noise_values: gtsam.Values | None = None) -> ModelGraph:
    """The whole graph; ``initial_states`` (n_epochs, 10) and ``interval_modes`` (n_epochs - 1) for kinematic logs.

    ``angles=False``: distance-only readings (Zhuang section 3.2): the angles are no measurements;
    a gimbal-mirror tracker's angles still place the beam on its mirror (the distance sphere, eq. 21).
    ``gap_epoch_s``: epochs without readings inside longer intervals (:func:`epochs_of`); ``initial_states``
    then has one row per epoch of ``epochs_of(log, gap_epoch_s)``.
    ``noise_values``: estimated mirror parameters and beam-length offsets (a solution of this graph) at which
    the gimbal-mirror readings' noise ``J S J^T`` is evaluated, instead of the scene's guesses (the priors stay
    the scene's).
    """
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    unknowns: list[Unknown] = []
    priors: list[int] = []

    def add_prior(factor) -> None:
        priors.append(graph.size())
        graph.add(factor)

    # ---------------------------------------------------------------- trackers
    tracker_setup = []
    for i, tracker in enumerate(scene.trackers):
        pose0 = scene_pose(tracker)
        if tracker.reference or (tracker.position_sigma_m is None and tracker.rotation_sigma_rad is None):
            pose_key = pose0  # held fixed: the factors take the pose itself, no variable
        else:
            pose_key = K.pose(i)
            values.insert(pose_key, pose0)
            rotation_sigma = tracker.rotation_sigma_rad if tracker.rotation_sigma_rad is not None else FIXED_SIGMA
            position_sigma = tracker.position_sigma_m if tracker.position_sigma_m is not None else FIXED_SIGMA
            add_prior(gtsam.PriorFactorPose3(pose_key, pose0, gtsam.noiseModel.Diagonal.Sigmas(
                np.array([rotation_sigma] * 3 + [position_sigma] * 3))))
            unknowns.append(Unknown(tracker.id, "pose", pose_key))
        setup = {"pose": pose_key, "latency_key": None, "latency": tracker.latency_s, "offset_key": None,
                 "offset": tracker.range_offset_m, "alignment_key": None, "alignment": None, "mirror_key": None,
                 "mirror": None}
        if tracker.latency_sigma_s is not None:
            setup["latency_key"] = K.latency(i)
            values.insert(K.latency(i), float(tracker.latency_s))
            add_prior(gtsam.PriorFactorDouble(K.latency(i), float(tracker.latency_s),
                                              gtsam.noiseModel.Isotropic.Sigma(1, tracker.latency_sigma_s)))
            unknowns.append(Unknown(tracker.id, "latency", K.latency(i)))
        if tracker.range_kind == "relative" and tracker.range_offset_sigma_m is not None:
            setup["offset_key"] = K.offset(i)
            values.insert(K.offset(i), float(tracker.range_offset_m))
            add_prior(gtsam.PriorFactorDouble(K.offset(i), float(tracker.range_offset_m),
                                              gtsam.noiseModel.Isotropic.Sigma(1, tracker.range_offset_sigma_m)))
            unknowns.append(Unknown(tracker.id, "range_offset", K.offset(i)))
        vector_models = {"leica-mirror": ("alignment", K.alignment(i), leica_mirror.parameter_vector,
                                          leica_mirror.PARAMETER_NAMES),
                         "gimbal-mirror": ("mirror", K.mirror(i), gimbal_mirror.params_from_dict,
                                           gimbal_mirror.PARAMETER_NAMES)}
        if tracker.model in vector_models:
            kind, key, to_vector, all_names = vector_models[tracker.model]
            vector = to_vector(tracker.alignment)
            setup[kind] = vector
            if tracker.alignment_sigma:
                sigma, names = _vector_prior(vector, all_names, tracker.alignment_sigma)
                setup[f"{kind}_key"] = key
                values.insert(key, vector)
                add_prior(gtsam.PriorFactorVector(key, vector, gtsam.noiseModel.Diagonal.Sigmas(sigma)))
                unknowns.append(Unknown(tracker.id, kind, key, names, all_names))
        if noise_values is not None and tracker.model == "gimbal-mirror":  # the reading noise at an estimate
            for name, key in (("offset", setup["offset_key"]), ("mirror", setup["mirror_key"])):
                if key is not None and noise_values.exists(key):
                    setup[name] = noise_values.atDouble(key) if name == "offset" else noise_values.atVector(key)
        tracker_setup.append(setup)

    # ---------------------------------------------------------------- planes
    plane_setup = []
    for j, plane in enumerate(scene.planes):
        estimated = plane.normal_sigma_rad is not None or plane.offset_sigma_m is not None
        if estimated:
            key = K.plane(j)
            values.insert(key, plane_from_scene(plane.normal, plane.offset_m))
            add_prior(plane_prior_factor(key, plane.normal, plane.offset_m, plane.normal_sigma_rad or FIXED_SIGMA,
                                         plane.offset_sigma_m or FIXED_SIGMA))
            unknowns.append(Unknown(plane.id, "plane", key))
            plane_setup.append(key)
        else:
            plane_setup.append(None)

    # ---------------------------------------------------------------- epochs and motion
    times, epoch = epochs_of(log, gap_epoch_s)
    epoch_keys = [K.state(k) for k in range(len(times))]
    motion_indices: list[int] = []
    modes = list(interval_modes or [])
    if len(times):
        if initial_states is None or motion is None:
            raise ValueError("a kinematic log needs initial states and motion settings")
        for k, key in enumerate(epoch_keys):
            values.insert(key, np.asarray(initial_states[k], float))
        sigma0 = initial_state_sigmas if initial_state_sigmas is not None else first_state_sigmas()
        add_prior(gtsam.PriorFactorVector(epoch_keys[0], np.asarray(initial_states[0], float),
                                          gtsam.noiseModel.Diagonal.Sigmas(sigma0)))
        if len(modes) != len(times) - 1:
            raise ValueError("one mode per interval")
        for k, mode in enumerate(modes_with_switches(modes)):
            motion_indices.append(graph.size())
            graph.add(interval_factor(mode, epoch_keys[k], epoch_keys[k + 1], times[k + 1] - times[k], motion.psd,
                                      turn_rate_psd=motion.turn_rate_psd, sigma_idle=motion.sigma_idle,
                                      sigma_switch=motion.sigma_switch, sigma_turn_switch=motion.sigma_turn_switch))

    # ---------------------------------------------------------------- points
    point_keys: dict[int, int] = {}
    for j in np.unique(log.point[log.point >= 0]):
        key = K.point(int(j))
        point_keys[int(j)] = key
        guess = None if initial_points is None else initial_points.get(int(j))
        values.insert(key, np.zeros(3) if guess is None else np.asarray(guess, float))

    # ---------------------------------------------------------------- readings
    reading_indices, reading_rows = [], []
    ranges, azimuths, zeniths = log.range_m.tolist(), log.azimuth_rad.tolist(), log.zenith_rad.tolist()
    tracker_of, point_of, epoch_of, face_of = log.tracker.tolist(), log.point.tolist(), epoch.tolist(), log.face.tolist()
    trackers = [scene.tracker(tid) for tid in log.tracker_ids]
    setups = [tracker_setup[scene.tracker_ids.index(tid)] for tid in log.tracker_ids]
    for row in range(len(log)):
        tracker, setup = trackers[tracker_of[row]], setups[tracker_of[row]]
        if point_of[row] >= 0:
            target_key, model = point_keys[point_of[row]], None
        else:
            target_key, model = epoch_keys[epoch_of[row]], STATE_MODEL
        r, h, v = ranges[row], azimuths[row], zeniths[row]
        if tracker.model == "gimbal-mirror":
            if math.isnan(h) or math.isnan(v):  # eq. (21): the joint angles place the beam on the mirror
                raise InputError(log.source or "log", f"tracker {tracker.id} is a gimbal-mirror tracker: its readings "
                                 "need both joint angles (they place the beam on the mirror, Zhuang eq. 21); use "
                                 "--measurements distance to leave them out of the fit",
                                 int(log.line[row]) if log.line is not None else None)
        factor = reading_factor(tracker, setup, target_key, model, r, h, v, face_of[row], robust, robust_k, angles)
        reading_indices.append(graph.size())
        reading_rows.append(row)
        graph.add(factor)

    # ---------------------------------------------------------------- planes' points
    for j in np.unique(log.point[(log.point >= 0) & (log.plane >= 0)]):
        plane_index = int(log.plane[np.flatnonzero(log.point == j)[0]])
        plane = scene.plane(log.plane_ids[plane_index])
        key = plane_setup[scene.plane_ids.index(plane.id)]
        if key is None:
            factor = point_on_plane_factor(point_keys[int(j)], normal=plane.normal, offset_m=plane.offset_m,
                                           roughness_m=plane.roughness_m)
        else:
            factor = point_on_plane_factor(point_keys[int(j)], plane_key=key, roughness_m=plane.roughness_m)
        graph.add(factor)

    return ModelGraph(graph, values, times, epoch_keys, modes, point_keys, unknowns, np.array(reading_indices, int),
                      np.array(reading_rows, int), np.array(motion_indices, int), np.array(priors, int))


def reading_factor(tracker: TrackerSpec, setup: dict, target_key: int, state_model: str | None, r: float, h: float,
                   v: float, face: int, robust: str | None = None, robust_k: float | None = None, angles: bool = True,
                   noise: gtsam.noiseModel.Base | None = None):
    """The factor of one reading row on a state (``state_model``) or a static point (None).

    ``setup``: the tracker's keys or fixed values as :func:`build` lays them out (pose, latency, offset,
    alignment, mirror).  ``noise``: the spherical reading's noise model when the caller keeps one per
    pattern of present components (the replay does); by default made from the tracker's sigmas.
    """
    if tracker.model == "gimbal-mirror":
        return _gimbal_factor(tracker, setup, target_key, state_model, r, h, v, robust, robust_k, angles)
    if not angles:
        h = v = math.nan
    present = [not math.isnan(c) for c in (r, h, v)]
    if noise is None and robust is not None:
        sigmas = tracker.measurement_sigmas[np.asarray(present)]
        noise = robust_noise(gtsam.noiseModel.Diagonal.Sigmas(sigmas), robust, robust_k)
    return spherical_factor(
        setup["pose"], target_key, range_m=r, azimuth_rad=h, zenith_rad=v,
        sigmas=None if noise is not None else tracker.measurement_sigmas, noise=noise, state_model=state_model,
        latency_key=setup["latency_key"] if state_model else None, latency_s=setup["latency"] if state_model else 0.0,
        range_offset_key=setup["offset_key"] if present[0] else None,
        range_offset_m=setup["offset"] if tracker.range_kind == "relative" else 0.0,
        alignment_key=setup["alignment_key"], alignment=None if setup["alignment_key"] else setup["alignment"],
        face=face)


def with_modes(model: ModelGraph, interval_modes: Sequence[str], motion: MotionSettings) -> ModelGraph:
    """The same graph with its motion factors for new interval modes (the reading factors and priors reused).

    Building the reading factors again is most of :func:`build`'s time (11 s at 100,000 readings); a mode
    re-estimation changes only the motion factors.  Factor indices stay as they were.
    """
    modes = list(interval_modes)
    if len(modes) != len(model.epoch_keys) - 1:
        raise ValueError("one mode per interval")
    replaced = dict(zip(model.motion_factors.tolist(), range(len(modes))))
    marked = modes_with_switches(modes)
    times, keys = model.epoch_times, model.epoch_keys
    graph = gtsam.NonlinearFactorGraph()
    for i in range(model.graph.size()):
        k = replaced.get(i)
        if k is None:
            graph.add(model.graph.at(i))
        else:
            graph.add(interval_factor(marked[k], keys[k], keys[k + 1], times[k + 1] - times[k], motion.psd,
                                      turn_rate_psd=motion.turn_rate_psd, sigma_idle=motion.sigma_idle,
                                      sigma_switch=motion.sigma_switch, sigma_turn_switch=motion.sigma_turn_switch))
    return ModelGraph(graph, model.initial, model.epoch_times, model.epoch_keys, modes, model.point_keys,
                      model.unknowns, model.reading_factors, model.reading_rows, model.motion_factors,
                      model.prior_factors)


def _gimbal_factor(tracker, setup, target_key, model, r, h, v, robust, robust_k, angles=True):
    offset_key = setup["offset_key"]
    if not angles:
        noise = gtsam.noiseModel.Isotropic.Sigma(1, tracker.sigma_range_m)
        return distance_sphere_factor(setup["pose"], target_key, r, h, v, noise=robust_noise(noise, robust, robust_k),
                                      offset_key=offset_key, beam_length_offset_m=setup["offset"],
                                      mirror_key=setup["mirror_key"],
                                      mirror_params=None if setup["mirror_key"] else setup["mirror"],
                                      state_model=model)
    noise = gimbal_reading_noise(r, h, v, tracker.measurement_sigmas, setup["mirror"], setup["offset"])
    return gimbal_reading_factor(setup["pose"], target_key, r, h, v, noise=robust_noise(noise, robust, robust_k),
                                 offset_key=offset_key,
                                 beam_length_offset_m=setup["offset"], mirror_key=setup["mirror_key"],
                                 mirror_params=setup["mirror"], state_model=model)


def gimbal_noise_varies(model: ModelGraph, scene: Scene) -> bool:
    """Whether a gimbal-mirror tracker's mirror parameters or beam-length offset are unknowns of ``model``: its
    readings' noise ``J S J^T`` then depends on them, and a solution's values give it better than the scene's
    guesses (``build(noise_values=...)``)."""
    gimbal = {t.id for t in scene.trackers if t.model == "gimbal-mirror"}
    return any(u.owner in gimbal and u.kind in ("mirror", "range_offset") for u in model.unknowns)


def first_state_sigmas() -> np.ndarray:
    """Weak prior on the first state: 1 m position, 1 m/s velocity, 10 m/s^2 acceleration, 10 rad/s turn rate."""
    sigma = np.empty(DIMENSION)
    sigma[[0, 3, 6]] = 1.0
    sigma[[1, 4, 7]] = 1.0
    sigma[[2, 5, 8]] = 10.0
    sigma[9] = 10.0
    return sigma

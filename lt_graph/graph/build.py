"""Build the factor graph of a log and its scene: states, points, instrument unknowns, factors, priors.

From a validated :class:`~lt_graph.types.Log` and :class:`~lt_graph.types.Scene`:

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
* **Factors**: one reading factor per row, chosen by the tracker's instrument model
  (:data:`READING_FACTORS`: spherical and Leica-style, :func:`factors.spherical.spherical_factor`;
  gimbal-mirror, :func:`factors.distance_sphere.gimbal_reading_factor`, or the distance sphere
  in a distance-only fit), a motion factor per interval by its mode
  (:func:`factors.switching.interval_factor`), point-on-plane factors for rows with a
  plane, priors from the scene, a weak prior on the first state.

The parts are shared by the batch graph (:func:`build`: smooth and calibrate) and the replay,
which adds the same factors batch by batch: :func:`scene_unknowns` (the scene's unknowns, their
priors and each tracker's :class:`TrackerSetup`), :func:`reading_factor`, :func:`plane_factor`.
:class:`ModelGraph` keeps what is needed to read the solution back by name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from factors.cartesian import cartesian_factor
from factors.distance_sphere import distance_sphere_factor, gimbal_reading_factor, gimbal_reading_noise
from factors.noise import gaussian
from factors.plane import plane_from_scene, plane_prior_factor, point_on_plane_factor
from factors.spherical import spherical_factor
from factors.switching import DIMENSION, interval_factor, modes_with_switches

from ..errors import InputError
from ..models.instruments import Cartesian, GimbalMirror, InstrumentModel, LeicaMirror, Spherical
from ..models.readings import TrackerPose, instrument_of, range_offset, reading_covariances
from ..types import Log, Scene, TrackerSpec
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


def epochs_of(log: Log, gap_epoch_s: float | None = None, extra_times: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """Distinct stamps of the kinematic rows and each kinematic row's epoch index.

    With ``gap_epoch_s``, an interval between stamps longer than that gets epochs without
    readings, equally spaced at most ``gap_epoch_s`` apart (see :func:`fill_gaps`).
    ``extra_times``: epochs at these times too, read or not (the times of held-out readings, where
    :mod:`lt_graph.graph.validation` predicts them); they join the stamps before the gaps are filled.
    """
    rows = np.flatnonzero(log.kinematic)
    stamps, inverse = np.unique(log.time_s[rows], return_inverse=True)
    epoch = np.full(len(log), -1, np.int64)
    if extra_times is not None and len(extra_times):
        stamps = np.union1d(stamps, np.asarray(extra_times, float))
        inverse = np.searchsorted(stamps, log.time_s[rows])
    times = stamps if gap_epoch_s is None else fill_gaps(stamps, gap_epoch_s)
    epoch[rows] = inverse if len(times) == len(stamps) else np.searchsorted(times, stamps)[inverse]
    return times, epoch


def fill_gaps(stamps: np.ndarray, gap_epoch_s: float) -> np.ndarray:
    """``stamps`` (sorted, distinct) plus equally spaced epochs in every interval longer than ``gap_epoch_s``.

    An interval ``dt`` is cut into ``ceil(dt / gap_epoch_s)`` equal pieces: a beam break
    then has states, and marginal sigmas, through it, bridged by the motion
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


@dataclass
class TrackerSetup:
    """One tracker as the reading factors take it: each quantity a key (an unknown) or a fixed value.

    ``parameters`` is the instrument's alignment vector (Leica alignment, gimbal mirror), ``None`` for a
    model without one; ``range_offset_m`` the beam-length offset added to its range readings.
    """

    tracker: TrackerSpec
    pose: object  # a key, or the fixed gtsam.Pose3 itself
    latency_key: int | None = None
    latency_s: float = 0.0
    offset_key: int | None = None
    range_offset_m: float = 0.0
    parameters_key: int | None = None
    parameters: np.ndarray | None = None

    @property
    def instrument(self) -> InstrumentModel:
        return instrument_of(self.tracker)


@dataclass
class SceneUnknowns:
    """The scene's unknowns with their initial values and prior factors, and each tracker's and plane's set-up."""

    priors: gtsam.NonlinearFactorGraph
    initial: gtsam.Values
    unknowns: list[Unknown]
    trackers: list[TrackerSetup]  # in scene order
    plane_keys: list[int | None]  # in scene order; None: the plane is known

    def tracker(self, tracker_id: str) -> TrackerSetup:
        return next(t for t in self.trackers if t.tracker.id == tracker_id)


_PARAMETER_KEYS = {"alignment": K.alignment, "mirror": K.mirror}


def scene_unknowns(scene: Scene, noise_values: gtsam.Values | None = None) -> SceneUnknowns:
    """Every unknown the scene declares (a ``*_sigma``), its initial value and prior; fixed quantities as values.

    Tracker poses (the reference tracker's and any without a pose sigma are held fixed: the factors
    take the pose itself), latencies, range offsets of relative trackers, the instrument's alignment
    vector (components without a sigma held by a :data:`FIXED_SIGMA` prior), planes.
    ``noise_values``: estimated mirror parameters and beam-length offsets (a solution) at which the
    gimbal-mirror readings' noise ``J S J^T`` is evaluated instead of the scene's guesses (the
    priors stay the scene's).
    """
    priors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    unknowns: list[Unknown] = []
    setups: list[TrackerSetup] = []
    for i, tracker in enumerate(scene.trackers):
        model = instrument_of(tracker)
        pose0 = scene_pose(tracker)
        setup = TrackerSetup(tracker, pose0, latency_s=float(tracker.latency_s), range_offset_m=range_offset(tracker))
        if not (tracker.reference or (tracker.position_sigma_m is None and tracker.rotation_sigma_rad is None)):
            setup.pose = K.pose(i)
            values.insert(setup.pose, pose0)
            rotation_sigma = tracker.rotation_sigma_rad if tracker.rotation_sigma_rad is not None else FIXED_SIGMA
            position_sigma = tracker.position_sigma_m if tracker.position_sigma_m is not None else FIXED_SIGMA
            priors.add(gtsam.PriorFactorPose3(setup.pose, pose0, gtsam.noiseModel.Diagonal.Sigmas(
                np.array([rotation_sigma] * 3 + [position_sigma] * 3))))
            unknowns.append(Unknown(tracker.id, "pose", setup.pose))
        if tracker.latency_sigma_s is not None:
            setup.latency_key = K.latency(i)
            values.insert(K.latency(i), float(tracker.latency_s))
            priors.add(gtsam.PriorFactorDouble(K.latency(i), float(tracker.latency_s),
                                               gtsam.noiseModel.Isotropic.Sigma(1, tracker.latency_sigma_s)))
            unknowns.append(Unknown(tracker.id, "latency", K.latency(i)))
        if tracker.range_kind == "relative" and tracker.range_offset_sigma_m is not None:
            setup.offset_key = K.offset(i)
            values.insert(K.offset(i), float(tracker.range_offset_m))
            priors.add(gtsam.PriorFactorDouble(K.offset(i), float(tracker.range_offset_m),
                                               gtsam.noiseModel.Isotropic.Sigma(1, tracker.range_offset_sigma_m)))
            unknowns.append(Unknown(tracker.id, "range_offset", K.offset(i)))
        if model.parameter_kind is not None:
            vector = model.parameter_vector(tracker.alignment)
            setup.parameters = vector
            if tracker.alignment_sigma:
                key = _PARAMETER_KEYS[model.parameter_kind](i)
                sigma, names = _vector_prior(vector, model.parameter_names, tracker.alignment_sigma)
                setup.parameters_key = key
                values.insert(key, vector)
                priors.add(gtsam.PriorFactorVector(key, vector, gtsam.noiseModel.Diagonal.Sigmas(sigma)))
                unknowns.append(Unknown(tracker.id, model.parameter_kind, key, names, model.parameter_names))
        if noise_values is not None and isinstance(model, GimbalMirror):  # the reading noise at an estimate
            if setup.offset_key is not None and noise_values.exists(setup.offset_key):
                setup.range_offset_m = noise_values.atDouble(setup.offset_key)
            if setup.parameters_key is not None and noise_values.exists(setup.parameters_key):
                setup.parameters = noise_values.atVector(setup.parameters_key)
        setups.append(setup)

    plane_keys: list[int | None] = []
    for j, plane in enumerate(scene.planes):
        if plane.normal_sigma_rad is None and plane.offset_sigma_m is None:
            plane_keys.append(None)
            continue
        key = K.plane(j)
        values.insert(key, plane_from_scene(plane.normal, plane.offset_m))
        priors.add(plane_prior_factor(key, plane.normal, plane.offset_m, plane.normal_sigma_rad or FIXED_SIGMA,
                                      plane.offset_sigma_m or FIXED_SIGMA))
        unknowns.append(Unknown(plane.id, "plane", key))
        plane_keys.append(key)
    return SceneUnknowns(priors, values, unknowns, setups, plane_keys)


def build(log: Log, scene: Scene, initial_states: np.ndarray | None = None,
          interval_modes: Sequence[str] | None = None, motion: MotionSettings | None = None,
          initial_points: dict[int, np.ndarray] | None = None, *, robust: str | None = None,
          robust_k: float | None = None, initial_state_sigmas: np.ndarray | None = None, angles: bool = True,
          gap_epoch_s: float | None = None, noise_values: gtsam.Values | None = None,
          extra_epoch_times: np.ndarray | None = None, reading_covariances: np.ndarray | None = None) -> ModelGraph:
    """The whole graph; ``initial_states`` (n_epochs, 10), ``interval_modes`` (n_epochs - 1) and ``motion``
    for kinematic logs, ``initial_points`` (point index -> (3,)) for static points (default: the origin).

    ``angles=False``: distance-only readings (Zhuang section 3.2): the angles are no measurements;
    a gimbal-mirror tracker's angles still place the beam on its mirror (the distance sphere, eq. 21).
    ``gap_epoch_s``: epochs without readings inside longer intervals (:func:`epochs_of`); ``initial_states``
    then has one row per epoch of ``epochs_of(log, gap_epoch_s)``.
    ``noise_values``: see :func:`scene_unknowns`.  ``extra_epoch_times``: see :func:`epochs_of`.
    ``reading_covariances`` (n_rows, 3, 3): every row's noise instead of :func:`row_covariances` (a noise
    model estimated from the data, :mod:`lt_graph.models.noise`).
    """
    parts = scene_unknowns(scene, noise_values)
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(parts.priors)
    values = parts.initial
    priors = list(range(graph.size()))

    # ---------------------------------------------------------------- epochs and motion
    times, epoch = epochs_of(log, gap_epoch_s, extra_epoch_times)
    epoch_keys = [K.state(k) for k in range(len(times))]
    motion_indices: list[int] = []
    modes = list(interval_modes or [])
    if len(times):
        if initial_states is None or motion is None:
            raise ValueError("a kinematic log needs initial states and motion settings")
        for k, key in enumerate(epoch_keys):
            values.insert(key, np.asarray(initial_states[k], float))
        sigma0 = initial_state_sigmas if initial_state_sigmas is not None else first_state_sigmas()
        priors.append(graph.size())
        graph.add(gtsam.PriorFactorVector(epoch_keys[0], np.asarray(initial_states[0], float),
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
    readings = log.readings()
    covariances = row_covariances(log, scene, readings) if reading_covariances is None else reading_covariances
    triples = readings.tolist()
    tracker_of, point_of, epoch_of, face_of = log.tracker.tolist(), log.point.tolist(), epoch.tolist(), log.face.tolist()
    setups = [parts.tracker(tid) for tid in log.tracker_ids]
    for row in range(len(log)):
        setup = setups[tracker_of[row]]
        if point_of[row] >= 0:
            target_key, model = point_keys[point_of[row]], None
        else:
            target_key, model = epoch_keys[epoch_of[row]], STATE_MODEL
        reading = triples[row]
        if setup.instrument.range_needs_angles and (math.isnan(reading[1]) or math.isnan(reading[2])):
            raise InputError(log.source or "log", f"tracker {setup.tracker.id} is a {setup.instrument.name} tracker: "
                             "its readings need both joint angles (they place the beam on the mirror, Zhuang eq. 21); "
                             "use --measurements distance to leave them out of the fit",
                             int(log.line[row]) if log.line is not None else None)
        if setup.instrument.range_needs_angles and math.isnan(reading[0]):
            raise InputError(log.source or "log", f"tracker {setup.tracker.id} is a {setup.instrument.name} tracker: "
                             "its readings need the interferometer's distance as well as the joint angles (the "
                             "model maps the three together, Zhuang eq. 9-14)",
                             int(log.line[row]) if log.line is not None else None)
        factor = reading_factor(setup, target_key, model, reading, face_of[row], robust=robust, robust_k=robust_k,
                                angles=angles, covariance=None if covariances is None else covariances[row])
        reading_indices.append(graph.size())
        reading_rows.append(row)
        graph.add(factor)

    # ---------------------------------------------------------------- planes' points
    for j in np.unique(log.point[(log.point >= 0) & (log.plane >= 0)]):
        plane_index = int(log.plane[np.flatnonzero(log.point == j)[0]])
        graph.add(plane_factor(scene, parts, log.plane_ids[plane_index], point_keys[int(j)]))

    return ModelGraph(graph, values, times, epoch_keys, modes, point_keys, parts.unknowns,
                      np.array(reading_indices, int), np.array(reading_rows, int), np.array(motion_indices, int),
                      np.array(priors, int))


def plane_factor(scene: Scene, parts: SceneUnknowns, plane_id: str, point_key: int):
    """The point-on-plane factor of a static point on the scene's plane ``plane_id`` (known or an unknown)."""
    plane = scene.plane(plane_id)
    key = parts.plane_keys[scene.plane_ids.index(plane_id)]
    if key is None:
        return point_on_plane_factor(point_key, normal=plane.normal, offset_m=plane.offset_m,
                                     roughness_m=plane.roughness_m)
    return point_on_plane_factor(point_key, plane_key=key, roughness_m=plane.roughness_m)


def row_covariances(log: Log, scene: Scene, readings: np.ndarray | None = None) -> np.ndarray | None:
    """Every row's noise covariance (n, 3, 3) in its tracker's components when the log carries per-reading
    noise (:func:`lt_graph.models.readings.reading_covariances`); None when it carries none (the factors then
    take the scene's sigmas, shared between readings)."""
    if not log.has_reading_noise:
        return None
    readings = log.readings() if readings is None else readings
    out = np.empty((len(log), 3, 3))
    for k, tracker_id in enumerate(log.tracker_ids):
        rows = np.flatnonzero(log.tracker == k)
        if len(rows):
            out[rows] = reading_covariances(scene.tracker(tracker_id), readings[rows], log.row_noise(rows))
    return out


def reading_factor(setup: TrackerSetup, target_key: int, state_model: str | None, reading, face: int, *,
                   robust: str | None = None, robust_k: float | None = None, angles: bool = True,
                   noise: gtsam.noiseModel.Base | None = None, covariance: np.ndarray | None = None):
    """The factor of one reading row on a state (``state_model``) or a static point (None), by the tracker's
    instrument model (:data:`READING_FACTORS`).

    ``reading``: the row's three components in the model's order (range, azimuth, zenith; x, y, z for a
    ``cartesian`` instrument; NaN = not measured).  ``covariance`` (3, 3): the reading's own noise in those
    components (:func:`row_covariances`); by default the tracker's sigmas.  ``noise``: the noise model when
    the caller keeps one per pattern of present components (the replay does).
    """
    make = READING_FACTORS[type(setup.instrument)]
    r, h, v = reading
    return make(setup, target_key, state_model, r, h, v, face, robust, robust_k, angles, noise, covariance)


def reading_noise_model(covariance: np.ndarray, robust: str | None = None, robust_k: float | None = None):
    """The noise model of one reading's covariance (diagonal when it is), robust if asked."""
    if not np.count_nonzero(covariance - np.diag(np.diag(covariance))):
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(np.diag(covariance)))
    else:
        noise = gaussian(covariance)
    return noise if robust is None else robust_noise(noise, robust, robust_k)


def _spherical_reading_factor(setup, target_key, state_model, r, h, v, face, robust, robust_k, angles, noise,
                              covariance):
    """Spherical and Leica-style readings: :func:`factors.spherical.spherical_factor` (residual in reading space)."""
    tracker = setup.tracker
    if not angles:
        h = v = math.nan
    present = [not math.isnan(c) for c in (r, h, v)]
    if noise is None and covariance is not None:
        noise = reading_noise_model(covariance[np.ix_(present, present)], robust, robust_k)
    if noise is None and robust is not None:
        sigmas = tracker.measurement_sigmas[np.asarray(present)]
        noise = robust_noise(gtsam.noiseModel.Diagonal.Sigmas(sigmas), robust, robust_k)
    return spherical_factor(
        setup.pose, target_key, range_m=r, azimuth_rad=h, zenith_rad=v,
        sigmas=None if noise is not None else tracker.measurement_sigmas, noise=noise, state_model=state_model,
        latency_key=setup.latency_key if state_model else None, latency_s=setup.latency_s if state_model else 0.0,
        range_offset_key=setup.offset_key if present[0] else None, range_offset_m=setup.range_offset_m,
        alignment_key=setup.parameters_key,
        alignment=None if setup.parameters_key is not None else setup.parameters, face=face)


def _gimbal_reading_factor(setup, target_key, state_model, r, h, v, face, robust, robust_k, angles, noise,
                           covariance):
    """Gimbal-mirror readings (Zhuang eq. 10, 14; the distance sphere of eq. 21 in a distance-only fit); a
    reading's own sigmas (the diagonal of ``covariance``) replace the scene's in ``J S J^T``."""
    tracker = setup.tracker
    sigmas = tracker.measurement_sigmas if covariance is None else np.sqrt(np.diag(covariance))
    if not angles:
        noise = gtsam.noiseModel.Isotropic.Sigma(1, float(sigmas[0]))
        return distance_sphere_factor(setup.pose, target_key, r, h, v, noise=robust_noise(noise, robust, robust_k),
                                      offset_key=setup.offset_key, beam_length_offset_m=setup.range_offset_m,
                                      mirror_key=setup.parameters_key,
                                      mirror_params=None if setup.parameters_key is not None else setup.parameters,
                                      state_model=state_model)
    noise = gimbal_reading_noise(r, h, v, sigmas, setup.parameters, setup.range_offset_m)
    return gimbal_reading_factor(setup.pose, target_key, r, h, v, noise=robust_noise(noise, robust, robust_k),
                                 offset_key=setup.offset_key, beam_length_offset_m=setup.range_offset_m,
                                 mirror_key=setup.parameters_key, mirror_params=setup.parameters,
                                 state_model=state_model)


def _cartesian_reading_factor(setup, target_key, state_model, x, y, z, face, robust, robust_k, angles, noise,
                              covariance):
    """A Cartesian instrument's point reading: :func:`factors.cartesian.cartesian_factor` (residual in its frame).

    ``angles`` does not apply (a point has no separate angles to leave out)."""
    if noise is None:
        cov = np.diag(setup.tracker.cartesian_sigmas ** 2) if covariance is None else covariance
        noise = reading_noise_model(cov, robust, robust_k)
    return cartesian_factor(setup.pose, target_key, (x, y, z), noise=noise, state_model=state_model,
                            latency_key=setup.latency_key if state_model else None,
                            latency_s=setup.latency_s if state_model else 0.0)


READING_FACTORS = {Spherical: _spherical_reading_factor, LeicaMirror: _spherical_reading_factor,
                   GimbalMirror: _gimbal_reading_factor, Cartesian: _cartesian_reading_factor}
"""The reading factor of each instrument model, by its type."""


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


def gimbal_noise_varies(model: ModelGraph, scene: Scene) -> bool:
    """Whether a gimbal-mirror tracker's mirror parameters or beam-length offset are unknowns of ``model``: its
    readings' noise ``J S J^T`` then depends on them, and a solution's values give it better than the scene's
    guesses (``build(noise_values=...)``)."""
    gimbal = {t.id for t in scene.trackers if isinstance(instrument_of(t), GimbalMirror)}
    return any(u.owner in gimbal and u.kind in ("mirror", "range_offset") for u in model.unknowns)


def first_state_sigmas() -> np.ndarray:
    """Weak prior on the first state: 1 m position, 1 m/s velocity, 10 m/s^2 acceleration, 10 rad/s turn rate."""
    sigma = np.empty(DIMENSION)
    sigma[[0, 3, 6]] = 1.0
    sigma[[1, 4, 7]] = 1.0
    sigma[[2, 5, 8]] = 10.0
    sigma[9] = 10.0
    return sigma

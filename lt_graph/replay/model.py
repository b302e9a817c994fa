"""The replay's factors: the batch smoother's, built batch by batch as the rows arrive.

The replay feeds the same factors as ``smooth``: it is built from the parts of
:mod:`lt_graph.graph.build` that the batch graph is built from:

* **Unknowns and their priors**: :func:`~lt_graph.graph.build.scene_unknowns` gives the
  scene's unknowns (keys, initial values, prior factors: tracker poses, latencies, range
  offsets, alignment or mirror parameters, planes) and each tracker's
  :class:`~lt_graph.graph.build.TrackerSetup`.  With ``--parameters`` (a previous ``smooth`` or
  ``calibrate``), each named quantity the file holds replaces its scene prior by a prior at
  the file's value with the file's covariance (:func:`parameter_priors`); entries with a
  null sigma (not determined by their run) keep the scene's prior.
* **Readings**: one factor per row, :func:`~lt_graph.graph.build.reading_factor`, on the epoch's state (kinematic rows) or on a static
  point (``Point3``, initialised from its first complete readings by
  :func:`lt_graph.graph.smoother.initial_points`; its point-on-plane factor,
  :func:`~lt_graph.graph.build.plane_factor`, comes with it).
* **Motion**: :func:`factors.switching.interval_factor` per interval.  Its linear factors
  (cv, ca, switch) depend only on the mode and the step: one is built per distinct
  ``(mode, dt)`` and its whitened matrices are reused in a new ``LinearContainerFactor``
  for each interval (a fraction of the cost of building the factor again); the CT factor is
  :func:`factors.motion.motion_factor` with its noise model cached per step (what
  ``interval_factor('ct', ...)`` builds).  With a noise estimate's speed scales each interval's
  densities are scaled by its speed class (:meth:`ReplayModel.speed_levels`, in the batch problem's
  scale steps), and the cache is per ``(mode, dt, level)``.
* **First state**: the weak prior ``build`` puts on epoch 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gtsam
import numpy as np

from factors.motion import motion_factor, process_noise_model
from factors.noise import diagonal
from factors.plane import plane_prior_factor
from factors.switching import interval_factor

from ..errors import InputError, did_you_mean
from ..graph import keys as K
from ..graph.build import (
    FIXED_SIGMA,
    STATE_MODEL,
    MotionSettings,
    SceneUnknowns,
    Unknown,
    first_state_sigmas,
    plane_factor,
    reading_factor,
    robust_noise,
    scene_unknowns,
)
from ..graph.naming import blocks, rpy_jacobian
from ..graph.initial_points import initial_points
from ..models.frames import rotation_from_rpy
from ..models.instruments import Cartesian, GimbalMirror
from ..models.readings import instrument_of
from ..models.motion import MODELS
from ..types import Log, ParameterEstimate, ParameterSet, Scene

__all__ = ["ReplayModel", "parameter_priors"]

_ZERO = np.zeros(MODELS[STATE_MODEL].dimension)


@dataclass
class ReplayModel:
    """Factors of the replay, batch by batch (module docstring)."""

    scene: Scene
    motion: MotionSettings | None
    parameters: ParameterSet | None = None
    parameters_source: str = ""
    robust: str | None = None
    robust_k: float | None = None
    # the reading noise of an earlier estimate (lt_graph.models.noise.NoiseModel; ``replay --noise-from``)
    noise: object = None
    base: SceneUnknowns = field(init=False)
    _motion_cache: dict = field(init=False, default_factory=dict)
    _points: dict = field(init=False, default_factory=dict)  # log point index -> key, once initialised
    _noise_cache: dict = field(init=False, default_factory=dict)
    _replaced: dict = field(init=False, default_factory=dict)  # parameter_priors of --parameters, by key

    def __post_init__(self):
        self.base = scene_unknowns(self.scene)
        self._replaced = parameter_priors(self.base, self.scene, self.parameters, self.parameters_source)
        self._noise_at_parameters()

    def reading_covariances(self, rows, readings, velocity_m_s=None, expected: bool = True):
        """Each row's noise (n, 3, 3), or None for the scene's shared sigmas: the log's own per-reading noise
        (:func:`~lt_graph.graph.build.row_covariances`), replaced by ``noise``'s where the replay has one:
        ``a + b d`` and, for a tracker with a ``sigma_time_s``, the time-stamp term of Ulrich eq. 20-21 at
        ``velocity_m_s`` (n, 3; zeros for static points).  The streaming window gives it the front end's
        velocity at the reading's epoch (the IMM's, with its lookahead): the one it knows when the reading
        enters, as the batch smoother's first solve takes the filter's.  None: no time-stamp term.
        Student-t readings: ``R`` times :meth:`reading_loss`'s factor (``expected`` as there)."""
        from ..graph.build import row_covariances

        if self.noise is None:
            return row_covariances(rows, self.scene, readings)
        covariances = self.noise.reading_covariances(rows, self.scene, velocity_m_s)
        if self.noise.dof is not None:
            covariances = covariances * self.reading_loss(expected)[0]
        return covariances

    def reading_loss(self, expected: bool = True) -> tuple[float, str | None, float | None]:
        """``(factor on R, loss, k)`` of the readings: the user's loss on ``R`` (factor 1), or for Student-t readings
        of ``noise`` (:func:`lt_graph.graph.batched_smoother.student_reading_noise`) the Cauchy reweighting
        (``expected=False``: the batched window solves the t's MAP with it and takes its marginals at the expected
        information, as ``smooth`` does) or the Gaussian of the expected information (``expected``: the ISAM2
        window, whose marginals come from its Bayes tree at the factors' own weights: a Gaussian at the t's
        Fisher information gives ``smooth``'s covariances, with a Gaussian's estimate instead of the t's MAP)."""
        if self.noise is None or self.noise.dof is None:
            return 1.0, self.robust, self.robust_k
        from ..graph.batched_smoother import student_reading_noise

        factor, robust, robust_k = student_reading_noise(self.noise.dof, for_marginals=expected)
        return factor, (self.robust if expected else robust), (self.robust_k if expected else robust_k)

    def speed_scales(self, speed_m_s: np.ndarray) -> np.ndarray:
        """Each interval's density scale of its speed class (:func:`lt_graph.models.speed_densities.speed_class`;
        ``speed_m_s``: the mean speed of its two epochs) under ``noise.speed_scales``; ones without them."""
        speed_m_s = np.asarray(speed_m_s, float)
        scales = getattr(self.noise, "speed_scales", None) if self.noise is not None else None
        if not scales:
            return np.ones(speed_m_s.shape)
        from ..models.speed_densities import class_scales

        return class_scales(speed_m_s, scales)

    def speed_levels(self, speed_m_s: np.ndarray) -> np.ndarray:
        """:meth:`speed_scales` as density scale steps (``2^(level / SCALE_GRID)``,
        :meth:`lt_graph.graph.batched.BatchProblem.set_modes`' grid)."""
        from ..graph.batched import SCALE_GRID

        return np.rint(np.log2(self.speed_scales(speed_m_s)) * SCALE_GRID).astype(np.int64)

    # ------------------------------------------------------------------ unknowns

    def _noise_at_parameters(self) -> None:
        """With ``--parameters``, a gimbal-mirror tracker's reading noise ``J S J^T`` is taken at the file's mirror
        parameters and beam-length offset (a calibration's estimates), not at the scene's guesses, as
        ``calibrate`` re-evaluates it at its solution: the guesses' noise misstates the covariance."""
        replaced = self._replaced
        for setup in self.base.trackers:
            if not isinstance(setup.instrument, GimbalMirror):
                continue
            if setup.parameters_key in replaced:
                setup.parameters = np.asarray(replaced[setup.parameters_key][1], float)
            if setup.offset_key in replaced:
                setup.range_offset_m = float(replaced[setup.offset_key][1])

    @property
    def unknown_keys(self) -> list[int]:
        return [u.key for u in self.base.unknowns]

    def unknowns(self) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """The unknowns' priors and initial values (the first update)."""
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values(self.base.initial)
        replaced = self._replaced
        for index in range(self.base.priors.size()):
            factor = self.base.priors.at(index)
            if int(factor.keys()[0]) not in replaced:
                graph.add(factor)
        for key, (factor, value) in replaced.items():
            graph.add(factor)
            values.update(key, value)
        return graph, values

    # ------------------------------------------------------------------ states

    @staticmethod
    def first_state_prior(key: int, state: np.ndarray):
        """``build``'s weak prior on the first state."""
        return gtsam.PriorFactorVector(key, np.asarray(state, float),
                                       gtsam.noiseModel.Diagonal.Sigmas(first_state_sigmas()))

    def interval(self, mode: str, key_k: int, key_next: int, dt: float, level: int = 0):
        """The motion factor of one interval (module docstring: the same as ``interval_factor``), its densities
        times ``2^(level / SCALE_GRID)`` (:meth:`speed_levels`)."""
        m = self.motion
        cache_key = (mode, round(float(dt), 12), int(level))
        cached = self._motion_cache.get(cache_key)
        if cached is None:
            cached = self._motion_template(mode, float(dt), int(level))
            if len(self._motion_cache) > 4096:
                self._motion_cache.clear()
            self._motion_cache[cache_key] = cached
        if mode == "ct":
            return motion_factor("ct", key_k, key_next, float(dt), self._psd(level)["ct"],
                                 turn_rate_psd=m.turn_rate_psd, noise=cached)
        a_k, a_next, b, unit = cached
        point = gtsam.Values()
        point.insert(key_k, _ZERO)
        point.insert(key_next, _ZERO)
        return gtsam.LinearContainerFactor(gtsam.JacobianFactor(key_k, a_k, key_next, a_next, b, unit), point)

    def stiffness(self, mode: str, dt: float, level: int = 0) -> float:
        """The largest whitened coefficient of an interval's factor (0 for CT, whose noise is the larger):
        its square against the readings' information says how ill-conditioned the normal equations get."""
        if mode == "ct":
            return 0.0
        self.interval(mode, K.state(0), K.state(1), dt, level)  # fills the cache
        a_k, a_next, _, _ = self._motion_cache[(mode, round(float(dt), 12), int(level))]
        return float(max(np.abs(a_k).max(), np.abs(a_next).max()))

    def _psd(self, level: int) -> dict:
        from ..graph.batched import SCALE_GRID

        psd = self.motion.psd
        return psd if not level else {name: value * 2.0 ** (level / SCALE_GRID) for name, value in psd.items()}

    def _motion_template(self, mode: str, dt: float, level: int = 0):
        m = self.motion
        psd = self._psd(level)
        if mode == "ct":
            return process_noise_model("ct", dt, psd["ct"], turn_rate_psd=m.turn_rate_psd)
        k0, k1 = K.state(0), K.state(1)
        template = interval_factor(mode, k0, k1, dt, psd, turn_rate_psd=m.turn_rate_psd, sigma_idle=m.sigma_idle,
                                   sigma_switch=m.sigma_switch, sigma_turn_switch=m.sigma_turn_switch)
        point = gtsam.Values()
        point.insert(k0, _ZERO)
        point.insert(k1, _ZERO)
        linear = template.linearize(point)
        if [int(k) for k in linear.keys()] != [k0, k1]:  # noqa: SIM118 (a gtsam factor, not a dict)
            raise RuntimeError("unexpected key order in a linear interval factor")
        a, b = linear.jacobian()  # whitened: the factor's noise is the unit model
        n = _ZERO.size
        return (np.ascontiguousarray(a[:, :n]), np.ascontiguousarray(a[:, n:]), np.asarray(b, float),
                gtsam.noiseModel.Unit.Create(a.shape[0]))

    # ------------------------------------------------------------------ readings

    def reading(self, tracker_index: int, target_key: int, is_state: bool, reading, face: int,
                covariance: np.ndarray | None = None):
        """The factor of one row, as ``build`` makes it (``reading``: its three components in the tracker's
        model's order; ``covariance``: the reading's own noise, :func:`~lt_graph.graph.build.row_covariances`)."""
        setup = self.base.trackers[tracker_index]
        model = STATE_MODEL if is_state else None
        noise = None
        if covariance is None and not isinstance(setup.instrument, GimbalMirror):  # gimbal: its noise is per row
            noise = self._noise(tracker_index, tuple(not math.isnan(c) for c in reading))
        return reading_factor(setup, target_key, model, reading, face, robust=self.robust, robust_k=self.robust_k,
                              noise=noise, covariance=covariance)

    def _noise(self, tracker_index: int, present: tuple[bool, bool, bool]):
        """``build``'s reading noise (diagonal of the present components' sigmas, robust if asked), made once per
        tracker and pattern of present components."""
        cache_key = (tracker_index, present)
        noise = self._noise_cache.get(cache_key)
        if noise is None:
            tracker = self.scene.trackers[tracker_index]
            all_sigmas = tracker.cartesian_sigmas if isinstance(instrument_of(tracker), Cartesian) \
                else tracker.measurement_sigmas
            sigmas = all_sigmas[np.asarray(present)]
            if self.robust is None:
                noise = diagonal(sigmas)  # what spherical_factor makes of sigmas= (reading_noise)
            else:
                noise = robust_noise(gtsam.noiseModel.Diagonal.Sigmas(sigmas), self.robust, self.robust_k)
            self._noise_cache[cache_key] = noise
        return noise

    # ------------------------------------------------------------------ static points

    def new_points(self, rows: Log, final: bool = False) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, list[int]]:
        """Variables (and point-on-plane factors) of the static points of ``rows`` seen for the first time that
        can be placed there, from a complete reading or their ranges (``final``: all of them, or an InputError)."""
        graph, values, keys = gtsam.NonlinearFactorGraph(), gtsam.Values(), []
        static = rows.point >= 0
        fresh = [int(j) for j in np.unique(rows.point[static]) if int(j) not in self._points]
        if not fresh:
            return graph, values, keys
        # a point that cannot be placed yet waits for more rows; at the end it is an input error
        guesses = initial_points(rows.select(static & np.isin(rows.point, fresh)), self.scene, strict=final)
        for j in fresh:
            if j not in guesses and not final:
                continue
            key = K.point(j)
            self._points[j] = key
            values.insert(key, np.asarray(guesses.get(j, np.zeros(3)), float))
            keys.append(key)
            plane = self._plane_factor(rows, j, key)
            if plane is not None:
                graph.add(plane)
        return graph, values, keys

    def point_key(self, j: int) -> int | None:
        return self._points.get(int(j))

    def _plane_factor(self, rows: Log, j: int, key: int):
        first = np.flatnonzero(rows.point == j)[0]
        if rows.plane[first] < 0:
            return None
        return plane_factor(self.scene, self.base, rows.plane_ids[rows.plane[first]], key)


# ---------------------------------------------------------------------- priors from parameters.json


def parameter_priors(base: SceneUnknowns, scene: Scene, parameters: ParameterSet | None,
                     source: str = "") -> dict[int, tuple[object, object]]:
    """``{key: (prior factor, value)}`` for the unknowns ``parameters`` names (module docstring).

    Raises :class:`InputError` for a name that is not an unknown of the scene or a value of the wrong size.
    """
    if parameters is None:
        return {}
    named = {b.name: b for b in blocks(base, base.initial)}
    given: dict[str, ParameterEstimate] = {}
    from ..models.noise import is_noise_parameter

    for i, p in enumerate(parameters.parameters):
        if p.name not in named and is_noise_parameter(p.name):
            continue  # a noise estimate's entry: --noise-from takes those
        if p.name not in named:
            raise InputError(source, f"'{p.name}' is not estimated in the scene{did_you_mean(p.name, named)}",
                             key=f"parameters[{i}].name")
        size = named[p.name].jacobian.shape[0]
        if np.size(p.value) != size:
            raise InputError(source, f"'{p.name}' needs {size} value(s), got {np.size(p.value)}",
                             key=f"parameters[{i}].value")
        if _usable(p):
            given[p.name] = p
    out = {}
    for unknown in base.unknowns:
        prior = _prior_of(unknown, scene, given, base.initial)
        if prior is not None:
            out[unknown.key] = prior
    return out


def _usable(p: ParameterEstimate) -> bool:
    if p.sigma is None:
        return False
    sigma = np.atleast_1d(np.asarray(p.sigma, float))
    return bool(np.all(np.isfinite(sigma)) and np.all(sigma > 0.0))


def _variance(p: ParameterEstimate) -> np.ndarray:
    if p.covariance is not None and np.all(np.isfinite(p.covariance)):
        return np.atleast_2d(np.asarray(p.covariance, float))
    return np.diag(np.atleast_1d(np.asarray(p.sigma, float)) ** 2)


def _prior_of(unknown: Unknown, scene: Scene, given: dict, initial: gtsam.Values):
    owner, key = unknown.owner, unknown.key
    if unknown.kind == "pose":
        return _pose_prior(scene.tracker(owner), key, given.get(f"{owner}.position_m"),
                           given.get(f"{owner}.rotation_rpy_deg"))
    if unknown.kind in ("latency", "range_offset"):
        p = given.get(f"{owner}.{'latency_s' if unknown.kind == 'latency' else 'range_offset_m'}")
        if p is None:
            return None
        value = float(np.asarray(p.value, float).ravel()[0])
        sigma = float(np.sqrt(_variance(p)[0, 0]))
        return gtsam.PriorFactorDouble(key, value, gtsam.noiseModel.Isotropic.Sigma(1, sigma)), value
    if unknown.kind in ("alignment", "mirror"):
        return _vector_prior(scene.tracker(owner), unknown, given, initial.atVector(key))
    if unknown.kind == "plane":
        return _plane_prior(scene.plane(owner), key, given.get(f"{owner}.normal"), given.get(f"{owner}.offset_m"))
    return None


def _pose_prior(tracker, key: int, position: ParameterEstimate | None, rotation: ParameterEstimate | None):
    if position is None and rotation is None:
        return None
    t = np.asarray(position.value if position is not None else tracker.position_m, float)
    rpy_deg = np.asarray(rotation.value, float) if rotation is not None else np.degrees(tracker.rotation_rpy_rad)
    rot = gtsam.Rot3(rotation_from_rpy(*np.radians(rpy_deg)))
    pose = gtsam.Pose3(rot, t)
    sigma_t = tracker.position_sigma_m if tracker.position_sigma_m is not None else FIXED_SIGMA
    sigma_r = np.degrees(tracker.rotation_sigma_rad) if tracker.rotation_sigma_rad is not None else FIXED_SIGMA
    cov_t = _variance(position) if position is not None else np.eye(3) * sigma_t**2
    cov_r = _variance(rotation) if rotation is not None else np.eye(3) * sigma_r**2
    j_r = np.linalg.inv(rpy_jacobian(rot))  # degrees of roll-pitch-yaw -> tangent rotation (rad)
    r_t = rot.matrix().T  # world position -> the tangent's translation (tracker frame)
    tangent = np.zeros((6, 6))
    tangent[:3, :3] = j_r @ cov_r @ j_r.T
    tangent[3:, 3:] = r_t @ cov_t @ r_t.T
    tangent = 0.5 * (tangent + tangent.T)
    return gtsam.PriorFactorPose3(key, pose, gtsam.noiseModel.Gaussian.Covariance(tangent)), pose


def _vector_prior(tracker, unknown: Unknown, given: dict, scene_value: np.ndarray):
    names = [n for n in unknown.names if f"{tracker.id}.alignment.{n}" in given]
    if not names:
        return None
    value = np.array(scene_value, float)
    sigma = np.array([tracker.alignment_sigma.get(n, FIXED_SIGMA) for n in unknown.all_names], float)
    for n in names:
        p = given[f"{tracker.id}.alignment.{n}"]
        i = unknown.all_names.index(n)
        value[i] = float(np.asarray(p.value, float).ravel()[0])
        sigma[i] = float(np.sqrt(_variance(p)[0, 0]))
    return gtsam.PriorFactorVector(unknown.key, value, gtsam.noiseModel.Diagonal.Sigmas(sigma)), value


def _plane_prior(plane, key: int, normal: ParameterEstimate | None, offset: ParameterEstimate | None):
    if normal is None and offset is None:
        return None
    from factors.plane import plane_from_scene

    n = np.asarray(normal.value, float) if normal is not None else np.asarray(plane.normal, float)
    d = float(np.asarray(offset.value, float).ravel()[0]) if offset is not None else float(plane.offset_m)
    # the normal's covariance has rank 2 (tangent plane): its rms angle per tangent direction
    normal_sigma = float(np.sqrt(np.trace(_variance(normal)) / 2.0)) if normal is not None else \
        (plane.normal_sigma_rad or FIXED_SIGMA)
    offset_sigma = float(np.sqrt(_variance(offset)[0, 0])) if offset is not None else (plane.offset_sigma_m or FIXED_SIGMA)
    return plane_prior_factor(key, n, d, normal_sigma, offset_sigma), plane_from_scene(n, d)

"""The reading noise model: what a tracker's readings scatter by, as the estimators take it.

Per tracker and reading component ``c`` (range, azimuth, zenith for a spherical tracker; x, y, z of the
instrument's frame for a Cartesian one) the noise of a reading at distance ``d`` is

    sigma_c(d) = a_c + b_c * d                                    (a manufacturer's "a + b * L" form)

plus the kinematic part of Ulrich eq. (20)-(21): a reading stamped ``t`` is taken at ``t + t_s``, with
``t_s`` a synchronisation error of standard deviation ``sigma_time_s``, so to first order its error is
``dh/dp . V t_s`` (eq. 20, carried into the reading's components through the instrument's Jacobian) and

    R = D C D + sigma_time_s^2 u u^T,   D = diag(sigma_c(d)),   u = dh/dp_local . R_tracker^T V_world  (eq. 21)

(eq. 21 is the diagonal of this rank-one term in Cartesian components; the ``t_s^2 sigma_V^2`` term
vanishes for a zero-mean ``t_s``).  ``C`` is the components' correlation matrix: the identity for a
spherical tracker, whose range and angle encoders are independent, and estimated for a Cartesian one.
A Cartesian reading in a frame that is not the instrument's (SpatialAnalyzer exports points in the job's
world frame) is a spherical reading rotated: its noise is an ellipsoid thin along the beam (the
interferometer or ADM) and wide across it (the angle encoders), whose axes are no frame axis
(docs/noise.md: the model).  With ``dof`` the readings are Student-t with that many degrees of freedom
and scale matrix ``R`` (a Gaussian scale mixture: ``e | w ~ N(0, R / w)``, ``w ~ Gamma(dof/2, dof/2)``;
Lange, Little & Taylor 1989), for the heavy tails real logs show.

A :class:`NoiseModel` also carries the motion densities it was estimated with (``psd``, replacing the
scene's ``[motion] psd`` and the smoother's jerk floor), so that a smooth with it is the model the
estimate describes, with ``motion_dof`` a Student-t process noise of that many degrees of freedom
(each interval's density a scale mixture, :mod:`lt_graph.graph.heavy_motion`), and with ``speed_scales``
each speed class's density scale (:mod:`lt_graph.models.speed_densities`).
:mod:`lt_graph.graph.noise_estimation` estimates one from a log.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..types import CARTESIAN_COV_FIELDS, Log, Scene
from .readings import TrackerPose, instrument_of
from .speed_densities import CLASS_NAMES
from .spherical import point_from_reading, reading_jacobian

__all__ = ["TrackerNoise", "NoiseModel", "COMPONENTS", "CORRELATION_PAIRS", "correlation_names", "reading_distances",
           "timing_directions", "noise_model_from_parameters", "is_noise_parameter"]

#: the reading components' names by instrument kind (parameter names ``T1.sigma_<component>_<unit>``)
COMPONENTS = {"spherical": ("range_m", "azimuth_rad", "zenith_rad"), "cartesian": ("x_m", "y_m", "z_m")}
#: the component pairs of :attr:`TrackerNoise.correlation`, in its order (x-y, x-z, y-z)
CORRELATION_PAIRS = ((0, 1), (0, 2), (1, 2))


@dataclass(frozen=True)
class TrackerNoise:
    """One tracker's reading noise: ``floor`` a_c and ``per_metre`` b_c (3,) in SI per component, and the
    time-stamp uncertainty ``sigma_time_s`` (module docstring)."""

    floor: tuple[float, float, float]
    per_metre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma_time_s: float = 0.0
    # the components' correlations (c0-c1, c0-c2, c1-c2): x-y, x-z, y-z of a Cartesian tracker
    correlation: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def correlation_matrix(self) -> np.ndarray:
        """(3, 3) ``C`` of ``R = D C D`` (module docstring)."""
        c = np.eye(3)
        for (a, b), r in zip(CORRELATION_PAIRS, self.correlation):
            c[a, b] = c[b, a] = float(r)
        return c

    def sigmas(self, distance_m: np.ndarray) -> np.ndarray:
        """(n, 3) sigma_c(d) = a_c + b_c d."""
        d = np.asarray(distance_m, float)[:, None]
        return np.asarray(self.floor, float)[None, :] + np.asarray(self.per_metre, float)[None, :] * d

    def covariances(self, distance_m: np.ndarray, direction: np.ndarray | None = None) -> np.ndarray:
        """(n, 3, 3) ``R = D C D + sigma_t^2 u u^T`` (module docstring); ``direction`` the rows'
        ``u`` (:func:`timing_directions`), None: no time-stamp term."""
        sigma = self.sigmas(distance_m)
        cov = sigma[:, :, None] * self.correlation_matrix()[None, :, :] * sigma[:, None, :]
        if self.sigma_time_s > 0.0 and direction is not None:
            u = np.asarray(direction, float)
            cov += self.sigma_time_s ** 2 * u[:, :, None] * u[:, None, :]
        return cov


@dataclass(frozen=True)
class NoiseModel:
    """Every tracker's :class:`TrackerNoise` (trackers not named keep the scene's sigmas), the Student-t
    ``dof`` of the readings (None: Gaussian), the motion densities ``psd`` (None: the scene's) and the
    Student-t ``motion_dof`` of the process noise (None: Gaussian)."""

    trackers: Mapping[str, TrackerNoise] = field(default_factory=dict)
    dof: float | None = None
    psd: Mapping[str, float] | None = None
    motion_dof: float | None = None
    # {speed class: density scale} of lt_graph.models.speed_densities (None: one density at every speed)
    speed_scales: Mapping[int, float] | None = None

    def reading_covariances(self, log: Log, scene: Scene, velocity_m_s: np.ndarray | None = None,
                            base: np.ndarray | None = None) -> np.ndarray:
        """(n, 3, 3): each row's scale matrix ``R`` (module docstring) in its tracker's components.

        ``velocity_m_s`` (n, 3): the target's world velocity at each row (its epoch's smoothed or filtered
        velocity; zeros for static points), needed when a tracker has a ``sigma_time_s``; ``base``: the
        covariances of rows whose tracker this model does not name (default: the scene's sigmas and the
        log's own per-reading noise, :func:`lt_graph.graph.build.row_covariances`).
        """
        from ..graph.build import row_covariances

        n = len(log)
        readings = log.readings()
        if base is None:
            base = row_covariances(log, scene, readings)
        out = np.zeros((n, 3, 3)) if base is None else np.array(base, float, copy=True)
        if base is None:
            for k, tracker_id in enumerate(log.tracker_ids):
                rows = np.flatnonzero(log.tracker == k)
                tracker = scene.tracker(tracker_id)
                sigmas = tracker.cartesian_sigmas if instrument_of(tracker).name == "cartesian" \
                    else tracker.measurement_sigmas
                out[rows] = np.diag(np.nan_to_num(sigmas) ** 2)
        for noise, tracker, rows in self._modelled(log, scene):
            direction = None if velocity_m_s is None or noise.sigma_time_s <= 0.0 else \
                timing_directions(tracker, readings[rows], np.asarray(velocity_m_s, float)[rows])
            out[rows] = noise.covariances(reading_distances(tracker, readings[rows]), direction)
        return out

    def _modelled(self, log: Log, scene: Scene):
        """``(TrackerNoise, TrackerSpec, rows)`` of every tracker of ``log`` this model names (with rows)."""
        for k, tracker_id in enumerate(log.tracker_ids):
            noise = self.trackers.get(tracker_id)
            rows = np.flatnonzero(log.tracker == k)
            if noise is not None and len(rows):
                yield noise, scene.tracker(tracker_id), rows

    def with_reading_sigmas(self, log: Log, scene: Scene) -> Log:
        """``log`` with every modelled tracker's rows carrying ``sigma_c(d)`` as their own per-reading sigmas
        (the ``sigma_*`` columns, and a Cartesian tracker's correlations as ``cov_*``): how a static
        calibration, whose engines take per-reading noise, gets the model (no time-stamp term: static points
        do not move)."""
        from dataclasses import replace as replace_fields

        readings = log.readings()
        columns = {name: (np.full(len(log), np.nan) if getattr(log, name) is None else getattr(log, name).copy())
                   for name in ("sigma_range_m", "sigma_azimuth_rad", "sigma_zenith_rad",
                                "sigma_x_m", "sigma_y_m", "sigma_z_m", *CARTESIAN_COV_FIELDS)}
        touched = set()
        for noise, tracker, rows in self._modelled(log, scene):
            sigma = noise.sigmas(reading_distances(tracker, readings[rows]))
            cartesian = instrument_of(tracker).name == "cartesian"
            names = ("sigma_x_m", "sigma_y_m", "sigma_z_m") if cartesian \
                else ("sigma_range_m", "sigma_azimuth_rad", "sigma_zenith_rad")
            for c, name in enumerate(names):
                columns[name][rows] = sigma[:, c]
                touched.add(name)
            if cartesian and any(noise.correlation):
                for (a, b), r, name in zip(CORRELATION_PAIRS, noise.correlation, CARTESIAN_COV_FIELDS):
                    columns[name][rows] = float(r) * sigma[:, a] * sigma[:, b]
                    touched.add(name)
        return replace_fields(log, **{name: columns[name] for name in touched})


def correlation_names(kind: str) -> tuple[str, str, str]:
    """The parameter names of the components' correlations (``correlation_x_y``, ``correlation_x_z``,
    ``correlation_y_z``; ``T1.`` before them in ``parameters.json``), in :attr:`TrackerNoise.correlation`'s order."""
    short = [c.split("_", 1)[0] for c in COMPONENTS[kind]]
    return tuple(f"correlation_{short[a]}_{short[b]}" for a, b in CORRELATION_PAIRS)


def reading_distances(tracker, readings: np.ndarray) -> np.ndarray:
    """(n,) each reading's distance from the instrument (m): the range reading (plus the scene's beam-length
    offset for a relative range), or the norm of a Cartesian reading; NaN-free (a missing range: the
    median of the others)."""
    readings = np.asarray(readings, float)
    if instrument_of(tracker).name == "cartesian":
        d = np.linalg.norm(np.nan_to_num(readings), axis=1)
    else:
        d = readings[:, 0] + (tracker.range_offset_m if tracker.range_kind == "relative" else 0.0)
    if np.isnan(d).any():
        fill = np.nanmedian(d) if np.isfinite(d).any() else 0.0
        d = np.where(np.isnan(d), fill, d)
    return d


def timing_directions(tracker, readings: np.ndarray, velocity_m_s: np.ndarray) -> np.ndarray:
    """(n, 3) ``u = dh/dp_local . R^T V``: the change of each reading per second of time-stamp error
    (Ulrich eq. 20 in the reading's components).  Rows whose reading lacks an angle take the direction of
    the others' median (only the present components' entries are used)."""
    pose = TrackerPose.of(tracker)
    local_velocity = np.asarray(velocity_m_s, float) @ np.asarray(pose.rotation, float)  # R^T V, row-wise
    if instrument_of(tracker).name == "cartesian":
        return local_velocity
    r = reading_distances(tracker, readings)
    azimuth = np.where(np.isnan(readings[:, 1]), 0.0, readings[:, 1])
    zenith = np.where(np.isnan(readings[:, 2]), np.pi / 2, readings[:, 2])
    local = point_from_reading(r, azimuth, zenith)
    jacobian = reading_jacobian(local)  # (n, 3, 3): d(range, azimuth, zenith) / d(local point)
    return np.einsum("nij,nj->ni", jacobian, local_velocity)


def is_noise_parameter(name: str) -> bool:
    """Whether a ``parameters.json`` name is a noise estimate's (``T1.sigma_range_m``, ``T1.sigma_time_s``,
    ``T1.noise_dof``, ``motion.psd.ca``, ``motion.dof``, ...), not an instrument unknown."""
    if name.startswith(("motion.psd.", "motion.speed_scale.")) or name == "motion.dof":
        return True
    quantity = name.split(".", 1)[-1]
    return quantity.startswith(("sigma_", "correlation_")) or quantity == "noise_dof"


def read_noise_model(path, scene: Scene) -> NoiseModel:
    """The :class:`NoiseModel` of a ``parameters.json`` at ``path`` (:func:`noise_model_from_parameters`), for
    ``replay --noise-from``, ``lt.smooth(noise=path)`` and ``lt.Replay(noise=path)``.  Raises
    :class:`~lt_graph.errors.InputError` for a bad file or one that holds no noise estimate."""
    from ..errors import InputError
    from ..io.parameters import read_parameters

    model = noise_model_from_parameters(read_parameters(path), scene)
    if model is None:
        raise InputError(str(path), "holds no noise estimate (no T1.sigma_range_m, T1.sigma_time_s, motion.psd.*: "
                         "a parameters.json of smooth --noise estimate)")
    return model


def noise_model_from_parameters(parameters, scene: Scene) -> NoiseModel | None:
    """The :class:`NoiseModel` a ``parameters.json`` of an estimate holds (``T1.sigma_range_m``,
    ``T1.sigma_range_m_per_m``, ``T1.sigma_time_s``, ``T1.noise_dof``, ``motion.psd.ca``, ``motion.dof``,
    ``motion.speed_scale.1_10mm_s``, ...), for a later
    smooth or replay; None when it holds no noise estimate.  Components it does not name keep the scene's."""
    values = {p.name: p.value for p in parameters.parameters if not np.ndim(p.value)}
    trackers: dict[str, TrackerNoise] = {}
    dof = None
    for tracker in scene.trackers:
        kind = "cartesian" if instrument_of(tracker).name == "cartesian" else "spherical"
        names = COMPONENTS[kind]
        keys = [f"{tracker.id}.sigma_{n}" for n in names]
        per_metre_keys = [f"{tracker.id}.sigma_{n}_per_m" for n in names]
        time_key = f"{tracker.id}.sigma_time_s"
        correlation_keys = [f"{tracker.id}.{n}" for n in correlation_names(kind)]
        if not any(k in values for k in keys + per_metre_keys + [time_key] + correlation_keys):
            continue
        base = tracker.cartesian_sigmas if kind == "cartesian" else tracker.measurement_sigmas
        floor = tuple(float(values.get(k, np.nan_to_num(b))) for k, b in zip(keys, base))
        per_metre = tuple(float(values.get(k, 0.0)) for k in per_metre_keys)
        correlation = tuple(float(values.get(k, 0.0)) for k in correlation_keys)
        trackers[tracker.id] = TrackerNoise(floor, per_metre, float(values.get(time_key, 0.0)), correlation)
        if f"{tracker.id}.noise_dof" in values:
            dof = float(values[f"{tracker.id}.noise_dof"])
    psd = {m: float(values[f"motion.psd.{m}"]) for m in ("cv", "ca", "ct", "rest") if f"motion.psd.{m}" in values}
    if not trackers and not psd:
        return None
    motion_dof = float(values["motion.dof"]) if "motion.dof" in values else None
    speed = {c: float(values[f"motion.speed_scale.{name}"]) for c, name in enumerate(CLASS_NAMES)
             if f"motion.speed_scale.{name}" in values}
    return NoiseModel(trackers, dof, psd or None, motion_dof, speed or None)

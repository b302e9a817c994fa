"""The static calibration of :mod:`lt_graph.graph.calibration` evaluated per tracker in numpy, solved by its arrow.

:func:`lt_graph.graph.build.build` makes one GTSAM ``CustomFactor`` per reading; a gimbal-mirror reading's
factor calls the mirror model (:mod:`lt_graph.models.gimbal_mirror`) once per linearisation, from Python,
and that model is most of a calibration's time.  :class:`CalibrationProblem` is the same graph with the
gimbal-mirror readings held as arrays: every tracker's rows are evaluated by *one* call of the same model
functions (they broadcast over readings), with the Jacobians of
:func:`factors.distance_sphere.gimbal_reading_factor` (angles and distance: ``pose^-1 r - P(reading)``,
whitened by ``J S J^T`` at the noise values) and :func:`factors.distance_sphere.distance_sphere_factor`
(distance only: ``|R c + t - r| - (l_m + l_r - l_s)``).  Everything else (the scene's priors, the
point-on-plane factors, readings of other instruments) stays a GTSAM factor, linearised by GTSAM and
scattered into the blocks.  A test holds the batched residuals and Jacobians equal to the factors' to 1e-12.

The unknowns are in the arrow structure of :class:`lt_graph.graph.arrow.ArrowSystem` without a chain: the
target points are the independent local blocks (3 each), the instrument unknowns and planes the border.
The problem implements what :func:`lt_graph.graph.batch_solver.optimize_batched` asks of a problem
(``initial``, ``error``, ``linearize_factored``, ``retract``), so the Levenberg-Marquardt loop is that one,
the rules of :func:`lt_graph.graph.solver.optimize`.  Two additions make it the same iteration as the
GTSAM path's (:func:`optimize_calibration`):

* **diagonal damping** (``SolverParams.diagonal_damping``: ``lambda clamp(diag(H))`` instead of ``lambda I``,
  what calibrate uses) is identity damping in the Jacobi-scaled variables ``y = D^(1/2) x``: the system is
  handed to the solver scaled (``D^-1/2 H D^-1/2``, ``D^-1/2 g``) and its step scaled back in
  :meth:`CalibrationProblem.retract`.  The linearised decrease the loop computes from the scaled step,
  ``-g^T delta / 2 + lambda |delta|^2 / 2``, is then ``-g^T dx / 2 + lambda dx^T D dx / 2``, GTSAM's.
* a rejected step repeats the linearisation at the same values with a larger lambda: the undamped blocks
  of the last linearisation are kept and copied instead of evaluated again.

Marginals come from the same elimination (:meth:`ArrowSystem.marginals`: every point's 3 x 3, the border's
joint covariance), the observability from the measurement rows with the points projected out per point
(:func:`observability`, the steps of :func:`lt_graph.graph.observability.analyse`).
"""

from __future__ import annotations

import gtsam
import numpy as np
from numba import njit

from factors.plane import plane_from_scene, scene_from_plane

from ..models import gimbal_mirror
from ..models.instruments import GimbalMirror
from ..models.readings import instrument_of
from ..types import Log, Scene
from . import keys as K
from .arrow import ArrowSystem, NotPositiveDefinite
from .batch_solver import optimize_batched
from .batched import BatchValues, whitened_factor_rows
from .build import ModelGraph, build, plane_factor, reading_factor, row_covariances, scene_unknowns
from .marginals import StructuredMarginals
from .model_observability import _named_maps, gauge_directions
from .observability import ZERO_RELATIVE, Observability, analyse_reduced
from .solver import SolverParams, SolverResult

__all__ = ["CalibrationProblem", "DeferredCalibrationGraph", "GimbalGroup", "optimize_calibration", "supported",
           "sqrt_informations", "observability"]

N_MIRROR = gimbal_mirror.N_PARAMS
POSE, OFFSET, MIRROR = 0, 6, 7  # the border slots of a gimbal reading: pose (6, GTSAM's tangent), l_r, mirror (9)
SLOTS = 7 + N_MIRROR
_STATE_DIM = 10  # the (empty) chain's state size, as the smoother's


def supported(log: Log, scene: Scene) -> bool:
    """Whether :func:`lt_graph.graph.calibration.calibrate` takes this engine by default: every static log whose
    gimbal-mirror rows carry complete readings (range and both joint angles; the rows of other instruments go
    through their GTSAM factors inside the arrowhead elimination, which is linear in the points and faster at
    scale).  A gimbal-mirror row lacking a component goes to the GTSAM engine, whose graph names what is
    missing."""
    if len(log) == 0 or log.kinematic.any() or (log.point < 0).any():
        return False
    readings = log.readings()
    for k, tracker_id in enumerate(log.tracker_ids):
        if isinstance(instrument_of(scene.tracker(tracker_id)), GimbalMirror):
            if not np.isfinite(readings[log.tracker == k]).all():
                return False
    return True


def sqrt_informations(covariances: np.ndarray) -> np.ndarray:
    """(n, m, m) upper-triangular ``R`` with ``R^T R = covariance^-1``: :func:`factors.noise.sqrt_information`
    for a stack of covariances (the same steps, on the correlation matrices)."""
    q = np.asarray(covariances, float)
    scale = np.sqrt(np.einsum("nii->ni", q))
    corr = q / (scale[:, :, None] * scale[:, None, :])
    lower = np.linalg.cholesky(np.linalg.inv(0.5 * (corr + np.swapaxes(corr, 1, 2))))
    return np.swapaxes(lower, 1, 2) / scale[:, None, :]


@njit(cache=True)
def _householder_r(a):
    """The ``R`` (n, n) of a Householder QR of ``a`` (m, n), m >= n, overwriting ``a``: compiled loops, as
    LAPACK's ``geqrf`` up to the signs of R's rows (the singular values are R's).  A matrix of a few tens of
    columns: a threaded LAPACK call costs more than the arithmetic, and much more on a loaded machine."""
    m, n = a.shape
    v = np.empty(m)
    for k in range(n):
        norm = 0.0
        for i in range(k, m):
            norm += a[i, k] * a[i, k]
        norm = np.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if a[k, k] >= 0.0 else norm
        for i in range(k, m):
            v[i] = a[i, k]
        v[k] -= alpha
        vv = 0.0
        for i in range(k, m):
            vv += v[i] * v[i]
        if vv == 0.0:
            continue
        for j in range(k, n):
            dot = 0.0
            for i in range(k, m):
                dot += v[i] * a[i, j]
            f = 2.0 * dot / vv
            for i in range(k, m):
                a[i, j] -= f * v[i]
    r = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            r[i, j] = a[i, j]
    return r


def _skew_rows(v: np.ndarray) -> np.ndarray:
    """``[v]x`` (n, 3, 3) of rows v (n, 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


class GimbalGroup:
    """One gimbal-mirror tracker's readings: its rows, their points and readings, its unknowns' border columns
    (``cols[slot]``, -1 for a constant), its constants, and the rows' whitening (``(n, 3, 3)`` upper-triangular
    square-root information with angles; ``(n,)`` inverse sigmas of the distance alone)."""

    def __init__(self, problem: CalibrationProblem, setup, rows: np.ndarray, readings: np.ndarray,
                 sigmas: np.ndarray):
        self.rows = rows
        self.target = np.array([problem.point_index[int(j)] for j in problem.log.point[rows]], np.int64)
        self.unique_targets = len(np.unique(self.target)) == len(self.target)
        self.l_m, self.theta1, self.theta2 = (np.ascontiguousarray(readings[:, a]) for a in range(3))
        self.sigmas = sigmas  # (n, 3): each row's (s_lm, s_theta1, s_theta2)
        self.angles = problem.angles
        self.pose_key = setup.pose if not isinstance(setup.pose, gtsam.Pose3) else None
        if self.pose_key is None:
            self.rotation0 = np.asarray(setup.pose.rotation().matrix(), float)
            self.translation0 = np.asarray(setup.pose.translation(), float)
        self.offset_key, self.mirror_key = setup.offset_key, setup.parameters_key
        self.l_r0 = float(setup.range_offset_m)
        self.rho0 = np.asarray(setup.parameters, float).reshape(N_MIRROR)
        cols = np.full(SLOTS, -1, np.int64)
        for key, slot, dim in ((self.pose_key, POSE, 6), (self.offset_key, OFFSET, 1), (self.mirror_key, MIRROR,
                                                                                       N_MIRROR)):
            if key is not None:
                cols[slot:slot + dim] = problem.border_offsets[key] + np.arange(dim)
        self.used = np.flatnonzero(cols >= 0)  # the slots that are unknowns
        self.cols = cols[self.used]  # their border columns
        self.variable_model = self.offset_key is not None or self.mirror_key is not None
        if not self.variable_model:  # the model's output is a constant of the reading
            if self.angles:
                self.p_fixed = np.asarray(gimbal_mirror.target_from_reading(self.l_m, self.theta1, self.theta2,
                                                                            self.rho0, self.l_r0), float)
            else:
                self.c_fixed = np.asarray(gimbal_mirror.incidence_point(self.theta1, self.theta2, self.rho0), float)
                self.ls_fixed = np.asarray(gimbal_mirror.path_change(self.theta1, self.theta2, self.rho0), float)
        elif self.mirror_key is None and not self.angles:
            self.c_fixed = np.asarray(gimbal_mirror.incidence_point(self.theta1, self.theta2, self.rho0), float)
            self.ls_fixed = np.asarray(gimbal_mirror.path_change(self.theta1, self.theta2, self.rho0), float)
        self.set_noise(setup.parameters, setup.range_offset_m)

    def set_noise(self, mirror_params, beam_length_offset_m: float) -> None:
        """The rows' whitening: ``J S J^T`` at these mirror parameters and offset (angles), or the range sigma."""
        if self.angles:  # as factors.distance_sphere.gimbal_reading_noise, for every row at once
            j_read, _ = gimbal_mirror.target_jacobians(self.l_m, self.theta1, self.theta2,
                                                       np.asarray(mirror_params, float), float(beam_length_offset_m))
            s2 = self.sigmas ** 2
            covariance = np.einsum("nij,nj,nkj->nik", j_read, s2, j_read)
            self.whiten = sqrt_informations(covariance)
        else:
            self.whiten = 1.0 / self.sigmas[:, 0]

    # ------------------------------------------------------------------ evaluation
    def _unknowns(self, border: gtsam.Values):
        if self.pose_key is None:
            rotation, translation = self.rotation0, self.translation0
        else:
            pose = border.atPose3(self.pose_key)
            rotation, translation = np.asarray(pose.rotation().matrix(), float), np.asarray(pose.translation(), float)
        l_r = border.atDouble(self.offset_key) if self.offset_key is not None else self.l_r0
        rho = np.asarray(border.atVector(self.mirror_key), float) if self.mirror_key is not None else self.rho0
        return rotation, translation, l_r, rho

    def evaluate(self, points: np.ndarray, border: gtsam.Values, jacobians: bool):
        """``(e, whitened e, A_point, A_border)``: the rows' residuals (n, m) as the factors' ``unwhitenedError``
        (m = 3 with angles, 1 without), whitened, and the whitened Jacobians on the point (n, m, 3) and on the
        used border slots (n, m, len(used)); without ``jacobians`` the last two are None."""
        rotation, translation, l_r, rho = self._unknowns(border)
        p = points[self.target]
        if self.angles:
            e, j_point, j_slots = self._reading(p, rotation, translation, l_r, rho, jacobians)
            we = np.einsum("nij,nj->ni", self.whiten, e)
            if not jacobians:
                return e, we, None, None
            a_point = self.whiten @ j_point if j_point.ndim == 3 else np.einsum("nij,jk->nik", self.whiten, j_point)
            a_border = self.whiten @ j_slots
            return e, we, a_point, a_border
        e, j_point, j_slots = self._distance(p, rotation, translation, l_r, rho, jacobians)
        w = self.whiten[:, None]
        we = w * e
        if not jacobians:
            return e, we, None, None
        return e, we, w[:, :, None] * j_point, w[:, :, None] * j_slots

    def _reading(self, p, rotation, translation, l_r, rho, jacobians):
        """:func:`factors.distance_sphere.gimbal_reading_factor`: ``R^T (r - t) - P`` and its Jacobians."""
        j_par = None
        if not self.variable_model:
            target = self.p_fixed
        elif jacobians:
            target, _, j_par = gimbal_mirror.target_with_jacobians(self.l_m, self.theta1, self.theta2, rho, l_r)
        else:
            target = gimbal_mirror.target_from_reading(self.l_m, self.theta1, self.theta2, rho, l_r)
        q = (p - translation) @ rotation  # R^T (r - t), row by row
        e = q - target
        if not jacobians:
            return e, None, None
        n = len(p)
        j_slots = np.zeros((n, 3, SLOTS))
        if self.pose_key is not None:  # Pose3.transformTo: [skew(q), -I]
            j_slots[:, :, 0:3] = _skew_rows(q)
            j_slots[:, 0, 3] = j_slots[:, 1, 4] = j_slots[:, 2, 5] = -1.0
        if j_par is not None:
            j_slots[:, :, OFFSET] = -j_par[:, :, N_MIRROR]
            j_slots[:, :, MIRROR:] = -j_par[:, :, :N_MIRROR]
        return e, rotation.T, j_slots[:, :, self.used]

    def _distance(self, p, rotation, translation, l_r, rho, jacobians):
        """:func:`factors.distance_sphere.distance_sphere_factor`: ``|R c + t - r| - (l_m + l_r - l_s)``."""
        dq_dp = dls_dp = None
        if self.mirror_key is None:
            c, l_s = self.c_fixed, self.ls_fixed
        elif not jacobians:
            c = np.asarray(gimbal_mirror.incidence_point(self.theta1, self.theta2, rho), float)
            l_s = np.asarray(gimbal_mirror.path_change(self.theta1, self.theta2, rho), float)
        else:
            c, l_s, _, dq_dp, _, dls_dp = gimbal_mirror.incidence_with_jacobians(self.theta1, self.theta2, rho)
        diff = c @ rotation.T + translation - p
        dist = np.sqrt(np.einsum("ni,ni->n", diff, diff))
        e = (dist - (self.l_m + l_r - l_s))[:, None]
        if not jacobians:
            return e, None, None
        u = diff / dist[:, None]
        v = u @ rotation  # R^T u, row by row: u R
        n = len(p)
        j_slots = np.zeros((n, 1, SLOTS))
        if self.pose_key is not None:  # u [-R skew(c), R] (Pose3.transformFrom)
            j_slots[:, 0, 0:3] = np.cross(c, v)
            j_slots[:, 0, 3:6] = v
        j_slots[:, 0, OFFSET] = -1.0
        if dq_dp is not None:
            j_slots[:, 0, MIRROR:] = np.einsum("ni,nik->nk", v, dq_dp) + dls_dp
        return e, -u[:, None, :], j_slots[:, :, self.used]


class PlaneGroup:
    """The points on one scene plane: :func:`factors.plane.point_on_plane_factor` for all of them, ``n . p + d``
    (``OrientedPlane3``: ``d = -offset``) over the roughness, the plane an unknown (``key``) or held."""

    def __init__(self, problem: CalibrationProblem, plane_id: str, point_ids: list[int]):
        spec = problem.scene.plane(plane_id)
        self.plane_id = plane_id
        self.target = np.array([problem.point_index[j] for j in point_ids], np.int64)
        self.inverse_sigma = 1.0 / float(spec.roughness_m)
        self.key = problem.parts.plane_keys[problem.scene.plane_ids.index(plane_id)]
        if self.key is None:
            self.normal, self.offset = scene_from_plane(plane_from_scene(spec.normal, spec.offset_m))
        else:
            start = problem.border_offsets[self.key]
            self.cols = slice(start, start + 3)

    def evaluate(self, points: np.ndarray, border: gtsam.Values, jacobians: bool):
        """``(e, whitened e, A_point (n, 3), A_plane (n, 3) or None)`` of the plane's points."""
        p = points[self.target]
        if self.key is None:
            normal, e = self.normal, p @ self.normal - self.offset
            basis = None
        else:
            plane = border.atOrientedPlane3(self.key)
            unit = plane.normal()
            normal = np.asarray(unit.point3(), float)
            e = p @ normal + plane.distance()
            basis = np.asarray(unit.basis(), float) if jacobians else None
        we = e * self.inverse_sigma
        if not jacobians:
            return e, we, None, None
        a_point = np.broadcast_to(normal * self.inverse_sigma, p.shape)
        if basis is None:
            return e, we, a_point, None
        a_plane = np.empty((len(p), 3))
        a_plane[:, :2] = p @ basis
        a_plane[:, 2] = 1.0
        return e, we, a_point, a_plane * self.inverse_sigma


class CalibrationProblem:
    """The graph of :func:`lt_graph.graph.build.build` for a static log (same arguments, same model) with the
    gimbal-mirror readings batched per tracker (module docstring)."""

    def __init__(self, log: Log, scene: Scene, initial_points: dict[int, np.ndarray] | None = None, *,
                 angles: bool = True, noise_values: gtsam.Values | None = None):
        if log.kinematic.any() or (log.point < 0).any():
            raise ValueError("the calibration problem takes static readings only (every row names a point)")
        self.log, self.scene, self.angles = log, scene, angles
        self.initial_points = initial_points
        parts = scene_unknowns(scene, noise_values)
        self.parts = parts
        self.unknowns = parts.unknowns
        self.border_keys = [u.key for u in parts.unknowns]
        dims = {int(k): int(d) for k, d in parts.initial.dims().items()}
        self.border_dims = [dims[k] for k in self.border_keys]
        self.border_offsets = dict(zip(self.border_keys, np.concatenate([[0], np.cumsum(self.border_dims)])[:-1]
                                       .astype(int).tolist()))
        self.border_dim = int(sum(self.border_dims))
        self.epoch_keys: list[int] = []
        point_ids = np.unique(log.point)
        self.point_index = {int(j): i for i, j in enumerate(point_ids)}
        self.point_keys = {int(j): K.point(int(j)) for j in point_ids}
        points = np.zeros((len(point_ids), 3))
        for j, i in self.point_index.items():
            guess = None if initial_points is None else initial_points.get(j)
            if guess is not None:
                points[i] = np.asarray(guess, float)
        self.initial = BatchValues(np.zeros((0, _STATE_DIM)), points, gtsam.Values(parts.initial))
        self.noise_values = noise_values

        readings = log.readings()
        covariances = row_covariances(log, scene, readings)
        self.groups: list[GimbalGroup] = []
        self.other = gtsam.NonlinearFactorGraph()
        self.other.push_back(parts.priors)
        self.n_prior_factors = parts.priors.size()
        self.other_reading_index: dict[int, int] = {}  # log row -> index in ``other`` (readings not batched)
        for ti, tracker_id in enumerate(log.tracker_ids):
            setup = parts.tracker(tracker_id)
            rows = np.flatnonzero(log.tracker == ti)
            if not len(rows):
                continue
            if isinstance(setup.instrument, GimbalMirror):
                if not np.isfinite(readings[rows]).all():
                    raise ValueError(f"tracker {tracker_id}: gimbal-mirror readings need the range and both angles")
                sigmas = np.tile(setup.tracker.measurement_sigmas, (len(rows), 1)) if covariances is None else \
                    np.sqrt(np.einsum("nii->ni", covariances[rows]))
                self.groups.append(GimbalGroup(self, setup, rows, readings[rows], sigmas))
                continue
            for row in rows.tolist():  # any other instrument: its GTSAM factor
                self.other_reading_index[row] = self.other.size()
                self.other.add(reading_factor(setup, self.point_keys[int(log.point[row])], None,
                                              readings[row].tolist(), int(log.face[row]), angles=angles,
                                              covariance=None if covariances is None else covariances[row]))
        on_plane: dict[int, list[int]] = {}
        for j in np.unique(log.point[log.plane >= 0]):
            on_plane.setdefault(int(log.plane[np.flatnonzero(log.point == j)[0]]), []).append(int(j))
        self.planes: list[PlaneGroup] = []
        for plane_index, point_ids in on_plane.items():
            plane_id = log.plane_ids[plane_index]
            if scene.plane(plane_id).roughness_m is None:  # the factor says what is missing
                plane_factor(scene, parts, plane_id, self.point_keys[point_ids[0]])
            self.planes.append(PlaneGroup(self, plane_id, point_ids))
        self._layout = []  # per factor of ``other``, per key: (role, index, dim), 'p' point or 'b' border offset
        point_of_key = {key: self.point_index[j] for j, key in self.point_keys.items()}
        border_dim_of = dict(zip(self.border_keys, self.border_dims))
        for i in range(self.other.size()):
            roles = []
            for key in self.other.at(i).keys():
                key = int(key)
                roles.append(("p", point_of_key[key], 3) if key in point_of_key else
                             ("b", self.border_offsets[key], border_dim_of[key]))
            self._layout.append(roles)
        touched = sorted({index for roles in self._layout for role, index, _ in roles if role == "p"})
        key_of = {i: key for key, i in point_of_key.items()}
        self._other_points = [(i, key_of[i]) for i in touched]
        self.diagonal_damping = False
        self.min_diagonal, self.max_diagonal = 1e-6, 1e32
        self._workspace: ArrowSystem | None = None
        self._kept = None  # the undamped blocks of the last linearisation and the values they were made at
        self._scale = None  # (points (P, 3), border (b,)): D^-1/2 of the last diagonally damped system

    # ------------------------------------------------------------------ noise
    def with_noise_at(self, values: BatchValues) -> CalibrationProblem:
        """The same problem with the gimbal-mirror readings' noise ``J S J^T`` at ``values``' mirror parameters and
        offsets (``build(noise_values=...)``; the priors stay the scene's)."""
        other = CalibrationProblem.__new__(CalibrationProblem)
        other.__dict__.update(self.__dict__)
        other.noise_values = gtsam.Values(values.border)
        other.parts = scene_unknowns(self.scene, other.noise_values)
        other.groups = []
        for group in self.groups:
            copy = GimbalGroup.__new__(GimbalGroup)
            copy.__dict__.update(group.__dict__)
            setup = other.parts.tracker(self.log.tracker_ids[int(self.log.tracker[group.rows[0]])])
            copy.set_noise(setup.parameters, setup.range_offset_m)
            other.groups.append(copy)
        other._workspace, other._kept, other._scale = None, None, None
        return other

    # ------------------------------------------------------------------ the solver's interface
    def error(self, values: BatchValues) -> float:
        """The nonlinear error, ``graph.error`` of the equivalent GTSAM graph."""
        total = 0.0
        for group in self.groups:
            _, we, _, _ = group.evaluate(values.points, values.border, False)
            total += 0.5 * float(np.einsum("ni,ni->", we, we))
        for plane in self.planes:
            _, we, _, _ = plane.evaluate(values.points, values.border, False)
            total += 0.5 * float(we @ we)
        if self.other.size():
            total += self.other.error(self._other_values(values))
        return total

    def _other_values(self, values: BatchValues) -> gtsam.Values:
        """What the GTSAM-evaluated factors read: the border and the points they touch."""
        out = gtsam.Values(values.border)
        for i, key in self._other_points:
            out.insert(key, values.points[i])
        return out

    def linearize(self, values: BatchValues, measurement_only: bool = False) -> tuple[ArrowSystem, float]:
        """The Gauss-Newton blocks at ``values`` (undamped, unscaled, a new system) and the linearised error at
        zero; ``measurement_only``: without the scene's priors."""
        system = ArrowSystem.zeros(0, _STATE_DIM, len(self.point_index), 3, self.border_dim)
        linear = self._accumulate(values, system, self.n_prior_factors if measurement_only else 0)
        return system, linear

    def _accumulate(self, values: BatchValues, system: ArrowSystem, first_other: int = 0) -> float:
        total = 0.0
        D, B, g = system.point_diagonal, system.point_border, system.point_gradient
        C, gb = system.border, system.border_gradient
        for group in self.groups:
            _, we, a_point, a_border = group.evaluate(values.points, values.border, True)
            total += 0.5 * float(np.einsum("ni,ni->", we, we))
            hpp = np.einsum("nri,nrj->nij", a_point, a_point)
            gp = np.einsum("nri,nr->ni", a_point, we)
            cols = group.cols
            hpb = np.einsum("nri,nrj->nij", a_point, a_border) if len(cols) else None
            if group.unique_targets:
                D[group.target] += hpp
                g[group.target] += gp
                if hpb is not None:
                    block = B[group.target]
                    block[:, :, cols] += hpb
                    B[group.target] = block
            else:
                np.add.at(D, group.target, hpp)
                np.add.at(g, group.target, gp)
                if hpb is not None:
                    block = np.zeros((len(self.point_index), 3, len(cols)))
                    np.add.at(block, group.target, hpb)
                    B[:, :, cols] += block
            if len(cols):
                C[np.ix_(cols, cols)] += np.einsum("nri,nrj->ij", a_border, a_border)
                gb[cols] += np.einsum("nri,nr->i", a_border, we)
        for plane in self.planes:
            _, we, a_point, a_plane = plane.evaluate(values.points, values.border, True)
            total += 0.5 * float(we @ we)
            np.add.at(D, plane.target, a_point[:, :, None] * a_point[:, None, :])
            np.add.at(g, plane.target, a_point * we[:, None])
            if plane.key is not None:
                cols = plane.cols
                np.add.at(B, (plane.target, slice(None), slice(cols.start, cols.stop)),
                          a_point[:, :, None] * a_plane[:, None, :])
                C[cols, cols] += a_plane.T @ a_plane
                gb[cols] += a_plane.T @ we
        if self.other.size() > first_other:
            total += self._scatter_other(self._other_values(values), system, first_other)
        return total

    def other_linear_blocks(self, gvalues: gtsam.Values, first: int = 0):
        """Each GTSAM-evaluated factor from ``first`` on, linearised: ``(b, [((role, index), A block), ...])``."""
        linear_graph = self.other.linearize(gvalues)
        for i in range(first, len(self._layout)):
            a, b = linear_graph.at(i).jacobian()
            a, b = np.asarray(a, float), np.asarray(b, float)
            blocks, start = [], 0
            for role, index, dim in self._layout[i]:
                blocks.append(((role, index), a[:, start:start + dim]))
                start += dim
            yield b, blocks

    def _scatter_other(self, gvalues: gtsam.Values, system: ArrowSystem, first: int = 0) -> float:
        total = 0.0
        for b, blocks in self.other_linear_blocks(gvalues, first):
            total += 0.5 * float(b @ b)
            for (ra, ia), ja in blocks:
                grad = -(ja.T @ b)
                if ra == "p":
                    system.point_gradient[ia] += grad
                else:
                    system.border_gradient[ia:ia + ja.shape[1]] += grad
                for (rb, ib), jb in blocks:
                    if ra == "b" and rb == "b":
                        system.border[ia:ia + ja.shape[1], ib:ib + jb.shape[1]] += ja.T @ jb
                    elif ra == "p" and rb == "b":
                        system.point_border[ia, :, ib:ib + jb.shape[1]] += ja.T @ jb
                    elif ra == "p" and rb == "p":
                        if ia != ib:
                            raise ValueError("a factor couples two points: outside the arrow structure")
                        system.point_diagonal[ia] += ja.T @ jb
        return total

    def _border_vector(self, border: gtsam.Values) -> np.ndarray:
        """The border's values as one flat vector (to recognise values seen before)."""
        parts = []
        for unknown in self.unknowns:
            key = unknown.key
            if unknown.kind == "pose":
                parts.append(np.asarray(border.atPose3(key).matrix(), float).ravel())
            elif unknown.kind in ("latency", "range_offset"):
                parts.append(np.array([border.atDouble(key)]))
            elif unknown.kind == "plane":
                parts.append(np.asarray(border.atOrientedPlane3(key).planeCoefficients(), float))
            else:
                parts.append(np.asarray(border.atVector(key), float))
        return np.concatenate(parts) if parts else np.zeros(0)

    def _same_values(self, values: BatchValues) -> bool:
        if self._kept is None:
            return False
        return np.array_equal(self._kept[1], values.points) and \
            np.array_equal(self._kept[2], self._border_vector(values.border))

    def linearize_factored(self, values: BatchValues, lam: float) -> tuple[ArrowSystem, float]:
        """The blocks at ``values`` ready for :meth:`ArrowSystem.solve` with ``lam`` (the solver's call): into the
        workspace, from the kept blocks when ``values`` are those of the last call; scaled by ``D^-1/2`` with
        diagonal damping (module docstring)."""
        if not self._same_values(values):
            system, linear = self.linearize(values)
            scale = None
            if self.diagonal_damping:  # GTSAM: lambda * clamp(diag(J^T J)) on every variable
                diagonal_points = np.clip(np.einsum("nii->ni", system.point_diagonal), self.min_diagonal,
                                          self.max_diagonal)
                diagonal_border = np.clip(np.diag(system.border), self.min_diagonal, self.max_diagonal)
                sp, sb = 1.0 / np.sqrt(diagonal_points), 1.0 / np.sqrt(diagonal_border)
                system.point_diagonal *= sp[:, :, None] * sp[:, None, :]
                system.point_border *= sp[:, :, None] * sb[None, None, :]
                system.point_gradient *= sp
                system.border *= sb[:, None] * sb[None, :]
                system.border_gradient *= sb
                scale = (sp, sb)
            self._kept = (system, values.points.copy(), self._border_vector(values.border), linear, scale)
            self._workspace = ArrowSystem.zeros(0, _STATE_DIM, len(self.point_index), 3, self.border_dim)
        kept, _, _, linear, scale = self._kept
        work = self._workspace
        for name in ("point_diagonal", "point_border", "point_gradient", "border", "border_gradient"):
            np.copyto(getattr(work, name), getattr(kept, name))
        work.factored = work.chain_factored = False
        self._scale = scale
        return work, linear

    def retract(self, values: BatchValues, delta, out: BatchValues | None = None) -> BatchValues:
        """``values`` moved by ``delta`` (chain, points, border) of the last :meth:`linearize_factored`'s system
        (scaled back to the variables with diagonal damping); into ``out``'s arrays when given."""
        _, points, border = delta
        if self._scale is not None:
            points, border = points * self._scale[0], border * self._scale[1]
        vector = gtsam.VectorValues()
        for key, dim in zip(self.border_keys, self.border_dims):
            start = self.border_offsets[key]
            vector.insert(key, np.asarray(border[start:start + dim], float))
        moved = values.border.retract(vector) if self.border_keys else gtsam.Values(values.border)
        if out is None:
            return BatchValues(values.states.copy(), values.points + points, moved)
        np.add(values.points, points, out=out.points)
        out.border = moved
        return out

    # ------------------------------------------------------------------ results
    def marginals(self, values: BatchValues) -> StructuredMarginals | None:
        """Every point's covariance and the border's joint covariance at ``values``; None when a pivot of the
        elimination is not positive (the caller then asks GTSAM, whose marginals fall back to QR)."""
        system, _ = self.linearize(values)
        try:
            _, points, border = system.marginals(np.zeros(0, np.int64))
        except NotPositiveDefinite:
            return None
        point_keys = [self.point_keys[j] for j in sorted(self.point_index, key=self.point_index.get)]
        return StructuredMarginals([], np.zeros((0, 3, 3)), point_keys, points, self.border_keys, self.border_dims,
                                   border)

    def whitened_residuals(self, values: BatchValues) -> np.ndarray:
        """(n_rows, 3) as :func:`lt_graph.graph.smoother.whitened_residuals`: a gimbal-mirror reading's 3-D point
        residual as it is (the distance alone in column 0), NaN elsewhere."""
        out = np.full((len(self.log), 3), np.nan)
        for group in self.groups:
            _, we, _, _ = group.evaluate(values.points, values.border, False)
            out[group.rows, :we.shape[1]] = we
        if self.other_reading_index:
            whitened_factor_rows(self.other, self.other_reading_index, self._other_values(values), self.log, out)
        return out

    def gtsam_values(self, values: BatchValues) -> gtsam.Values:
        """Every variable in one ``gtsam.Values`` (the keys of :func:`~lt_graph.graph.build.build`)."""
        out = gtsam.Values(values.border)
        for j, key in self.point_keys.items():
            out.insert(key, values.points[self.point_index[j]])
        return out

    def measurement_rows(self, values: BatchValues) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The whitened measurement Jacobian (priors left out) by rows: each row's point (-1: none), its point
        columns (rows, 3) and its border columns (rows, b)."""
        point, a_points, a_border = [], [], []
        for group in self.groups:
            _, _, a_point, a_slots = group.evaluate(values.points, values.border, True)
            m = a_point.shape[1]
            full = np.zeros((len(group.rows), m, self.border_dim))
            full[:, :, group.cols] = a_slots
            point.append(np.repeat(group.target, m))
            a_points.append(a_point.reshape(-1, 3))
            a_border.append(full.reshape(-1, self.border_dim))
        for plane in self.planes:
            _, _, a_point, a_plane = plane.evaluate(values.points, values.border, True)
            full = np.zeros((len(plane.target), self.border_dim))
            if plane.key is not None:
                full[:, plane.cols] = a_plane
            point.append(plane.target)
            a_points.append(a_point)
            a_border.append(full)
        if self.other.size() > self.n_prior_factors:
            for _, blocks in self.other_linear_blocks(self._other_values(values), self.n_prior_factors):
                rows = blocks[0][1].shape[0]
                ap, ab, index = np.zeros((rows, 3)), np.zeros((rows, self.border_dim)), -1
                for (role, i), a in blocks:
                    if role == "p":
                        ap, index = ap + a, i
                    else:
                        ab[:, i:i + a.shape[1]] += a
                point.append(np.full(rows, index, np.int64))
                a_points.append(ap)
                a_border.append(ab)
        if not point:
            return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, self.border_dim))
        return np.concatenate(point), np.vstack(a_points), np.vstack(a_border)


def optimize_calibration(problem: CalibrationProblem, initial: BatchValues, params: SolverParams) -> SolverResult:
    """:func:`lt_graph.graph.batch_solver.optimize_batched` on the problem with ``params``' damping (diagonal or
    not: module docstring); the result's ``values`` is a ``BatchValues``."""
    problem.diagonal_damping = bool(params.diagonal_damping)
    problem.min_diagonal, problem.max_diagonal = params.min_diagonal, params.max_diagonal
    problem._kept = None
    try:
        return optimize_batched(problem, initial, params)
    finally:
        problem._kept, problem._scale = None, None


def observability(problem: CalibrationProblem, values: BatchValues, scene: Scene, model: ModelGraph) -> Observability:
    """:func:`lt_graph.graph.model_observability.observability_of` on the problem at ``values``: the whitened
    measurement Jacobian (priors left out), its parameter columns named (:func:`_named_maps`), every column scaled
    to unit norm (one at rounding level, 1e-9 of the largest, is no column), the points projected out of the
    parameter columns point by point (they touch no other point), the rest by
    :func:`lt_graph.graph.observability.analyse_reduced` from the ``R`` of the reduced rows.  The steps of
    :func:`lt_graph.graph.observability.analyse`, which does the projection with a sparse LU of all points."""
    named = _named_maps(model, values.border, scene)
    names: list[str] = []
    blocks = []
    for unknown in model.unknowns:
        component_names, _, to_tangent = named[unknown.key]
        if not component_names:
            continue
        block = np.zeros((problem.border_dim, len(component_names)))
        start = problem.border_offsets[unknown.key]
        block[start:start + to_tangent.shape[0]] = to_tangent
        blocks.append(block)
        names += component_names
    transform = np.hstack(blocks) if blocks else np.zeros((problem.border_dim, 0))
    point, a_points, a_border = problem.measurement_rows(values)
    a_parameters = a_border @ transform
    n_points = len(problem.point_index)
    has_point = point >= 0
    point_norms = np.zeros((n_points, 3))
    np.add.at(point_norms, point[has_point], a_points[has_point] ** 2)
    point_norms = np.sqrt(point_norms)
    norms = np.sqrt(np.einsum("ij,ij->j", a_parameters, a_parameters))
    top = max(norms.max(initial=0.0), point_norms.max(initial=0.0))
    norms = np.where(norms > ZERO_RELATIVE * top, norms, 0.0)
    point_norms = np.where(point_norms > ZERO_RELATIVE * top, point_norms, 0.0)
    a_parameters = a_parameters * np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0)[None, :]
    point_scale = np.where(point_norms > 0, 1.0 / np.where(point_norms > 0, point_norms, 1.0), 0.0)
    a_points = np.where(has_point[:, None], a_points * point_scale[np.maximum(point, 0)], 0.0)
    notes: list[str] = []
    h_nn = np.zeros((n_points, 3, 3))
    h_np = np.zeros((n_points, 3, len(names)))
    np.add.at(h_nn, point[has_point], np.einsum("ri,rj->rij", a_points[has_point], a_points[has_point]))
    np.add.at(h_np, point[has_point], np.einsum("ri,rj->rij", a_points[has_point], a_parameters[has_point]))
    zero = point_norms == 0
    if zero.any():
        notes.append(f"{int(zero.sum())} state or point components are touched by no measurement")
        h_nn[:, [0, 1, 2], [0, 1, 2]] += zero
    try:
        solved = np.linalg.solve(h_nn, h_np) if n_points else h_np
        if not np.all(np.isfinite(solved)):
            raise np.linalg.LinAlgError("singular")
    except np.linalg.LinAlgError:
        notes.append("the states or points are not all determined by the data even with every parameter known")
        ridge = 1e-12 * max(1.0, float(np.einsum("nii->ni", h_nn).max(initial=0.0)))
        solved = np.linalg.solve(h_nn + ridge * np.eye(3), h_np)
    reduced = a_parameters.copy()
    reduced[has_point] -= np.einsum("ri,rij->rj", a_points[has_point], solved[point[has_point]])
    if reduced.shape[1] and reduced.shape[0] > reduced.shape[1]:
        reduced = _householder_r(np.ascontiguousarray(reduced))
    return analyse_reduced(reduced, tuple(names), norms, notes,
                           gauges=lambda: gauge_directions(model, values.border, scene, named))


class DeferredCalibrationGraph(ModelGraph):
    """A :class:`ModelGraph` of a batched calibration: its layout at once, its GTSAM graph (with the noise the
    solve used) on first use."""

    def __init__(self, problem: CalibrationProblem):
        self._problem = problem
        self._built: ModelGraph | None = None
        self.epoch_times = np.zeros(0)
        self.epoch_keys = []
        self.interval_modes = []
        self.point_keys = problem.point_keys
        self.unknowns = problem.unknowns
        n_priors = problem.n_prior_factors
        self.prior_factors = np.arange(n_priors, dtype=int)
        self.motion_factors = np.zeros(0, dtype=int)
        self.reading_rows = np.arange(len(problem.log), dtype=int)
        self.reading_factors = n_priors + self.reading_rows

    def _model(self) -> ModelGraph:
        if self._built is None:
            p = self._problem
            self._built = build(p.log, p.scene, initial_points=p.initial_points, angles=p.angles,
                                noise_values=p.noise_values)
        return self._built

    @property
    def graph(self) -> gtsam.NonlinearFactorGraph:
        return self._model().graph

    @property
    def initial(self) -> gtsam.Values:
        return self._model().initial


"""Zhuang et al. section 3 set-ups for the observability tests, built exactly at the truth.

Every scene here states the *true* poses, offsets, mirror parameters and planes as its initial
guesses, and the points are given their true positions, so that the graph's initial
``Values`` are the truth and :func:`lt_graph.graph.model_observability.observability_of`
is evaluated exactly there (the readings are noise-free, every residual is zero).

Geometry (Zhuang section 4.1): the planes of Table 1, the tracker poses of Table 3, the
gimbal-mirror parameters of Table 2; points drawn on the planes over the patch of
:mod:`lt_graph.sim.multibeam` (y in [-0.3, 0.3] m, z in [-0.45, 0.05] m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gtsam
import numpy as np

from lt_graph.graph import keys as K
from lt_graph.graph.build import ModelGraph, build
from lt_graph.graph.model_observability import (
    measurement_graph,
    named_columns,
    observability_of,
)
from lt_graph.graph.observability import Observability
from lt_graph.io.log import Log
from lt_graph.io.scene import PlaneSpec, Scene, TrackerSpec
from lt_graph.models import gimbal_mirror
from lt_graph.models.frames import rotation_from_rpy, to_tracker
from lt_graph.sim import multibeam

SIGMA_RANGE_M = 1e-6
SIGMA_ANGLE_RAD = 30e-6 / math.sqrt(3)
ROUGHNESS_M = 10e-6 / math.sqrt(3)
NOISE_FLOOR = 1e-7
"""Singular values from ``sqrt(eig(Schur complement))`` carry an absolute error of about
``sqrt(eps) * s_max`` ~ 1.5e-8 s_max: a true zero comes out anywhere in [0, ~3e-8] s_max."""

TABLE1_PLANES = tuple((pid, normal.copy(), float(offset)) for pid, normal, offset in multibeam.PLANES)
TABLE3_POSES = tuple((tid, position.copy(), np.radians(rpy_deg)) for tid, position, rpy_deg in multibeam.TRACKERS)


def points_on_planes(planes: Sequence[tuple[str, np.ndarray, float]], per_plane: int, seed: int = 0):
    """``per_plane`` points exactly on each plane ``n . p = a`` (no roughness): (points (n, 3), plane index (n,))."""
    rng = np.random.default_rng(seed)
    points, index = [], []
    for k, (_, normal, offset) in enumerate(planes):
        y = rng.uniform(*multibeam.PATCH_Y_M, per_plane)
        z = rng.uniform(*multibeam.PATCH_Z_M, per_plane)
        x = (offset - normal[1] * y - normal[2] * z) / normal[0]
        points.append(np.column_stack([x, y, z]))
        index += [k] * per_plane
    return np.vstack(points), np.array(index)


def spherical_tracker(tid: str, position, rpy_rad=(0.0, 0.0, 0.0), *, reference: bool = False,
                      position_sigma: float | None = None, rotation_sigma: float | None = None,
                      range_kind: str = "absolute", range_offset_m: float = 0.0,
                      range_offset_sigma: float | None = None, latency_sigma: float | None = None) -> TrackerSpec:
    return TrackerSpec(
        id=tid, model="spherical", range_kind=range_kind, reference=reference,
        position_m=tuple(float(v) for v in position), rotation_rpy_rad=tuple(float(v) for v in rpy_rad),
        sigma_range_m=SIGMA_RANGE_M, sigma_azimuth_rad=SIGMA_ANGLE_RAD, sigma_zenith_rad=SIGMA_ANGLE_RAD,
        position_sigma_m=position_sigma, rotation_sigma_rad=rotation_sigma,
        latency_sigma_s=latency_sigma, range_offset_m=range_offset_m, range_offset_sigma_m=range_offset_sigma,
    )


def gimbal_tracker(tid: str, position, rpy_rad, alignment: dict, *, reference: bool = False,
                   position_sigma: float | None = None, rotation_sigma: float | None = None,
                   range_offset_sigma: float | None = None, alignment_sigma: dict | None = None) -> TrackerSpec:
    return TrackerSpec(
        id=tid, model="gimbal-mirror", range_kind="relative", reference=reference,
        position_m=tuple(float(v) for v in position), rotation_rpy_rad=tuple(float(v) for v in rpy_rad),
        sigma_range_m=SIGMA_RANGE_M, sigma_azimuth_rad=SIGMA_ANGLE_RAD, sigma_zenith_rad=SIGMA_ANGLE_RAD,
        position_sigma_m=position_sigma, rotation_sigma_rad=rotation_sigma,
        range_offset_m=gimbal_mirror.TABLE2_BEAM_LENGTH_OFFSET_M, range_offset_sigma_m=range_offset_sigma,
        alignment=dict(alignment), alignment_sigma=dict(alignment_sigma or {}),
    )


def plane_specs(planes, *, free: bool = False) -> tuple[PlaneSpec, ...]:
    """Scene planes at their true values; ``free``: normal and offset estimated."""
    return tuple(PlaneSpec(id=pid, normal=tuple(float(v) for v in normal), offset_m=float(offset),
                           roughness_m=ROUGHNESS_M, normal_sigma_rad=0.01 if free else None,
                           offset_sigma_m=1e-3 if free else None) for pid, normal, offset in planes)


def static_log(scene: Scene, points: np.ndarray, plane_index: np.ndarray | None, *, angles: bool) -> Log:
    """Noise-free readings of every point by every tracker of the scene, at the scene's (true) values.

    Spherical trackers: ``|q|`` (less the range offset for a relative range), and the angles of
    ``q`` when ``angles``; gimbal-mirror trackers: the interferometer reading and the joint angles
    (:func:`lt_graph.models.gimbal_mirror.reading_from_target`); ``angles`` False leaves the
    angle cells empty.  ``plane_index`` None: free points (no plane column).
    """
    n = len(points)
    cols = {k: [] for k in ("time", "tracker", "range", "az", "zen", "point", "plane")}
    for i, tracker in enumerate(scene.trackers):
        rotation = rotation_from_rpy(*tracker.rotation_rpy_rad)
        local = to_tracker(points, rotation, np.asarray(tracker.position_m, float))
        if tracker.model == "gimbal-mirror":
            params = gimbal_mirror.params_from_dict(tracker.alignment)
            rng, az, zen = gimbal_mirror.reading_from_target(local, params, tracker.range_offset_m)
        else:
            rng = np.linalg.norm(local, axis=1) - (tracker.range_offset_m if tracker.range_kind == "relative" else 0.0)
            az = np.arctan2(local[:, 1], local[:, 0])
            zen = np.arctan2(np.hypot(local[:, 0], local[:, 1]), local[:, 2])
        if not angles:
            az, zen = np.full(n, np.nan), np.full(n, np.nan)
        cols["time"].append(np.arange(n, dtype=float))
        cols["tracker"].append(np.full(n, i))
        cols["range"].append(rng)
        cols["az"].append(az)
        cols["zen"].append(zen)
        cols["point"].append(np.arange(n))
        cols["plane"].append(np.full(n, -1) if plane_index is None else np.asarray(plane_index))
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    return Log(cat["time"], cat["tracker"], scene.tracker_ids, range_m=cat["range"], azimuth_rad=cat["az"],
               zenith_rad=cat["zen"], point=cat["point"], point_ids=tuple(f"R{j}" for j in range(n)),
               plane=cat["plane"], plane_ids=scene.plane_ids if plane_index is not None else ())


def build_at_truth(scene: Scene, points: np.ndarray, plane_index: np.ndarray | None, *,
                   angles: bool = False, fit_angles: bool = True) -> tuple[ModelGraph, Log]:
    """The static graph of :func:`static_log`'s readings with the true points as the points' values.

    ``fit_angles=False``: Zhuang eq. (21), the interferometer reading the only measurement of a
    gimbal-mirror tracker, its *measured* joint angles placing the incidence point (``build(angles=False)``).
    """
    log = static_log(scene, points, plane_index, angles=angles)
    model = build(log, scene, initial_points={j: points[j] for j in range(len(points))}, angles=fit_angles)
    return model, log


def max_whitened_error(model: ModelGraph, values: gtsam.Values | None = None) -> float:
    """The largest whitened residual of the measurement factors (priors left out), at ``values`` or the initial values."""
    values = model.initial if values is None else values
    graph = measurement_graph(model)
    return max(float(np.max(np.abs(graph.at(i).whitenedError(values)))) for i in range(graph.size()))


def analyse_at_truth(model: ModelGraph, scene: Scene) -> Observability:
    return observability_of(model, model.initial, scene)


def numerical_rank(result: Observability, floor: float = NOISE_FLOOR) -> int:
    """The rank with singular values below ``floor`` of the largest counted as zero (the Schur noise floor)."""
    s = result.singular_values
    return int(np.sum(s > floor * s[0])) if len(s) else 0


def scaled_direction(result: Observability, direction: dict[str, float]) -> np.ndarray:
    """A direction over named components (unscaled) in the analysis' unit-column coordinates, normalised."""
    v = np.zeros(result.n_parameters)
    for name, value in direction.items():
        v[result.names.index(name)] = value
    v *= result.column_norms
    return v / np.linalg.norm(v)


def unscaled_null_space(result: Observability) -> np.ndarray:
    """The reported null space back in the named components' own units (columns normalised)."""
    norms = np.where(result.column_norms > 0, result.column_norms, 1.0)
    basis = result.null_space / norms[:, None]
    return basis / np.linalg.norm(basis, axis=0, keepdims=True)


def distance_from_span(vectors: np.ndarray, basis: np.ndarray) -> float:
    """The largest distance of the unit columns of ``vectors`` from the span of the columns of ``basis``."""
    if vectors.shape[1] == 0:
        return 0.0
    q, _ = np.linalg.qr(basis)
    return float(np.max(np.linalg.norm(vectors - q @ (q.T @ vectors), axis=0)))


def beam_line_rotation(model: ModelGraph, values: gtsam.Values, scene: Scene, tracker_id: str) -> tuple[np.ndarray, dict]:
    """The tangent (6,) of a rotation of the tracker about its incoming beam line, and that direction by name.

    The incidence point ``Q = c_r + l_s b_I`` (eq. 13-14) always lies on the incoming beam,
    the line through ``c_r`` along ``b_I`` (tracker frame), so a rotation about it moves no
    incidence point: tangent ``[b_I, -b_I x c_r]`` (GTSAM's Pose3 tangent, body frame).
    """
    tracker = scene.tracker(tracker_id)
    params = gimbal_mirror.params_from_dict(tracker.alignment)
    b, ex, ey = (np.asarray(v, float) for v in gimbal_mirror.beam(params))
    c_r = params[gimbal_mirror.CENTER_X] * ex + params[gimbal_mirror.CENTER_Y] * ey
    xi = np.concatenate([b, -np.cross(b, c_r)])
    key = K.pose(scene.tracker_ids.index(tracker_id))
    names, to_named = named_columns(model, values, scene)[key]
    return xi, dict(zip(names, to_named @ xi))


# --------------------------------------------------------------------------- the set-ups


def spherical_scene(positions=None, planes=TABLE1_PLANES, *, relative: bool = False, free_planes: bool = False,
                    rotations: bool = False) -> Scene:
    """Range-only spherical trackers at ``positions`` (T1, T2, T3; default Table 3), T2/T3 positions estimated.

    ``relative``: interferometers with every tracker's range offset (2.0001 m, Table 2's l_r)
    estimated; ``rotations``: T2/T3 rotations estimated too; ``free_planes``: normals and
    offsets estimated.
    """
    poses = TABLE3_POSES if positions is None else tuple(
        (tid, np.asarray(p, float), rpy) for (tid, _, rpy), p in zip(TABLE3_POSES, positions))
    trackers = []
    for tid, position, rpy in poses:
        reference = tid == "T1"
        trackers.append(spherical_tracker(
            tid, position, rpy, reference=reference, position_sigma=None if reference else 5e-3,
            rotation_sigma=0.01 if rotations and not reference else None,
            range_kind="relative" if relative else "absolute",
            range_offset_m=gimbal_mirror.TABLE2_BEAM_LENGTH_OFFSET_M if relative else 0.0,
            range_offset_sigma=1e-3 if relative else None))
    return Scene(tuple(trackers), plane_specs(planes, free=free_planes))


def gimbal_scene(alignment: dict, *, rotations: bool = True, offsets: bool = False) -> Scene:
    """Table 3 gimbal-mirror trackers with (fixed, pre-calibrated) mirror parameters ``alignment``, Table 1 planes fixed.

    T2/T3 positions estimated, their rotations if ``rotations``; every beam-length offset if ``offsets``.
    """
    trackers = []
    for tid, position, rpy in TABLE3_POSES:
        reference = tid == "T1"
        trackers.append(gimbal_tracker(
            tid, position, rpy, alignment, reference=reference, position_sigma=None if reference else 5e-3,
            rotation_sigma=0.01 if rotations and not reference else None,
            range_offset_sigma=1e-3 if offsets else None))
    return Scene(tuple(trackers), plane_specs(TABLE1_PLANES))


# ------------------------------------------------------------------------------------------------ stage 1, independently
def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _expm_so3(w: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(w))
    k = _skew(w)
    if angle < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(angle) / angle * k + (1.0 - math.cos(angle)) / angle ** 2 * k @ k


def independent_stage_one(log: Log, scene: Scene, k: int, start: dict | None = None) -> dict:
    """Zhuang's stage 1 for tracker ``k`` (its own angles and distances, the scene's planes known) by
    ``scipy.optimize.least_squares``, independent of the factor graph: residuals in *reading* space
    (the predicted (l_m, theta1, theta2) of each point by :func:`gimbal_mirror.reading_from_target`, less the
    reading, over the scene's sigmas; the graph whitens in target space), finite-difference Jacobians (the graph's
    are analytic), the rotation as ``R0 expm([w]x)``.  The same priors as the scene's (pose: rotation and
    translation about the guess in the guess's frame, as ``PriorFactorPose3``; offset; mirror parameters) and
    the same plane factors (``n . p - a`` over the roughness).

    ``start``: initial values {"rotation": R, "position": t, "params": (9,), "offset": l_r, "points": (n, 3)};
    by default the scene's guesses and the points from the tracker's own readings.  Returns the solution
    (same keys), the cost ``0.5 |r|^2``, the whitened reading RMS and the Gauss-Newton covariance of the
    tracker's unknowns (``sigma``: named as in the result's ``names``).
    """
    from scipy.optimize import least_squares

    tracker = scene.tracker(log.tracker_ids[k])
    rows = np.flatnonzero(log.tracker == k)
    point_of = log.point[rows]
    points_used = np.unique(point_of)
    index = {int(j): i for i, j in enumerate(points_used)}
    local = np.array([index[int(j)] for j in point_of])
    measured = np.column_stack([log.range_m[rows], log.azimuth_rad[rows], log.zenith_rad[rows]])
    sigmas = tracker.measurement_sigmas
    plane_of = {int(log.point[r]): int(log.plane[r]) for r in rows if log.plane[r] >= 0}
    planes = [scene.plane(pid) for pid in log.plane_ids]
    estimate_pose = not tracker.reference and tracker.position_sigma_m is not None
    R0 = rotation_from_rpy(*tracker.rotation_rpy_rad)
    t0 = np.asarray(tracker.position_m, float)
    p0 = gimbal_mirror.params_from_dict(tracker.alignment)
    psig = np.array([tracker.alignment_sigma[name] for name in gimbal_mirror.PARAMETER_NAMES])
    if start is None:
        own = gimbal_mirror.target_from_reading(measured[:, 0], measured[:, 1], measured[:, 2], p0,
                                                tracker.range_offset_m) @ R0.T + t0
        pts = np.array([own[local == i].mean(axis=0) for i in range(len(points_used))])
        start = {"rotation": R0, "position": t0, "params": p0, "offset": tracker.range_offset_m, "points": pts}
    names = (["rotation_w_x", "rotation_w_y", "rotation_w_z", "position_x", "position_y", "position_z"]
             if estimate_pose else []) + list(gimbal_mirror.PARAMETER_NAMES) + ["range_offset_m"]
    n_tracker = len(names)

    def unpack(x):
        at = 0
        if estimate_pose:
            rotation, position, at = R0 @ _expm_so3(x[0:3]), x[3:6], 6
        else:
            rotation, position = R0, t0
        params, offset = x[at:at + 9], x[at + 9]
        return rotation, position, params, offset, x[n_tracker:].reshape(-1, 3)

    def residual(x):
        rotation, position, params, offset, pts = unpack(x)
        predicted = np.column_stack(gimbal_mirror.reading_from_target(to_tracker(pts[local], rotation, position),
                                                                     params, offset))
        misfit = predicted - measured
        misfit[:, 1:] = (misfit[:, 1:] + np.pi) % (2 * np.pi) - np.pi
        out = [(misfit / sigmas).ravel()]
        for j, i in index.items():
            if j in plane_of:
                plane = planes[plane_of[j]]
                out.append([(np.dot(plane.normal, pts[i]) - plane.offset_m) / plane.roughness_m])
        if estimate_pose:
            out.append(x[0:3] / tracker.rotation_sigma_rad)
            out.append(R0.T @ (position - t0) / tracker.position_sigma_m)
        out.append((params - p0) / psig)
        out.append([(offset - tracker.range_offset_m) / tracker.range_offset_sigma_m])
        return np.concatenate([np.ravel(o) for o in out])

    w = np.zeros(3)
    if estimate_pose:
        relative = R0.T @ start["rotation"]
        angle = math.acos(np.clip((np.trace(relative) - 1.0) / 2.0, -1.0, 1.0))
        axis = np.array([relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0],
                         relative[1, 0] - relative[0, 1]])
        w = axis * (0.5 if angle < 1e-12 else angle / (2.0 * math.sin(angle)))
    x0 = np.concatenate([np.concatenate([w, start["position"]]) if estimate_pose else np.zeros(0),
                         start["params"], [start["offset"]], np.ravel(start["points"])])
    solution = least_squares(residual, x0, jac="3-point", method="trf", x_scale="jac", ftol=1e-15, xtol=1e-15,
                             gtol=1e-15, max_nfev=200)
    rotation, position, params, offset, pts = unpack(solution.x)
    J = solution.jac
    covariance = np.linalg.inv(J.T @ J)[:n_tracker, :n_tracker]
    r = residual(solution.x)
    reading = r[:3 * len(rows)]
    return {"rotation": rotation, "position": position, "params": params, "offset": float(offset), "points": pts,
            "cost": float(0.5 * r @ r), "rms_whitened": float(np.sqrt(np.mean(reading ** 2))), "names": names,
            "sigma": np.sqrt(np.diag(covariance)), "nfev": int(solution.nfev), "status": int(solution.status),
            "point_ids": points_used}

"""Observability of a built graph: the measurement Jacobian by named columns, and the set-up's gauges.

Formats spec section 3 (``observability.json``), Zhuang et al. section 3 (Theorems 1-4).
From a :class:`~lt_graph.graph.build.ModelGraph` and the values to linearize at:

1. **Measurement Jacobian**: every factor but the scene's priors (readings, motion model,
   point-on-plane) linearized once; GTSAM's sparse ``[A | b]`` triplets, columns in
   ascending key order (measured), never a dense matrix.
2. **Named columns**: each unknown's tangent columns are carried to the named
   components of ``parameters.json`` (:func:`lt_graph.graph.naming.blocks`): a pose's to
   ``rotation_rpy_deg`` and world ``position_m``, a plane's to its normal's tangent
   ``[t1]``, ``[t2]`` and ``offset_m``; components the scene holds fixed are no unknowns
   (their columns are dropped).  States and points are the nuisance columns.
3. **Gauges**: a rigid motion of everything but the fixed trackers (rotation about the
   reference tracker's axes, translation along them) changes no distance; with range-only
   readings and free planes it changes no measurement at all (Zhuang, Theorem 4's
   setting).  Each such motion is tried as a direction (its tangent by
   ``Values.localCoordinates``); one that lies in the null space is reported as what it is.
4. :func:`lt_graph.graph.observability.analyse` does the rest.
"""

from __future__ import annotations

import gtsam
import numpy as np
import scipy.sparse as sp

from ..io.scene import Scene
from ..models.motion import MODELS
from .build import ModelGraph, Unknown, scene_pose
from .naming import rpy_jacobian
from .observability import Observability, analyse

__all__ = ["measurement_graph", "observability_of", "named_columns", "rigid_motion", "GAUGE_NAMES"]

AXES = "xyz"
GAUGE_NAMES = tuple(f"rotation of the whole set-up about the reference tracker's {a} axis" for a in AXES) + \
    tuple(f"translation of the whole set-up along the reference tracker's {a} axis" for a in AXES)
_STEP = 1e-6


def measurement_graph(model: ModelGraph) -> gtsam.NonlinearFactorGraph:
    """The model's factors without the scene's priors (and without the first state's prior)."""
    priors = set(int(i) for i in model.prior_factors)
    graph = gtsam.NonlinearFactorGraph()
    for i in range(model.graph.size()):
        if i not in priors:
            graph.add(model.graph.at(i))
    return graph


def _column_layout(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[list[int], dict[int, slice], int]:
    """Keys the linear graph has (ascending: GTSAM's default ordering), their column slices, the column count."""
    present: set[int] = set()
    for i in range(graph.size()):
        present.update(int(k) for k in graph.at(i).keys())
    zero = values.zeroVectors()
    keys = sorted(present)
    slices, start = {}, 0
    for key in keys:
        dim = int(zero.at(key).shape[0])
        slices[key] = slice(start, start + dim)
        start += dim
    return keys, slices, start


def _sparse_jacobian(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, columns: int) -> sp.csc_matrix:
    linear = graph.linearize(values)
    triplets = linear.sparseJacobian_()
    rows, cols, entries = triplets[0].astype(np.int64) - 1, triplets[1].astype(np.int64) - 1, triplets[2]
    keep = cols < columns  # the last column is b
    n_rows = int(rows.max()) + 1 if rows.size else 0
    return sp.csc_matrix((entries[keep], (rows[keep], cols[keep])), shape=(n_rows, columns))


def _named_map(unknown: Unknown, values: gtsam.Values, scene: Scene) -> tuple[list[str], np.ndarray, list[int]]:
    """An unknown's named components, the square map from its tangent to them, and the ones estimated."""
    owner = unknown.owner
    if unknown.kind == "pose":
        rotation = values.atPose3(unknown.key).rotation()
        names = [f"{owner}.rotation_rpy_deg[{i}]" for i in range(3)] + [f"{owner}.position_m[{i}]" for i in range(3)]
        full = np.zeros((6, 6))
        full[:3, :3] = np.radians(rpy_jacobian(rotation))  # radians: scale is irrelevant once columns are normalised
        full[3:, 3:] = rotation.matrix()  # position t + R v
        tracker = scene.tracker(owner)
        kept = ([0, 1, 2] if tracker.rotation_sigma_rad is not None else []) + \
            ([3, 4, 5] if tracker.position_sigma_m is not None else [])
        return names, full, kept
    if unknown.kind in ("latency", "range_offset"):
        name = "latency_s" if unknown.kind == "latency" else "range_offset_m"
        return [f"{owner}.{name}"], np.eye(1), [0]
    if unknown.kind in ("alignment", "mirror"):
        names = [f"{owner}.alignment.{n}" for n in unknown.all_names]
        return names, np.eye(len(names)), [unknown.all_names.index(n) for n in unknown.names]
    if unknown.kind == "plane":
        plane = scene.plane(owner)
        kept = ([0, 1] if plane.normal_sigma_rad is not None else []) + ([2] if plane.offset_sigma_m is not None else [])
        return [f"{owner}.normal[t1]", f"{owner}.normal[t2]", f"{owner}.offset_m"], np.diag([1.0, 1.0, -1.0]), kept
    raise ValueError(f"unknown kind {unknown.kind!r}")


def named_columns(model: ModelGraph, values: gtsam.Values, scene: Scene) -> dict[int, tuple[list[str], np.ndarray]]:
    """Per unknown key: the estimated components' names and the map from its tangent to them (m, dim)."""
    return {key: (names, to_named) for key, (names, to_named, _) in _named_maps(model, values, scene).items()}


def _named_maps(model: ModelGraph, values: gtsam.Values, scene: Scene) -> dict[int, tuple[list[str], np.ndarray,
                                                                                           np.ndarray]]:
    """Per unknown key: the estimated components' names, tangent-to-named (m, dim) and named-to-tangent (dim, m)
    maps (the fixed components held)."""
    out = {}
    for unknown in model.unknowns:
        names, full, kept = _named_map(unknown, values, scene)
        out[unknown.key] = ([names[i] for i in kept], full[kept], np.linalg.inv(full)[:, kept])
    return out


def rigid_motion(model: ModelGraph, values: gtsam.Values, motion: gtsam.Pose3, unknowns_only: bool = False
                 ) -> gtsam.Values:
    """Every unknown that lives in the world frame moved by ``motion`` (points, states, poses, planes);
    ``unknowns_only``: the instrument unknowns alone (``values`` may then hold only those)."""
    moved = gtsam.Values(values)
    rotation, translation = motion.rotation().matrix(), np.asarray(motion.translation(), float)
    for unknown in model.unknowns:
        if unknown.kind == "pose":
            moved.update(unknown.key, motion.compose(values.atPose3(unknown.key)))
        elif unknown.kind == "plane":
            plane = values.atOrientedPlane3(unknown.key)
            coefficients = np.asarray(plane.planeCoefficients(), float)  # n . x + d = 0
            normal = rotation @ coefficients[:3]
            moved.update(unknown.key, gtsam.OrientedPlane3(*normal, coefficients[3] - normal @ translation))
    if unknowns_only:
        return moved
    for key in model.point_keys.values():
        moved.update(key, rotation @ values.atPoint3(key) + translation)
    layout = MODELS["ct"]
    for key in model.epoch_keys:
        state = np.array(values.atVector(key))
        state[layout.position_index] = rotation @ state[layout.position_index] + translation
        state[layout.velocity_index] = rotation @ state[layout.velocity_index]
        state[layout.acceleration_index] = rotation @ state[layout.acceleration_index]
        moved.update(key, state)
    return moved


def _gauge_motions(scene: Scene) -> list[gtsam.Pose3]:
    """Small rotations about, and translations along, the reference tracker's axes, in the world frame."""
    reference = next((t for t in scene.trackers if t.reference), None)
    anchor = scene_pose(reference) if reference is not None else gtsam.Pose3()
    out = []
    for i in range(6):
        xi = np.zeros(6)
        xi[i] = _STEP
        out.append(anchor.compose(gtsam.Pose3.Expmap(xi)).compose(anchor.inverse()))
    return out


def observability_of(model: ModelGraph, values: gtsam.Values, scene: Scene) -> Observability:
    """Formats spec section 3 for the model at ``values``: named parameters, states and points eliminated."""
    graph = measurement_graph(model)
    keys, slices, n_columns = _column_layout(graph, values)
    jacobian = _sparse_jacobian(graph, values, n_columns)
    named = _named_maps(model, values, scene)
    parameter_keys = set(named)

    parameter_blocks, names = [], []
    for unknown in model.unknowns:
        component_names = named[unknown.key][0]
        if not component_names:
            continue
        if unknown.key in slices:
            tangent = jacobian[:, slices[unknown.key]]
            parameter_blocks.append(sp.csc_matrix(tangent @ named[unknown.key][2]))
        else:  # touched by no measurement
            parameter_blocks.append(sp.csc_matrix((jacobian.shape[0], len(component_names))))
        names += component_names
    nuisance_keys = [k for k in keys if k not in parameter_keys]
    nuisance = [jacobian[:, np.concatenate([np.arange(slices[k].start, slices[k].stop) for k in nuisance_keys])]] \
        if nuisance_keys else []  # one slice of all the state and point columns (not one per key)
    n_parameter = sum(b.shape[1] for b in parameter_blocks)
    matrix = sp.hstack(parameter_blocks + nuisance, format="csc")
    return analyse(matrix, np.arange(n_parameter), tuple(names), np.arange(n_parameter, matrix.shape[1]),
                   gauges=lambda: gauge_directions(model, values, scene, named))  # only tried if a null space exists


def gauge_directions(model: ModelGraph, values: gtsam.Values, scene: Scene,
                     named: dict[int, tuple[list[str], np.ndarray, np.ndarray]]) -> list[tuple[str, np.ndarray]]:
    """Each rigid motion's direction over the named parameter components (unscaled); only the unknowns of
    ``values`` are read (the direction is over them)."""
    out = []
    for name, motion in zip(GAUGE_NAMES, _gauge_motions(scene)):
        moved = rigid_motion(model, values, motion, unknowns_only=True)
        delta = values.localCoordinates(moved)
        parts = []
        for unknown in model.unknowns:
            component_names, to_named, _ = named[unknown.key]
            if component_names:
                parts.append(to_named @ np.asarray(delta.at(unknown.key), float) / _STEP)
        out.append((name, np.concatenate(parts) if parts else np.zeros(0)))
    return out

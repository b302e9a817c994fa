"""The graph's unknowns by the scene's names, with their covariances in the names' units.

Formats spec section 3 (``parameters.json``): ``T2.position_m``, ``T2.rotation_rpy_deg``,
``T2.latency_s``, ``T1.range_offset_m``, ``T1.alignment.<name>``, ``P1.normal``,
``P1.offset_m``.  Each variable's tangent-space covariance (GTSAM's ``Pose3`` tangent is
``[rotation, translation]`` in the tracker frame, ``OrientedPlane3``'s ``[normal (2),
distance]``) is carried to the named quantities by the Jacobian of the map:

* position ``t(xi) = t + R v``: ``d t / d xi = [0, R]``;
* roll-pitch-yaw of ``R Exp(omega)`` (degrees): central differences of the analytic map;
* plane normal ``n + B delta`` (``B`` the Unit3 basis), offset ``-d``.

:func:`named_covariance` gives the joint covariance of every named component (for the
correlation heat map), through :func:`named_transform`; :func:`named_parameters` the ``parameters.json`` entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from factors.plane import scene_from_plane

from ..io.parameters import ParameterEstimate, ParameterSet
from ..io.scene import Scene
from ..io.units import to_deg
from ..models.frames import rpy_from_rotation
from .build import ModelGraph, Unknown
from .marginals import Marginals


@dataclass(frozen=True)
class NamedBlock:
    name: str  # parameters.json name
    value: np.ndarray  # (m,)
    jacobian: np.ndarray  # (m, tangent dim of the variable)
    key: int
    scalar: bool


def _rpy_deg(rotation: np.ndarray) -> np.ndarray:
    return to_deg(np.array(rpy_from_rotation(rotation)))


def rpy_jacobian(rotation: gtsam.Rot3, step: float = 1e-7) -> np.ndarray:
    out = np.empty((3, 3))
    for i in range(3):
        delta = np.zeros(3)
        delta[i] = step
        up = _rpy_deg(rotation.retract(delta).matrix())
        down = _rpy_deg(rotation.retract(-delta).matrix())
        out[:, i] = (up - down) / (2 * step)
    return out


def blocks(model: ModelGraph, values: gtsam.Values) -> list[NamedBlock]:
    """The named quantities of every unknown, with the Jacobians from its tangent space."""
    out: list[NamedBlock] = []
    for unknown in model.unknowns:
        out.extend(_blocks_of(unknown, values))
    return out


def _blocks_of(unknown: Unknown, values: gtsam.Values) -> list[NamedBlock]:
    key, owner = unknown.key, unknown.owner
    if unknown.kind == "pose":
        pose = values.atPose3(key)
        rotation = pose.rotation()
        j_position = np.hstack([np.zeros((3, 3)), rotation.matrix()])
        j_rotation = np.hstack([rpy_jacobian(rotation), np.zeros((3, 3))])
        return [NamedBlock(f"{owner}.position_m", np.asarray(pose.translation(), float), j_position, key, False),
                NamedBlock(f"{owner}.rotation_rpy_deg", _rpy_deg(rotation.matrix()), j_rotation, key, False)]
    if unknown.kind in ("latency", "range_offset"):
        name = "latency_s" if unknown.kind == "latency" else "range_offset_m"
        return [NamedBlock(f"{owner}.{name}", np.array([values.atDouble(key)]), np.eye(1), key, True)]
    if unknown.kind in ("alignment", "mirror"):
        vector = values.atVector(key)
        out = []
        for name in unknown.names:
            i = unknown.all_names.index(name)
            row = np.zeros((1, len(unknown.all_names)))
            row[0, i] = 1.0
            out.append(NamedBlock(f"{owner}.alignment.{name}", vector[i:i + 1].copy(), row, key, True))
        return out
    if unknown.kind == "plane":
        plane = values.atOrientedPlane3(key)
        normal, offset = scene_from_plane(plane)
        basis = np.asarray(plane.normal().basis(), float)
        j_normal = np.hstack([basis, np.zeros((3, 1))])
        return [NamedBlock(f"{owner}.normal", normal, j_normal, key, False),
                NamedBlock(f"{owner}.offset_m", np.array([offset]), np.array([[0.0, 0.0, -1.0]]), key, True)]
    raise ValueError(f"unknown kind {unknown.kind!r}")


def named_transform(model: ModelGraph, values: gtsam.Values) -> tuple[list[str], list[int], np.ndarray]:
    """``(names, keys, T)``: the component names (``T2.position_m[0]``, ``T2.latency_s``, ...), the variables they
    come from in order, and the Jacobian ``T`` (names x the keys' stacked tangent spaces) that carries a tangent
    covariance to the names'."""
    named = blocks(model, values)
    keys = list(dict.fromkeys(b.key for b in named))
    dims = [next(b.jacobian.shape[1] for b in named if b.key == k) for k in keys]
    offsets = dict(zip(keys, np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(int))) if keys else {}
    rows, names = [], []
    for b in named:
        full = np.zeros((b.jacobian.shape[0], int(sum(dims))))
        start = offsets[b.key]
        full[:, start:start + b.jacobian.shape[1]] = b.jacobian
        rows.append(full)
        names += [b.name] if b.scalar else [f"{b.name}[{i}]" for i in range(b.jacobian.shape[0])]
    return names, keys, (np.vstack(rows) if rows else np.zeros((0, 0)))


def named_covariance(model: ModelGraph, values: gtsam.Values, marginals: Marginals) -> tuple[list[str], np.ndarray]:
    """Component names (``T2.position_m[0]``, ``T2.latency_s``, ...) and their joint covariance."""
    names, keys, transform = named_transform(model, values)
    if not keys:
        return [], np.zeros((0, 0))
    joint = marginals.joint(keys)
    index = np.concatenate([np.arange(joint.slices[k].start, joint.slices[k].stop) for k in keys])
    tangent = joint.matrix[np.ix_(index, index)]
    return names, transform @ tangent @ transform.T


def named_parameters(model: ModelGraph, values: gtsam.Values, marginals: Marginals | None,
                     scene: Scene) -> ParameterSet:
    """``parameters.json`` entries: value, sigma and covariance of every unknown."""
    named = blocks(model, values)
    joint = marginals.joint(list(dict.fromkeys(b.key for b in named))) if (marginals is not None and named) else None
    out = []
    for b in named:
        if joint is None:
            out.append(ParameterEstimate(b.name, float(b.value[0]) if b.scalar else b.value))
            continue
        tangent = joint.block(b.key)
        covariance = b.jacobian @ tangent @ b.jacobian.T
        sigma = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
        if b.scalar:
            out.append(ParameterEstimate(b.name, float(b.value[0]), float(sigma[0])))
        else:
            out.append(ParameterEstimate(b.name, b.value, sigma, covariance))
    return ParameterSet(tuple(out))

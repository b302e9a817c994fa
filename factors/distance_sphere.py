"""Multi-beam interferometer factors for gimbal-mirror trackers (Zhuang et al. eq. 6, 10, 21, 31).

Distance sphere (range only, Zhuang eq. 6, 21 with eq. 10):
    ``|R c_k(theta) + t_k - r| = l_m + l_r - l_s(theta)``

with ``c_k`` the incidence point on the mirror (eq. 13-14) and ``l_s`` the path change
(:func:`lt_graph.models.gimbal_mirror.incidence_point`, ``path_change``), the joint angles
``theta1, theta2`` known constants of the reading, ``(R, t)`` the tracker's pose (world from
tracker), ``l_r`` the beam-length offset (``range_offset_m``), ``r`` the target.
Residual (1-D, metres): ``|R c + t - r| - (l_m + l_r - l_s)``.

Angle and distance (the full gimbal-mirror reading, 3-D): the target in the tracker frame is
``P = Q + (l_m + l_r - l_s) b_R`` (:func:`lt_graph.models.gimbal_mirror.target_from_reading`);
residual ``pose^-1 * r - P`` (tracker frame, metres), with the reading noise
``diag(s_lm, s_theta1, s_theta2)^2`` carried to it by ``dP/d(l_m, theta)`` at the mirror
parameters given at construction (first order).

Keys, in this order: pose (Pose3), target (Point3, or a state vector with ``state_model``),
then whichever are given of beam-length offset (double) and mirror parameters (Vector 9).
Held constant when no key is given: the offset (``beam_length_offset_m``) and the mirror
parameters (``mirror_params``); with constant parameters ``c`` and ``l_s`` are computed once.
"""

from __future__ import annotations

import math

import numpy as np
import gtsam

from lt_graph.models import gimbal_mirror
from .noise import as_noise_model, scalar_noise
from .target import TargetReader

__all__ = ["distance_sphere_factor", "gimbal_reading_factor", "gimbal_reading_noise"]


def _keys(pose_key, target_key, offset_key, mirror_key):
    """Keys and the indices of the optional ones; a ``gtsam.Pose3`` for ``pose_key`` is a fixed pose, no key."""
    keys = [target_key] if isinstance(pose_key, gtsam.Pose3) else [pose_key, target_key]
    i_offset = i_mirror = None
    if offset_key is not None:
        i_offset = len(keys)
        keys.append(offset_key)
    if mirror_key is not None:
        i_mirror = len(keys)
        keys.append(mirror_key)
    return keys, i_offset, i_mirror


def _layout(pose_key, target_key, offset_key, mirror_key, state_model):
    """What both gimbal-mirror factors bind: keys, optional indices, the pose and target readers."""
    keys, i_offset, i_mirror = _keys(pose_key, target_key, offset_key, mirror_key)
    read_pose, i_pose, i_target = _pose_reader(pose_key)
    target = TargetReader(target_key, state_model)
    return keys, i_offset, i_mirror, read_pose, i_pose, i_target, target.reader(), target.is_state


def _pose_reader(pose_key):
    """``read(values) -> Pose3`` and the index of the pose's and the target's H blocks."""
    if isinstance(pose_key, gtsam.Pose3):
        fixed = pose_key
        return (lambda values: fixed), None, 0
    return (lambda values: values.atPose3(pose_key)), 0, 1


def distance_sphere_factor(pose_key: int, target_key: int, interferometer_m: float, theta1_rad: float,
                           theta2_rad: float, *, sigma_m=None, noise=None, offset_key: int | None = None,
                           beam_length_offset_m: float = 0.0, mirror_key: int | None = None, mirror_params=None,
                           state_model=None) -> gtsam.CustomFactor:
    """Zhuang eq. (21) with eq. (10): one interferometer reading of a gimbal-mirror tracker, range only."""
    noise = scalar_noise(noise, sigma_m, "sigma_m")
    keys, i_offset, i_mirror, read_pose, i_pose, i_target, read_target, is_state = _layout(
        pose_key, target_key, offset_key, mirror_key, state_model)
    l_m = float(interferometer_m)
    t1, t2 = float(theta1_rad), float(theta2_rad)
    l_r0 = float(beam_length_offset_m)
    if mirror_key is None:
        rho0 = _mirror_or_ideal(mirror_params)
        c_fixed = np.asarray(gimbal_mirror.incidence_point(t1, t2, rho0), float)
        ls_fixed = float(gimbal_mirror.path_change(t1, t2, rho0))

    def error(this, values, H):
        pose = read_pose(values)
        r, dr_dx, _ = read_target(values, H is not None)
        l_r = values.atDouble(offset_key) if i_offset is not None else l_r0
        if i_mirror is None:
            c, l_s = c_fixed, ls_fixed
        elif H is None:
            rho = values.atVector(mirror_key)
            c = np.asarray(gimbal_mirror.incidence_point(t1, t2, rho), float)
            l_s = float(gimbal_mirror.path_change(t1, t2, rho))
        else:  # one evaluation of the mirror geometry for the values and the derivatives
            c, l_s, _, dq_dp, _, dls_dp = gimbal_mirror.incidence_with_jacobians(t1, t2, values.atVector(mirror_key))
            c, l_s = np.asarray(c, float), float(l_s)
        if H is None:
            cw = pose.transformFrom(c)
        else:
            h_pose = np.empty((3, 6), order="F")
            h_c = np.empty((3, 3), order="F")
            cw = pose.transformFrom(c, h_pose, h_c)
        diff = cw - r
        dist = math.sqrt(float(diff @ diff))
        e = np.array([dist - (l_m + l_r - l_s)])
        if H is None:
            return e
        u = (diff / dist).reshape(1, 3)
        if i_pose is not None:
            H[i_pose] = u @ h_pose
        H[i_target] = -(u @ dr_dx) if is_state else -u
        if i_offset is not None:
            H[i_offset] = np.array([[-1.0]])
        if i_mirror is not None:
            H[i_mirror] = u @ h_c @ dq_dp + dls_dp.reshape(1, -1)
        return e

    return gtsam.CustomFactor(noise, keys, error)


def _mirror_or_ideal(mirror_params) -> np.ndarray:
    if mirror_params is None:
        return gimbal_mirror.params_from_dict(gimbal_mirror.IDEAL)
    return np.asarray(mirror_params, float).reshape(gimbal_mirror.N_PARAMS)


def gimbal_reading_noise(interferometer_m: float, theta1_rad: float, theta2_rad: float, sigmas, mirror_params=None,
                         beam_length_offset_m: float = 0.0) -> gtsam.noiseModel.Base:
    """The 3-D Gaussian noise of :func:`gimbal_reading_factor`'s residual: the reading's sigmas
    (s_lm [m], s_theta1, s_theta2 [rad]) carried to the tracker-frame point, ``J diag(s^2) J^T`` with
    ``J = dP/d(l_m, theta1, theta2)`` of eq. (10), (14) at ``mirror_params`` (None: the ideal mirror)."""
    j_read, _ = gimbal_mirror.target_jacobians(float(interferometer_m), float(theta1_rad), float(theta2_rad),
                                               _mirror_or_ideal(mirror_params), float(beam_length_offset_m))
    s = np.asarray(sigmas, float).reshape(3)
    return as_noise_model(j_read @ np.diag(s * s) @ j_read.T, 3)


def gimbal_reading_factor(pose_key: int, target_key: int, interferometer_m: float, theta1_rad: float,
                          theta2_rad: float, *, sigmas=None, noise=None, offset_key: int | None = None,
                          beam_length_offset_m: float = 0.0, mirror_key: int | None = None, mirror_params=None,
                          state_model=None) -> gtsam.CustomFactor:
    """The full gimbal-mirror reading (l_m, theta1, theta2): 3-D residual ``pose^-1 r - P(reading)``.

    ``sigmas`` = (s_lm [m], s_theta1 [rad], s_theta2 [rad]) are carried to the tracker-frame
    point through ``dP/d(l_m, theta1, theta2)`` at ``mirror_params`` / ``beam_length_offset_m``
    (the initial values when those are variables); or pass a 3-D ``noise`` model.
    """
    l_m = float(interferometer_m)
    t1, t2 = float(theta1_rad), float(theta2_rad)
    l_r0 = float(beam_length_offset_m)
    rho0 = _mirror_or_ideal(mirror_params)
    if noise is None:
        if sigmas is None:
            raise ValueError("pass sigmas or noise")
        noise = gimbal_reading_noise(l_m, t1, t2, sigmas, rho0, l_r0)
    else:
        noise = as_noise_model(noise, 3)
    keys, i_offset, i_mirror, read_pose, i_pose, i_target, read_target, is_state = _layout(
        pose_key, target_key, offset_key, mirror_key, state_model)
    if mirror_key is None and offset_key is None:
        p_fixed = np.asarray(gimbal_mirror.target_from_reading(l_m, t1, t2, rho0, l_r0), float)

    def error(this, values, H):
        pose = read_pose(values)
        r, dr_dx, _ = read_target(values, H is not None)
        l_r = values.atDouble(offset_key) if i_offset is not None else l_r0
        rho = values.atVector(mirror_key) if i_mirror is not None else rho0
        variable = i_mirror is not None or i_offset is not None
        if not variable:
            p = p_fixed
        elif H is None:
            p = np.asarray(gimbal_mirror.target_from_reading(l_m, t1, t2, rho, l_r), float)
        else:  # one evaluation of the mirror geometry for the values and the derivatives
            p, _, j_par = gimbal_mirror.target_with_jacobians(l_m, t1, t2, rho, l_r)
            p = np.asarray(p, float)
        if H is None:
            return pose.transformTo(r) - p
        h_pose = np.empty((3, 6), order="F")
        h_r = np.empty((3, 3), order="F")
        e = pose.transformTo(r, h_pose, h_r) - p
        if i_pose is not None:
            H[i_pose] = h_pose
        H[i_target] = h_r @ dr_dx if is_state else h_r
        if variable:
            if i_mirror is not None:
                H[i_mirror] = -j_par[:, :gimbal_mirror.N_PARAMS]
            if i_offset is not None:
                H[i_offset] = -j_par[:, gimbal_mirror.N_PARAMS:]
        return e

    return gtsam.CustomFactor(noise, keys, error)

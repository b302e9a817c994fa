"""Spherical tracker reading factor: one reading (range, azimuth, zenith; any subset) of the target.

Model (Ulrich eq. 1, formats spec): the target in the tracker frame is
``q = pose^-1 * p`` (pose = world from tracker, ``p_world = R q + t``), and the ideal reading
is ``(d, theta, phi) = (|q|, atan2(q_y, q_x), atan2(hypot(q_x, q_y), q_z))``
(:class:`lt_graph.models.instruments.Spherical`; the factor evaluates it and its Jacobian
``d(d, theta, phi)/dq`` with the model's compiled single-point kernel
:func:`lt_graph.models.spherical.reading_and_jacobian_into`).

Residual, in measurement space, one row per present component (range, azimuth, zenith):
``e = (d, theta, phi)(q) - c(z)``, the azimuth row wrapped to (-pi, pi], where ``c(z)`` is
the measured reading made ideal:

* range: ``offset + z_range`` (``offset`` = the range-offset key of a relative
  interferometer, else 0);
* Leica alignment key (18 parameters, :mod:`lt_graph.models.leica_mirror`): the corrected
  reading ``correct(z, params)`` (eq. R, H, V), evaluated at the measured raw angles and the
  measured range (or at the predicted range ``d(q)`` when the reading has no range);
* back-face readings (native form, sin V < 0) are brought to front form
  ``(H - pi, 2 pi - V)`` after correction.

Target: a ``Point3`` key, or a kinematic state vector (``state_model`` 'cv'/'ca'/'ct') seen
with a latency ``L`` (scalar key or constant): the reading sees ``p - v L (+ a L^2 / 2)``
(Ulrich eq. 20, 31; :mod:`factors.target`).

Keys, in this order: pose (Pose3), target (Point3 or Vector), then whichever are given of
latency (double), range offset (double), alignment (Vector 18).
All Jacobians are analytic.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import gtsam

from lt_graph.models import leica_mirror
from lt_graph.models.instruments import Spherical
from lt_graph.models.spherical import reading_and_jacobian_into
from .noise import as_noise_model
from .target import TargetReader

__all__ = ["spherical_factor", "reading_noise", "predicted_reading"]

_TWO_PI = 2.0 * math.pi
SPHERICAL = Spherical()


def _wrap_angle(a: float) -> float:
    """(-pi, pi], as lt_graph.models.spherical.wrap_angle, for one float."""
    w = math.pi - ((math.pi - a) % _TWO_PI)
    return w


@lru_cache(maxsize=256)
def _cached_diagonal(sigmas: tuple[float, ...]) -> gtsam.noiseModel.Base:
    return as_noise_model(np.array(sigmas), len(sigmas))


def reading_noise(sigmas, present) -> gtsam.noiseModel.Base:
    """Diagonal noise of the present components; ``sigmas`` has 3 entries (range, azimuth, zenith)
    or one per present component.  Models are cached and shared between factors."""
    s = np.asarray(sigmas, float).ravel()
    m = int(sum(present))
    if s.size == 3 and m != 3:
        s = s[np.asarray(present, bool)]
    if s.size != m:
        raise ValueError(f"need 3 sigmas or one per present component ({m}), got {s.size}")
    return _cached_diagonal(tuple(float(v) for v in s))


def _present(value) -> bool:
    return value is not None and math.isfinite(float(value))


def predicted_reading(pose: gtsam.Pose3, point) -> np.ndarray:
    """The ideal reading (d, theta, phi) of a world point from a tracker at ``pose`` (eq. 1 inverse)."""
    return SPHERICAL.reading_from_point(pose.transformTo(np.asarray(point, float)))


def spherical_factor(pose_key: int, target_key: int, *, range_m=None, azimuth_rad=None, zenith_rad=None,
                     sigmas=None, noise=None, state_model=None, latency_key: int | None = None,
                     latency_s: float = 0.0, range_offset_key: int | None = None, range_offset_m: float = 0.0,
                     alignment_key: int | None = None, alignment=None, face: int | None = None) -> gtsam.CustomFactor:
    """A ``CustomFactor`` for one tracker reading.

    ``range_m``, ``azimuth_rad``, ``zenith_rad``: the reading (None or NaN = not measured;
    at least one).  ``sigmas``: 3 sigmas (range m, azimuth rad, zenith rad; absent ones
    ignored) or one per present component; or pass ``noise`` (a model of the residual's
    dimension, e.g. robust).  ``state_model``: None for a ``Point3`` target key, else the
    motion model (name or object) of the state vector at ``target_key``.  ``latency_key``
    / ``latency_s``: a latency variable (double) or a constant.  ``range_offset_key`` /
    ``range_offset_m``: range = offset + reading (relative interferometer).  ``alignment_key``
    / ``alignment``: Leica alignment parameters (Vector 18) as a variable or a constant
    (18,).  ``face``: 1 or 2, checked against sin(zenith) (needed only when there is no
    zenith and the reading is a back-face one).
    """
    present = (_present(range_m), _present(azimuth_rad), _present(zenith_rad))
    if not any(present):
        raise ValueError("a reading needs at least one of range, azimuth, zenith")
    rows = [i for i in range(3) if present[i]]
    m = len(rows)
    if noise is None:
        if sigmas is None:
            raise ValueError("pass sigmas or noise")
        noise = reading_noise(sigmas, present)
    else:
        noise = as_noise_model(noise, m)

    z_range = float(range_m) if present[0] else None
    z_az = float(azimuth_rad) if present[1] else 0.0
    z_ze = float(zenith_rad) if present[2] else math.pi / 2
    if present[2]:
        back = math.sin(z_ze) < 0.0
        if face is not None and (face == 2) != back:
            raise ValueError(f"zenith {z_ze:.6g} rad is not a native face-{face} reading")
    else:
        back = face == 2
    if face not in (None, 1, 2):
        raise ValueError("face must be 1 or 2")

    target = TargetReader(target_key, state_model, latency_key, float(latency_s))
    read_target = target.reader()
    fixed_pose = pose_key if isinstance(pose_key, gtsam.Pose3) else None
    keys = [target_key] if fixed_pose is not None else [pose_key, target_key]
    i_target = len(keys) - 1
    i_latency = i_offset = i_align = None
    if latency_key is not None:
        i_latency = len(keys)
        keys.append(latency_key)
    if range_offset_key is not None:
        if not present[0]:
            raise ValueError("a range-offset key needs a range reading")
        i_offset = len(keys)
        keys.append(range_offset_key)
    use_alignment = alignment_key is not None or alignment is not None
    if alignment_key is not None:
        i_align = len(keys)
        keys.append(alignment_key)
    alignment_const = None if alignment is None else np.asarray(alignment, float).reshape(leica_mirror.PARAMETER_COUNT)
    offset_const = float(range_offset_m)
    is_state = target.is_state
    has_range = present[0]
    all_rows = m == 3
    flip = np.array([1.0, 1.0, -1.0])
    h_q = np.empty(3)  # the ideal reading and d(d, theta, phi)/dq at the current linearisation point
    j = np.empty((3, 3))

    if not use_alignment:
        # the measured reading in front form, fixed
        c_az, c_ze = (z_az - math.pi, _TWO_PI - z_ze) if back else (z_az, z_ze)

    def error(this, values, H):
        pose = fixed_pose if fixed_pose is not None else values.atPose3(pose_key)
        p, dp_dx, dp_dl = read_target(values, H is not None)
        if H is None:
            q = pose.transformTo(p)
        else:
            h_pose = np.empty((3, 6), order="F")
            h_point = np.empty((3, 3), order="F")
            q = pose.transformTo(p, h_pose, h_point)
        x, y, zq = q.tolist()
        reading_and_jacobian_into(x, y, zq, h_q, j)
        d, theta, phi = h_q.tolist()

        if has_range:
            offset = values.atDouble(range_offset_key) if i_offset is not None else offset_const
            r_meas = z_range + offset
        if not use_alignment:
            c = (r_meas if has_range else 0.0, c_az, c_ze)
        else:
            params = values.atVector(alignment_key) if i_align is not None else alignment_const
            r_eval = r_meas if has_range else d
            d_r, d_h, d_v = (float(v) for v in leica_mirror.corrections(r_eval, z_az, z_ze, params))
            c_r, c_h, c_v = r_eval + d_r, z_az + d_h, z_ze + d_v
            if back:
                c_h, c_v = c_h - math.pi, _TWO_PI - c_v
            c = (c_r, c_h, c_v)
        e_full = (d - c[0], _wrap_angle(theta - c[1]), phi - c[2])
        if all_rows:
            e = np.array(e_full)
        else:
            e = np.array([e_full[i] for i in rows])
        if H is None:
            return e

        if use_alignment:
            dc_dr = leica_mirror.reading_jacobian(r_eval, z_az, z_ze, params)[:, 0] * flip if back else \
                leica_mirror.reading_jacobian(r_eval, z_az, z_ze, params)[:, 0]
            jr = j - np.outer(dc_dr, j[0]) if not has_range else j
        else:
            jr = j
        if not all_rows:
            jr = jr[rows]
        if fixed_pose is None:
            H[0] = jr @ h_pose
        de_dp = jr @ h_point
        H[i_target] = de_dp @ dp_dx if is_state else de_dp
        if i_latency is not None:
            H[i_latency] = (de_dp @ dp_dl).reshape(m, 1)
        if i_offset is not None:
            if use_alignment:
                col = -dc_dr
            else:
                col = np.array([-1.0, 0.0, 0.0])
            H[i_offset] = (col if all_rows else col[rows]).reshape(m, 1)
        if i_align is not None:
            pj = leica_mirror.parameter_jacobian(r_eval, z_az, z_ze)
            if back:
                pj = pj * flip[:, None]
            H[i_align] = -(pj if all_rows else pj[rows])
        return e

    return gtsam.CustomFactor(noise, keys, error)

"""The single-beam gimbal-mirror laser tracker of Zhuang et al. (section 2, eq. 9-19, Table 2).

A fixed incoming laser beam hits a flat mirror turned by a two-axis gimbal
(joint angles theta1 about the vertical axis, theta2 about the horizontal axis);
the reflected beam goes to the retroreflector, and the interferometer counts the
change l_m of the optical path.  Zhuang & Roth's own 10-parameter model
(ref. [6] of the paper, 1995) is not at hand and could not be found; this is a
reconstruction, self-consistent, with the same ten parameters:
b_I (2), (c_x, c_y) (2), a1, e2 (2), alpha1, dtheta2, alpha2 (3), l_r (1).

Derivation (tracker frame: z = the vertical axis 1, origin on it at the foot of
its common normal with axis 2, x = that common normal at theta1 = 0):

* Gimbal chain (Denavit-Hartenberg style), mirror frame
  ``M = Rz(theta1) Tx(a1) Rx(pi/2 + d_alpha1) Rz(theta2 + pi/2 + d_theta2) Rx(pi/2 + d_alpha2) Tz(e2)``.
  Mirror normal ``n = M e3``; the mirror plane is ``n . x = d`` through the frame's
  origin ``a1 u1 + e2 n`` (``u1 = Rz(theta1) e1``), so ``d = a1 (n . u1) + e2``.
  a1 is the common normal between the axes, alpha1 their twist, dtheta2 the zero of
  joint 2, alpha2 the angle between axis 2 and the mirror normal, e2 the offset of
  the mirror surface from axis 2 along the normal.  Nominally (all deviations 0)
  ``n = (cos t1 cos t2, sin t1 cos t2, sin t2)``: theta1 is the azimuth and theta2
  the elevation of the mirror normal.
* Incoming beam: direction ``b_I = (cos az sin ze, sin az sin ze, cos ze)`` (absolute
  azimuth / zenith, formats spec section 1), passing through
  ``c_r = c_x e_x + c_y e_y`` with ``e_x = (-sin az, cos az, 0)``,
  ``e_y = (-cos az cos ze, -sin az cos ze, sin ze)``, so that (e_x, e_y, b_I) is a
  right-handed frame: c is the mirror-centre offset, the miss distance of the beam
  from the nominal mirror centre (the origin), and c_r the beam's point nearest it.
* Incidence point (eq. 13-14): ``Q = c_r + l_s b_I`` with
  ``l_s = (d - n . c_r) / (n . b_I)``: l_s is the signed distance along b_I from
  c_r to Q, the change of the beam path up to the mirror.
* Reflection: ``b_R = b_I - 2 (n . b_I) n``.
* Range (eq. 9-10): ``l = |P - Q| = l_m + l_r - l_s``, so l_m + l_r is the whole
  optical path from c_r via Q to the target, and ``P = Q + (l_m + l_r - l_s) b_R``.
  l_r is the tracker's ``range_offset_m``: with the interferometer zeroed on a
  reference point P0 read at joint angles theta0, ``l_r = |P0 - Q(theta0)| + l_s(theta0)``.

With c = 0 and a1 = e2 = 0 the mirror plane always contains the origin and the
beam passes through it, so Q = 0 for all joint angles and l_s = 0 (the geometric
root of Zhuang's Theorem 2: with c_k = 0 the tracker's orientation errors are
unobservable); c != 0 (or a1, e2 != 0) moves Q with the joint angles.

Changed from the reconstruction in models-reference.md section 6: there the beam ran
through a fixed p0 and c was a point of the mirror plane, which leaves Q (and so
everything) independent of c; here c places the beam, as Zhuang's "mirror centre
offset" does, and e2 is measured along the normal (along axis 2, as that note and
``catalogue`` say, it would not move a mirror that contains axis 2).  The chain,
the reflection law and the reading of c are this reconstruction's, not Zhuang's text.

Parameters in files are the names of ``catalogue.GIMBAL_MIRROR``; the three
angles of nominal value 90 deg are stored as deviations from 90 deg (0 = ideal),
so Table 2's (90.1, 90.1, 90.02) deg become (0.1, 0.1, 0.02) deg.  ``IDEAL`` (all
zero) is the perfect gimbal with the beam up the vertical axis (b_I = +z).
All functions broadcast over leading axes of readings; ``params`` is (..., 9) in
``PARAMETER_NAMES`` order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .catalogue import GIMBAL_MIRROR

PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in GIMBAL_MIRROR)
(BEAM_AZIMUTH, BEAM_ZENITH, CENTER_X, CENTER_Y, A1, E2, ALPHA1, DTHETA2, ALPHA2) = range(9)
N_PARAMS = len(PARAMETER_NAMES)

_B_TABLE2 = np.array([-0.5012, -0.8661, 0.0013]) / np.linalg.norm([-0.5012, -0.8661, 0.0013])

TABLE2: dict[str, float] = {
    "beam_azimuth_rad": math.atan2(_B_TABLE2[1], _B_TABLE2[0]),
    "beam_zenith_rad": math.acos(_B_TABLE2[2]),
    "mirror_center_x_m": 0.1e-3,
    "mirror_center_y_m": 0.1e-3,
    "axis_offset_a1_m": 0.01e-3,
    "axis_offset_e2_m": 0.01e-3,
    "axis_twist_alpha1_rad": math.radians(0.1),  # 90.1 deg
    "joint_offset_theta2_rad": math.radians(0.1),  # 90.1 deg
    "mirror_twist_alpha2_rad": math.radians(0.02),  # 90.02 deg
}
"""Zhuang Table 2 (all three trackers) in this parameterisation."""
TABLE2_BEAM_LENGTH_OFFSET_M = 2.0001
"""Zhuang Table 2: l_r = 2000.1 mm (the tracker's ``range_offset_m``)."""
IDEAL: dict[str, float] = {name: 0.0 for name in PARAMETER_NAMES}


def params_from_dict(values: Mapping[str, float]) -> np.ndarray:
    """The parameter vector (9,) from names in files; missing names are 0."""
    unknown = set(values) - set(PARAMETER_NAMES)
    if unknown:
        raise KeyError(f"not gimbal-mirror parameters: {sorted(unknown)}")
    return np.array([float(values.get(name, 0.0)) for name in PARAMETER_NAMES])


def params_to_dict(params) -> dict[str, float]:
    """Inverse of :func:`params_from_dict`."""
    return {name: float(v) for name, v in zip(PARAMETER_NAMES, np.asarray(params, float))}


def _vec(x, y, z) -> np.ndarray:
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([x, y, z], axis=-1)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def beam(params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(b_I, e_x, e_y): incoming direction and the transverse axes of c (eq. 13's b_i)."""
    p = np.asarray(params, float)
    ca, sa = np.cos(p[..., BEAM_AZIMUTH]), np.sin(p[..., BEAM_AZIMUTH])
    cz, sz = np.cos(p[..., BEAM_ZENITH]), np.sin(p[..., BEAM_ZENITH])
    return _vec(ca * sz, sa * sz, cz), _vec(-sa, ca, 0.0 * ca), _vec(-ca * cz, -sa * cz, sz)


@dataclass(frozen=True)
class Trace:
    """The beam for one reading: incidence point Q (eq. 14), l_s, b_R, l (eq. 10), target P."""

    incidence: np.ndarray  # Q (..., 3)
    path_change: np.ndarray  # l_s (...)
    reflected: np.ndarray  # b_R (..., 3)
    length: np.ndarray  # l = l_m + l_r - l_s (...)
    target: np.ndarray  # P (..., 3)


def _geometry(theta1, theta2, params, derivatives: bool):
    """Q, l_s, b_R and (optionally) their derivatives w.r.t. (theta1, theta2, params[0..8])."""
    p = np.asarray(params, float)
    t1, t2 = np.broadcast_arrays(np.asarray(theta1, float), np.asarray(theta2, float))
    shape = np.broadcast_shapes(t1.shape, p.shape[:-1])
    t1, t2 = np.broadcast_to(t1, shape), np.broadcast_to(t2, shape)
    p = np.broadcast_to(p, shape + (N_PARAMS,))

    b, ex, ey = beam(p)
    cx, cy = p[..., CENTER_X], p[..., CENTER_Y]
    a1, e2 = p[..., A1], p[..., E2]
    cr = cx[..., None] * ex + cy[..., None] * ey

    c1, s1 = np.cos(t1), np.sin(t1)
    al1 = np.pi / 2 + p[..., ALPHA1]
    th2 = t2 + np.pi / 2 + p[..., DTHETA2]
    al2 = np.pi / 2 + p[..., ALPHA2]
    ca1, sa1 = np.cos(al1), np.sin(al1)
    ct2, st2 = np.cos(th2), np.sin(th2)
    ca2, sa2 = np.cos(al2), np.sin(al2)

    def rz1(v):  # Rz(theta1) v
        return _vec(c1 * v[..., 0] - s1 * v[..., 1], s1 * v[..., 0] + c1 * v[..., 1], v[..., 2])

    def ax1(v):  # Rx(alpha1) v
        return _vec(v[..., 0], ca1 * v[..., 1] - sa1 * v[..., 2], sa1 * v[..., 1] + ca1 * v[..., 2])

    zero = np.zeros(shape)
    u1 = _vec(c1, s1, zero)
    z2 = rz1(_vec(zero, -sa1, ca1))  # axis 2
    x2 = rz1(ax1(_vec(ct2, st2, zero)))  # common normal of axis 2 and the mirror normal
    n = rz1(ax1(_vec(st2 * sa2, -ct2 * sa2, ca2)))
    nu = _dot(n, u1)
    d = a1 * nu + e2
    den = _dot(n, b)
    num = d - _dot(n, cr)
    s = num / den
    q = cr + s[..., None] * b
    br = b - 2.0 * den[..., None] * n
    if not derivatives:
        return q, s, br, n, None

    k = 2 + N_PARAMS
    ez = np.broadcast_to(np.array([0.0, 0.0, 1.0]), shape + (3,))
    dn = np.zeros(shape + (3, k))
    dn[..., 0] = np.cross(ez, n)
    dn[..., 1] = np.cross(z2, n)
    dn[..., 2 + ALPHA1] = np.cross(u1, n)
    dn[..., 2 + DTHETA2] = dn[..., 1]
    dn[..., 2 + ALPHA2] = np.cross(x2, n)
    du1 = np.zeros(shape + (3, k))
    du1[..., 0] = np.cross(ez, u1)
    dd = a1[..., None] * (np.einsum("...ik,...i->...k", dn, u1) + np.einsum("...ik,...i->...k", du1, n))
    dd[..., 2 + A1] += nu
    dd[..., 2 + E2] += 1.0
    db = np.zeros(shape + (3, k))
    db[..., 2 + BEAM_AZIMUTH] = np.sin(p[..., BEAM_ZENITH])[..., None] * ex
    db[..., 2 + BEAM_ZENITH] = -ey
    ca, sa = np.cos(p[..., BEAM_AZIMUTH]), np.sin(p[..., BEAM_AZIMUTH])
    cz = np.cos(p[..., BEAM_ZENITH])
    dcr = np.zeros(shape + (3, k))
    dcr[..., 2 + BEAM_AZIMUTH] = cx[..., None] * _vec(-ca, -sa, zero) + cy[..., None] * _vec(sa * cz, -ca * cz, zero)
    dcr[..., 2 + BEAM_ZENITH] = cy[..., None] * b
    dcr[..., 2 + CENTER_X] = ex
    dcr[..., 2 + CENTER_Y] = ey

    dnum = dd - np.einsum("...ik,...i->...k", dn, cr) - np.einsum("...ik,...i->...k", dcr, n)
    dden = np.einsum("...ik,...i->...k", dn, b) + np.einsum("...ik,...i->...k", db, n)
    ds = (dnum - s[..., None] * dden) / den[..., None]
    dq = dcr + b[..., :, None] * ds[..., None, :] + s[..., None, None] * db
    dbr = db - 2.0 * (n[..., :, None] * dden[..., None, :] + den[..., None, None] * dn)
    return q, s, br, n, (dq, ds, dbr)


def mirror_normal(theta1, theta2, params) -> np.ndarray:
    """The mirror normal n = M e3 (..., 3) of the gimbal chain."""
    return _geometry(theta1, theta2, params, False)[3]


def incidence_point(theta1, theta2, params) -> np.ndarray:
    """Eq. (13)-(14): the beam's incidence point on the mirror, c = c_r + l_s b_I (..., 3)."""
    return _geometry(theta1, theta2, params, False)[0]


def path_change(theta1, theta2, params) -> np.ndarray:
    """l_s of eq. (9)-(10): signed distance along b_I from c_r to the incidence point (...)."""
    return _geometry(theta1, theta2, params, False)[1]


def reflected_direction(theta1, theta2, params) -> np.ndarray:
    """b_R = b_I - 2 (n . b_I) n (..., 3), unit."""
    return _geometry(theta1, theta2, params, False)[2]


def trace(interferometer_m, theta1_rad, theta2_rad, params, beam_length_offset_m) -> Trace:
    """Eq. (9)-(14): Q, l_s, b_R, l = l_m + l_r - l_s and the target P = Q + l b_R."""
    q, s, br, _, _ = _geometry(theta1_rad, theta2_rad, params, False)
    length = np.asarray(interferometer_m, float) + np.asarray(beam_length_offset_m, float) - s
    return Trace(q, s, br, length, q + length[..., None] * br)


def target_from_reading(interferometer_m, theta1_rad, theta2_rad, params, beam_length_offset_m) -> np.ndarray:
    """Eq. (10), (14): the target P = Q + (l_m + l_r - l_s) b_R (..., 3) in the tracker frame."""
    return trace(interferometer_m, theta1_rad, theta2_rad, params, beam_length_offset_m).target


def target_with_jacobians(interferometer_m, theta1_rad, theta2_rad, params, beam_length_offset_m):
    """The target P (..., 3), dP/d(l_m, theta1, theta2) (..., 3, 3) and dP/d(params, l_r) (..., 3, 10), eq. (10),
    (14), from one evaluation of the mirror geometry.

    The parameter columns follow ``PARAMETER_NAMES``; the last one is l_r.
    """
    q, s, br, _, (dq, ds, dbr) = _geometry(theta1_rad, theta2_rad, params, True)
    length = np.asarray(interferometer_m, float) + np.asarray(beam_length_offset_m, float) - s
    d = dq - br[..., :, None] * ds[..., None, :] + length[..., None, None] * dbr
    j_read = np.concatenate([br[..., :, None], d[..., :2]], axis=-1)
    j_par = np.concatenate([d[..., 2:], br[..., :, None]], axis=-1)
    return q + length[..., None] * br, j_read, j_par


def target_jacobians(interferometer_m, theta1_rad, theta2_rad, params, beam_length_offset_m):
    """dP/d(l_m, theta1, theta2) (..., 3, 3) and dP/d(params, l_r) (..., 3, 10) (:func:`target_with_jacobians`)."""
    _, j_read, j_par = target_with_jacobians(interferometer_m, theta1_rad, theta2_rad, params, beam_length_offset_m)
    return j_read, j_par


def incidence_with_jacobians(theta1_rad, theta2_rad, params):
    """Eq. (14)'s Q (..., 3) and l_s (...) with their derivatives, from one evaluation of the geometry:
    (Q, l_s, dQ/dtheta (..., 3, 2), dQ/dparams (..., 3, 9), dl_s/dtheta (..., 2), dl_s/dparams (..., 9)); what
    the distance-sphere factor ``|R c_k + t_k - r| = l_m + l_r - l_s`` (eq. 6, 21) needs."""
    q, s, _, _, (dq, ds, _) = _geometry(theta1_rad, theta2_rad, params, True)
    return q, s, dq[..., :2], dq[..., 2:], ds[..., :2], ds[..., 2:]


def incidence_jacobians(theta1_rad, theta2_rad, params):
    """The derivatives of :func:`incidence_with_jacobians` alone."""
    return incidence_with_jacobians(theta1_rad, theta2_rad, params)[2:]


def _wrap(angle):
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def reading_from_target(target, params, beam_length_offset_m, tol: float = 1e-13, max_iter: int = 30):
    """Inverse of eq. (10), (14): (l_m, theta1, theta2) pointing the reflected beam at the target.

    Start: the ideal mirror through c_r, ``n = (b_R - b_I) / |b_R - b_I|`` (facing the
    incoming beam, theta2 in [-pi/2, pi/2]); then Newton on ``P(l_m, theta) = target``
    with the analytic Jacobian until every step is below ``tol``.  theta1 in (-pi, pi].
    Raises RuntimeError where no solution is near: targets close to the incoming beam's
    direction (grazing incidence) or needing a mirror normal within about
    |d_alpha1| + |d_alpha2| of the vertical, which a twisted gimbal cannot reach.
    """
    target = np.asarray(target, float)
    p = np.asarray(params, float)
    l_r = np.asarray(beam_length_offset_m, float)
    b, ex, ey = beam(p)
    cr = p[..., CENTER_X, None] * ex + p[..., CENTER_Y, None] * ey
    v = target - cr
    dist = np.linalg.norm(v, axis=-1)
    n0 = v / dist[..., None] - b
    n0 = n0 / np.linalg.norm(n0, axis=-1, keepdims=True)
    t1 = np.arctan2(n0[..., 1], n0[..., 0])
    t2 = np.arcsin(np.clip(n0[..., 2], -1.0, 1.0)) - p[..., DTHETA2]
    lm = dist - l_r
    x = np.stack(np.broadcast_arrays(lm, t1, t2), axis=-1)
    for _ in range(max_iter):
        tr = trace(x[..., 0], x[..., 1], x[..., 2], p, l_r)
        j_read, _ = target_jacobians(x[..., 0], x[..., 1], x[..., 2], p, l_r)
        step = np.linalg.solve(j_read, (tr.target - target)[..., None])[..., 0]
        x = x - step
        if np.all(np.abs(step) <= tol):
            break
    else:
        raise RuntimeError("gimbal-mirror inverse did not converge: a target near the incoming beam "
                           "or beyond the gimbal's reach about the vertical")
    return x[..., 0], _wrap(x[..., 1]), x[..., 2]

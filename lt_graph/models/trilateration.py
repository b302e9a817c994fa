"""Closed-form trilateration of a target from three distances (Zhuang et al. section 2, eq. 1-5).

Three sphere centres c1, c2, c3 (the beam incidence points on the trackers'
mirrors, in the reference frame: ``1c_k = 1R_k c_k + 1t_k``, eq. 1) and three
distances l1, l2, l3 (eq. 10: ``l_k = l_m,k + l_r,k - l_s,k``).  In the frame A'
with its origin at c1, its x axis towards c2 and c3 in its x-y plane (steps 1-3),

    r_x = (l1^2 - l2^2 + c2x^2) / (2 c2x)                                  (2)
    r_y = (l1^2 - l3^2 + |c3|^2 - 2 r_x c3x) / (2 c3y)                     (3)
    r_z = +- sqrt(l1^2 - r_x^2 - r_y^2)                                    (4)

and the target in the reference frame is ``c1 + R_A'^T r`` (5).  The sign of r_z
is the physical choice the paper leaves to "the configuration": here the root
nearer a hint (e.g. the target from one tracker's angles and distance), which
makes the choice automatic.  When the spheres do not quite meet (noise, a
target near the trackers' plane) the square root's argument is clipped at 0 and
the point returned is the closest one in the trackers' plane.

:func:`multibeam_targets` is the angle-and-distance computation of section
2.2: the incidence points and path changes from the gimbal joint angles
(:mod:`lt_graph.models.gimbal_mirror`), then eq. (2)-(5).

:func:`multilaterate` places many targets from their distances to the same n >= 3
centres (range-only trackers, the classic multilateration set-up): eq. (2)-(5) for
three; for more, the same differences of squared sphere equations solved by least
squares, refined by Gauss-Newton on the distances themselves.  :func:`sphere_residuals`
are the distances' misfits, for telling noise from spheres that do not meet.
"""

from __future__ import annotations

import numpy as np

from . import gimbal_mirror


def _frame(c1: np.ndarray, c2: np.ndarray, c3: np.ndarray):
    """Rows of ``R_A'`` (..., 3, 3): x towards c2, z normal to the trackers' plane (step 3)."""
    x = c2 - c1
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(c2 - c1, c3 - c1)
    norm = np.linalg.norm(z, axis=-1, keepdims=True)
    if np.any(norm <= 1e-12 * np.linalg.norm(c2 - c1, axis=-1, keepdims=True) ** 2):
        raise ValueError("the three sphere centres are collinear: the target is not determined (Zhuang Theorem 1)")
    z = z / norm
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-2)


def trilaterate(centres, lengths, hint=None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2)-(5): both intersections (..., 3) of three spheres, the one nearer ``hint`` first.

    ``centres`` (..., 3, 3): c1, c2, c3 as rows; ``lengths`` (..., 3).  Without a hint
    the first root is the one on the +z side of A' (c1 -> c2 -> c3 counter-clockwise).
    """
    centres = np.asarray(centres, float)
    lengths = np.asarray(lengths, float)
    c1, c2, c3 = centres[..., 0, :], centres[..., 1, :], centres[..., 2, :]
    rotation = _frame(c1, c2, c3)
    b = np.einsum("...ij,...j->...i", rotation, c2 - c1)  # (|c2 - c1|, 0, 0)
    c = np.einsum("...ij,...j->...i", rotation, c3 - c1)  # (c3x, c3y, 0)
    l1, l2, l3 = lengths[..., 0], lengths[..., 1], lengths[..., 2]
    rx = (l1**2 - l2**2 + b[..., 0] ** 2) / (2 * b[..., 0])
    ry = (l1**2 - l3**2 + np.sum(c * c, axis=-1) - 2 * rx * c[..., 0]) / (2 * c[..., 1])
    rz = np.sqrt(np.clip(l1**2 - rx**2 - ry**2, 0.0, None))
    local = np.stack([rx, ry, rz], axis=-1)
    mirrored = local * np.array([1.0, 1.0, -1.0])
    first = c1 + np.einsum("...ji,...j->...i", rotation, local)
    second = c1 + np.einsum("...ji,...j->...i", rotation, mirrored)
    if hint is not None:
        hint = np.asarray(hint, float)
        swap = np.linalg.norm(second - hint, axis=-1) < np.linalg.norm(first - hint, axis=-1)
        first, second = np.where(swap[..., None], second, first), np.where(swap[..., None], first, second)
    return first, second


def multibeam_targets(interferometer_m, theta1_rad, theta2_rad, rotations, positions, params,
                      beam_length_offsets_m) -> np.ndarray:
    """Section 2.2: targets (n, 3) from three gimbal-mirror trackers' readings of each target.

    ``interferometer_m``, ``theta1_rad``, ``theta2_rad``: (n, 3), one column per tracker;
    ``rotations`` (3, 3, 3) and ``positions`` (3, 3): world from tracker; ``params`` (3, 9)
    gimbal parameters; ``beam_length_offsets_m`` (3,).  The root is chosen nearer the
    mean of the three single-tracker (angle and distance) targets.
    """
    interferometer_m, theta1_rad, theta2_rad = (np.asarray(a, float) for a in (interferometer_m, theta1_rad, theta2_rad))
    centres, lengths, singles = [], [], []
    for k in range(3):
        traced = gimbal_mirror.trace(interferometer_m[:, k], theta1_rad[:, k], theta2_rad[:, k], params[k],
                                     beam_length_offsets_m[k])
        centres.append(traced.incidence @ rotations[k].T + positions[k])  # eq. (1)
        lengths.append(traced.length)  # eq. (10)
        singles.append(traced.target @ rotations[k].T + positions[k])
    first, _ = trilaterate(np.stack(centres, axis=1), np.stack(lengths, axis=1), hint=np.mean(singles, axis=0))
    return first


COPLANAR = 1e-6  # centres whose smallest principal extent is below this fraction of the largest lie in a plane
GAUSS_NEWTON_STEPS = 5
NEAR_PLANE_STEPS = 12  # n > 3: the candidates start far (a nearly planar set-up's linear solution): more steps


def centres_plane(centres) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid (3,), unit normal (3,) of the centres' best-fit plane, principal extents (3,), largest first).

    The normal's sign is fixed (its largest component positive) so that a side of the plane means the
    same for every caller.  Raises ValueError when the centres are collinear (Zhuang Theorem 1).
    """
    centres = np.asarray(centres, float)
    mean = centres.mean(axis=0)
    _, extent, vt = np.linalg.svd(centres - mean)
    extent = np.concatenate([extent, np.zeros(3 - len(extent))])
    if len(centres) < 3 or extent[1] <= 1e-9 * max(extent[0], 1e-300):
        raise ValueError("the sphere centres are collinear: the target is not determined (Zhuang Theorem 1)")
    normal = vt[2] if vt.shape[0] == 3 else np.cross(vt[0], vt[1])
    normal = normal * np.sign(normal[np.argmax(np.abs(normal))])
    return mean, normal, extent


def circle_points(centres, lengths) -> np.ndarray:
    """(m, 3): for centres (n, 3) on one line, a point of the circle in which the spheres of radii ``lengths``
    (m, n) meet, the one with the largest world z (any point of it fits the distances: Zhuang Theorem 1).

    The circle's axis is the centres' line; its plane and radius from the two centres farthest apart
    (eq. 2: ``x = (l_a^2 - l_b^2 + d^2) / 2d`` along the line, radius ``sqrt(l_a^2 - x^2)``, clipped at 0).
    """
    centres = np.asarray(centres, float)
    lengths = np.atleast_2d(np.asarray(lengths, float))
    mean = centres.mean(axis=0)
    _, _, vt = np.linalg.svd(centres - mean)
    axis = vt[0]
    along = (centres - mean) @ axis
    a, b = int(np.argmin(along)), int(np.argmax(along))
    d = float(along[b] - along[a])
    if d <= 0.0:
        raise ValueError("the centres are one point: no line, no circle")
    x = (lengths[:, a] ** 2 - lengths[:, b] ** 2 + d * d) / (2.0 * d)
    radius = np.sqrt(np.clip(lengths[:, a] ** 2 - x ** 2, 0.0, None))
    up = np.array([0.0, 0.0, 1.0]) - axis[2] * axis
    if np.linalg.norm(up) < 1e-9:  # a vertical line: any horizontal direction
        up = np.array([1.0, 0.0, 0.0]) - axis[0] * axis
    up /= np.linalg.norm(up)
    return centres[a] + x[:, None] * axis + radius[:, None] * up


def sphere_residuals(points, centres, lengths) -> np.ndarray:
    """``|p - c_k| - l_k`` (m, n) of points (m, 3) against centres (n, 3) and distances (m, n)."""
    points, centres = np.asarray(points, float), np.asarray(centres, float)
    return np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2) - np.asarray(lengths, float)


def _gauss_newton(points: np.ndarray, centres: np.ndarray, lengths: np.ndarray,
                  steps: int = GAUSS_NEWTON_STEPS) -> np.ndarray:
    """Levenberg-Marquardt steps on ``sum_k (|p - c_k| - l_k)^2``, every point at once: a step that does not
    lower a point's cost is refused and its damping raised tenfold (near the centres' plane the Jacobian's
    normal component vanishes and an undamped step can throw the point metres away)."""
    def cost(p):
        return np.sum(sphere_residuals(p, centres, lengths) ** 2, axis=1)

    current = cost(points)
    damping = np.full(len(points), 1e-12)
    for _ in range(steps):
        offset = points[:, None, :] - centres[None, :, :]  # (m, n, 3)
        distance = np.linalg.norm(offset, axis=2)
        jacobian = offset / np.where(distance > 0, distance, 1.0)[..., None]
        residual = distance - lengths
        normal = np.einsum("mki,mkj->mij", jacobian, jacobian)
        normal = normal + damping[:, None, None] * np.trace(normal, axis1=1, axis2=2)[:, None, None] * np.eye(3)
        trial = points - np.linalg.solve(normal, np.einsum("mki,mk->mi", jacobian, residual)[..., None])[..., 0]
        trial_cost = cost(trial)
        better = trial_cost <= current
        points = np.where(better[:, None], trial, points)
        current = np.where(better, trial_cost, current)
        damping = np.where(better, np.maximum(damping * 0.1, 1e-12), damping * 10.0)
    return points


def multilaterate(centres, lengths) -> tuple[np.ndarray, np.ndarray]:
    """Both candidate targets (m, 3) from their distances ``lengths`` (m, n) to n >= 3 shared ``centres`` (n, 3).

    * n = 3: eq. (2)-(5) (:func:`trilaterate`): the two roots, mirror images through the centres'
      plane (the first on the +normal side of :func:`centres_plane`).
    * n > 3, centres in one plane: the differences ``|p - c_k|^2 - |p - c_1|^2 = l_k^2 - l_1^2``
      are linear in p (eq. 2-3 generalised); their least squares in the plane gives the target's
      projection on it, its height ``+- sqrt(mean_k(l_k^2 - |p' - c_k|^2))`` (eq. 4, clipped at 0)
      the mirror pair; both refined by Gauss-Newton on the distances.
    * n > 3, centres not in one plane: the same differences solved by least squares in 3-D, refined
      by Gauss-Newton: one target, returned as both roots -- unless the two roots from the centres'
      best-fit plane (as above) fit the distances better.  Nearly planar centres (an out-of-plane
      extent that the poses' errors swamp) make the 3-D solution ill-conditioned: it can land metres
      off, and the planar pair is then the better start; which of the two fits is for the caller.

    Spheres that do not quite meet give the point nearest to all of them (in the centres' plane for
    n = 3, eq. 4 clipped); :func:`sphere_residuals` tells how far off that is.  Raises ValueError for
    collinear centres.
    """
    centres = np.asarray(centres, float)
    lengths = np.atleast_2d(np.asarray(lengths, float))
    n = centres.shape[0]
    if n < 3 or lengths.shape[1] != n:
        raise ValueError(f"need at least three centres and one distance per centre, got {n} and {lengths.shape[1]}")
    mean, normal, extent = centres_plane(centres)
    if n == 3:
        first, second = trilaterate(np.broadcast_to(centres, (len(lengths), 3, 3)), lengths)
        swap = (first - mean) @ normal < (second - mean) @ normal
        return np.where(swap[:, None], second, first), np.where(swap[:, None], first, second)
    # |p - c_k|^2 - |p - c_1|^2 = l_k^2 - l_1^2  <=>  2 (c_k - c_1) . p = |c_k|^2 - |c_1|^2 - l_k^2 + l_1^2
    a = 2.0 * (centres[1:] - centres[0])
    b = (np.sum(centres[1:] ** 2, axis=1) - np.sum(centres[0] ** 2))[None, :] - lengths[:, 1:] ** 2 \
        + lengths[:, :1] ** 2  # (m, n - 1)
    _, _, vt = np.linalg.svd(centres - mean)
    axes = vt[:2]  # the centres' (best-fit) plane
    local, *_ = np.linalg.lstsq(a @ axes.T, (b - (a @ mean)[None, :]).T, rcond=None)  # p = mean + axes^T u
    foot = mean + local.T @ axes
    height = np.sqrt(np.clip(np.mean(lengths ** 2 - np.sum((foot[:, None, :] - centres) ** 2, axis=2), axis=1),
                             0.0, None))
    first = _gauss_newton(foot + height[:, None] * normal, centres, lengths, NEAR_PLANE_STEPS)
    second = _gauss_newton(foot - height[:, None] * normal, centres, lengths, NEAR_PLANE_STEPS)
    if extent[2] <= COPLANAR * extent[0]:
        return first, second
    # centres off one plane: the linear solution is unique, but ill-conditioned when they are nearly in one (the
    # out-of-plane extent small against the distances); it is kept where it fits better than both planar roots
    point, *_ = np.linalg.lstsq(a, b.T, rcond=None)
    point = _gauss_newton(point.T, centres, lengths, NEAR_PLANE_STEPS)
    fit = [np.sqrt(np.mean(sphere_residuals(q, centres, lengths) ** 2, axis=1)) for q in (point, first, second)]
    linear = fit[0] <= np.minimum(fit[1], fit[2]) * (1.0 + 1e-9) + 1e-12
    return np.where(linear[:, None], point, first), np.where(linear[:, None], point, second)

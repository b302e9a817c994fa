"""Initial values of static points: from their complete readings, or from their ranges alone.

A static point's variable needs a start near the truth: the spherical reading's Jacobian is singular
at the tracker's origin, where a point started "at zero" would sit.  Two sources, in this order:

* :func:`complete_points`: the mean of the points its complete readings (range and both angles) give
  through each tracker's instrument model and the scene's pose (Ulrich eq. 1, 30; Zhuang eq. 1, 14);
* :func:`range_points`: for a point without a complete reading, multilateration from the ranges of
  three or more trackers (Zhuang eq. 2-5; :func:`lt_graph.models.trilateration.multilaterate`).

:func:`initial_points` is both, for ``smooth``, ``calibrate`` and the replay.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..models.readings import TrackerPose, absolute_range, instrument_of, local_points
from ..models.trilateration import centres_plane, circle_points, multilaterate, sphere_residuals
from ..types import Log, Scene, TrackerSpec

__all__ = ["initial_points", "complete_points", "range_points", "INCONSISTENT_SIGMAS", "DECISIVE_SIGMAS",
           "COLLINEAR_EXTENT", "ROOT_RULES"]

INCONSISTENT_SIGMAS = 5.0  # range_points: spheres missing each other by more than this many sigmas do not meet
DECISIVE_SIGMAS = 3.0  # range_points: a plane picks a root when the two roots' distances from it differ by this many
NEAR_LINE_SIGMAS = 3.0  # range_points' message: trackers off their line by less than this many position sigmas
COLLINEAR_EXTENT = 1e-3  # range_points: trackers off their best line by less than this share of their spread are on it
#: why range_points took a point's root (the rules of its docstring), in words
ROOT_RULES = {
    "ranges": "the only root that fits the ranges (the trackers are off one plane): the data decide",
    "plane": "the root nearer the point's plane (rule 1): the data decide",
    "side": "the root on the side of the trackers' plane where the other points lie (rule 2): the ranges alone "
            "fit its mirror image as well",
    "line": "a point of the circle the trackers on one line leave it (Zhuang Theorem 1: any point of it fits the "
            "ranges), the one with the largest world z",
    "up": "the root with the larger world z, above the trackers (rule 3, a guess: no plane, angle or other point "
          "tells the side, and the ranges fit its mirror image as well)",
}


def initial_points(log: Log, scene: Scene, *, strict: bool = True) -> dict[int, np.ndarray]:
    """Every static point's start: :func:`complete_points`, then :func:`range_points` for the rest.

    ``strict``: a point that cannot be placed is an :class:`InputError`; without, it is left out (the
    replay's points wait for more rows).
    """
    points = complete_points(log, scene)
    points.update(range_points(log, scene, points, strict=strict))
    return points


def complete_points(log: Log, scene: Scene) -> dict[int, np.ndarray]:
    """Each static point from its complete readings (range and both angles, or a Cartesian point) through the
    scene's models and poses (mean)."""
    sums: dict[int, np.ndarray] = {}
    counts: dict[int, int] = {}
    readings = log.readings()
    complete = np.isfinite(readings).all(1)
    for k, tracker_id in enumerate(log.tracker_ids):
        rows = np.flatnonzero((log.tracker == k) & (log.point >= 0) & complete)
        if not len(rows):
            continue
        tracker = scene.tracker(tracker_id)
        pose = TrackerPose.of(tracker)
        local = local_points(tracker, *readings[rows].T, log.face[rows])
        world = local @ pose.rotation.T + pose.position
        for j, point in zip(log.point[rows], world):
            sums[int(j)] = sums.get(int(j), 0.0) + point
            counts[int(j)] = counts.get(int(j), 0) + 1
    return {j: sums[j] / counts[j] for j in sums}


def _range_sigma(tracker: TrackerSpec) -> float:
    """How far a tracker's sphere may be from the truth before the fit: its range noise, the prior sigma of its
    beam-length offset (relative ranges) and of its position (an unknown pose), in quadrature."""
    parts = [tracker.sigma_range_m, tracker.position_sigma_m,
             tracker.range_offset_sigma_m if tracker.range_kind == "relative" else None]
    return float(np.sqrt(sum(x * x for x in parts if x is not None)))


def range_points(log: Log, scene: Scene, placed: dict[int, np.ndarray] | None = None, *,
                 strict: bool = True, reasons: dict[int, str] | None = None,
                 on_line: bool = False) -> dict[int, np.ndarray]:
    """Initial values of the static points not in ``placed`` from their ranges alone (multilateration).

    ``strict=False``: the points that cannot be placed (yet) are left out instead of raising.  ``reasons``:
    a dict filled with the rule that chose each point's root (:data:`ROOT_RULES` key), for the points with
    two roots.  ``on_line``: points ranged only by trackers on one line (Theorem 1) are placed on their circle
    (:func:`lt_graph.models.trilateration.circle_points`, reason ``"line"``) instead of refused: what the
    observability needs to name the null space; a calibration refuses them.

    For range-only trackers (interferometers: no angles, Zhuang section 3.2) a point's readings are
    distances to the trackers' origins (the sphere centres; poses as the scene states them).  A relative
    range is made absolute with the scene's beam-length offset ``range_offset_m`` (its prior value, eq. 10);
    repeated readings by one tracker are averaged.  The points are grouped by the set of trackers that range
    them and each group is solved at once (:func:`lt_graph.models.trilateration.multilaterate`): Zhuang
    eq. (2)-(5) in closed form for three trackers, least squares for more.

    **Which of the two mirror roots** (three trackers, or more in one plane; the roots are mirror images
    through the trackers' plane; with four or more nearly in one plane, the two best-fit candidates):

    0. where only one of the two fits the ranges (within :data:`INCONSISTENT_SIGMAS`), that one;

    1. the one nearer the plane the point lies on (the log's ``plane`` column, the scene's plane), when
       the two distances differ by more than :data:`DECISIVE_SIGMAS` times the combined sigma (plane
       roughness and priors, the trackers' sphere sigmas); a plane whose normal lies in the trackers'
       plane holds both roots and does not decide;
    2. else the side of the trackers' plane where most of the points already placed lie: those decided by
       a plane and those placed by complete (angle and distance) readings; the work volume is on one side;
    3. else (nothing decides: free points, no angles) the root with the larger world z: the reference
       tracker's +z axis is the zenith's origin, up for an upright tracker, and with nothing else to go on
       the points are taken to be above the trackers' plane.  This is a guess; a plane or one complete
       reading of the point removes it.

    Points with a reading of a model whose range needs the angles (the gimbal mirror: the joint angles place
    the beam on the mirror, eq. 21) are left out: ``build`` refuses such rows without angles.  Raises :class:`InputError` naming the point and a log line when a point cannot be placed:
    no complete reading and the ranges of fewer than three trackers; trackers that range it on one line
    (Zhuang Theorem 1; or nearly: off their best line by less than :data:`COLLINEAR_EXTENT` of their spread,
    where eq. 4's height is lost in the poses' errors); or spheres that miss each other by more than :data:`INCONSISTENT_SIGMAS` times
    the sigmas the scene states (:func:`_range_sigma`), i.e. ranges inconsistent with the trackers' poses.
    """
    placed = {} if placed is None else placed
    static = log.point >= 0
    candidates = np.setdiff1d(np.unique(log.point[static]), np.array(sorted(placed), dtype=np.int64))
    if not len(candidates):
        return {}
    trackers = [scene.tracker(tid) for tid in log.tracker_ids]
    needs_angles = np.array([instrument_of(t).range_needs_angles for t in trackers])  # the gimbal mirror
    with_angle_model = np.zeros(len(log.point_ids), bool)
    with_angle_model[log.point[static & needs_angles[log.tracker]]] = True
    candidates = candidates[~with_angle_model[candidates]]
    if not len(candidates):
        return {}
    wanted = np.zeros(len(log.point_ids), bool)
    wanted[candidates] = True
    rows = np.flatnonzero(static & wanted[np.maximum(log.point, 0)])
    first_row = np.full(len(log.point_ids), -1)
    first_row[log.point[rows[::-1]]] = rows[::-1]  # the first row of each point (assignment keeps the last)
    ranged = rows[~np.isnan(log.range_m[rows])]
    absolute = np.empty(len(ranged))
    for k, tracker in enumerate(trackers):
        mine = log.tracker[ranged] == k
        absolute[mine] = absolute_range(log.range_m[ranged[mine]], tracker)
    shape = (len(log.point_ids), len(trackers))
    sums, counts = np.zeros(shape), np.zeros(shape)
    np.add.at(sums, (log.point[ranged], log.tracker[ranged]), absolute)
    np.add.at(counts, (log.point[ranged], log.tracker[ranged]), 1.0)
    centres_all = np.array([t.position_m for t in trackers], float).reshape(-1, 3)
    sigma_all = np.array([_range_sigma(t) for t in trackers])
    placed_points = np.array([placed[j] for j in sorted(placed)], float).reshape(-1, 3)

    def line_of(j: int, k: int | None = None) -> int:
        row = first_row[j]
        if k is not None:
            own = ranged[(log.point[ranged] == j) & (log.tracker[ranged] == k)]
            row = own[0] if len(own) else row
        return int(log.line[row])

    def names(ks) -> str:
        return ", ".join(log.tracker_ids[k] for k in ks) or "none"

    out: dict[int, np.ndarray] = {}
    patterns = counts[candidates] > 0
    for pattern in np.unique(patterns, axis=0):
        group = candidates[(patterns == pattern).all(axis=1)]
        ks = np.flatnonzero(pattern)
        j0 = int(group[0])
        if len(ks) < 3:
            if not strict:
                continue
            raise InputError(log.source or "log", f"point '{log.point_ids[j0]}' cannot be placed: it has no "
                             "complete reading (range, azimuth and zenith) and ranges from "
                             f"{len(ks)} tracker{'' if len(ks) == 1 else 's'} only ({names(ks)}); from ranges "
                             "alone a point needs three trackers or more (multilateration, Zhuang eq. 2-5)",
                             line_of(j0))
        centres = centres_all[ks]
        lengths = sums[np.ix_(group, ks)] / counts[np.ix_(group, ks)]
        try:
            mean, normal, extent = centres_plane(centres)
            collinear = bool(extent[1] <= COLLINEAR_EXTENT * extent[0])
        except ValueError:  # exactly on one line
            collinear = True
        if collinear and on_line:  # any point of the circle fits: one, said so (Theorem 1)
            try:
                on_circle = circle_points(centres, lengths)
            except ValueError:  # the trackers stand at one point: no line either
                on_circle = None
            if on_circle is not None:
                for j, point in zip(group.tolist(), on_circle):
                    out[int(j)] = point
                if reasons is not None:
                    reasons.update({int(j): "line" for j in group})
                continue
        if collinear:
            if not strict:
                continue
            raise InputError(log.source or "log", f"point '{log.point_ids[j0]}' cannot be placed: the trackers that "
                             f"range it ({names(ks)}) stand on one line (off it by less than "
                             f"{COLLINEAR_EXTENT:.1%} of their spread), so their spheres meet in a circle, not a "
                             "point: every point can turn "
                             "about that line without changing a range (Zhuang Theorem 1); add a tracker off the "
                             "line", line_of(j0))
        first, second = multilaterate(centres, lengths)
        sigma = float(np.sqrt(np.sum(sigma_all[ks] ** 2)))
        worst = lambda p: np.abs(sphere_residuals(p, centres, lengths)).max(axis=1)  # noqa: E731
        fits = (worst(first) <= INCONSISTENT_SIGMAS * sigma, worst(second) <= INCONSISTENT_SIGMAS * sigma)
        forced = np.where(fits[0] & ~fits[1], 1, np.where(fits[1] & ~fits[0], -1, 0))  # rule 0: the ranges decide
        chosen, rule = _choose_roots(log, scene, group, first, second, mean, normal, sigma, placed_points, forced)
        if reasons is not None:
            reasons.update({int(j): r for j, r in zip(group, rule) if r})
        misfit = np.abs(sphere_residuals(chosen, centres, lengths))  # the nearest point to spheres that miss
        bad = np.flatnonzero(misfit.max(axis=1) > INCONSISTENT_SIGMAS * sigma + 1e-9)
        keep = np.ones(len(group), bool)
        if len(bad) and not strict:
            keep[bad] = False
        elif len(bad):
            i = int(bad[0])
            k = int(ks[np.argmax(misfit[i])])
            spread = max((t.position_sigma_m or 0.0) for t in (trackers[q] for q in ks))
            why = (f"; the trackers stand nearly on one line (off it by {extent[1] * 1e3:.3g} mm, within "
                   f"{NEAR_LINE_SIGMAS:g} sigma of their positions' {spread * 1e3:.3g} mm), where eq. (4)'s height "
                   "is lost in the poses' errors (Zhuang Theorem 1)") if extent[1] <= NEAR_LINE_SIGMAS * spread else \
                ": the ranges do not fit the trackers' poses"
            raise InputError(log.source or "log", f"point '{log.point_ids[int(group[i])]}' cannot be placed: the "
                             f"ranges of {names(ks)} do not meet at one point (the nearest point misses them by up "
                             f"to {misfit[i].max() * 1e3:.4g} mm, more than {INCONSISTENT_SIGMAS:g} sigma = "
                             f"{INCONSISTENT_SIGMAS * sigma * 1e3:.4g} mm of the range noise, beam-length offsets and "
                             f"tracker positions the scene states){why}", line_of(int(group[i]), k))
        for j, point in zip(group[keep].tolist(), chosen[keep]):
            out[int(j)] = point
    return out


def _choose_roots(log: Log, scene: Scene, group: np.ndarray, first: np.ndarray, second: np.ndarray,
                  mean: np.ndarray, normal: np.ndarray, sigma: float, placed: np.ndarray, forced: np.ndarray
                  ) -> tuple[np.ndarray, list[str | None]]:
    """One of each point's two mirror roots, by the rules of :func:`range_points` (0: ``forced`` +1 / -1, the
    only root that fits the ranges; 1: its plane, 2: the side of the points already placed, 3: the larger world
    z), and the rule that chose it (a :data:`ROOT_RULES` key; None where the two roots are one)."""
    side = lambda p: np.sign((p - mean) @ normal)  # noqa: E731 - +1 / -1: the side of the trackers' plane
    distinct = np.linalg.norm(first - second, axis=1) > 0
    by_ranges = distinct & (forced != 0)
    decided = by_ranges.copy()
    take_first = np.where(by_ranges, forced > 0, True)
    plane_of = np.full(len(log.point_ids), -1)
    on_plane = (log.point >= 0) & (log.plane >= 0)
    plane_of[log.point[on_plane]] = log.plane[on_plane]  # one plane per point (read_inputs checks it)
    planes = [scene.plane(plane_id) for plane_id in log.plane_ids]
    k = plane_of[group]
    with_plane = distinct & ~by_ranges & (k >= 0)
    if with_plane.any():
        k = k[with_plane]
        normal_of = np.array([p.normal for p in planes], float)[k]
        offset_of = np.array([p.offset_m for p in planes], float)[k]
        d1 = np.abs(np.einsum("ij,ij->i", normal_of, first[with_plane]) - offset_of)
        d2 = np.abs(np.einsum("ij,ij->i", normal_of, second[with_plane]) - offset_of)
        reach = np.maximum(np.linalg.norm(first[with_plane], axis=1), np.linalg.norm(second[with_plane], axis=1))
        fixed = np.array([p.roughness_m ** 2 + (p.offset_sigma_m or 0.0) ** 2 for p in planes])[k]
        tilt = np.array([p.normal_sigma_rad or 0.0 for p in planes])[k]
        tolerance = np.sqrt(fixed + (tilt * reach) ** 2 + sigma ** 2)
        decisive = np.abs(d1 - d2) > DECISIVE_SIGMAS * tolerance
        index = np.flatnonzero(with_plane)[decisive]
        decided[index], take_first[index] = True, (d1 < d2)[decisive]
    open_ = distinct & ~decided
    rule = None
    if open_.any():
        known = np.concatenate([side(np.where(take_first[decided, None], first[decided], second[decided])),
                                side(placed)])
        vote = float(np.sum(known))
        if vote != 0:
            take_first[open_] = side(first[open_]) == np.sign(vote)
        else:
            take_first[open_] = first[open_, 2] >= second[open_, 2]
        rule = "side" if vote != 0 else "up"
    rules = [None if not distinct[i] else "ranges" if by_ranges[i] else "plane" if decided[i] else rule
             for i in range(len(group))]
    return np.where(take_first[:, None], first, second), rules

"""What a range-only set-up can determine, by name: Zhuang et al.'s conditions checked on the log and scene.

The numerical analysis (:mod:`lt_graph.graph.model_observability`) finds the null space of any set-up and
names the rigid motions in it; this module says *why* a range-only set-up has it, in the terms of the
paper, before anything is solved.  A range ``|p - t_k|`` sees neither a tracker's rotation nor a rigid
motion of everything about the reference tracker, so for the static points that only ranges place:

* **free planes** (Zhuang's second strategy, section 3): with every plane estimated, the whole set-up
  can turn about the reference tracker (three rotations) without changing a range or moving a point off
  its plane; only the priors fix the frame.
* **one plane** (Theorem 4, eq. 39): with the known planes' normals all parallel, the set-up can still
  turn about that normal through the reference tracker; with that one plane free, the beam-length
  offsets and the plane's offset trade off as well ("using a single-plane constraint, one cannot calibrate
  a multiple-tracker system").
* **trackers on one line** (Theorem 1): their spheres meet in a circle; ``observability`` places each point on
  it to name the null space, a calibration refuses them by name
  (:func:`lt_graph.graph.initial_points.range_points`).
* **trackers in one plane with free points** (three trackers always are): each point on no plane has a
  mirror image through the trackers' plane with the same ranges; the root taken and why
  (:data:`lt_graph.graph.initial_points.ROOT_RULES`) is stated.
* **too few readings**: ranges and plane constraints against the unknowns (three per point, the
  parameters) less the gauges; a free point ranged by three trackers carries no information on the
  trackers at all (three equations, three unknowns).

:func:`range_findings` returns the sentences that apply (none for a set-up with angles).
"""

from __future__ import annotations

import math

import numpy as np

from ..models.readings import instrument_of
from ..types import Log, Scene
from .initial_points import ROOT_RULES, complete_points, range_points

__all__ = ["range_findings", "range_only_trackers", "redundancy"]

PARALLEL_RAD = 1e-3  # known planes whose normals differ by less than this are one direction


def range_only_trackers(log: Log, scene: Scene) -> list[int]:
    """Indices of the trackers whose static readings hold ranges and no angle (and whose range alone places the
    beam: not the gimbal mirror)."""
    static = log.point >= 0
    out = []
    for k, tid in enumerate(log.tracker_ids):
        rows = static & (log.tracker == k)
        if not rows.any() or instrument_of(scene.tracker(tid)).range_needs_angles:
            continue
        ranged = np.isfinite(log.range_m[rows]).any()
        others = any(col is not None and np.isfinite(col[rows]).any()
                     for col in (log.azimuth_rad, log.zenith_rad, log.x_m))
        if ranged and not others:
            out.append(k)
    return out


def _plane_of_points(log: Log) -> np.ndarray:
    plane_of = np.full(len(log.point_ids), -1)
    rows = (log.point >= 0) & (log.plane >= 0)
    plane_of[log.point[rows]] = log.plane[rows]
    return plane_of


def redundancy(log: Log, scene: Scene) -> dict:
    """Equations against unknowns of the static points only ranges place: ``ranges`` (distinct point-tracker
    pairs), ``plane_constraints``, ``point_unknowns``, ``parameters`` (the scene's estimated components that a
    range sees), ``gauges`` (rigid motions no range or plane sees) and ``redundancy`` (equations less
    unknowns plus gauges; the priors aside)."""
    trackers = [scene.tracker(t) for t in log.tracker_ids]
    static = (log.point >= 0) & np.isfinite(log.range_m)
    pairs = np.unique(log.point[static] * len(trackers) + log.tracker[static])
    points = np.unique(log.point[static])
    plane_of = _plane_of_points(log)
    on_plane = int(np.sum(plane_of[points] >= 0))
    parameters = 0
    for t in trackers:
        parameters += 3 if t.position_sigma_m is not None and not t.reference else 0
        parameters += 1 if t.range_kind == "relative" and t.range_offset_sigma_m is not None else 0
    used = sorted(set(int(k) for k in plane_of[points] if k >= 0))
    planes = [scene.plane(log.plane_ids[k]) for k in used]
    free = [p for p in planes if p.normal_sigma_rad is not None or p.offset_sigma_m is not None]
    for p in free:
        parameters += (2 if p.normal_sigma_rad is not None else 0) + (1 if p.offset_sigma_m is not None else 0)
    gauges = _gauge_count(planes)
    equations = len(pairs) + on_plane
    unknowns = 3 * len(points) + parameters
    return {"ranges": int(len(pairs)), "plane_constraints": on_plane, "point_unknowns": 3 * int(len(points)),
            "parameters": parameters, "gauges": gauges, "redundancy": equations - unknowns + gauges}


def _known_normals(planes) -> np.ndarray:
    return np.array([p.normal for p in planes if p.normal_sigma_rad is None and p.offset_sigma_m is None],
                    float).reshape(-1, 3)


def _normal_rank(normals: np.ndarray) -> int:
    if not len(normals):
        return 0
    s = np.linalg.svd(normals / np.linalg.norm(normals, axis=1, keepdims=True), compute_uv=False)
    return int(np.sum(s > PARALLEL_RAD * s[0]))


def _gauge_count(planes) -> int:
    """Rotations about the reference tracker that no range and no known plane sees: 3 without a known plane,
    1 with known planes all parallel (about their normal), 0 otherwise."""
    return {0: 3, 1: 1}.get(_normal_rank(_known_normals(planes)), 0)


def range_findings(log: Log, scene: Scene) -> tuple[str, ...]:
    """The sentences of the module docstring that apply to the static points only ranges place."""
    only = range_only_trackers(log, scene)
    ranging = np.unique(log.tracker[(log.point >= 0)])
    if len(only) < 3 or len(only) < len(ranging):  # a tracker with angles sees rotations: other counts apply
        return ()
    out: list[str] = []
    trackers = [scene.tracker(log.tracker_ids[k]) for k in only]
    names = ", ".join(t.id for t in trackers)
    plane_of = _plane_of_points(log)
    static = (log.point >= 0) & np.isfinite(log.range_m)
    points = np.unique(log.point[static])
    used = sorted(set(int(k) for k in plane_of[points] if k >= 0))
    planes = [scene.plane(log.plane_ids[k]) for k in used]
    known = _known_normals(planes)
    rank = _normal_rank(known)
    free_planes = [p.id for p in planes if p.normal_sigma_rad is not None or p.offset_sigma_m is not None]
    if planes and rank == 0:
        out.append(f"range-only trackers ({names}) on free planes ({', '.join(free_planes)}): the whole set-up can "
                   "turn about the reference tracker (three rotations) without changing a range or moving a point "
                   "off its plane; only the priors of the trackers' positions and of the planes fix the frame "
                   "(Zhuang's second strategy). Hold one plane known to remove one rotation, two or three "
                   "non-parallel ones to remove all")
    elif not planes:
        out.append(f"range-only trackers ({names}) and no plane: the whole set-up can turn about the reference "
                   "tracker (three rotations) without changing a range; only the priors of the trackers' positions "
                   "fix the frame")
    if rank == 1 or (len(planes) == 1 and planes[0].id in free_planes):
        held = [p.id for p in planes if p.id not in free_planes] or [p.id for p in planes]
        extra = (" and, the plane being free, its offset trades off against the beam-length offsets"
                 if len(planes) == 1 and free_planes else "")
        where = f"all points on one plane ({held[0]})" if len(planes) == 1 else \
            f"the known planes ({', '.join(held)}) parallel"
        out.append(f"{where}: the set-up can turn about their normal "
                   f"through the reference tracker without changing a range{extra} (Zhuang Theorem 4, "
                   "eq. 39: a single plane cannot calibrate a multi-tracker system); add points on a known plane "
                   "of another normal")
    reasons: dict[int, str] = {}
    range_points(log, scene, complete_points(log, scene), strict=False, reasons=reasons, on_line=True)
    on_line = [int(j) for j in points if reasons.get(int(j)) == "line"]
    if on_line:
        def listed(ids):
            return ", ".join(ids[:5]) + (f" and {len(ids) - 5} more" if len(ids) > 5 else "")

        turning = [log.point_ids[j] for j in on_line if plane_of[j] < 0]
        held = [log.point_ids[j] for j in on_line if plane_of[j] >= 0]
        parts = []
        if turning:
            parts.append(f"{len(turning)} point{'s' if len(turning) > 1 else ''} on no plane ({listed(turning)}) can "
                         "turn about the line without changing a range (one direction of the null space each)")
        if held:
            parts.append(f"{len(held)} point{'s' if len(held) > 1 else ''} on planes ({listed(held)}) are held by "
                         "their plane to the two places where it cuts the circle, a discrete ambiguity")
        out.append("trackers that stand on one line range " + " and ".join(parts) + " (Zhuang Theorem 1: their "
                   "spheres meet in a circle about the line); taken for the analysis: " + ROOT_RULES["line"] +
                   ". Add a tracker off the line")
    free_points = points[plane_of[points] < 0]
    if len(free_points):
        chosen: dict[str, list[str]] = {}
        for j in free_points:
            rule = reasons.get(int(j))
            if rule in ("side", "up"):
                chosen.setdefault(rule, []).append(log.point_ids[int(j)])
        for rule, ids in chosen.items():
            shown = ", ".join(ids[:5]) + (f" and {len(ids) - 5} more" if len(ids) > 5 else "")
            out.append(f"the trackers {names} lie in one plane (or so nearly that the ranges cannot tell the sides "
                       f"apart) and {len(ids)} point{'s' if len(ids) > 1 else ''} ({shown}) lie on no plane: each "
                       "has a mirror image through the trackers' plane with the same ranges, a discrete ambiguity "
                       f"no derivative shows; taken: {ROOT_RULES[rule]}")
    count = redundancy(log, scene)
    needed = count["point_unknowns"] + count["parameters"] - count["gauges"]
    if count["redundancy"] < 0:
        per = _per_point_redundancy(log, points, plane_of)
        more = f"; each further point like these adds {per} equation{'s' if per != 1 else ''} more than unknowns, " \
               f"so at least {_points(math.ceil(-count['redundancy'] / per))} more are needed" if per > 0 else \
               "; points like these add no information on the trackers (as many ranges as coordinates): add " \
               "trackers, planes or angle readings"
        gauges = f" once the {count['gauges']} rotation{'s' if count['gauges'] > 1 else ''} no range sees " \
            "are set aside" if count["gauges"] else ""
        out.append(f"too few readings: {count['ranges']} ranges and {count['plane_constraints']} plane constraints "
                   f"for {count['point_unknowns']} point coordinates and {count['parameters']} parameter components "
                   f"({needed} unknowns{gauges}): {-count['redundancy']} short{more}")
    return tuple(out)


def _points(n: int) -> str:
    return f"{n} point{'s' if n != 1 else ''}"


def _per_point_redundancy(log: Log, points: np.ndarray, plane_of: np.ndarray) -> int:
    """Equations less unknowns of a typical point of the log (the median): its trackers' ranges, plus one on a
    plane, less three."""
    static = (log.point >= 0) & np.isfinite(log.range_m)
    counts = np.zeros(len(log.point_ids), int)
    pairs = np.unique(log.point[static] * max(len(log.tracker_ids), 1) + log.tracker[static])
    np.add.at(counts, pairs // max(len(log.tracker_ids), 1), 1)
    each = counts[points] + (plane_of[points] >= 0) - 3
    return int(np.median(each)) if len(each) else 0

"""``simulate multilateration``: range-only trackers (laser tracers, interferometers) on static points.

The classic multilateration set-up and the "distance only" case of Zhuang et al. (section 3.2,
eq. 31-38; Theorem 4 for the planes): every tracker reads only the distance from its centre to
each point, ``l = |p - t_k|`` (absolute ranges) or ``l = |p - t_k| - l_r,k`` (relative ranges:
an interferometer count with an unknown beam-length offset ``l_r``, eq. 10).  No angle cell is
written; the scene states no angle sigma.

* **Trackers**: T1 the reference at the origin; T2 at (2.2, 0.1, 0.15) m, T3 at (0.2, 2.4, 0.3) m
  (not on one line: Theorem 1), with ``trackers=4`` also T4 at (1.1, 1.3, 1.9) m (off the plane
  of the first three: the mirror ambiguity of free points goes).  Rotations are identity and not
  estimated: a distance does not see them.
* **Points**: ``points_per_plane`` on each of three planes whose normals are independent
  (Theorem 4: ``x = 3``, ``y = 3.2``, ``z = -1.5`` m, patches about 2 x 1 m, 2.5-4 m from the
  trackers), each pushed off its plane by N(0, roughness); ``free_points`` more on no plane.
  Every point lies below the trackers' plane, so the mirror root of eq. (4) is the wrong one by
  metres and the initial values must choose it from the planes.
* **Noise**: Gaussian, ``sigma_range_m`` (1 um) on every range, roughness 5 um; the scene states
  both, so a Monte Carlo campaign tests the stated covariances against the truth.
* **Scene guesses**: the truth plus a draw from the prior they state: positions 5 mm (T2.., T1 is
  the reference and fixed), beam-length offsets 1 mm (relative ranges only).  ``planes``:
  ``"known"`` the true planes held fixed (Zhuang's first strategy), ``"free"`` the planes
  estimated from guesses 10 mrad / 1 mm off (the second strategy: rotations about the reference
  are then a gauge, fixed only by the priors), ``"none"`` no plane at all (every point free).
"""

from __future__ import annotations

import math

import numpy as np

from ..io.log import Log
from ..io.parameters import ParameterEstimate, ParameterSet
from ..io.truth import Truth
from ..types import PlaneSpec, Scene, TrackerSpec
from . import Simulation

__all__ = ["simulate", "TRACKERS", "PLANES", "SIGMA_RANGE_M", "ROUGHNESS_M", "PRIOR_POSITION_M", "PRIOR_OFFSET_M"]

TRACKERS = (  # id, centre (m), true beam-length offset l_r (m, relative ranges)
    ("T1", (0.0, 0.0, 0.0), 2.0001),
    ("T2", (2.2, 0.1, 0.15), 1.5),
    ("T3", (0.2, 2.4, 0.3), 0.8),
    ("T4", (1.1, 1.3, 1.9), 1.1),
)
PLANES = (  # id, normal, offset, the patch (ranges of the two free coordinates)
    ("P1", (1.0, 0.0, 0.0), 3.0, ((0.5, 2.5), (-1.2, -0.3))),
    ("P2", (0.0, 1.0, 0.0), 3.2, ((0.3, 2.3), (-1.2, -0.3))),
    ("P3", (0.0, 0.0, 1.0), -1.5, ((0.5, 2.5), (0.5, 2.5))),
)
FREE_BOX_M = ((0.6, 2.0), (0.4, 1.8), (-1.2, -0.6))  # free points: below the trackers, inside the planes
SIGMA_RANGE_M = 1e-6
ROUGHNESS_M = 5e-6
PRIOR_POSITION_M = 5e-3
PRIOR_OFFSET_M = 1e-3
PRIOR_NORMAL_RAD = 10e-3
PRIOR_PLANE_OFFSET_M = 1e-3
PLANE_CHOICES = ("known", "free", "none")
RANGE_CHOICES = ("relative", "absolute")


def _tilt(normal: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    tilted = normal + rng.normal(0.0, sigma, 3)
    tilted -= (tilted - normal) @ normal * normal  # tangent draw, then back onto the sphere
    return tilted / np.linalg.norm(tilted)


def simulate(seed: int = 0, points_per_plane: int = 8, trackers: int = 3, ranges: str = "relative",
             planes: str = "known", free_points: int | None = None, sigma_range_m: float = SIGMA_RANGE_M,
             centres=None, plane_ids: tuple[str, ...] | None = None) -> Simulation:
    """A range-only static log, its scene of guesses and the truth (module docstring).

    ``free_points``: points on no plane (default 2, or ``3 * points_per_plane`` with ``planes="none"``);
    ``centres`` ((n, 3), m): other tracker centres than :data:`TRACKERS`' (any geometry, degenerate ones
    included, for tests); ``plane_ids``: a subset of the planes (``("P3",)``: Theorem 4's single plane).
    ``truth.csv`` row k is point k (time_s = k); the truth parameters name T2.. positions, every
    relative tracker's ``range_offset_m`` and, with ``planes="free"``, the planes.
    """
    if centres is not None:
        centres = np.asarray(centres, float).reshape(-1, 3)
        trackers = len(centres)
    if not 3 <= trackers <= len(TRACKERS) and centres is None:
        raise ValueError(f"trackers must be 3 or {len(TRACKERS)}, got {trackers}")
    if free_points is None:
        free_points = 3 * int(points_per_plane) if planes == "none" else 2
    if ranges not in RANGE_CHOICES:
        raise ValueError(f"ranges must be one of {RANGE_CHOICES}")
    if planes not in PLANE_CHOICES:
        raise ValueError(f"planes must be one of {PLANE_CHOICES}")
    per_plane = 0 if planes == "none" else int(points_per_plane)
    if per_plane + free_points <= 0 or (planes == "none" and free_points < 1):
        raise ValueError("no point to simulate")
    rng = np.random.default_rng(seed)
    points, plane, ids = [], [], []
    used = tuple(p for p in PLANES if plane_ids is None or p[0] in plane_ids) if per_plane else ()
    for k, (pid, normal, offset, (u, v)) in enumerate(used):
        s, t = rng.uniform(*u, per_plane), rng.uniform(*v, per_plane)
        fixed = np.full(per_plane, offset)
        p = {"P1": (fixed, s, t), "P2": (s, fixed, t), "P3": (s, t, fixed)}[pid]
        points.append(np.column_stack(p) + np.outer(rng.normal(0.0, ROUGHNESS_M, per_plane), normal))
        plane += [k] * per_plane
        ids += [f"{pid}-{i + 1:02d}" for i in range(per_plane)]
    if free_points:
        points.append(np.column_stack([rng.uniform(*box, free_points) for box in FREE_BOX_M]))
        plane += [-1] * free_points
        ids += [f"F-{i + 1:02d}" for i in range(free_points)]
    points, plane = np.vstack(points), np.array(plane)
    m = len(points)
    chosen = TRACKERS[:trackers] if centres is None else tuple(
        (f"T{i + 1}", tuple(c), 1.0 + 0.1 * i) for i, c in enumerate(centres))
    relative = ranges == "relative"

    time, tracker, range_m, point, plane_rows = ([] for _ in range(5))
    for i, (_, centre, offset) in enumerate(chosen):
        distance = np.linalg.norm(points - np.array(centre), axis=1)
        range_m.append(distance - (offset if relative else 0.0) + rng.normal(0.0, sigma_range_m, m))
        time.append(np.arange(m, dtype=float))
        tracker.append(np.full(m, i))
        point.append(np.arange(m))
        plane_rows.append(plane)
    order = np.argsort(np.concatenate(time) * trackers + np.concatenate(tracker), kind="stable")
    cat = lambda rows: np.concatenate(rows)[order]  # noqa: E731
    log = Log(cat(time), cat(tracker), tuple(t[0] for t in chosen), range_m=cat(range_m), point=cat(point),
              point_ids=tuple(ids), plane=cat(plane_rows), plane_ids=tuple(p[0] for p in used))

    specs, truths = [], []
    for i, (tid, centre, offset) in enumerate(chosen):
        reference = i == 0
        guess = np.array(centre) + (0.0 if reference else rng.normal(0.0, PRIOR_POSITION_M, 3))
        specs.append(TrackerSpec(
            id=tid, model="spherical", range_kind=ranges, reference=reference,
            position_m=tuple(float(x) for x in guess), rotation_rpy_rad=(0.0, 0.0, 0.0),
            sigma_range_m=sigma_range_m, sigma_azimuth_rad=None, sigma_zenith_rad=None,
            position_sigma_m=None if reference else PRIOR_POSITION_M,
            range_offset_m=float(offset + rng.normal(0.0, PRIOR_OFFSET_M)) if relative else 0.0,
            range_offset_sigma_m=PRIOR_OFFSET_M if relative else None))
        if not reference:
            truths.append(ParameterEstimate(f"{tid}.position_m", np.array(centre, float)))
        if relative:
            truths.append(ParameterEstimate(f"{tid}.range_offset_m", float(offset)))
    plane_specs = []
    for pid, normal, offset, _ in used:
        normal = np.array(normal, float)
        if planes == "free":
            plane_specs.append(PlaneSpec(pid, tuple(float(x) for x in _tilt(normal, PRIOR_NORMAL_RAD, rng)),
                                         float(offset + rng.normal(0.0, PRIOR_PLANE_OFFSET_M)), ROUGHNESS_M,
                                         normal_sigma_rad=PRIOR_NORMAL_RAD, offset_sigma_m=PRIOR_PLANE_OFFSET_M))
            truths += [ParameterEstimate(f"{pid}.normal", normal), ParameterEstimate(f"{pid}.offset_m", float(offset))]
        else:
            plane_specs.append(PlaneSpec(pid, tuple(normal), float(offset), ROUGHNESS_M))
    truth = Truth(np.arange(m, dtype=float), points, np.zeros_like(points))
    notes = (f"{trackers} range-only trackers ({ranges} ranges), planes {planes}, {per_plane} points per plane, "
             f"{free_points} free points; noise N(0, {sigma_range_m} m), roughness N(0, {ROUGHNESS_M} m); "
             "truth.csv row k is point k (time_s = k)",)
    return Simulation("multilateration", seed, log, Scene(tuple(specs), tuple(plane_specs), None), truth,
                      ParameterSet(tuple(truths)), notes)

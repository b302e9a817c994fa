"""A log and its scene, read together and checked against each other.

Every command that takes ``LOG --scene SCENE`` starts here, so that all input
errors are found before any output is written.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .log import Log, read_log
from .scene import Scene, read_scene


@dataclass(frozen=True, eq=False)
class Inputs:
    log: Log
    scene: Scene


def read_inputs(log_path: str | os.PathLike, scene_path: str | os.PathLike) -> Inputs:
    """Read the scene, then the log with the scene's tracker and plane ids, and cross-check them."""
    scene = read_scene(scene_path)
    log = read_log(log_path, scene.tracker_ids, scene.plane_ids)
    check_points(log)
    check_kinematic(log, scene)
    check_sigmas(log, scene)
    return Inputs(log, scene)


#: (log column, the component's name in messages, the scene key of its noise sigma)
SIGMA_KEYS = (("range_m", "range", "sigma_range_m"), ("azimuth_rad", "azimuth", "sigma_azimuth_rad"),
              ("zenith_rad", "zenith", "sigma_zenith_rad"))


def check_sigmas(log: Log, scene: Scene) -> None:
    """Every component the log holds for a tracker (range, azimuth, zenith) has its noise sigma in the scene.

    The scene may leave out the sigma of a component a tracker never measures (the angles of a
    range-only interferometer); one the log does hold is an error at the scene key, with the line of
    the tracker's table and the first log line holding such a reading.
    """
    for k, tracker_id in enumerate(log.tracker_ids):
        i = scene.tracker_ids.index(tracker_id)
        tracker = scene.trackers[i]
        rows = log.tracker == k
        for column, name, key in SIGMA_KEYS:
            if getattr(tracker, key) is not None:
                continue
            held = np.flatnonzero(rows & ~np.isnan(getattr(log, column)))
            if len(held):
                raise scene.key_error(f"trackers[{i}].{key}", f"missing: the log holds {name} readings of tracker "
                                      f"{tracker_id} ({log.source or 'log'} line {int(log.line[held[0]])})")


def check_points(log: Log) -> None:
    """A static point lies on one plane only: every row of a point names the same plane."""
    static = np.flatnonzero(log.point >= 0)
    if not len(static):
        planes_without_point = np.flatnonzero(log.plane >= 0)
        if len(planes_without_point):
            raise InputError(log.source, "a 'plane' cell needs a 'point' cell (the plane is what a static point lies on)",
                             int(log.line[planes_without_point[0]]))
        return
    order = static[np.lexsort((log.line[static], log.point[static]))]
    same = log.point[order[1:]] == log.point[order[:-1]]
    differ = same & (log.plane[order[1:]] != log.plane[order[:-1]])
    if differ.any():
        k = int(np.flatnonzero(differ)[0])
        first, second = order[k], order[k + 1]
        plane = lambda i: log.plane_ids[log.plane[i]] if log.plane[i] >= 0 else "no plane"  # noqa: E731
        raise InputError(
            log.source,
            f"point '{log.point_ids[log.point[second]]}' is on {plane(second)} here but on {plane(first)} "
            f"at line {log.line[first]}",
            int(log.line[second]),
        )


def check_kinematic(log: Log, scene: Scene) -> None:
    """Kinematic rows (no point id) need the scene's [motion] section for filtering and smoothing."""
    if scene.motion is None and log.kinematic.any():
        row = int(np.flatnonzero(log.kinematic)[0])
        raise InputError(scene.source, f"the log has kinematic readings (no point id, e.g. line {log.line[row]}) "
                         "but the scene has no [motion] section", key="motion")

"""Fixed-lag smoothing of rows pushed from memory: the replay's loop without files.

:class:`Replay` runs the same loop as ``lt-graph replay`` (:mod:`.run`: the IMM front end, the
batch smoother's factors in an ISAM2 window, epochs leaving it ``lag_s`` after the newest
reading) on rows a program pushes as they arrive -- a live feed, or a log read in pieces.
Each :meth:`Replay.push` returns the epochs that left the window, with their smoothed state and
marginal position covariance at that moment; :meth:`Replay.close` returns the rest and sets
:attr:`Replay.parameters` (the unknowns' estimates at the end).

What a file replay learns from its validating survey of the whole log, the in-memory replay
takes from the first rows pushed: the trackers the front end reads (those whose pose the scene
holds, or every tracker with complete readings there, :func:`.frontend.anchored_trackers`) and
whether static points call for the QR factorisation from the start.  Push rows of every tracker
in the first call when they are available.
"""

from __future__ import annotations

import math
import threading
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..graph.smoother import MODE_NAMES, SmootherOptions, motion_settings
from ..graph.stack import with_large_stack
from ..io.inputs import check_points, check_sigmas, resolve_readings
from ..models.noise import NoiseModel, read_noise_model
from ..types import Log, ParameterSet, PathEstimate, Scene
from .model import ReplayModel
from .run import ReplayOptions, _Run, run_class
from .stream import Survey, check_gimbal_angles, check_planes_across_blocks

__all__ = ["Replay"]


class _EpochCollector:
    """Where the loop puts the epochs that leave the window: arrays, taken by each push."""

    path = None

    def __init__(self):
        self.rows = 0
        self._parts: list[tuple] = []

    def add_epochs(self, time_s, position_m, velocity_m_s, covariance_m2, modes) -> None:
        self._parts.append((np.asarray(time_s, float), position_m, velocity_m_s, covariance_m2, modes))
        self.rows += len(time_s)

    def flush(self, log_time_s=None) -> None:
        pass

    def close(self, compact: bool = True) -> None:
        pass

    def take(self) -> PathEstimate:
        parts, self._parts = self._parts, []
        if not parts:
            return PathEstimate(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)),
                                {m: np.zeros(0) for m in MODE_NAMES})
        time_s, position, velocity, covariance, modes = (np.concatenate(c) for c in zip(*parts))
        return PathEstimate(time_s, position, velocity, covariance,
                            {m: modes[:, i] for i, m in enumerate(MODE_NAMES)})


class Replay:
    """Fixed-lag smoothing of pushed rows (module docstring).

    ``scene``: a validated :class:`~lt_graph.types.Scene`; ``lag_s``: the window's lag in seconds of
    log time; ``parameters``: a previous run's :class:`~lt_graph.types.ParameterSet` whose estimates
    become the unknowns' priors (as ``--parameters``); ``smoother``: the motion, robust and gap
    settings of the batch smoother; ``noise``: a noise estimate's reading noise, densities, Student-t shapes and
    speed scales (a :class:`~lt_graph.models.noise.NoiseModel`, or the path of its ``parameters.json``: as
    ``replay --noise-from``; None: the scene's); ``settle_max_s``: the longest warm-up (:mod:`.run`); ``engine``: the window,
    ``"batched"`` (:mod:`.batched_window`, where it supports the scene and the first rows pushed hold no static
    point: rows of static points pushed later are then a ValueError) or ``"isam2"`` (:mod:`.smoother`).
    Raises :class:`~lt_graph.errors.InputError` for a bad lag or parameters, and from :meth:`push`
    for rows out of time order or a gimbal-mirror reading without its joint angles.
    """

    def __init__(self, scene: Scene, lag_s: float = 0.5, *, parameters: ParameterSet | None = None,
                 smoother: SmootherOptions | None = None, settle_max_s: float = 30.0, progress: bool = False,
                 engine: str = "batched", noise=None):
        if not (isinstance(lag_s, (int, float)) and math.isfinite(lag_s) and lag_s >= 0.0):
            raise InputError("lag_s", f"must be a number of seconds >= 0, got {lag_s!r}")
        smoother = smoother or SmootherOptions(progress=False)
        if noise is not None and not isinstance(noise, NoiseModel):
            noise = read_noise_model(noise, scene)
        if noise is not None:
            smoother = replace(smoother, noise=noise)
        self.scene, self.lag_s = scene, float(lag_s)
        if engine not in ("batched", "isam2"):
            raise ValueError(f"engine must be 'batched' or 'isam2', got {engine!r}")
        self.options = ReplayOptions(smoother=smoother, settle_max_s=settle_max_s, progress=progress,
                                     parameters_json=False, engine=engine)
        self.model = ReplayModel(scene, motion_settings(scene, smoother), parameters, "parameters",
                                 smoother.robust, smoother.robust_k, smoother.noise)
        self.parameters: ParameterSet | None = None
        self._sink = _EpochCollector()
        self._run: _Run | None = None
        self._last_time = -math.inf
        self._planes_of: dict = {}  # point -> (plane, line of its first row), across pushes
        self._closed = False

    def push(self, rows: Log) -> PathEstimate:
        """Rows read since the last push (any order within them; none older than the rows pushed before):
        the epochs that left the window."""
        if self._closed:
            raise ValueError("the replay is closed")
        if not len(rows):
            return self._sink.take()
        order = np.argsort(rows.time_s, kind="stable")
        rows = rows.select(order) if np.any(order != np.arange(len(rows))) else rows
        if rows.time_s[0] < self._last_time:
            line = int(rows.line[0]) if rows.line is not None else None
            raise InputError(rows.source or "rows", f"time {rows.time_s[0]:.6f} s is before the rows pushed earlier "
                             f"(up to {self._last_time:.6f} s)", line)
        if tuple(rows.tracker_ids) != tuple(self.scene.tracker_ids):
            raise InputError(rows.source or "rows", f"the rows' tracker ids {list(rows.tracker_ids)} are not the scene's "
                             f"{list(self.scene.tracker_ids)}: read them with the scene (lt.read)")
        rows = resolve_readings(rows, self.scene)
        check_points(rows)
        check_planes_across_blocks(rows, self._planes_of)
        check_sigmas(rows, self.scene)
        check_gimbal_angles(rows, self.scene)
        self._last_time = float(rows.time_s[-1])
        if self._run is None:
            survey = _survey_of(rows, self.scene)
            self._run = run_class(self.scene, survey, self.options)(None, self.scene, survey, self.lag_s, self.model, self._sink,
                             threading.Event(), self.options)
        with_large_stack(lambda: self._run.feed(rows))
        return self._sink.take()

    def close(self) -> PathEstimate:
        """The end of the rows: every epoch still in the window; :attr:`parameters` holds the unknowns' estimates."""
        if self._closed:
            return self._sink.take()
        self._closed = True
        if self._run is not None:
            self.parameters = with_large_stack(self._run.finish)
        return self._sink.take()

    def __enter__(self) -> "Replay":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()


def _survey_of(rows: Log, scene: Scene) -> Survey:
    """What the loop needs to know ahead, from the first rows pushed (module docstring)."""
    index = [scene.tracker_ids.index(tid) for tid in rows.tracker_ids]
    trackers = sorted({index[k] for k in np.unique(rows.tracker).tolist()})
    kinematic = rows.kinematic
    complete = kinematic & np.isfinite(rows.readings()).all(1)
    complete_trackers = sorted({index[k] for k in np.unique(rows.tracker[complete]).tolist()})
    return Survey(len(rows), float(rows.time_s[0]), float(rows.time_s[-1]), tuple(trackers), int(kinematic.sum()),
                  int((~kinematic).sum()), tuple(complete_trackers), True)

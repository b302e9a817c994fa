"""Fixed-lag smoothing replayed from logs (``lt-graph replay``).

The log is read as a stream, the IMM front end runs online, and the batch smoother's
factors go into a fixed-lag window -- the batched engine's (:mod:`.batched_window`, the
default where it supports the log: no static points, spherical or Cartesian trackers) or one
over ISAM2 (:mod:`.smoother`, ``ReplayOptions(engine="isam2")``); each epoch is written to
``path.csv`` when it leaves the window, with its smoothed value and marginal covariance at that
moment.

Entry point for the CLI (``lt-graph replay LOG --scene SCENE --lag SECONDS --out DIR
[--parameters parameters.json] [--robust LOSS] [--gap-epochs S] [--warm-up-max S]``)::

    from lt_graph.replay import replay
    summary = replay(log_path, scene_path, lag_s, out_dir, parameters_path)   # InputError: exit 2

Speed and accuracy against the batch smoother: ``python -m bench replay`` (``docs/benchmarks.md``;
earlier figures in ``docs/history.md``).  In memory (no files): :class:`lt_graph.Replay`
(:mod:`.memory`).

Modules: :mod:`.stream` (validating survey, time-ordered blocks), :mod:`.window` (update
batches, which epochs leave when), :mod:`.frontend` (the online IMM: initial states, modes),
:mod:`.model` (the factors, priors from ``parameters.json``), :mod:`.memory` (rows pushed from memory), :mod:`.smoother` (the ISAM2
window; the measured choice against IncrementalFixedLagSmoother), :mod:`.batched_window` and
:mod:`.batched_run` (the window on the batched engine, and the loop around it), :mod:`.writer` (the
appendable ``path.csv``), :mod:`.run` (the loop, signals, progress).
"""

from .run import ReplayOptions, ReplaySummary, replay
from .smoother import LagSmoother, SmootherSettings
from .window import Batcher, EpochWindow, update_period

__all__ = [
           "Batcher",
           "EpochWindow",
           "LagSmoother",
           "ReplayOptions",
           "ReplaySummary",
           "SmootherSettings",
           "replay",
           "update_period",
]

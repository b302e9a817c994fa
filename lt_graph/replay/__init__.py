"""Fixed-lag smoothing replayed from logs (issue [7/8], ``lt-graph replay``).

The log is read as a stream, the IMM front end runs online, and the batch smoother's
factors go into a fixed-lag window over ISAM2; each epoch is written to ``path.csv`` when it
leaves the window, with its smoothed value and marginal covariance at that moment.

Entry point for the CLI (``lt-graph replay LOG --scene SCENE --lag SECONDS --out DIR
[--parameters parameters.json] [--robust LOSS] [--gap-epochs S] [--warm-up-max S]``)::

    from lt_graph.replay import replay
    summary = replay(log_path, scene_path, lag_s, out_dir, parameters_path)   # InputError: exit 2

Measured (``python -m bench replay`` on the shared 2-core machine, session 3, the machine otherwise idle):
one tracker at 1 kHz (70 s of the cube), 3.35x / 3.37x / 2.56x real time (wall; CPU the same) at lags 0.1 /
0.5 / 2 s (lag 2 s rerun three times: 3.17 - 3.37x; the code of session 2 on the same log: 1.60 - 3.32x,
the machine's noise); three trackers at 1 kHz each with unknown poses (QR, a warm-up of 6.6 s), 0.97x on a
common trigger and 0.46x on their own clocks (three times the epochs).  ``datasets/cube`` at lag 0.5 s:
RMSE 7.88 um against the batch smoother's 8.68 um (ratio 0.91), 95.2 % of the epochs' NEES inside
chi2(3)'s 95 % interval (batch 95.8 %); over 10 seeds of the whole cube path the per-epoch ANEES has mean
2.55 (95 % band of a 10-run mean [1.68, 4.70], 90 % of the epochs inside; the batch smoother's 100-run
campaign: 2.56).  Peak memory 269.5 MB for 1 min and 271.8 MB for 10 min of log (ratio 1.008).

Modules: :mod:`.stream` (validating survey, time-ordered blocks), :mod:`.window` (update
batches, which epochs leave when), :mod:`.frontend` (the online IMM: initial states, modes),
:mod:`.model` (the factors, priors from ``parameters.json``), :mod:`.smoother` (the ISAM2
window; the measured choice against IncrementalFixedLagSmoother), :mod:`.writer` (the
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

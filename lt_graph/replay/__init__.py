"""Fixed-lag smoothing replayed from logs (issue [7/8], ``lt-graph replay``).

The log is read as a stream, the IMM front end runs online, and the batch smoother's
factors go into a fixed-lag window over ISAM2; each epoch is written to ``path.csv`` when it
leaves the window, with its smoothed value and marginal covariance at that moment.

Entry point for the CLI (``lt-graph replay LOG --scene SCENE --lag SECONDS --out DIR
[--parameters parameters.json]``)::

    from lt_graph.replay import replay
    summary = replay(log_path, scene_path, lag_s, out_dir, parameters_path)   # InputError: exit 2

Measured (``python -m bench replay`` on the shared 2-core machine; the CPU figure is what a quiet machine
gives): one tracker at 1 kHz (70 s of the cube), 3.8-4.1x real time (CPU) at lags 0.1 and 0.5 s and
3.5-3.7x at 2 s, wall 3.4-4.2x and 3.1-3.3x with the machine's other load; three trackers at 1 kHz each
with unknown poses (QR), 1.1-1.2x on a common trigger and 0.5x on their own clocks (three times the
epochs).  ``datasets/cube`` at lag 0.5 s: RMSE 8.32 um against the batch smoother's 8.86 um (ratio 0.94),
ANEES 2.62 (batch 2.44), 95 % of the epochs' NEES inside chi2(3)'s 95 % interval (batch 96 %); over 10
seeds the per-epoch ANEES has mean 2.90 with 88 % of the epochs inside its 95 % band (the batch
smoother's docstring: 2.61-2.69, 88-89 %).  Peak memory 270 MB for 1 min and for 10 min of log.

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

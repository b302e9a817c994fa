"""The fixed-lag window's arithmetic: when the smoother updates, which epochs leave the window.

* **Updates** (:class:`Batcher`): the time-ordered rows are cut into batches on a fixed grid
  of log time, ``t0 + k * period``; the smoother takes one batch per update.  A batch holds
  every row of its stamps (stamps never straddle a cut) and no batch is empty.
* **Leaving** (:class:`EpochWindow`): after the update whose newest epoch is ``T``, every
  epoch with ``t <= T - lag`` leaves the window, oldest first: it is emitted (its smoothed
  value and marginal covariance at that moment) and marginalised.  So an emitted epoch has
  seen at least ``lag`` seconds of later data, and at most ``lag + period`` (the grid's
  granularity) plus one sampling interval; the window never holds more than ``(lag + period)`` seconds of epochs.  The
  newest epoch never leaves before the end (the next interval's factor attaches to it), so
  with lag 0 each epoch leaves one update after it entered.  At the
  end of the log the rest leaves at once (:meth:`EpochWindow.drain`).  Every epoch enters
  once and leaves once, in time order.
* **Period** (:func:`update_period`): ``lag / 2.5``, clipped to [``MIN_PERIOD_S``,
  ``MAX_PERIOD_S``].  A shorter period costs more updates, each with a fixed part (the
  marginal covariance of the oldest epoch walks the Bayes tree from the root, in time linear
  in the window; the further epochs' covariances reuse that walk): halving the period to
  ``lag / 5`` makes the covariances' CPU time per epoch markedly larger (figures:
  ``docs/history.md``); a longer one delays the emission (an epoch leaves between ``lag`` and
  ``1.4 lag`` after its stamp).  ``MAX_PERIOD_S`` keeps the output flushed at least once per
  second of log time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import numpy as np

from ..io.log import Log, concatenate

__all__ = ["MAX_PERIOD_S", "MIN_PERIOD_S", "PERIOD_PER_LAG", "Batcher", "EpochWindow", "update_period"]

MIN_PERIOD_S = 0.01
PERIOD_PER_LAG = 2.5
MAX_PERIOD_S = 1.0


def update_period(lag_s: float, period_s: float | None = None) -> float:
    """The smoother's update period in log time for a lag (module docstring), or ``period_s`` if given."""
    if not (math.isfinite(lag_s) and lag_s >= 0.0):
        raise ValueError(f"the lag must be a finite number >= 0 s, got {lag_s!r}")
    if period_s is None:
        return min(MAX_PERIOD_S, max(MIN_PERIOD_S, lag_s / PERIOD_PER_LAG))
    if not (math.isfinite(period_s) and 0.0 < period_s <= 1.0):
        raise ValueError(f"the update period must be in (0, 1] s, got {period_s!r}")
    return float(period_s)


class Batcher:
    """Cut time-ordered blocks of rows into batches ``[t0 + k p, t0 + (k + 1) p)`` (module docstring)."""

    def __init__(self, period_s: float):
        self.period = float(period_s)
        self._origin: float | None = None
        self._pending: list[Log] = []
        self._cut = math.inf  # end of the batch being filled

    def _cell(self, t: float) -> float:
        """The end of the grid cell holding ``t``: the first grid time after ``t`` (rounding-proof)."""
        k = math.floor((t - self._origin) / self.period) + 1
        while self._origin + k * self.period <= t:
            k += 1
        return self._origin + k * self.period

    def push(self, block: Log) -> Iterator[Log]:
        """Take the next time-ordered block; yield the batches it completes."""
        if not len(block):
            return
        if self._origin is None:
            self._origin = float(block.time_s[0])
            self._cut = self._cell(self._origin)
        time_s = block.time_s
        start = 0
        while start < len(block):
            stop = int(np.searchsorted(time_s, self._cut, side="left"))
            if stop > start:
                self._pending.append(block.select(slice(start, stop)) if (start, stop) != (0, len(block)) else block)
            if stop == len(block):
                break
            if self._pending:
                yield self._take()
            self._cut = self._cell(float(time_s[stop]))
            start = stop

    def finish(self) -> Iterator[Log]:
        """The last batch, if rows are left."""
        if self._pending:
            yield self._take()

    def _take(self) -> Log:
        batch = self._pending[0] if len(self._pending) == 1 else concatenate(self._pending)
        self._pending = []
        return batch


class EpochWindow:
    """Epochs from entering the window to leaving it (module docstring); epochs are numbered 0, 1, ... in order."""

    def __init__(self, lag_s: float):
        self.lag = float(lag_s)
        self._times = np.empty(0)
        self._first = 0  # number of the oldest epoch in the window
        self._start = 0  # its position in self._times

    @property
    def size(self) -> int:
        return len(self._times) - self._start

    @property
    def first(self) -> int:
        """Number of the oldest epoch in the window (= how many have left)."""
        return self._first

    @property
    def end(self) -> int:
        """Number the next epoch to enter gets (= how many have entered)."""
        return self._first + self.size

    @property
    def latest(self) -> float:
        return float(self._times[-1]) if self.size else -math.inf

    def time(self, number: int) -> float:
        return float(self._times[self._start + number - self._first])

    def times(self, first: int, stop: int) -> np.ndarray:
        return self._times[self._start + first - self._first:self._start + stop - self._first].copy()

    def enter(self, times: Iterable[float]) -> range:
        """Add epochs (increasing, after the latest); their numbers."""
        times = np.asarray(times, float)
        if len(times) and (np.any(np.diff(times) <= 0.0) or (self.size and times[0] <= self._times[-1])):
            raise ValueError("epochs must enter in increasing time order")
        number = self.end
        if self._start > 4096 and self._start > self.size:
            self._times = self._times[self._start:].copy()
            self._start = 0
        self._times = np.concatenate([self._times, times])
        return range(number, number + len(times))

    def due(self) -> range:
        """Numbers of the epochs that leave now: ``t <= latest - lag``, oldest first, never the newest one (the
        next interval's factor attaches to it; with lag 0 it leaves at the next update); see :meth:`leave`."""
        if not self.size:
            return range(self._first, self._first)
        count = int(np.searchsorted(self._times[self._start:], self.latest - self.lag, side="right"))
        return range(self._first, self._first + min(count, self.size - 1))

    def drain(self) -> range:
        """Numbers of every epoch in the window (the end of the log)."""
        return range(self._first, self.end)

    def leave(self, count: int) -> None:
        """The ``count`` oldest epochs have left."""
        if not 0 <= count <= self.size:
            raise ValueError(f"cannot remove {count} of {self.size} epochs")
        self._first += count
        self._start += count

"""The replay's loop with the window on the batched engine (:mod:`.batched_window`).

The same loop as :mod:`.run` (stream, batches, IMM front end, look-ahead, warm-up, output): only
what goes into the window differs.  No GTSAM factor is made per reading or interval: a batch's
epochs (their IMM initial states and interval modes) and kinematic rows go into the window as
arrays, the window is solved again (:meth:`.batched_window.BatchedWindow.update`), and the due
epochs leave with the marginals of that factorisation.  :func:`.run.replay` and
:class:`lt_graph.Replay` choose it when :func:`.batched_window.supported` holds and
``ReplayOptions.engine`` is ``"batched"`` (the default).
"""

from __future__ import annotations

import numpy as np

from ..io.log import Log
from .batched_window import BatchedWindow
from .run import _Run

__all__ = ["BatchedRun"]


class BatchedRun(_Run):
    """:class:`.run._Run` over a :class:`BatchedWindow` (module docstring)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.smoother = BatchedWindow(self.model, self.scene, self.options.max_iterations)

    def _process(self, batch: Log, lookahead: np.ndarray, final: bool) -> None:
        if (batch.point >= 0).any():
            raise ValueError("static points are not supported by the batched replay window: use engine='isam2'")
        self._rows += len(batch)
        numbers, times, inverse, states, modes = self._new_epochs(batch, lookahead)
        if len(numbers):
            self._previous_time = float(times[-1])
        moving = batch.select(batch.kinematic)
        window = self.smoother
        window.add(times, states, modes, numbers, moving, numbers.start + np.asarray(inverse, np.int64))
        # warming up, nothing leaves: the window is solved only when the warm-up is checked (rebuild_check_s), and
        # at the end (the cost of a solve grows with the window, which grows until the unknowns settle)
        if not self._settling or final or self.window.latest >= self._next_rebuild_check:
            window.update()
        self._latest = max(self._latest, float(batch.time_s[-1]))
        self._max_window = max(self._max_window, window.size)
        if not self._settling:
            self._emit(self.window.due())
        self._maybe_rebuild()
        self._progress()

    def _emit(self, numbers: range, marginalize: bool = True) -> None:
        if not len(numbers):
            return
        states, covariance = self.smoother.leave(len(numbers), marginalize)
        self._write(numbers, states, covariance)

    def _flush_deferred(self) -> None:
        return None  # (no static points on this engine)

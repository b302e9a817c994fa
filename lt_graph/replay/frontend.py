"""The IMM front end run online: initial states and interval modes of the epochs as they arrive.

The batch smoother (:func:`lt_graph.graph.smoother.prepare`) filters the whole log with the
IMM (:func:`lt_graph.imm.run_filter`, method ``imm``, on the rows of the trackers whose pose
the scene holds), then takes each epoch's initial state from the filtered path
(:func:`~lt_graph.graph.smoother.initial_states`: positions and velocities interpolated,
accelerations from the velocities, turn rates by Ulrich eq. 26) and each interval's mode
as the IMM's most probable model at its end (:func:`~lt_graph.graph.smoother.imm_modes`).
:class:`OnlineFront` does the same block by block:

* the IMM runs over each batch's anchored rows in the compiled loop of
  :mod:`lt_graph.imm.run` (the same kernels, the estimator's state carried from batch to
  batch), starting at the first complete reading as ``run_filter`` does;
* :meth:`OnlineFront.guesses` evaluates the two smoother functions on the new epochs with a
  context of the previous ``CONTEXT`` epochs and the filtered rows since, so that the
  acceleration's finite differences and moving average see the samples before a batch's
  first epoch as the batch smoother would (the last few epochs of a batch see no later
  samples: their initial accelerations are the less smoothed, which the smoother's first
  relinearisations absorb);
* modes continue across batches: the previous interval's mode decides where a CA or CT
  stretch starts (:func:`factors.switching.modes_with_switches`);
* after a break in the readings longer than ``FilterOptions.reacquire_s`` the filters start
  afresh at the first complete reading after it, as ``run_filter`` does.

Memory stays bounded: only the filtered rows since the context's first epoch are kept.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise

import numpy as np

from factors.switching import modes_with_switches

from ..graph.smoother import bridge_gaps, gap_modes, imm_modes, initial_states, widen_manoeuvres
from ..imm import FilterOptions
from ..imm.imm import IMMEstimator, ModelFilter
from ..imm.measurement import readings_of
from ..imm.run import initialize_estimator, run_trackers
from ..io.log import Log
from ..io.path import PathEstimate
from ..io.scene import Scene

__all__ = ["CONTEXT", "OnlineFront", "anchored_trackers"]

CONTEXT = 16  # previous epochs each batch's initial states see (>= the half width of initial_states' average)


def anchored_trackers(scene: Scene, present) -> list[int]:
    """Scene indices of the trackers the IMM reads: those whose pose the scene holds (as the batch smoother's
    ``_anchored_rows``), or every tracker in ``present`` when none of those reads the path."""
    fixed = [i for i, t in enumerate(scene.trackers)
             if t.reference or (t.position_sigma_m is None and t.rotation_sigma_rad is None)]
    chosen = [i for i in fixed if i in present]
    return chosen or sorted(present)


def _estimator(scene: Scene, options: FilterOptions) -> IMMEstimator:
    """The IMM of ``run_filter(..., "imm", options)`` (:func:`lt_graph.imm.run.run_readings`)."""
    psd = dict(scene.motion.psd)
    psd.update(options.psd or {})
    filters = [ModelFilter(name, float(psd[name]), turn_rate_psd=options.turn_rate_psd if name == "ct" else None)
               for name in scene.motion.models]
    transition = np.array(options.transition if options.transition is not None else scene.motion.transition_matrix,
                          float)
    return IMMEstimator(filters, transition, settings=replace(options.settings, residual_mean=False))


class OnlineFront:
    """The IMM over the anchored trackers' kinematic rows, fed batch by batch (module docstring)."""

    def __init__(self, scene: Scene, anchored, options: FilterOptions, margin_s: float = 0.0):
        self.scene = scene
        self.options = options
        self.anchored = np.asarray(sorted(anchored), np.int32)
        self.estimator: IMMEstimator | None = None
        self._stacked = None
        self._previous = 0.0
        self._names: tuple[str, ...] = tuple(scene.motion.models)
        self._rows = _Rows(len(self._names))
        self._context_times = np.empty(0)
        self._context_seen = np.zeros(0, bool)
        self._last_mode: str | None = None
        self.margin_s = float(margin_s)
        self._history: tuple[np.ndarray, list[str]] = (np.empty(0), [])  # see _remember
        self._restarting = False  # after a break: waiting for a complete reading

    @property
    def started(self) -> bool:
        return self.estimator is not None

    def feed(self, batch: Log) -> None:
        """Filter the batch's kinematic rows of the anchored trackers (a break longer than the options'
        ``reacquire_s`` starts the filters afresh at the next complete reading, as ``run_filter`` does)."""
        rows = batch.kinematic & np.isin(batch.tracker, self.anchored)
        if not rows.any():
            return
        readings = readings_of(batch.select(rows), self.scene)
        points, complete = readings.points()
        time_s = readings.time_s
        reacquire = self.options.reacquire_s
        breaks = np.zeros(len(readings), bool)
        if reacquire is not None:
            before = np.concatenate([[self._previous if self.started else time_s[0]], time_s[:-1]])
            breaks = time_s - before > reacquire
        cuts = [0] + np.flatnonzero(breaks).tolist() + [len(readings)]
        for lo, hi in pairwise(cuts):
            if lo < hi:
                self._stretch(readings, points, complete, lo, hi, restart=bool(breaks[lo]))

    def _stretch(self, readings, points, complete, lo: int, hi: int, restart: bool) -> None:
        """Readings ``lo:hi`` through the compiled loop; (re)started at the first complete one if need be."""
        self._restarting = self._restarting or restart or self.estimator is None
        start = lo
        if self._restarting:
            found = np.flatnonzero(complete[lo:hi])
            if not len(found):
                return  # rows before the first complete reading of a stretch are not filtered (run_readings)
            start = lo + int(found[0])
            self.estimator = _estimator(self.scene, self.options)
            initialize_estimator(self.estimator, readings, points, start, "imm", self.options)
            self._stacked = tuple(np.array([t.kernel_arguments[i] for t in readings.trackers]) for i in range(6))
            self._previous = float(readings.time_s[start])
            self._restarting = False
        n = hi - start
        time_s = np.ascontiguousarray(readings.time_s[start:hi], float)
        out = self._rows.reserve(n)
        e = self.estimator
        self._previous = run_trackers(e.state(), e.config, e.position_velocity_index, 0, n, self._previous, time_s,
                                       np.ascontiguousarray(readings.tracker[start:hi], np.int64),
                                       np.ascontiguousarray(readings.z[start:hi], float), *self._stacked, *out[1:])
        out[0][:] = time_s

    def guesses(self, times: np.ndarray, observed: np.ndarray | None = None, lookahead=()
                ) -> tuple[np.ndarray, list[str], list[str | None]]:
        """Initial states (n, 10) of new epochs ``times``, the factor mode of the interval ending at each (with
        'switch' where a CA or CT stretch starts) and the IMM's mode of that interval; both None for the very
        first epoch (no interval ends at it).  ``observed`` (n,): False for the epochs without readings in a beam
        break; their states lie on the chord and the intervals touching them are CA, as the batch smoother's
        (:func:`~lt_graph.graph.smoother.bridge_gaps`, :func:`~lt_graph.graph.smoother.gap_modes`).
        ``lookahead``: stamps after ``times`` the filter has already seen, so that a CV interval just before a
        manoeuvre the filter finds there takes its mode (:func:`~lt_graph.graph.smoother.widen_manoeuvres`,
        with the intervals of the last ``margin_s`` before ``times`` as they were committed)."""
        times = np.asarray(times, float)
        if not len(times):
            return np.zeros((0, 10)), [], []
        observed = np.ones(len(times), bool) if observed is None else np.asarray(observed, bool)
        context = self._context_times
        filtered = self._rows.path(self._names)
        all_times = np.concatenate([context, times])
        states = initial_states(all_times, filtered)
        seen = np.concatenate([self._context_seen, observed])
        if not observed.all():
            states = bridge_gaps(all_times, states, seen)
        states = states[len(context):]
        first = not len(context)
        bounds = times if first else np.concatenate([context[-1:], times])  # the epochs around the new intervals
        ahead = np.asarray(lookahead, float)
        span = np.concatenate([bounds, ahead])
        span_seen = np.concatenate([observed if first else np.concatenate([[True], observed]), np.ones(len(ahead), bool)])
        plain = gap_modes(imm_modes(span, filtered), span_seen, self.scene.motion.models)
        history_times, history_modes = self._history
        if len(history_modes) and history_times[-1] != span[0]:
            history_times, history_modes = span[:1], []  # (a first batch, or the filter restarted)
        widened = widen_manoeuvres(history_modes + plain, np.concatenate([history_times[:-1], span]), self.margin_s)
        count = len(bounds) - 1
        new = widened[len(history_modes):len(history_modes) + count]
        if first:
            raw: list[str | None] = [None] + new
            modes: list[str | None] = [None] + modes_with_switches(new)
        else:
            raw = list(new)
            head = [self._last_mode] if self._last_mode else []
            modes = modes_with_switches(head + raw)[len(head):]
        if raw[-1] is not None:
            self._last_mode = raw[-1]
        self._remember(np.concatenate([history_times[:-1], bounds]), history_modes + plain[:count])
        self._context_times = all_times[-CONTEXT:]
        self._context_seen = seen[-CONTEXT:]
        self._rows.trim_before(self._context_times[0])
        return states, modes, raw

    def _remember(self, times: np.ndarray, modes: list[str]) -> None:
        """The committed intervals (their unwidened modes) ending within ``margin_s`` of the newest epoch."""
        keep = int(np.searchsorted(times[1:], times[-1] - self.margin_s, side="left"))
        self._history = (times[keep:], modes[keep:])


class _Rows:
    """The filtered path's recent rows: time, position, velocity, covariance, mode probabilities."""

    def __init__(self, n_modes: int):
        self.n_modes = n_modes
        self.arrays = [np.empty(0), np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 3, 3)), np.empty((0, n_modes))]

    def reserve(self, n: int) -> list[np.ndarray]:
        """n new rows appended; the views to fill (time, position, velocity, covariance, modes)."""
        old = len(self.arrays[0])
        grown = []
        for a in self.arrays:
            b = np.empty((old + n,) + a.shape[1:])
            b[:old] = a
            grown.append(b)
        self.arrays = grown
        return [a[old:] for a in grown]

    def trim_before(self, t: float) -> None:
        """Drop rows before ``t`` except the last one before it (interpolation needs it)."""
        keep = max(0, int(np.searchsorted(self.arrays[0], t, side="right")) - 1)
        if keep:
            self.arrays = [a[keep:].copy() for a in self.arrays]

    def path(self, names) -> PathEstimate:
        t, p, v, c, m = self.arrays
        return PathEstimate(t, p, v, c, {name: m[:, j] for j, name in enumerate(names)})
